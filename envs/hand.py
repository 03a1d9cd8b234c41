"""The hand both scenes share (``envs/assets/hand.xml``) and the bounded-force arm that moves it.

One module for what the grasp and the pick-and-place scene have in common, in MJX and in C
MuJoCo alike, without MJX itself (its twins are in :mod:`envs.hand_mjx`): model loading with a
config's time step and solver settings (:func:`load_model`), id / qpos addresses of the hand
and of the one free object (:class:`Ids`), the reset values of the hand and the object
(:func:`reset_values`, :func:`reset_native`), the arm's command and wrench (:class:`Command`,
:func:`wrench`, :func:`step_native`), which fingers touch the object (:func:`contact_fingers`),
the blow-up test (:func:`healthy`) and the lowest point of the hand (:func:`lowest_z`).
Numerical helpers take the array module ``xp`` (``numpy`` or ``jax.numpy``) and any leading
axes (``[..., 3]``), so the MJX rollout (one trial, vmapped) and the C MuJoCo engine (N trials
in lockstep, one NumPy call for all of them) run the same formulas.

The arm (bounded force). The hand is a free body; every physics step the arm applies a wrench
at the palm centre (the "hand" body origin), a Cartesian PD law towards the commanded pose with
velocity feed-forward, saturated in norm:

    F   = clip(kp (p* - p) + kd (v* - v), max_force)      [N, world frame]
    tau = clip(kr rot(q* q^-1) - dr w, max_torque)         [N m]

with ``rot`` the rotation vector (2 sin(angle/2) times the axis) of the orientation error.
Gravity is compensated (``gravcomp`` on the hand bodies), so the limits bound what the arm can
add for inertia, contact and payload. Defaults (:class:`Arm`): ``max_force`` = 40 N and
``max_torque`` = 5 N m, of the order of what a Barrett WAM (the paper's arm) exerts at its end
effector (its payload is about 4 kg, i.e. ~40 N); a 10 kg object (98 N) cannot be lifted, and
pressing the hand into the table or a shelf is resisted by the contact, not won by the arm.
Gains: kp = 2000 N/m, kd = 90 N s/m (critically damped for the 1.23 kg hand, time constant
kd / kp = 45 ms; stable for explicit steps up to 10 ms), kr = 20 N m/rad, dr = 0.4 N m s/rad.
Position error at 40 N: 2 cm, so the arm tracks the DMP closely in free space.

The WAM arm (``env.arm=wam``). The hand sits at the wrist of a 7-DOF arm after the Barrett WAM
(``envs/assets/wam.xml``: the WAM's kinematics, joint ranges, link masses, gravity
compensation, joint damping, torque limits; the sources are in that file), attached by
:func:`load_model` at a base pose the scene chooses. The arm is driven by the paper's
controller (:mod:`envs.arm_control`: damped pseudo-inverse inverse kinematics of the commanded
palm pose, joint velocities integrated and differentiated, feed-forward inverse dynamics plus
a low-gain joint PD, clipped to the joints' torque limits), every physics step, in both
engines; ``max_force`` / ``max_torque`` do not apply to it. The joints' ranges are MuJoCo
limit constraints, so the hand cannot leave the arm's workspace, whatever the DMP commands.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping, NamedTuple

from . import arm_control
from .scene_config import ARM_MAX_FORCE, ARM_MAX_TORQUE

import mujoco
import numpy as np

__all__ = ["FINGER_GEOMS", "HAND_GEOMS", "FINGER_JOINTS", "WAM_JOINTS", "WAM_XML", "ARMS", "Arm", "Command", "Ids",
           "load_model", "solve_ik", "palm_wrench", "palm_jacobian_native", "reset_qpos",
           "normalize_quat", "reset_values", "wrench", "reset_native", "step_native", "native_command",
           "contact_finger_index", "contact_fingers", "finger_contacts_native", "healthy", "stayed", "arm_of", "lowest_z", "tilt_cos"]

# collision geoms of each finger: finger 1, finger 2, thumb
FINGER_GEOMS = (("f1_prox_col", "f1_dist_col"), ("f2_prox_col", "f2_dist_col"), ("th_prox_col", "th_dist_col"))
HAND_GEOMS = ("palm_col",) + tuple(g for f in FINGER_GEOMS for g in f)
FINGER_JOINTS = ("spread1", "spread2", "f1_flex", "f2_flex", "th_flex")
# which of the 4 hand DOF [spread, f1 flex, f2 flex, thumb flex] sets each of FINGER_JOINTS
FINGER_DOF = np.array([0, 0, 1, 2, 3])
IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)
ARMS = ("free", "wam")
WAM_XML = os.path.join(os.path.dirname(__file__), "assets", "wam.xml")
WAM_JOINTS = tuple(f"wam_j{i}" for i in range(1, 8))
_PREFIX = "wam_attach_"  # names of the copied hand while it is moved under the wrist
QUAT_EPS = 1e-6  # a DMP quaternion shorter than this is degenerate (the identity is used)


@dataclasses.dataclass(frozen=True)
class Arm:
    """Gains and limits of the arm's wrench on the hand (see the module docstring).

    Attributes:
        max_force: bound on the norm of the force (N).
        max_torque: bound on the norm of the torque (N m).
        kp, kd: position stiffness (N/m) and damping (N s/m).
        kr, dr: orientation stiffness (N m/rad) and damping (N m s/rad).
        wam: the WAM's controller (:class:`envs.arm_control.WamControl`, :func:`arm_of`);
            None for the free hand.
    """

    max_force: float = ARM_MAX_FORCE
    max_torque: float = ARM_MAX_TORQUE
    kp: float = 2000.0
    kd: float = 90.0
    kr: float = 20.0
    dr: float = 0.4
    wam: Any = None


class Command(NamedTuple):
    """What the arm and the hand are told for one DMP step.

    Attributes:
        pos: [3] palm position (m). quat: [4] palm orientation (w, x, y, z), unit.
        vel: [3] palm velocity (m/s), the feed-forward term. fingers: [4] targets of the
        position servos [spread, f1 flex, f2 flex, thumb flex] (rad).
    """

    pos: Any
    quat: Any
    vel: Any
    fingers: Any


def load_model(xml_path: str, timestep: float, iterations: int, ls_iterations: int,
               geoms: Mapping[str, Mapping[str, Any]] | None = None, arm: str = "free",
               base: tuple | None = None) -> mujoco.MjModel:
    """The C MuJoCo model of a scene with a config's physics time step and solver iterations.

    Args:
        xml_path: the scene's MJCF file.
        timestep: physics time step (s). iterations, ls_iterations: solver iterations.
        geoms: geom name -> attributes to set before compiling: ``mass`` (kg; the body's
            inertia follows), ``friction`` (sliding coefficient), ``conaffinity`` (int), e.g.
            ``{"bottle": {"mass": 10.0}}``.
        arm: ``free`` (the hand on its free joint, moved by :func:`wrench`) or ``wam`` (the
            hand's free joint removed, the hand attached at the wrist of ``wam.xml``'s arm,
            whose base is put at ``base``).
        base: ``(pos [3], quat [4])`` of the WAM's base in the world (``arm=wam`` only).
    """
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {list(ARMS)}, got {arm!r}")
    spec = mujoco.MjSpec.from_file(xml_path)
    if arm == "wam":
        if base is None:
            raise ValueError("arm=wam needs the base pose of the arm")
        _attach_wam(spec, *base)
        spec.nuserdata = arm_control.N_USERDATA  # the controller's reference (envs.arm_control)
    for name, attrs in (geoms or {}).items():
        g = spec.geom(name)
        if g is None:
            raise ValueError(f"{xml_path} has no geom named {name!r}")
        for key, value in attrs.items():
            if key == "conaffinity":
                g.conaffinity = int(value)
            elif key not in ("mass", "friction"):
                raise ValueError(f"unknown geom attribute {key!r} (mass, friction or conaffinity)")
            elif not value > 0:
                raise ValueError(f"{key} of geom {name!r} must be > 0, got {value!r}")
            elif key == "mass":
                g.mass = float(value)
            else:
                g.friction[0] = float(value)
    m = spec.compile()
    m.opt.timestep = timestep
    m.opt.iterations = iterations
    m.opt.ls_iterations = ls_iterations
    return m


class Ids:
    """Addresses of the hand (on its free joint or at the WAM's wrist) and of one free object.

    Args:
        m: the model (:func:`load_model`). obj: the object's name.
        home: ``(pos [3], quat [4])``, the hand's initial pose: with the WAM, the arm's
            initial joints ``arm_home`` are its inverse kinematics (:func:`solve_ik`, once
            here); ignored for the free hand.

    Attributes:
        arm: ``free`` or ``wam`` (which the model has).
        hand_body: the hand body. hand_qadr, hand_dadr: its free joint's qpos / qvel address
            (``None`` with the WAM).
        arm_qadr, arm_dadr: [7] qpos / qvel addresses of the WAM's joints (empty when free).
        arm_range: [7, 2] their ranges (rad). torque_limit: [7] their torque limits (N m).
        arm_home: [7] the joints of the hand's initial pose (``None`` when free or without
            ``home``).
        finger_qadr: [5] qpos addresses of FINGER_JOINTS.
        finger_of_geom: [ngeom] int 0, 1, 2 for the geoms of finger 1, 2, the thumb, else -1.
        hand_geoms: [7] ids of HAND_GEOMS.
        obj_body, obj_geom, obj_qadr, obj_dadr: the object's body, geom, qpos / qvel address.
        obj_rest: [3] the object's position in the model (its perceived position).
    """

    def __init__(self, m: mujoco.MjModel, obj: str, home: tuple | None = None):
        jid = lambda n: _id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        gid = lambda n: _id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        self.hand_body = _id(m, mujoco.mjtObj.mjOBJ_BODY, "hand")
        self.arm = "free" if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hand_free") >= 0 else "wam"
        self.hand_qadr = self.hand_dadr = self.arm_home = None
        if self.arm == "free":
            self.hand_qadr = int(m.jnt_qposadr[jid("hand_free")])
            self.hand_dadr = int(m.jnt_dofadr[jid("hand_free")])
            self.arm_qadr = self.arm_dadr = np.zeros(0, np.int64)
            self.arm_range, self.torque_limit = np.zeros((0, 2)), np.zeros(0)
        else:
            joints = [jid(n) for n in WAM_JOINTS]
            self.arm_qadr = np.array([m.jnt_qposadr[j] for j in joints])
            self.arm_dadr = np.array([m.jnt_dofadr[j] for j in joints])
            self.arm_range = np.array([m.jnt_range[j] for j in joints], float)
            self.torque_limit = wam_torque_limit()
            if home is not None:
                self.arm_home = solve_ik(m, self, *home)
        self.finger_qadr = np.array([m.jnt_qposadr[jid(n)] for n in FINGER_JOINTS])
        self.finger_of_geom = -np.ones(m.ngeom, dtype=np.int32)
        for i, names in enumerate(FINGER_GEOMS):
            for n in names:
                self.finger_of_geom[gid(n)] = i
        self.hand_geoms = np.array([gid(n) for n in HAND_GEOMS])
        self.obj_body = _id(m, mujoco.mjtObj.mjOBJ_BODY, obj)
        self.obj_geom = gid(obj)
        self.obj_qadr = int(m.jnt_qposadr[jid(f"{obj}_free")])
        self.obj_dadr = int(m.jnt_dofadr[jid(f"{obj}_free")])
        self.obj_rest = np.asarray(m.body_pos[self.obj_body], float).copy()

    def reset_index(self) -> np.ndarray:
        """[19] qpos addresses that :func:`reset_qpos` fills: the hand's free joint 7 (or the
        WAM's 7 joints), fingers 5, object 7."""
        o = self.obj_qadr
        arm = np.arange(self.hand_qadr, self.hand_qadr + 7) if self.arm == "free" else self.arm_qadr
        return np.r_[arm, self.finger_qadr, np.arange(o, o + 7)]


