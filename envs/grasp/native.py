"""The grasp trial in C MuJoCo (``mujoco.mj_step``): a fast reference for tuning and tests.

Same scene, time steps, commands, lift and success test as :meth:`GraspTask.rollout`, for
one trajectory in one context, in NumPy; about 60x faster than MJX on a CPU. Contact
geometry differs slightly between C MuJoCo and MJX (different cylinder-capsule
routines), so borderline grasps may score differently.
"""

from __future__ import annotations

import mujoco
import numpy as np

from envs.grasp.env import FINGER_GEOMS, GraspTask

__all__ = ["NativeGrasp"]


class NativeGrasp:
    """C MuJoCo twin of a :class:`GraspTask` (shares its config and model)."""

    def __init__(self, task: GraspTask):
        self.task = task
        self.m = task.mj_model
        self.d = mujoco.MjData(self.m)
        gid = lambda n: mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_GEOM, n)
        self.finger_geoms = [{gid(a), gid(b)} for a, b in FINGER_GEOMS]

    def _command(self, x):
        q = np.asarray(x[3:7], float)
        n = np.linalg.norm(q)
        self.d.mocap_pos[0] = x[:3]
        self.d.mocap_quat[0] = q / n if np.isfinite(n) and n > 1e-6 else [1, 0, 0, 0]
        self.d.ctrl[:] = x[7:11]

    def _steps(self):
        for _ in range(self.task.config.substeps):
            mujoco.mj_step(self.m, self.d)

    def finger_contacts(self) -> np.ndarray:
        """[3] 1.0 where finger 1, finger 2, the thumb touch the bottle."""
        out = np.zeros(3)
        b = self.task.bottle_geom
        for c in self.d.contact[: self.d.ncon]:
            if c.dist >= self.task.config.contact_dist:
                continue
            g1, g2 = int(c.geom1), int(c.geom2)
            if b not in (g1, g2):
                continue
            other = g2 if g1 == b else g1
            for f, gs in enumerate(self.finger_geoms):
                if other in gs:
                    out[f] = 1.0
        return out

    def rollout(self, x_traj: np.ndarray, context) -> dict:
        """Run one trial.

        Args:
            x_traj: [T, D] DMP positions (e.g. ``task.trajectory(policy).x``).
            context: [3] bottle displacement.

        Returns:
            dict with success, per_finger [3], bottle_end [3], blowup.
        """
        t, cfg, m, d = self.task, self.task.config, self.m, self.d
        x_traj = np.asarray(x_traj, float)
        mujoco.mj_resetData(m, d)
        x0 = np.asarray(t.x0)
        q0 = x0[3:7] / np.linalg.norm(x0[3:7])
        h, b = t._hand_qadr, t._bottle_qadr
        d.qpos[h:h + 3], d.qpos[h + 3:h + 7] = x0[:3], q0
        d.qpos[t._finger_qadr] = x0[[7, 7, 8, 9, 10]]
        start = np.asarray(t.bottle_rest) + np.asarray(context, float)
        d.qpos[b:b + 3], d.qpos[b + 3:b + 7] = start, [1, 0, 0, 0]
        self._command(x0)
        mujoco.mj_forward(m, d)
        ok = True
        for x in x_traj:
            self._command(x)
            self._steps()
        ok &= bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
        u = np.linspace(0.0, 1.0, cfg.n_lift + 1)[1:]
        rise = cfg.lift_height * (10 * u**3 - 15 * u**4 + 6 * u**5)
        touch = np.zeros(3)
        rest_z = float(t.bottle_rest[2])
        for dz in rise:
            x = x_traj[-1].copy()
            x[2] += dz
            self._command(x)
            self._steps()
            if d.qpos[b + 2] > rest_z - cfg.fallen_drop:
                touch += self.finger_contacts()
        end = d.qpos[b:b + 3].copy()
        ok &= bool(np.all(np.isfinite(d.qpos)) and np.linalg.norm(end - start) < cfg.blowup_dist
                   and np.all(np.abs(d.qvel) < cfg.max_speed))
        per_finger = touch / cfg.n_lift
        return {"success": float(per_finger.mean()) if ok else 0.0, "per_finger": per_finger,
                "bottle_end": end, "blowup": not ok}
