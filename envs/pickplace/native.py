"""The pick-and-place trial in C MuJoCo: many trials stepped in lockstep on all cores.

The same scene (:class:`envs.pickplace.scene.PickPlaceScene`: model, addresses, arm,
shelves, blow-up test), the same episode (:meth:`PickPlaceScene.episode`, here over NumPy and
the lockstep batch, :class:`envs.lockstep.LockstepEngine`), so the same closed-loop control
law and cost side (``PickPlaceScene.control`` and ``PickPlaceScene.observe``, the very JAX
functions the MJX rollout calls, here jitted and vmapped over the N trials of a batch and
called once per DMP step), arm law (:func:`envs.hand.wrench`), servos and contact reading
(:func:`envs.hand.contact_fingers`) as the MJX rollout (:meth:`PickPlaceTask.rollout`); both
engines return a :class:`Trace` per trial, from which :meth:`PickPlaceScene.costs_from_trace`
computes the costs. The control
runs in the policy's dtype (float32 as MJX), the physics in C MuJoCo's float64 with its own
collision routines (``tests/test_pickplace_native.py`` counts where the engines disagree).

Speed: :class:`envs.lockstep.Lockstep` computes the arm's wrench for all N trials at once;
an :class:`envs.workers.Pool` of processes (one per core) steps their shares of a batch in
parallel. Each worker compiles the vmapped control once per chunk size. No MJX is imported.

Axis letters: ``N`` trials, ``P`` = 2 primitives, ``T`` DMP steps per primitive, ``D`` = 7.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..lockstep import Lockstep, LockstepEngine
from ..workers import PoolEngine
from .scene import HAND, HAND_QUAT, POS, PickPlaceScene, Trace
from pi2jax.types import Policy

__all__ = ["NativePickPlace", "Trace"]


class NativePickPlace(PoolEngine):
    """The C MuJoCo engine of pick-and-place: batches of trials shared out over processes
    (:class:`envs.workers.PoolEngine`).

    Args:
        scene: a :class:`PickPlaceScene` (a task's is ``task.scene``).
        workers: worker processes (default: one per core); 1 simulates in-process.
    """

    scene_type = PickPlaceScene

    def traces(self, theta: np.ndarray, goal: np.ndarray) -> Trace:
        """Simulate N trials: theta [N, P, D, B], goal [N, P, D]; a :class:`Trace` with [N]
        leading (fields [N, P*T, ...])."""
        return self.run([np.asarray(theta), np.asarray(goal)], Trace)

    def simulate(self, theta, goal, on_step: Callable | None = None) -> Trace:
        """:meth:`traces` in this process (:meth:`PickPlaceScene.episode` over the N trials
        in lockstep; ``on_step(mj_model, mj_data)`` of the first trial after every DMP step)."""
        s = self.scene
        f = np.asarray(theta).dtype
        pol = Policy(theta=jnp.asarray(theta), goal=jnp.asarray(goal, f))
        n_trials = pol.theta.shape[0]
        sim = Lockstep(s.mj_model, s.ids, s.arm, s.config, n_trials)
        sim.reset(s.x_rest[POS], HAND_QUAT, s.x_rest[HAND], np.broadcast_to(s.tube_start, (n_trials, 3)))
        return s.episode(np, LockstepEngine(on_step), sim, pol)

    def rollout(self, policy: Policy, on_step: Callable | None = None):
        """One trial in this process: (its Rollout as NumPy (immediate [2, T], terminal [2],
        metrics), its :class:`Trace` (fields [P*T, ...]))."""
        theta = np.asarray(policy.theta, np.float32)[None]
        tr = jax.tree.map(lambda a: a[0], self.simulate(theta, np.asarray(policy.goal, np.float32)[None], on_step))
        pol = Policy(theta=jnp.asarray(theta[0]), goal=jnp.asarray(policy.goal, jnp.float32))
        r = self.scene.costs_from_trace(Trace(*(jnp.asarray(v) for v in tr)), pol)
        return jax.tree.map(np.asarray, r), tr