_WAM_TORQUE_LIMIT = None


def wam_torque_limit() -> np.ndarray:
    """[7] the WAM's joint torque limits (N m), ``wam.xml``'s numeric ``torque_limit``."""
    global _WAM_TORQUE_LIMIT
    if _WAM_TORQUE_LIMIT is None:
        spec = mujoco.MjSpec.from_file(WAM_XML)
        _WAM_TORQUE_LIMIT = np.array([float(v) for v in spec.numeric("torque_limit").data])
    return _WAM_TORQUE_LIMIT.copy()


def _rotvec_error(xp, target, q):
    """[..., 3] 2 sin(angle/2) times the axis of the rotation from unit quaternions ``q`` to
    ``target`` (world frame), on the short way round."""
    w, u = target[..., :1], target[..., 1:]
    cw, cu = q[..., :1], -q[..., 1:]
    ew = w * cw - xp.sum(u * cu, axis=-1, keepdims=True)
    eu = w * cu + cw * u + _cross(xp, u, cu)
    return 2.0 * xp.where(ew < 0, -eu, eu)


def palm_jacobian_native(m: mujoco.MjModel, d: mujoco.MjData, ids: Ids) -> tuple[np.ndarray, np.ndarray]:
    """(Jp [3, 7], Jr [3, 7]) of the palm centre (the hand body's origin) over the WAM's
    joints (``mujoco.mj_jac`` at ``d``'s current kinematics)."""
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jacp, jacr, d.xpos[ids.hand_body], ids.hand_body)
    return jacp[:, ids.arm_dadr], jacr[:, ids.arm_dadr]


