"""N C MuJoCo trials of one scene stepped in lockstep: the engine both C MuJoCo backends
(``envs/grasp/native.py``, ``envs/pickplace/native.py``) step their trials with.

Every DMP step, the arm's wrench (:func:`envs.hand.wrench`, free hand) or joint torques
(:func:`envs.arm_control.control`, the WAM, through :func:`envs.hand.wam_tick_native`; its
``M(q) qdd`` by ``mujoco.mj_mulM`` trial by trial) are
computed for all N trials with one set of NumPy operations per physics step instead of one
per trial, so Python's
share of the work shrinks with N; ``mj_step`` then runs trial by trial. The state is read
through views of each ``MjData``'s arrays, gathered into [N, ...] arrays. Blow-ups are the
MJX rollout's test (:func:`envs.hand.healthy`) plus C MuJoCo's own instability warnings
(C MuJoCo resets a data whose accelerations blew up, and warns).

Axis letters: ``N`` trials.
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from . import hand

__all__ = ["Lockstep", "LockstepEngine", "BAD_WARNINGS"]

BAD_WARNINGS = np.array([mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                         mujoco.mjtWarning.mjWARN_BADQACC], dtype=int)


class Lockstep:
    """N ``MjData`` of one model, stepped together.

    Args:
        m: the C MuJoCo model. ids: the hand and object addresses. arm: the arm's law.
        config: the scene's config (``substeps``, ``contact_dist``, ``max_qpos``, ``max_speed``).
        n: N, the number of trials.
    """

    def __init__(self, m: mujoco.MjModel, ids: hand.Ids, arm: hand.Arm, config, n: int):
        self.m, self.ids, self.arm, self.cfg = m, ids, arm, config
        self.datas = [mujoco.MjData(m) for _ in range(n)]
        # views of each data's arrays (they stay valid while the data lives): gathering
        # stacks them without an attribute lookup per trial
        self._views = {a: [getattr(d, a) for d in self.datas]
                       for a in ("qpos", "qvel", "xipos", "xpos", "xquat", "geom_xpos", "geom_xmat",
                                 "xfrc_applied", "qfrc_applied", "ctrl")}
        self._warnings = [d.warning.number for d in self.datas]  # views too: [mjNWARNING] counts
        self._h, self._v, self._b = ids.hand_qadr, ids.hand_dadr, ids.hand_body

    def reset(self, hand_pos, hand_quat, fingers, obj_starts) -> None:
        """Every trial at rest (:func:`hand.reset_native`), the object at ``obj_starts`` [N, 3]."""
        for d, start in zip(self.datas, obj_starts):
            hand.reset_native(self.m, d, self.ids, hand_pos, hand_quat, fingers, start)

    def gather(self, attr: str, sl=slice(None)) -> np.ndarray:
        """[N, ...] ``data.<attr>[sl]`` of every trial."""
        # np.array of a list of equal-shaped arrays: the same copy as np.stack, in a third of
        # the time (this runs ~20 times per DMP step)
        return np.array(self._views[attr])[(slice(None),) + (sl if isinstance(sl, tuple) else (sl,))]

    def step(self, cmd: hand.Command, on_step: Callable | None = None) -> None:
        """One DMP step of every trial: the servos told ``cmd.fingers`` [N, 4], then
        ``substeps`` physics steps with the arm's wrench towards ``cmd`` ([N, ...] fields);
        ``on_step(m, data)`` of the first trial after it."""
        m, h, v, b = self.m, self._h, self._v, self._b
        for c, f in zip(self._views["ctrl"], cmd.fingers):
            c[:] = f
        step = mujoco.mj_step
        if self.ids.arm == "wam":
            self._step_wam(cmd)
        else:
            for _ in range(self.cfg.substeps):
                w = hand.wrench(np, self.arm, cmd, self.gather("qpos", slice(h, h + 7)),
                                self.gather("qvel", slice(v, v + 6)), self.gather("xipos", b))
                for d, x, wi in zip(self.datas, self._views["xfrc_applied"], w):
                    x[b] = wi
                    step(m, d)
        if on_step is not None:
            on_step(m, self.datas[0])

    def _step_wam(self, cmd: hand.Command) -> None:
        """``substeps`` physics steps of every trial with the WAM's controller."""
        n = self.cfg.substeps
        for s in range(n):
            hand.wam_tick_native(self.m, self.datas, self.arm.wam, cmd, s, n)
            for d in self.datas:
                mujoco.mj_step(self.m, d)

    def healthy(self) -> np.ndarray:
        """[N] :func:`hand.healthy` of every trial, and no instability warning of C MuJoCo."""
        warned = np.array(self._warnings)[:, BAD_WARNINGS].any(axis=1)
        cfg = self.cfg
        return hand.healthy(np, self.gather("qpos"), self.gather("qvel"), cfg.max_qpos, cfg.max_speed) & ~warned

    def lowest_z(self) -> np.ndarray:
        """[N] lowest point of the hand's capsules (:func:`hand.lowest_z`)."""
        return hand.lowest_z(np, self.gather("geom_xpos"), self.gather("geom_xmat"), self.m.geom_size, self.ids)

    def finger_contacts(self) -> np.ndarray:
        """[N, 3] :func:`hand.finger_contacts_native` of every trial: the contacts of all N
        read with one :func:`hand.contact_finger_index` call."""
        out = np.zeros((len(self.datas), 3))
        counts = [d.ncon for d in self.datas]
        if not any(counts):
            return out
        geom = np.concatenate([d.contact.geom[:k] for d, k in zip(self.datas, counts) if k])
        dist = np.concatenate([d.contact.dist[:k] for d, k in zip(self.datas, counts) if k])
        trial = np.repeat(np.arange(len(self.datas)), counts)
        finger = hand.contact_finger_index(np, geom, dist, self.ids, self.cfg.contact_dist)
        out[trial[finger >= 0], finger[finger >= 0]] = 1.0
        return out

    def obj_pose(self) -> np.ndarray:
        """[N, 7] the object's free-joint qpos."""
        o = self.ids.obj_qadr
        return self.gather("qpos", slice(o, o + 7))


class LockstepEngine:
    """N C MuJoCo trials in lockstep as a scene's episode sees them
    (:class:`envs.episode.Engine`, the state a :class:`Lockstep`, stepped in place):
    ``on_step(mj_model, mj_data)`` of the first trial after every step."""

    def __init__(self, on_step: Callable | None = None):
        self.on_step = on_step

    def step(self, sim: Lockstep, cmd: hand.Command) -> Lockstep:
        sim.step(cmd, self.on_step)
        return sim

    def healthy(self, sim: Lockstep) -> np.ndarray:
        return sim.healthy()

    def obj_pose(self, sim: Lockstep) -> np.ndarray:
        return sim.obj_pose()

    def lowest_z(self, sim: Lockstep) -> np.ndarray:
        return sim.lowest_z()

    def finger_contacts(self, sim: Lockstep) -> np.ndarray:
        return sim.finger_contacts()
