"""The grasp trial in C MuJoCo (``mujoco.mj_step``): a fast reference for tuning and tests.

Same scene, arm law, time steps, commands, lift and success test (:func:`lift_success`) as
:meth:`GraspTask.rollout`, for one trajectory in one context, in NumPy; about 60x faster
than MJX on a CPU. Contact geometry differs slightly between C MuJoCo and MJX (different
cylinder-capsule routines), so borderline grasps may score differently.
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from .. import hand
from .env import GraspTask, lift_success, tilt_cos

__all__ = ["NativeGrasp"]


class NativeGrasp:
    """C MuJoCo twin of a :class:`GraspTask` (shares its config, model and arm)."""

    def __init__(self, task: GraspTask):
        self.task = task
        self.m = task.mj_model
        self.d = mujoco.MjData(self.m)

    def _step(self, x, vel):
        cmd = hand.native_command(x[0:3], x[3:7], vel, x[7:11])
        hand.step_native(self.m, self.d, self.task.ids, self.task.arm, cmd, self.task.config.substeps)

    def finger_contacts(self) -> np.ndarray:
        """[3] 1.0 where finger 1, finger 2, the thumb touch the bottle."""
        return hand.finger_contacts_native(self.d, self.task.ids, self.task.config.contact_dist)

    def lowest_hand_z(self) -> float:
        """Lowest point of the hand's collision capsules now (m)."""
        d = self.d
        return float(hand.lowest_z(np, d.geom_xpos, d.geom_xmat, self.m.geom_size, self.task.ids))

    def rollout(self, x_traj: np.ndarray, context, xd: np.ndarray | None = None,
                on_step: Callable | None = None) -> dict:
        """Run one trial.

        Args:
            x_traj: [T, D] DMP positions (e.g. ``task.trajectory(policy).x``).
            context: [3] bottle displacement.
            xd: [T, D] DMP velocities (the arm's feed-forward); finite differences of
                ``x_traj`` if None.
            on_step: called as ``on_step(mj_model, mj_data)`` after every DMP and lift step.

        Returns:
            dict with success, per_finger [3], bottle_lift, lifted, bottle_end [3], blowup,
            lowest_hand_z.
        """
        t, cfg, m, d = self.task, self.task.config, self.m, self.d
        x_traj = np.asarray(x_traj, float)
        if xd is None:
            xd = np.gradient(x_traj, cfg.dmp_dt, axis=0)
        b = t.ids.obj_qadr
        x0 = np.asarray(t.x0, float)
        start = np.asarray(t.bottle_rest, float) + np.asarray(context, float)
        hand.reset_native(m, d, t.ids, x0[0:3], x0[3:7], x0[7:11], start)
        low = self.lowest_hand_z()
        for x, v in zip(x_traj, np.asarray(xd, float)):
            self._step(x, v[0:3])
            low = min(low, self.lowest_hand_z())
            if on_step is not None:
                on_step(m, d)
        ok = bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
        rise, rate = t.lift_rise, t.lift_rate
        lift_start = d.qpos[b + 2]
        touch, brise, up = [], [], []
        for dz, vz in zip(rise, rate):
            x = x_traj[-1].copy()
            x[2] += dz
            self._step(x, np.array([0.0, 0.0, vz]))
            low = min(low, self.lowest_hand_z())
            touch.append(self.finger_contacts())
            brise.append(d.qpos[b + 2] - lift_start)
            up.append(tilt_cos(np, d.qpos[b + 3:b + 7]))
            ok &= bool(np.all(np.isfinite(d.qpos)) and np.all(np.abs(d.qpos) < 1e3)
                       and np.all(np.abs(d.qvel) < cfg.max_speed))
            if on_step is not None:
                on_step(m, d)
        end = d.qpos[b:b + 3].copy()
        ok &= bool(np.linalg.norm(end - start) < cfg.blowup_dist)
        per_finger = lift_success(np, cfg, np.asarray(touch), np.asarray(brise), np.asarray(up), rise)
        lift = float(end[2] - start[2])
        lifted = ok and lift >= cfg.lifted_height and up[-1] >= np.cos(np.deg2rad(cfg.max_tilt))
        return {"success": float(per_finger.mean()) if ok else 0.0, "per_finger": per_finger,
                "bottle_lift": lift, "lifted": float(lifted), "bottle_end": end, "blowup": not ok,
                "lowest_hand_z": low}
