"""The MJX side of a task, made when it is first needed: a run in C MuJoCo
(``run.backend=native``) then never imports ``mujoco.mjx`` (about a second of start-up, and
its messages about a missing Warp). :class:`MjxEngine` is one MJX trial as a scene's episode
sees it."""

from __future__ import annotations

import importlib.util

from . import hand

__all__ = ["LazyMjx", "MjxEngine", "mjx_side", "resolve_impl"]


def resolve_impl(impl: str, platform: str | None = None, warp_measured: bool = True) -> str:
    """The MJX implementation ``env.impl`` names on JAX's ``platform`` (default: JAX's
    default backend): ``auto`` is ``warp`` on a GPU where the ``warp-lang`` package is
    installed and the scene's Warp training has been measured to match its JAX training
    (``warp_measured``, :attr:`LazyMjx.warp_measured`; docs/gpu.md), ``jax`` elsewhere (on
    a CPU the C MuJoCo engine runs the scenes, and Warp's CPU device is slower than MJX's JAX
    implementation); ``jax`` and ``warp`` are themselves."""
    if impl != "auto":
        return impl
    if platform is None:
        import jax

        platform = jax.default_backend()
    ok = platform == "gpu" and warp_measured and importlib.util.find_spec("warp") is not None
    return "warp" if ok else "jax"


class LazyMjx:
    """For a task class: its MJX model (``mjx_model``, ``env.impl``) and the empty data it
    resets from (``_data0``), built on first use, so that a run in C MuJoCo
    (``run.backend=native``) never imports ``mujoco.mjx`` (about a second, and its messages
    about a missing Warp). Both can be replaced (benchmarks swap in a Warp model). Needs
    ``self.mj_model`` and ``self.config.impl``; ``env.impl=warp`` is built at once
    (:meth:`_check_impl`), so a missing ``warp-lang`` is refused when the task is made.

    A rollout asks for its trial's world first (:meth:`trial_world`: None for the JAX
    implementation, a :class:`envs.mjx_warp.World` for Warp), then resets from
    :meth:`trial_data0` and reads finger contacts with :meth:`trial_finger_contacts`, so one
    rollout serves both implementations (:mod:`envs.mjx_warp` says what differs)."""

    _mjx_model_ = None
    _data0_ = None
    _warp_capacity_ = None
    _mjx_impl_ = None
    # whether env.impl=auto picks Warp on a GPU: set by a scene whose 50-session Warp and JAX
    # trainings were measured on one and agree within their intervals (docs/gpu.md)
    warp_measured = False

    def prepare_mjx(self) -> None:
        """Build the MJX model and data now: ``pi2jax.batch.backend_task`` calls it for the
        MJX backend, so that they are built before, not while, the trainer's programs are
        traced. For ``env.impl=warp`` the model and the per-world capacities (the Data
        itself depends on the batch: :meth:`trial_data0`)."""
        if self.mjx_impl == "warp":
            from . import mjx_warp

            _ = self.mjx_model
            if self._warp_capacity_ is None:
                self._warp_capacity_ = mjx_warp.capacity(self.mj_model)
            return
        _ = self._data0

    @property
    def mjx_impl(self) -> str:
        """The MJX implementation of :meth:`rollout` (``jax`` or ``warp``): ``env.impl``,
        ``auto`` resolved once, when first asked (:func:`resolve_impl`)."""
        if self._mjx_impl_ is None:
            self._mjx_impl_ = resolve_impl(self.config.impl, warp_measured=self.warp_measured)
        return self._mjx_impl_

    def trial_world(self, *inputs):
        """The trial's world among the batch (:func:`envs.mjx_warp.world` of the rollout's
        inputs) for ``env.impl=warp``, else None."""
        if self.mjx_impl != "warp":
            return None
        from . import mjx_warp

        return mjx_warp.world(*inputs)

    def trial_data0(self, world=None):
        """The empty data a trial resets from: :attr:`_data0` (JAX implementation), or the
        Warp Data sized to ``world.n`` worlds, its qpos made to depend on the world index (so
        the trial's Data is batched at every ``vmap`` level: :mod:`envs.mjx_warp`)."""
        if world is None:
            return self._data0
        from . import mjx_warp

        if self._warp_capacity_ is None:
            self._warp_capacity_ = mjx_warp.capacity(self.mj_model)
        d0 = mjx_warp.make_data(self.mj_model, self._warp_capacity_, world)
        return d0.replace(qpos=d0.qpos + (world.index * 0).astype(d0.qpos.dtype))

    def trial_finger_contacts(self, d, world=None):
        """[3] finger contacts with the object of the trial's Data (either implementation)."""
        if world is None:
            return mjx_side().finger_contacts_mjx(d, self.ids, self.config.contact_dist)
        from . import mjx_warp

        return mjx_warp.finger_contacts(d, self.ids, self.config.contact_dist, world)

    def _check_impl(self) -> None:
        if self.config.impl == "warp":  # auto never asks for a missing warp-lang
            _ = self.mjx_model

    @property
    def mjx_model(self):
        if self._mjx_model_ is None:
            import jax

            from . import hand_mjx

            with jax.ensure_compile_time_eval():  # concrete arrays, also when first read inside a trace
                self._mjx_model_ = hand_mjx.put_model(self.mj_model, self.mjx_impl,
                                                      self.config.warp_graph)
        return self._mjx_model_

    @mjx_model.setter
    def mjx_model(self, value) -> None:
        self._mjx_model_ = value

    @property
    def _data0(self):
        if self._data0_ is None:
            import jax
            from mujoco import mjx

            if self.mjx_impl == "warp":  # Warp's Data depends on the batch: trial_data0
                raise AttributeError("env.impl=warp: a trial's data is trial_data0(world), sized to its batch")
            model = self.mjx_model
            with jax.ensure_compile_time_eval():
                self._data0_ = mjx.make_data(model)
        return self._data0_

    @_data0.setter
    def _data0(self, value) -> None:
        self._data0_ = value


