"""One loop for a trial's episode in every engine: compiled to ``lax.scan`` for MJX, run as a
Python loop in NumPy for C MuJoCo.

A scene writes its episode once, as ``step(carry, x) -> (carry, y)`` over an array module
``xp`` and an :class:`Engine` (the physics: ``step`` the state with a command, read what the
costs need), and runs it with :func:`scan` (per-step inputs ``xs``: the grasp's DMP
trajectory and lift) or :func:`loop` (the step's index only: a closed loop, as
pick-and-place's, whose commands come from the state):

* ``xp`` = ``jax.numpy``: one trial (the batch is ``vmap``), the time axis of ``xs`` and of
  the outputs first, ``lax.scan``;
* ``xp`` = ``numpy``: N trials in lockstep (``envs.lockstep.Lockstep``), the trial axis
  first and the time axis second, a Python loop whose outputs are stacked on axis 1.

This is the shape of MuJoCo Playground's ``mjx_env.py`` (a state, ``reset`` / ``step``), with
the engine kept apart from the scene so that the same episode runs on MJX (JAX or Warp) and on
C MuJoCo.

Axis letters: ``N`` trials (NumPy), ``T`` steps.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Engine", "scan", "loop"]


class Engine(Protocol):
    """The physics of one trial (MJX) or of N in lockstep (C MuJoCo), as an episode sees it.

    ``state`` is the engine's (an ``mjx.Data``, a ``Lockstep``); ``step`` returns the next
    one (C MuJoCo steps in place and returns the same object). Readings are [...] for one
    trial, [N, ...] for a lockstep batch.
    """

    def step(self, state: Any, cmd: Any) -> Any: ...  # one control step (the scene's substeps)

    def healthy(self, state: Any) -> Any: ...  # [] / [N] bool: not blown up

    def obj_pose(self, state: Any) -> Any: ...  # [7] / [N, 7]: the object's free-joint qpos

    def lowest_z(self, state: Any) -> Any: ...  # [] / [N]: lowest point of the hand's capsules

    def finger_contacts(self, state: Any) -> Any: ...  # [3] / [N, 3]: fingers touching the object


def scan(xp, step: Callable, carry, xs):
    """``step(carry, x) -> (carry, y)`` over the steps of ``xs`` (a pytree of arrays).

    Args:
        xp: ``jax.numpy`` (``lax.scan``; the steps along axis 0) or ``numpy`` (a Python
            loop; the steps along axis 1, the trials along axis 0).
        step: one step; ``y`` a pytree of arrays, or None.
        carry: the initial carry. xs: the per-step inputs.

    Returns:
        (final carry, the ``y`` of every step stacked along the steps' axis, or None).
    """
    if xp is not np:
        return jax.lax.scan(step, carry, xs)
    leaves = jax.tree.leaves(xs)
    length = np.shape(leaves[0])[1] if leaves else 0
    return _python_loop(lambda c, i: step(c, jax.tree.map(lambda a: a[:, i], xs)), carry, length)


def loop(xp, step: Callable, carry, length: int):
    """``step(carry, i) -> (carry, y)`` for ``i`` in ``range(length)``, the step's index the
    same for every trial (a closed loop whose inputs come from the state, not from ``xs``).

    Args:
        xp: ``jax.numpy`` (``lax.scan`` over ``jnp.arange(length)``: ``i`` a traced int32) or
            ``numpy`` (a Python loop: ``i`` a Python int, the ``y`` stacked along axis 1).
        step: one step; ``y`` a pytree of arrays, or None.
        carry: the initial carry. length: the number of steps.

    Returns:
        (final carry, the ``y`` of every step stacked along the steps' axis, or None).
    """
    if xp is not np:
        return jax.lax.scan(step, carry, jnp.arange(length))
    return _python_loop(step, carry, length)


def _python_loop(step: Callable, carry, length: int):
    """``step(carry, i)`` for ``i`` in ``range(length)``, the ``y`` stacked along axis 1."""
    ys = []
    for i in range(length):
        carry, y = step(carry, i)
        ys.append(y)
    if not ys or ys[0] is None:
        return carry, None
    return carry, jax.tree.map(lambda *a: np.stack(a, axis=1), *ys)
