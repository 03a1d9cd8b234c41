"""MJX's Warp implementation (``env.impl=warp``): what a scene's MJX rollout does differently
when MuJoCo Warp simulates it.

Three things differ from the JAX implementation, and only these:

* **The Data is made from the C model** (``mjx.make_data(mj_model, impl="warp",
  naconmax=..., njmax=...)``) with its capacities fixed when it is made: ``naconmax``
  bounds the contacts of *all* worlds of a batch together, ``njmax`` the constraint rows of
  one world. They are sized here from the JAX implementation's own per-world layout (its
  contact slots and constraint rows, the most the scene can produce), times the batch's
  world count for ``naconmax``, so no contact is ever dropped (Warp would drop, and warn).
* **One contact list for every world.** Warp's Data holds the contacts of all the worlds
  of a batch in one list (``contact__geom``, ``contact__dist``, ``contact__worldid``, the
  count ``nacon``); these fields are not batched under ``vmap``. A trial reads its own
  contacts by its world index.
* **The world index.** MJX flattens nested ``vmap``s (sessions x trials x contexts) into one
  world axis, outer axes first. :func:`world` derives the same index (and the world count)
  inside the trial from the ``vmap``s themselves: a ``custom_vmap`` whose batching rule, at
  every level, combines the level's own axis index with the index of the levels outside it.
  So the batch functions (trainer, ``--evaluate``, benchmarks) pass nothing down and need no
  Warp-specific code; a trial simulated alone is world 0 of 1. The trial's reset state is
  made to depend on the index, so that its Data is batched at every level and MJX's world
  axis is exactly the product of the ``vmap`` sizes that :func:`world` counts.

CUDA graphs (``env.warp_graph``): MJX lets Warp capture and replay a CUDA graph per call on a
GPU by default (``GraphMode.WARP``). Inside XLA's FFI callback this capture can fail with
``Warp error: unknown stream``: Warp keys its stream registry by the raw CUDA stream that
XLA hands to the callback, wraps that stream anew in every call, and a released wrapper
unregisters the stream for all of them, so a later capture begins on a stream Warp no longer
knows (``warp/native/warp.cu``, ``wp_cuda_graph_begin_capture``). Without capture
(``GraphMode.NONE``) the callback only launches kernels on XLA's stream and never looks the
stream up, but it is slow: on one H200, 50 grasp sessions trained at 35-59 s per update
without capture and 1.3 s with Warp's (the JAX implementation: 2.9 s), where the capture
did not fail. So ``auto`` is Warp's capture on a GPU, and ``none`` is the fallback where it
fails; ``jax`` (XLA's own command buffers) is there to measure. On Warp's CPU device only
``none`` and ``jax`` exist (``auto``: MJX's default there, ``jax``).

Warp compiles its kernels on first use and keeps them in its kernel cache, which
:func:`pi2jax.compile_cache.enable` puts beside JAX's compilation cache (``WARP_CACHE_PATH``).
"""

from __future__ import annotations

import functools
import importlib.util
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import custom_batching

from . import hand
from pi2jax import strict

__all__ = ["World", "world", "available", "graph_mode", "put_model", "Capacity", "capacity", "make_data",
           "finger_contacts", "GRAPH_MODES"]

GRAPH_MODES = ("auto", "none", "jax", "warp")  # env.warp_graph


def available() -> bool:
    """Whether the ``warp-lang`` package is installed (the ``warp`` extra)."""
    return importlib.util.find_spec("warp") is not None


def _warp():
    """The ``warp`` module, or a ConfigError naming the extra that installs it."""
    try:
        import warp
    except ImportError:
        raise strict.ConfigError("env.impl=warp needs the warp-lang package: pip install 'pi2jax[warp]' "
                                 "(it runs on NVIDIA GPUs and on the CPU); or use env.impl=jax") from None
    return warp


def graph_mode(name: str, platform: str | None = None):
    """The ``warp.JaxCallableGraphMode`` of ``env.warp_graph`` on ``platform`` (default: JAX's).

    Raises:
        ConfigError: an unknown name, or ``warp`` on a CPU (Warp captures CUDA graphs only).
    """
    wp = _warp()
    platform = platform or jax.default_backend()
    modes = wp.JaxCallableGraphMode
    if name == "auto":
        return modes.WARP if platform != "cpu" else modes.JAX
    if name not in GRAPH_MODES:
        raise strict.ConfigError(f"env.warp_graph must be one of {list(GRAPH_MODES)}, got {name!r}")
    if name == "warp" and platform == "cpu":
        raise strict.ConfigError("env.warp_graph=warp: Warp captures CUDA graphs only on a GPU; "
                                 "use auto, none or jax on a CPU")
    return {"none": modes.NONE, "jax": modes.JAX, "warp": modes.WARP}[name]


def put_model(m: mujoco.MjModel, graph: str = "auto"):
    """``mjx.put_model(m, impl="warp", graph_mode=graph_mode(graph))``, without Warp's
    message at every step whose solver stops at its iteration limit (``solver_iterations``,
    ``ls_iterations`` bound the work on purpose, as in the JAX implementation, which says
    nothing); overflows of the contact and constraint capacities are still reported. Warp's
    line per kernel module it loads is switched off (``warp.config.log_level``: warnings)."""
    wp = _warp()
    from mujoco import mjx
    from mujoco.mjx.third_party import mujoco_warp as mjw

    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)

    mm = mjx.put_model(m, impl="warp", graph_mode=graph_mode(graph))
    opt = mm.opt._impl
    quiet = int(opt.warn_overflow) & ~int(mjw.OverflowType.ITERATIONS) & ~int(mjw.OverflowType.LS_ITERATIONS)
    return mm.replace(opt=mm.opt.replace(_impl=opt.replace(warn_overflow=quiet)))