def mjx_side():
    """:mod:`envs.hand_mjx`, imported when an MJX rollout is first traced."""
    from . import hand_mjx

    return hand_mjx


class MjxEngine:
    """The MJX physics of one trial of ``task`` (a :class:`LazyMjx` task with ``scene``,
    ``ids``, ``arm`` and ``config``) as its scene's episode sees it
    (:class:`envs.episode.Engine`, the state an ``mjx.Data``); ``world``: the trial's world
    for ``env.impl=warp`` (:meth:`LazyMjx.trial_world`), else None."""

    def __init__(self, task, world=None):
        self.task, self.world = task, world

    def step(self, d, cmd: hand.Command):
        """One DMP step: ``substeps`` MJX steps with the arm's law towards ``cmd``."""
        t = self.task
        return mjx_side().step_mjx(t.mjx_model, d, t.ids, t.arm, cmd, t.config.substeps)

    def healthy(self, d):
        """[] False once the physics blew up (the scene's ``healthy``)."""
        import jax.numpy as jnp

        return self.task.scene.healthy(jnp, d.qpos, d.qvel)

    def obj_pose(self, d):
        """[7] the object's free-joint qpos."""
        o = self.task.ids.obj_qadr
        return d.qpos[o:o + 7]

    def lowest_z(self, d):
        """[] lowest point of the hand's collision capsules (m)."""
        import jax.numpy as jnp

        t = self.task
        return hand.lowest_z(jnp, d.geom_xpos, d.geom_xmat, t.mjx_model.geom_size, t.ids)

    def finger_contacts(self, d):
        """[3] finger contacts with the object (:meth:`LazyMjx.trial_finger_contacts`)."""
        return self.task.trial_finger_contacts(d, self.world)
