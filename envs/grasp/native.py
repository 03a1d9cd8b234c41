"""The grasp trial in C MuJoCo: many trials stepped in lockstep on all cores.

The same scene (:class:`envs.grasp.scene.GraspScene`: model, addresses, arm, lift profile,
blow-up test, lift score of Eq. 24), arm law (:func:`envs.hand.wrench`), servos, time steps,
commands and contact reading (:func:`envs.hand.contact_fingers`) as the MJX rollout
(:meth:`GraspTask.rollout`); what both engines return is one :class:`Outcome` per trial,
from which :meth:`GraspScene.costs_from_outcome` computes the costs in JAX. So the two
engines differ only in the simulator: C MuJoCo in float64 with its own collision routines,
MJX in float32 (``tests/test_native_backend.py`` counts where they disagree).

Speed: :class:`envs.lockstep.Lockstep` computes the arm's wrench for all N trials of a
batch at once; an :class:`envs.workers.Pool` of processes (one per core) steps their
shares of the trials in parallel. No MJX is imported here.

Axis letters: ``N`` trials, ``T`` DMP steps, ``L`` lift steps, ``D`` = 11 DMP dims.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..lockstep import Lockstep, LockstepEngine
from ..workers import PoolEngine, native_workers
from .scene import HAND, POS, QUAT, GraspScene, Outcome

__all__ = ["Outcome", "NativeGrasp", "native_workers"]


class NativeGrasp(PoolEngine):
    """The C MuJoCo engine of the grasp: batches of trials shared out over processes
    (:class:`envs.workers.PoolEngine`).

    Args:
        scene: a :class:`GraspScene` (a task's is ``task.scene``).
        workers: worker processes (default: :func:`native_workers`); 1 simulates in-process.
    """

    scene_type = GraspScene

    def outcomes(self, x: np.ndarray, xd: np.ndarray, contexts: np.ndarray) -> Outcome:
        """Simulate N trials.

        Args:
            x: [N, T, D] DMP positions; xd: [N, T, D] velocities (the arm's feed-forward).
            contexts: [N, 3] bottle displacements (m).

        Returns:
            :class:`Outcome` with [N] leading.
        """
        arrays = [np.asarray(a, float) for a in (x, xd, contexts)]
        return self.run(arrays, Outcome)

    def simulate(self, x, xd, contexts, on_step: Callable | None = None) -> Outcome:
        """:meth:`outcomes` in this process (``on_step(mj_model, mj_data)`` of the first
        trial after every DMP and lift step)."""
        s = self.scene
        x, xd, contexts = (np.asarray(a, float) for a in (x, xd, contexts))
        sim = Lockstep(s.mj_model, s.ids, s.arm, s.config, x.shape[0])
        sim.reset(s.x0[POS], s.x0[QUAT], s.x0[HAND], s.bottle_rest[None] + contexts)
        return s.episode(np, LockstepEngine(on_step), sim, x, xd)

    def rollout(self, x_traj: np.ndarray, context, xd: np.ndarray, on_step: Callable | None = None) -> dict:
        """Replay one trial (``on_step(mj_model, mj_data)`` after every DMP and lift step).

        Returns:
            dict with success, per_finger [3], bottle_lift, lifted, blowup, lowest_hand_z.
        """
        o = self.simulate(np.asarray(x_traj, float)[None], np.asarray(xd, float)[None],
                          np.asarray(context, float)[None], on_step)
        cfg = self.scene.config
        ok = bool(o.ok[0])
        lift = float(o.lift[0])
        lifted = ok and lift >= cfg.lifted_height and o.upright_cos[0] >= np.cos(np.deg2rad(cfg.max_tilt))
        return {"success": float(o.per_finger[0].mean()) if ok else 0.0, "per_finger": o.per_finger[0],
                "bottle_lift": lift, "lifted": float(lifted), "blowup": not ok,
                "lowest_hand_z": float(o.lowest_z[0])}