def solve_ik(m: mujoco.MjModel, ids: Ids, pos, quat, seeds=None, tol: float = 1e-7, iters: int = 300) -> np.ndarray:
    """[7] the WAM's joints that put the palm at ``pos`` [3] with orientation ``quat`` [4]:
    damped least squares (step ``J^T (J J^T + 1e-4 I)^-1 e``, e = position and rotation
    error) from each of ``seeds`` [S, 7] (default: a few elbow-bent postures), each iterate
    kept inside the joint ranges; of the solutions that reach the pose, the one farthest
    from the joint limits (its smallest margin, as a fraction of the joint's range).

    Raises:
        ValueError: no seed reaches the pose within 1 mm and 0.01 rad (out of reach).
    """
    d = mujoco.MjData(m)
    lo, hi = ids.arm_range[:, 0] + 1e-3, ids.arm_range[:, 1] - 1e-3
    pos, quat = np.asarray(pos, float), normalize_quat(np, np.asarray(quat, float))
    if seeds is None:
        seeds = [[s1, s2, 0.0, s4, 0.0, s6, 0.0] for s1 in (-0.5, 0.0, 0.5) for s2 in (0.3, 0.8)
                 for s4 in (1.2, 2.0) for s6 in (-0.8, 0.8)]
    best, best_err = None, np.inf
    for seed in np.asarray(seeds, float):
        q = np.clip(seed, lo, hi)
        for _ in range(iters):
            d.qpos[ids.arm_qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            e = np.r_[pos - d.xpos[ids.hand_body], _rotvec_error(np, quat, d.xquat[ids.hand_body])]
            if np.max(np.abs(e)) < tol:
                break
            jp, jr = palm_jacobian_native(m, d, ids)
            j = np.vstack([jp, jr])
            q = np.clip(q + j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(6), e), lo, hi)
        d.qpos[ids.arm_qadr] = q
        mujoco.mj_kinematics(m, d)
        e = np.r_[pos - d.xpos[ids.hand_body], _rotvec_error(np, quat, d.xquat[ids.hand_body])]
        reached = np.linalg.norm(e[:3]) < 1e-4 and np.linalg.norm(e[3:]) < 1e-3
        span = ids.arm_range[:, 1] - ids.arm_range[:, 0]
        margin = np.min(np.minimum(q - ids.arm_range[:, 0], ids.arm_range[:, 1] - q) / span)
        err = (np.linalg.norm(e[:3]) + np.linalg.norm(e[3:])) - (10.0 * margin if reached else 0.0)
        if err < best_err:
            best, best_err, best_e = q.copy(), err, e
    if not (np.linalg.norm(best_e[:3]) < 1e-3 and np.linalg.norm(best_e[3:]) < 1e-2):
        raise ValueError(f"the WAM cannot reach the hand pose {pos.tolist()} (position error "
                         f"{np.linalg.norm(best_e[:3]):.3g} m)")
    return best