class World(NamedTuple):
    """A trial's place in MJX's world axis.

    Attributes:
        index: [] int32, the trial's world (0 ... n - 1; batched like the trial).
        n: the number of worlds of the batch (a Python int, fixed at trace time).
    """

    index: jax.Array
    n: int


_SIZES: list[int] = []  # the vmap sizes met by the rule, outermost first (trace time only)
_COUNTING: list[bool] = []  # non-empty while world() counts the levels


@custom_batching.custom_vmap
def _world_index(token: jax.Array) -> jax.Array:
    return jnp.zeros((), jnp.int32)


@_world_index.def_vmap
def _world_index_rule(axis_size, in_batched, token):
    if not _COUNTING:
        # a vmap applied to a function already traced (a jitted rollout, a jaxpr): its level
        # would enter the index but not the world count that sized the Data and its contact
        # list, so trials would read other worlds' contacts (or none), silently
        raise RuntimeError(
            "env.impl=warp: a vmap over an already traced rollout (e.g. jax.vmap(jax.jit(f))); the "
            f"world count fixed when it was traced leaves out this level of {axis_size}. vmap the "
            "function first, then jit it (jax.jit(jax.vmap(f))).")
    # the levels outside this one first (their rules run inside this call), then this level
    outer = _world_index(token[0] if in_batched[0] else token)
    _SIZES.append(int(axis_size))
    return outer * axis_size + jnp.arange(axis_size, dtype=jnp.int32), True


def world(*trees) -> World:
    """The world of the trial whose inputs are ``trees`` (pytrees of arrays), under any nest
    of ``vmap``s over them.

    Every ``vmap`` that encloses the trial batches at least one of its inputs, so a token
    computed from all of them (always 0) is batched at every level, and each level's
    batching rule adds its own axis: index = ((i_1 n_2 + i_2) n_3 + i_3) ..., outermost
    first, as MJX flattens nested batches; n = n_1 n_2 n_3 ...

    The ``vmap``s must enclose the trial when it is traced: a ``vmap`` applied afterwards to a
    traced function (``jax.vmap(jax.jit(f))``) batches its jaxpr without running this again,
    so ``n`` would leave that level out; its batching rule raises instead.
    """
    leaves = [jnp.asarray(x) for x in jax.tree.leaves(trees)]
    token = jnp.zeros((), jnp.int32)
    for x in leaves:
        token = token + jnp.sum(jnp.isnan(x) if jnp.issubdtype(x.dtype, jnp.inexact) else x != x).astype(jnp.int32) * 0
    del _SIZES[:]
    _COUNTING.append(True)
    try:
        index = _world_index(token)
    finally:
        _COUNTING.pop()
    n = int(np.prod(_SIZES, dtype=np.int64)) if _SIZES else 1
    del _SIZES[:]
    return World(index=index, n=n)


class Capacity(NamedTuple):
    """Per-world contact slots and constraint rows (the JAX implementation's layout)."""

    contacts: int
    rows: int


def capacity(m: mujoco.MjModel) -> Capacity:
    """The most contacts and constraint rows one world of ``m`` can have: the fixed slots of
    MJX's JAX implementation, which allots every colliding geom pair its largest number of
    contacts."""
    from mujoco import mjx

    with jax.ensure_compile_time_eval():
        d = mjx.make_data(mjx.put_model(m, impl="jax"))
    return Capacity(int(d._impl.contact.dist.shape[0]), int(d._impl.efc_J.shape[0]))


@functools.lru_cache(maxsize=16)
def _data(m: mujoco.MjModel, naconmax: int, njmax: int):
    from mujoco import mjx

    with jax.ensure_compile_time_eval():
        return mjx.make_data(m, impl="warp", naconmax=naconmax, njmax=njmax)


def make_data(m: mujoco.MjModel, cap: Capacity, w: World):
    """The empty Warp Data of one trial of ``w.n`` worlds: ``naconmax`` = n x the contact
    slots of one world, ``njmax`` = its constraint rows (made once per world count)."""
    return _data(m, max(1, w.n * cap.contacts), max(1, cap.rows))


def finger_contacts(d, ids: hand.Ids, contact_dist: float, w: World) -> jax.Array:
    """[3] :func:`envs.hand.contact_fingers` of the trial in world ``w.index`` of a Warp Data.

    The shared contact list is sorted into worlds once ([n, 3], a scatter over the list: the
    list is not batched, so this runs once per batch, not once per trial), then the trial
    takes its row."""
    impl = d._impl
    geom, dist, wid = impl.contact__geom, impl.contact__dist, impl.contact__worldid
    valid = jnp.arange(dist.shape[0]) < jnp.reshape(impl.nacon, (-1,))[0]
    finger = hand.contact_finger_index(jnp, geom, jnp.where(valid, dist, jnp.inf), ids, contact_dist)  # [naconmax]
    hit = finger >= 0
    rows = jnp.where(hit, jnp.clip(wid, 0, w.n - 1), w.n)  # misses go to a dropped row
    table = jnp.zeros((w.n + 1, 3), bool).at[rows, jnp.maximum(finger, 0)].max(hit)
    return table[w.index].astype(d.qpos.dtype)
