"""The grasp trial in C MuJoCo: many trials stepped in lockstep on all cores.

The same scene (``mj_model``), arm law (:func:`envs.hand.wrench`), servos, time steps,
commands, contact reading, blow-up test and lift score (:func:`lift_success`) as the MJX
rollout (:meth:`GraspTask.rollout`); what both engines return is one :class:`Outcome` per
trial, from which :meth:`GraspTask.costs_from_outcome` computes the costs in JAX. So the
two engines differ only in the simulator: C MuJoCo in float64 with its own collision
routines, MJX in float32 (``tests/test_native_backend.py`` counts where they disagree).

Speed: the arm's wrench is computed for all N trials of a batch with one set of NumPy
operations per physics step instead of one per trial, so Python's share of the work shrinks
with N; worker processes (one per core) step their share of the trials in parallel.

Axis letters: ``N`` trials, ``T`` DMP steps, ``L`` lift steps, ``D`` = 11 DMP dims.
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
from typing import Callable, NamedTuple

import mujoco
import numpy as np

from .. import hand

__all__ = ["Outcome", "NativeGrasp", "native_workers"]

BAD = np.array([mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC],
               dtype=int)


class Outcome(NamedTuple):
    """What the physics of one grasp trial yields (either engine; [N] leading when batched).

    Attributes:
        ok: [] bool, False once the physics blew up (non-finite or huge state, C MuJoCo's
            own instability warning, or the bottle farther than ``blowup_dist`` from its
            start).
        per_finger: [3] fraction of the evaluated lift steps each finger held the bottle.
        lift: [] bottle centre, end minus start height (m).
        upright_cos: [] cosine of the bottle's tilt at the end.
        lowest_z: [] lowest point of the hand's capsules over the trial (m).
    """

    ok: np.ndarray
    per_finger: np.ndarray
    lift: np.ndarray
    upright_cos: np.ndarray
    lowest_z: np.ndarray


def native_workers() -> int:
    """Workers for C MuJoCo batches: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _tilt_cos(quat):
    return 1.0 - 2.0 * (quat[..., 1] ** 2 + quat[..., 2] ** 2)


def _normalize_quats(q):
    """[N, 4] unit quaternions (the identity where degenerate), as :func:`hand.normalize_quat`."""
    n = np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    ok = np.isfinite(n) & (n > 1e-6)
    return np.where(ok, q / np.where(ok, n, 1.0), np.asarray(hand.IDENTITY_QUAT, float))