def _attach_wam(spec: mujoco.MjSpec, pos, quat) -> None:
    """Put ``wam.xml``'s arm at ``pos`` / ``quat`` in ``spec`` and move the scene's hand (its
    free joint deleted) to the arm's palm site, keeping every name of the hand (its
    actuators and equality follow it)."""
    spec.delete(spec.joint("hand_free"))
    frame = spec.worldbody.add_frame(pos=np.asarray(pos, float), quat=np.asarray(quat, float))
    frame.attach_body(mujoco.MjSpec.from_file(WAM_XML).body("base"), "wam_", "")
    spec.copy_during_attach = True  # the hand is moved by copying it and deleting the original
    old = spec.body("hand")
    spec.site("wam_palm").attach_body(old, _PREFIX, "")
    spec.delete(old)
    for items in (spec.bodies, spec.joints, spec.geoms, spec.sites, spec.actuators, spec.equalities):
        for e in items:
            e.name = e.name.removeprefix(_PREFIX)
    for e in spec.equalities:
        e.name1, e.name2 = e.name1.removeprefix(_PREFIX), e.name2.removeprefix(_PREFIX)
    for a in spec.actuators:
        a.target = a.target.removeprefix(_PREFIX)


def _id(m, kind, name: str) -> int:
    i = mujoco.mj_name2id(m, kind, name)
    if i < 0:
        raise ValueError(f"the model has no {kind.name[6:].lower()} named {name!r}")
    return int(i)