def _cross(a, b):
    """Row-wise cross product of [N, 3] arrays (``np.cross`` costs more than the product
    itself at these sizes)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def _wrenches(arm, pos_cmd, quat_cmd, vel_cmd, qpos7, qvel6, com):
    """[N, 6] :func:`hand.wrench` of N hands at once (every argument [N, ...])."""
    pos, q = qpos7[:, :3], qpos7[:, 3:7]
    force = _clip_rows(arm.kp * (pos_cmd - pos) + arm.kd * (vel_cmd - qvel6[:, :3]), arm.max_force)
    w, u = quat_cmd[:, :1], quat_cmd[:, 1:]
    cw, cu = q[:, :1], -q[:, 1:]
    ew = w * cw - np.sum(u * cu, axis=1, keepdims=True)
    eu = w * cu + cw * u + _cross(u, cu)
    rot = 2.0 * np.where(ew < 0, -eu, eu)
    omega = _rotate_rows(q, qvel6[:, 3:6])
    torque = _clip_rows(arm.kr * rot - arm.dr * omega, arm.max_torque)
    torque = torque + _cross(pos - com, force)
    return np.concatenate([force, torque], axis=1)


def _rotate_rows(q, v):
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _clip_rows(v, bound):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v * np.minimum(1.0, bound / np.maximum(n, 1e-12))


class _Lockstep:
    """N MjData stepped together: the state gathered into arrays, the wrench vectorised."""

    def __init__(self, task, n: int):
        self.task, self.m, self.ids, self.cfg = task, task.mj_model, task.ids, task.config
        self.datas = [mujoco.MjData(self.m) for _ in range(n)]
        # views of each data's arrays (they stay valid while the data lives): gathering
        # stacks them without an attribute lookup per trial
        self._views = {a: [getattr(d, a) for d in self.datas]
                       for a in ("qpos", "qvel", "xipos", "geom_xpos", "geom_xmat", "xfrc_applied", "ctrl")}
        ids = self.ids
        self._h, self._v, self._b = ids.hand_qadr, ids.hand_dadr, ids.hand_body
        self._g = ids.hand_geoms
        self._half = self.m.geom_size[self._g, 1]
        self._radius = self.m.geom_size[self._g, 0]

    def reset(self, x0, bottle_starts) -> None:
        for d, start in zip(self.datas, bottle_starts):
            hand.reset_native(self.m, d, self.ids, x0[0:3], x0[3:7], x0[7:11], start)

    def gather(self, attr: str, sl=slice(None)) -> np.ndarray:
        """[N, ...] ``data.<attr>[sl]`` of every trial."""
        return np.stack(self._views[attr])[(slice(None),) + (sl if isinstance(sl, tuple) else (sl,))]

    def step(self, pos, quat, vel, fingers, on_step: Callable | None = None) -> None:
        """One DMP step of every trial: ``substeps`` physics steps with the arm's wrench."""
        m, h, v, b, arm = self.m, self._h, self._v, self._b, self.task.arm
        for c, f in zip(self._views["ctrl"], fingers):
            c[:] = f
        step = mujoco.mj_step
        for _ in range(self.cfg.substeps):
            w = _wrenches(arm, pos, quat, vel, self.gather("qpos", slice(h, h + 7)),
                          self.gather("qvel", slice(v, v + 6)), self.gather("xipos", b))
            for d, x, wi in zip(self.datas, self._views["xfrc_applied"], w):
                x[b] = wi
                step(m, d)
        if on_step is not None:
            on_step(m, self.datas[0])

    def healthy(self) -> np.ndarray:
        """[N] the MJX rollout's test (finite, |qpos| < 1e3, |qvel| < max_speed), and no
        instability warning of C MuJoCo (which resets the data by itself)."""
        q, v = self.gather("qpos"), self.gather("qvel")
        warned = np.array([d.warning.number[BAD].any() for d in self.datas])
        with np.errstate(invalid="ignore"):
            return (np.all(np.isfinite(q), axis=1) & np.all(np.abs(q) < 1e3, axis=1)
                    & np.all(np.abs(v) < self.cfg.max_speed, axis=1) & ~warned)

    def lowest_z(self) -> np.ndarray:
        """[N] lowest point of the hand's capsules (:func:`hand.lowest_z`, vectorised)."""
        g = self._g
        z = self.gather("geom_xpos", (g, 2))
        axis_z = self.gather("geom_xmat", (g, 8))  # the z component of each capsule's axis
        return np.min(z - np.abs(axis_z) * self._half - self._radius, axis=1)

    def finger_contacts(self) -> np.ndarray:
        """[N, 3] :func:`hand.finger_contacts_native` of every trial."""
        ids, dist = self.ids, self.cfg.contact_dist
        out = np.zeros((len(self.datas), 3))
        for i, d in enumerate(self.datas):
            n = d.ncon
            if n == 0:
                continue
            geom = d.contact.geom[:n]
            near = d.contact.dist[:n] < dist
            is0, is1 = geom[:, 0] == ids.obj_geom, geom[:, 1] == ids.obj_geom
            other = np.where(is0, geom[:, 1], geom[:, 0])
            finger = np.where((is0 | is1) & near, ids.finger_of_geom[other], -1)
            out[i, finger[finger >= 0]] = 1.0
        return out