def normalize_quat(xp, q):
    """Unit quaternions [..., 4] from 4 DMP dims each (the identity where degenerate or
    non-finite)."""
    n = xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    ok = xp.isfinite(n) & (n > QUAT_EPS)
    return xp.where(ok, q / xp.where(ok, n, 1.0), xp.asarray(IDENTITY_QUAT, dtype=q.dtype))


def reset_values(xp, hand_pos, hand_quat, fingers, obj_pos):
    """[19] qpos values at :meth:`Ids.reset_index`: hand pose, finger joints from the 4 hand
    DOF ``fingers``, object upright at ``obj_pos``."""
    f = xp.asarray(fingers)[FINGER_DOF]
    q = normalize_quat(xp, xp.asarray(hand_quat))
    up = xp.asarray(IDENTITY_QUAT, dtype=q.dtype)
    return xp.concatenate([xp.asarray(hand_pos, q.dtype), q, f.astype(q.dtype),
                           xp.asarray(obj_pos, q.dtype), up])


def reset_qpos(xp, ids: Ids, hand_pos, hand_quat, fingers, obj_pos):
    """[19] qpos values at :meth:`Ids.reset_index`: :func:`reset_values`; with the WAM, its
    joints ``ids.arm_home`` (the inverse kinematics of the pose ``Ids`` was given, which must
    be ``hand_pos`` / ``hand_quat``) in place of the hand's free joint."""
    v = reset_values(xp, hand_pos, hand_quat, fingers, obj_pos)
    if ids.arm == "free":
        return v
    if ids.arm_home is None:
        raise ValueError("the WAM's initial joints are unknown: build Ids with home=(pos, quat)")
    return xp.concatenate([xp.asarray(ids.arm_home, v.dtype), v[7:]])


def reset_native(m: mujoco.MjModel, d: mujoco.MjData, ids: Ids, hand_pos, hand_quat, fingers, obj_pos) -> None:
    """:func:`envs.hand_mjx.reset_mjx` for C MuJoCo (in place)."""
    mujoco.mj_resetData(m, d)
    d.qpos[ids.reset_index()] = reset_qpos(np, ids, np.asarray(hand_pos, float), np.asarray(hand_quat, float),
                                           np.asarray(fingers, float), np.asarray(obj_pos, float))
    d.ctrl[:] = fingers
    if ids.arm == "wam":
        d.userdata[:] = np.r_[ids.arm_home, np.zeros(7)]  # the controller's reference at rest
    mujoco.mj_forward(m, d)


def _cross(xp, a, b):
    """Cross product over the last axis of [..., 3] arrays (``np.cross`` costs more than
    the product itself at the sizes of a lockstep batch)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return xp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _rotate(xp, q, v):
    """Vectors ``v`` [..., 3] rotated by unit quaternions ``q`` [..., 4]."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * _cross(xp, u, v)
    return v + w * t + _cross(xp, u, t)


def _clip_norm(xp, v, bound):
    n = xp.sqrt(xp.sum(v * v, axis=-1, keepdims=True))
    return v * xp.minimum(1.0, bound / xp.maximum(n, 1e-12))


def wrench(xp, arm: Arm, cmd: Command, qpos7, qvel6, com):
    """[..., 6] world force and torque about the hand's centre of mass (``xfrc_applied``
    layout) of the arm's bounded PD law at the palm centre (module docstring).

    Args:
        xp: numpy or jax.numpy.
        arm: gains and limits. cmd: the commanded pose, velocity (and fingers, unused here),
            each [..., 3] / [..., 4].
        qpos7: [..., 7] the hand's free-joint qpos. qvel6: [..., 6] its qvel (linear world,
            angular local). com: [..., 3] the hand body's centre of mass (``xipos``).
    """
    pos, q = qpos7[..., :3], qpos7[..., 3:7]
    force, torque = palm_wrench(xp, arm, cmd, pos, q, qvel6[..., :3], _rotate(xp, q, qvel6[..., 3:6]))
    torque = torque + _cross(xp, pos - com, force)  # the force acts at the palm centre
    return xp.concatenate([force, torque], axis=-1)


def palm_wrench(xp, arm: Arm, cmd: Command, pos, quat, vel, omega):
    """(force [..., 3], torque [..., 3]) at the palm centre, world frame: the bounded PD law
    of the module docstring at palm position ``pos``, orientation ``quat`` [..., 4], velocity
    ``vel`` and angular velocity ``omega`` (world)."""
    force = _clip_norm(xp, arm.kp * (cmd.pos - pos) + arm.kd * (cmd.vel - vel), arm.max_force)
    rot = _rotvec_error(xp, cmd.quat, quat)  # error e = q* conj(q), its vector part times sign(e_w)
    torque = _clip_norm(xp, arm.kr * rot - arm.dr * omega, arm.max_torque)
    return force, torque


def step_native(m: mujoco.MjModel, d: mujoco.MjData, ids: Ids, arm: Arm, cmd: Command, n: int) -> None:
    """:func:`envs.hand_mjx.step_mjx` in C MuJoCo (in place); ``cmd`` holds NumPy arrays."""
    b = ids.hand_body
    d.ctrl[:] = cmd.fingers
    if ids.arm == "wam":
        for s in range(n):
            wam_tick_native(m, [d], arm.wam, batch_command(cmd), s, n)
            mujoco.mj_step(m, d)
        return
    h, v = ids.hand_qadr, ids.hand_dadr
    for _ in range(n):
        d.xfrc_applied[b] = wrench(np, arm, cmd, d.qpos[h:h + 7], d.qvel[v:v + 6], d.xipos[b])
        mujoco.mj_step(m, d)


def batch_command(cmd: Command) -> Command:
    """A one-trial command (fields [3], [4], ...) as a batch of one (fields [1, ...])."""
    return Command(*(np.asarray(a, float)[None] for a in cmd))


def wam_tick_native(m: mujoco.MjModel, datas, ctl: arm_control.WamControl, cmd: Command, s: int, n: int) -> None:
    """One control tick of the WAM (:func:`envs.arm_control.control`) for the C MuJoCo
    ``datas`` (N of them, ``cmd`` [N, ...] fields): their ``qfrc_applied`` and ``userdata``
    set, to be stepped next."""
    qa, da = ctl.arm_qadr, ctl.arm_dadr
    ud = np.array([d.userdata for d in datas])
    q = np.array([d.qpos[qa] for d in datas])
    qd = np.array([d.qvel[da] for d in datas])
    bias = np.array([d.qfrc_bias[da] for d in datas])
    passive = np.array([d.qfrc_passive[da] for d in datas])

    def mul_m(qdd):
        out, vec, res = np.empty_like(qdd), np.zeros(m.nv), np.zeros(m.nv)
        for i, d in enumerate(datas):
            vec[da] = qdd[i]
            mujoco.mj_mulM(m, d, res, vec)
            out[i] = res[da]
        return out

    tau, ud = arm_control.control(np, ctl, ud, cmd, s, n, q, qd, bias, passive, mul_m)
    for d, t, u in zip(datas, tau, ud):
        d.qfrc_applied[da] = t
        d.userdata[:] = u


def native_command(pos, quat, vel, fingers) -> Command:
    """A :class:`Command` of float64 NumPy arrays, the quaternion normalised."""
    f = lambda a: np.asarray(a, float)
    return Command(f(pos), normalize_quat(np, f(quat)), f(vel), f(fingers))