class _Worker:
    """A worker process (:mod:`envs.grasp._worker`) simulating chunks of trials.

    Requests and results are pickled over its stdin / stdout. It builds its own task from
    the config, ignores SIGINT / SIGTERM (the trainer stops between updates, after the batch
    in flight) and ends when its stdin closes, also when the parent is killed.
    """

    def __init__(self, config):
        env = dict(os.environ, JAX_PLATFORMS="cpu")  # the worker never takes an accelerator
        # stdout is the results stream: it is moved aside before anything is imported, and
        # what libraries print there (MJX's "Failed to import warp") is dropped
        boot = (f"import os; fd = os.dup(1); os.dup2(os.open(os.devnull, os.O_WRONLY), 1); "
                f"from {__package__} import _worker; _worker.main(fd)")
        self.proc = subprocess.Popen([sys.executable, "-c", boot], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env)
        pickle.dump(config, self.proc.stdin)
        self.proc.stdin.flush()

    def submit(self, *arrays) -> None:
        pickle.dump(arrays, self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        self.proc.stdin.flush()

    def result(self) -> Outcome:
        try:
            out = pickle.load(self.proc.stdout)
        except EOFError:
            raise RuntimeError(f"a C MuJoCo worker ended (exit status {self.proc.wait()})") from None
        if isinstance(out, BaseException):
            raise out
        return Outcome(*out)

    def close(self) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()


class NativeGrasp:
    """C MuJoCo twin of a :class:`GraspTask`: batches of trials shared out over processes.

    ``mj_step`` releases the GIL, but the NumPy work between steps does not, so threads
    scale poorly; worker processes (one per core, started on the first batch that is worth
    splitting) each step their chunk of the trials in lockstep.

    Args:
        task: the grasp task (its config, model, arm, lift profile).
        workers: worker processes (default: :func:`native_workers`); 1 simulates in-process.
    """

    MIN_PER_WORKER = 4  # smaller batches are simulated in-process

    def __init__(self, task, workers: int | None = None):
        self.task = task
        self.workers = workers or native_workers()
        self._pool: list[_Worker] = []

    def start(self) -> list[_Worker]:
        """Start the worker processes (once; each boots in the background)."""
        if not self._pool and self.workers > 1:
            self._pool = [_Worker(self.task.config) for _ in range(self.workers)]
            atexit.register(self.close)
        return self._pool

    def close(self) -> None:
        """End the worker processes (they are started again when needed)."""
        pool, self._pool = self._pool, []
        for w in pool:
            w.close()

    def outcomes(self, x: np.ndarray, xd: np.ndarray, contexts: np.ndarray) -> Outcome:
        """Simulate N trials.

        Args:
            x: [N, T, D] DMP positions; xd: [N, T, D] velocities (the arm's feed-forward).
            contexts: [N, 3] bottle displacements (m).

        Returns:
            :class:`Outcome` with [N] leading.
        """
        x, xd, contexts = (np.asarray(a, float) for a in (x, xd, contexts))
        n = x.shape[0]
        k = min(self.workers, n // self.MIN_PER_WORKER)
        if k < 2:
            return self._simulate(x, xd, contexts)
        chunks = np.array_split(np.arange(n), k)
        pool = self.start()
        for w, idx in zip(pool, chunks):
            w.submit(x[idx], xd[idx], contexts[idx])
        parts = [w.result() for w, _ in zip(pool, chunks)]
        return Outcome(*(np.concatenate(f) for f in zip(*parts)))

    def _simulate(self, x, xd, contexts, on_step: Callable | None = None) -> Outcome:
        t, cfg = self.task, self.task.config
        n = x.shape[0]
        sim = _Lockstep(t, n)
        b = t.ids.obj_qadr
        starts = np.asarray(t.bottle_rest, float)[None] + contexts
        sim.reset(np.asarray(t.x0, float), starts)
        ok = np.ones(n, bool)
        low = sim.lowest_z()
        for i in range(x.shape[1]):
            sim.step(x[:, i, 0:3], _normalize_quats(x[:, i, 3:7]), xd[:, i, 0:3], x[:, i, 7:11], on_step)
            ok &= sim.healthy()
            low = np.minimum(low, sim.lowest_z())
        lift_start = sim.gather("qpos", b + 2)
        last = x[:, -1]
        quat = _normalize_quats(last[:, 3:7])
        touch, brise, up = [], [], []
        for dz, vz in zip(t.lift_rise, t.lift_rate):
            pos = last[:, 0:3] + np.array([0.0, 0.0, dz])
            sim.step(pos, quat, np.broadcast_to([0.0, 0.0, vz], (n, 3)), last[:, 7:11], on_step)
            ok &= sim.healthy()
            low = np.minimum(low, sim.lowest_z())
            touch.append(sim.finger_contacts())
            brise.append(sim.gather("qpos", b + 2) - lift_start)
            up.append(_tilt_cos(sim.gather("qpos", slice(b + 3, b + 7))))
        end = sim.gather("qpos", slice(b, b + 3))
        ok &= np.linalg.norm(np.nan_to_num(end - starts, nan=1e6), axis=1) < cfg.blowup_dist
        touch, brise, up = np.stack(touch, 1), np.stack(brise, 1), np.stack(up, 1)  # [N, L, ...]
        rise = np.asarray(t.lift_rise, float)
        per_finger = np.stack([t.lift_score(np, touch[i], brise[i], up[i], rise) for i in range(n)])
        return Outcome(ok=ok, per_finger=per_finger, lift=np.nan_to_num(end[:, 2] - starts[:, 2]),
                       upright_cos=up[:, -1], lowest_z=np.nan_to_num(low))

    def rollout(self, x_traj: np.ndarray, context, xd: np.ndarray, on_step: Callable | None = None) -> dict:
        """Replay one trial (``on_step(mj_model, mj_data)`` after every DMP and lift step).

        Returns:
            dict with success, per_finger [3], bottle_lift, lifted, blowup, lowest_hand_z.
        """
        o = self._simulate(np.asarray(x_traj, float)[None], np.asarray(xd, float)[None],
                           np.asarray(context, float)[None], on_step)
        cfg = self.task.config
        ok = bool(o.ok[0])
        lift = float(o.lift[0])
        lifted = ok and lift >= cfg.lifted_height and o.upright_cos[0] >= np.cos(np.deg2rad(cfg.max_tilt))
        return {"success": float(o.per_finger[0].mean()) if ok else 0.0, "per_finger": o.per_finger[0],
                "bottle_lift": lift, "lifted": float(lifted), "blowup": not ok,
                "lowest_hand_z": float(o.lowest_z[0])}