def contact_finger_index(xp, geom, dist, ids: Ids, contact_dist: float):
    """[NC] which finger each contact is of: 0, 1, 2 for a contact of finger 1, finger 2, the
    thumb (either of its links) with the object at a distance below ``contact_dist`` (m),
    else -1.

    Args:
        geom: [NC, 2] the geom pairs of the contacts; dist: [NC] their distances (MJX's
            contact slots or C MuJoCo's ``d.contact[:d.ncon]``).
    """
    g0, g1 = geom[:, 0], geom[:, 1]
    is0, is1 = g0 == ids.obj_geom, g1 == ids.obj_geom
    other = xp.where(is0, g1, g0)
    finger = xp.where(is0 | is1, xp.asarray(ids.finger_of_geom)[xp.maximum(other, 0)], -1)
    return xp.where(dist < contact_dist, finger, -1)


def contact_fingers(xp, geom, dist, ids: Ids, contact_dist: float):
    """[3] 1.0 where finger 1, finger 2, the thumb touch the object, else 0.0
    (:func:`contact_finger_index` of the contacts ``geom`` [NC, 2], ``dist`` [NC])."""
    finger = contact_finger_index(xp, geom, dist, ids, contact_dist)
    return xp.any(finger[None, :] == xp.arange(3)[:, None], axis=1).astype(float)


def finger_contacts_native(d: mujoco.MjData, ids: Ids, contact_dist: float) -> np.ndarray:
    """:func:`contact_fingers` of a C MuJoCo data."""
    n = d.ncon
    return contact_fingers(np, d.contact.geom[:n], d.contact.dist[:n], ids, contact_dist)


def healthy(xp, qpos, qvel, max_qpos: float, max_speed: float):
    """[...] False once the physics blew up: a non-finite qpos or qvel [..., nq / nv], a
    |qpos| of at least ``max_qpos`` or a |qvel| of at least ``max_speed``."""
    with np.errstate(invalid="ignore"):
        return (xp.all(xp.isfinite(qpos), axis=-1) & xp.all(xp.abs(qpos) < max_qpos, axis=-1)
                & xp.all(xp.isfinite(qvel), axis=-1) & xp.all(xp.abs(qvel) < max_speed, axis=-1))


def stayed(xp, start, end, blowup_dist: float):
    """[...] the object ended finitely within ``blowup_dist`` (m) of its start ([..., 3] each)."""
    dist = xp.sqrt(xp.sum((end - start) ** 2, axis=-1))
    return xp.isfinite(dist) & (dist < blowup_dist)


def arm_of(config, m: mujoco.MjModel | None = None, ids: Ids | None = None) -> Arm:
    """The arm of a scene config (:class:`envs.scene_config.SceneConfig`): its force and
    torque bounds, the default gains; with the WAM (``ids.arm == 'wam'``, its model ``m``)
    the WAM's controller at the config's physics step (:func:`envs.arm_control.make`)."""
    wam = None
    if ids is not None and ids.arm == "wam":
        wam = arm_control.make(m, ids, config.timestep)
    return Arm(max_force=config.arm_max_force, max_torque=config.arm_max_torque, wam=wam)


def tilt_cos(xp, quat):
    """[...] cosine of the angle between an object's axis (its local z) and the vertical,
    from its quaternions [..., 4]."""
    return 1.0 - 2.0 * (quat[..., 1] ** 2 + quat[..., 2] ** 2)


def lowest_z(xp, geom_xpos, geom_xmat, geom_size, ids: Ids):
    """[...] the lowest point (m) of the hand's collision capsules.

    Args:
        geom_xpos: [..., ngeom, 3]; geom_xmat: [..., ngeom, 3, 3] or [..., ngeom, 9];
        geom_size: [ngeom, 3].
    """
    g = ids.hand_geoms
    # the z component of each capsule's axis: row 2, column 2 of its rotation matrix
    axis_z = geom_xmat[..., g, 2, 2] if geom_xmat.ndim == geom_xpos.ndim + 1 else geom_xmat[..., g, 8]
    half, radius = geom_size[g, 1], geom_size[g, 0]
    return xp.min(geom_xpos[..., g, 2] - xp.abs(axis_z) * half - radius, axis=-1)

