"""The hand both scenes share (``envs/assets/hand.xml``) and the bounded-force arm that moves it.

One module for what the grasp and the pick-and-place scene have in common, in MJX and in C
MuJoCo alike: model loading with a config's time step and solver settings (:func:`load_model`),
id / qpos addresses of the hand and of the one free object (:class:`Ids`), the reset of the
hand and the object (:func:`reset_mjx`, :func:`reset_native`), the arm's command and wrench
(:class:`Command`, :func:`wrench`, :func:`step_mjx`, :func:`step_native`), finger contacts
(:func:`finger_contacts_mjx`, :func:`finger_contacts_native`) and the lowest point of the hand
(:func:`lowest_z`). Numerical helpers take the array module ``xp`` (``numpy`` or
``jax.numpy``), so the C MuJoCo twins run the same formulas as the MJX rollouts.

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
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

__all__ = ["FINGER_GEOMS", "HAND_GEOMS", "FINGER_JOINTS", "Arm", "Command", "Ids", "load_model",
           "normalize_quat", "wrench", "reset_mjx", "reset_native", "step_mjx", "step_native",
           "finger_contacts_mjx", "finger_contacts_native", "lowest_z"]

# collision geoms of each finger: finger 1, finger 2, thumb
FINGER_GEOMS = (("f1_prox_col", "f1_dist_col"), ("f2_prox_col", "f2_dist_col"), ("th_prox_col", "th_dist_col"))
HAND_GEOMS = ("palm_col",) + tuple(g for f in FINGER_GEOMS for g in f)
FINGER_JOINTS = ("spread1", "spread2", "f1_flex", "f2_flex", "th_flex")
# which of the 4 hand DOF [spread, f1 flex, f2 flex, thumb flex] sets each of FINGER_JOINTS
FINGER_DOF = np.array([0, 0, 1, 2, 3])
IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Arm:
    """Gains and limits of the arm's wrench on the hand (see the module docstring).

    Attributes:
        max_force: bound on the norm of the force (N).
        max_torque: bound on the norm of the torque (N m).
        kp, kd: position stiffness (N/m) and damping (N s/m).
        kr, dr: orientation stiffness (N m/rad) and damping (N m s/rad).
    """

    max_force: float = 40.0
    max_torque: float = 5.0
    kp: float = 2000.0
    kd: float = 90.0
    kr: float = 20.0
    dr: float = 0.4


class Command(NamedTuple):
    """What the arm and the hand are told for one DMP step.

    Attributes:
        pos: [3] palm position (m). quat: [4] palm orientation (w, x, y, z), unit.
        vel: [3] palm velocity (m/s), the feed-forward term. fingers: [4] targets of the
        position servos [spread, f1 flex, f2 flex, thumb flex] (rad).
    """

    pos: jax.Array
    quat: jax.Array
    vel: jax.Array
    fingers: jax.Array


def load_model(xml_path: str, timestep: float, iterations: int, ls_iterations: int,
               geoms: Mapping[str, Mapping[str, Any]] | None = None) -> mujoco.MjModel:
    """The C MuJoCo model of a scene with a config's physics time step and solver iterations.

    Args:
        xml_path: the scene's MJCF file.
        timestep: physics time step (s). iterations, ls_iterations: solver iterations.
        geoms: geom name -> attributes to set before compiling: ``mass`` (kg; the body's
            inertia follows), ``friction`` (sliding coefficient), ``conaffinity`` (int), e.g.
            ``{"bottle": {"mass": 10.0}}``.
    """
    spec = mujoco.MjSpec.from_file(xml_path)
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
    """Addresses of the hand and of one free object in a scene's model.

    Attributes:
        hand_body, hand_qadr, hand_dadr: the hand body, its free joint's qpos / qvel address.
        finger_qadr: [5] qpos addresses of FINGER_JOINTS.
        finger_of_geom: [ngeom] int 0, 1, 2 for the geoms of finger 1, 2, the thumb, else -1.
        hand_geoms: [7] ids of HAND_GEOMS.
        obj_body, obj_geom, obj_qadr, obj_dadr: the object's body, geom, qpos / qvel address.
        obj_rest: [3] the object's position in the model (its perceived position).
    """

    def __init__(self, m: mujoco.MjModel, obj: str):
        jid = lambda n: _id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        gid = lambda n: _id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        self.hand_body = _id(m, mujoco.mjtObj.mjOBJ_BODY, "hand")
        self.hand_qadr = int(m.jnt_qposadr[jid("hand_free")])
        self.hand_dadr = int(m.jnt_dofadr[jid("hand_free")])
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
        """[19] qpos addresses that :func:`reset_values` fills: hand 7, fingers 5, object 7."""
        h, o = self.hand_qadr, self.obj_qadr
        return np.r_[np.arange(h, h + 7), self.finger_qadr, np.arange(o, o + 7)]


def _id(m, kind, name: str) -> int:
    i = mujoco.mj_name2id(m, kind, name)
    if i < 0:
        raise ValueError(f"the model has no {kind.name[6:].lower()} named {name!r}")
    return int(i)


def normalize_quat(xp, q):
    """Unit quaternion from 4 DMP dims (the identity if degenerate or non-finite)."""
    n = xp.sqrt(xp.sum(q * q))
    ok = xp.isfinite(n) & (n > 1e-6)
    return xp.where(ok, q / xp.where(ok, n, 1.0), xp.asarray(IDENTITY_QUAT, dtype=q.dtype))


def reset_values(xp, hand_pos, hand_quat, fingers, obj_pos):
    """[19] qpos values at :meth:`Ids.reset_index`: hand pose, finger joints from the 4 hand
    DOF ``fingers``, object upright at ``obj_pos``."""
    f = xp.asarray(fingers)[FINGER_DOF]
    q = normalize_quat(xp, xp.asarray(hand_quat))
    up = xp.asarray(IDENTITY_QUAT, dtype=q.dtype)
    return xp.concatenate([xp.asarray(hand_pos, q.dtype), q, f.astype(q.dtype),
                           xp.asarray(obj_pos, q.dtype), up])


def reset_mjx(mm: mjx.Model, d0: mjx.Data, ids: Ids, hand_pos, hand_quat, fingers, obj_pos) -> mjx.Data:
    """MJX data at rest: the hand at ``hand_pos`` / ``hand_quat`` with ``fingers`` [4], the
    object upright at ``obj_pos`` [3], servo targets = ``fingers``; forward kinematics run."""
    q = d0.qpos.at[ids.reset_index()].set(reset_values(jnp, hand_pos, hand_quat, fingers, obj_pos))
    return mjx.forward(mm, d0.replace(qpos=q, ctrl=jnp.asarray(fingers, q.dtype)))


def reset_native(m: mujoco.MjModel, d: mujoco.MjData, ids: Ids, hand_pos, hand_quat, fingers, obj_pos) -> None:
    """:func:`reset_mjx` for C MuJoCo (in place)."""
    mujoco.mj_resetData(m, d)
    d.qpos[ids.reset_index()] = reset_values(np, np.asarray(hand_pos, float), np.asarray(hand_quat, float),
                                             np.asarray(fingers, float), np.asarray(obj_pos, float))
    d.ctrl[:] = fingers
    mujoco.mj_forward(m, d)


def _rotate(xp, q, v):
    """Vector ``v`` [3] rotated by unit quaternion ``q`` [4]."""
    w, u = q[0], q[1:]
    t = 2.0 * xp.cross(u, v)
    return v + w * t + xp.cross(u, t)


def _clip_norm(xp, v, bound):
    n = xp.sqrt(xp.sum(v * v))
    return v * xp.minimum(1.0, bound / xp.maximum(n, 1e-12))


def wrench(xp, arm: Arm, cmd: Command, qpos7, qvel6, com):
    """[6] world force and torque about the hand's centre of mass (``xfrc_applied`` layout)
    of the arm's bounded PD law at the palm centre (module docstring).

    Args:
        xp: numpy or jax.numpy.
        arm: gains and limits. cmd: the commanded pose, velocity (and fingers, unused here).
        qpos7: [7] the hand's free-joint qpos. qvel6: [6] its qvel (linear world, angular local).
        com: [3] the hand body's centre of mass (``xipos``).
    """
    pos, q = qpos7[:3], qpos7[3:7]
    force = _clip_norm(xp, arm.kp * (cmd.pos - pos) + arm.kd * (cmd.vel - qvel6[:3]), arm.max_force)
    w, u = cmd.quat[0], cmd.quat[1:]  # error e = q* conj(q), its vector part times sign(e_w)
    cw, cu = q[0], -q[1:]
    ew = w * cw - xp.sum(u * cu)
    eu = w * cu + cw * u + xp.cross(u, cu)
    rot = 2.0 * xp.where(ew < 0, -eu, eu)
    omega = _rotate(xp, q, qvel6[3:6])
    torque = _clip_norm(xp, arm.kr * rot - arm.dr * omega, arm.max_torque)
    torque = torque + xp.cross(pos - com, force)  # the force acts at the palm centre
    return xp.concatenate([force, torque])


def step_mjx(mm: mjx.Model, d: mjx.Data, ids: Ids, arm: Arm, cmd: Command, n: int) -> mjx.Data:
    """Command the hand and run ``n`` MJX steps (one DMP step), the arm's wrench renewed
    every step."""
    h, v, b = ids.hand_qadr, ids.hand_dadr, ids.hand_body
    d = d.replace(ctrl=cmd.fingers.astype(d.ctrl.dtype))

    def one(_, dd):
        f = wrench(jnp, arm, cmd, dd.qpos[h:h + 7], dd.qvel[v:v + 6], dd.xipos[b])
        return mjx.step(mm, dd.replace(xfrc_applied=dd.xfrc_applied.at[b].set(f.astype(dd.qpos.dtype))))

    return jax.lax.fori_loop(0, n, one, d)


def step_native(m: mujoco.MjModel, d: mujoco.MjData, ids: Ids, arm: Arm, cmd: Command, n: int) -> None:
    """:func:`step_mjx` in C MuJoCo (in place); ``cmd`` holds NumPy arrays."""
    h, v, b = ids.hand_qadr, ids.hand_dadr, ids.hand_body
    d.ctrl[:] = cmd.fingers
    for _ in range(n):
        d.xfrc_applied[b] = wrench(np, arm, cmd, d.qpos[h:h + 7], d.qvel[v:v + 6], d.xipos[b])
        mujoco.mj_step(m, d)


def native_command(pos, quat, vel, fingers) -> Command:
    """A :class:`Command` of float64 NumPy arrays, the quaternion normalised."""
    f = lambda a: np.asarray(a, float)
    return Command(f(pos), normalize_quat(np, f(quat)), f(vel), f(fingers))


def finger_contacts_mjx(d: mjx.Data, ids: Ids, contact_dist: float) -> jax.Array:
    """[3] 1.0 where finger 1, finger 2, the thumb touch the object (a contact of either of
    its links with distance below ``contact_dist``, m), else 0.0."""
    con = d._impl.contact
    g0, g1 = con.geom[:, 0], con.geom[:, 1]
    is0, is1 = g0 == ids.obj_geom, g1 == ids.obj_geom
    other = jnp.where(is0, g1, g0)
    finger = jnp.where(is0 | is1, jnp.asarray(ids.finger_of_geom)[jnp.maximum(other, 0)], -1)
    hit = (finger[None, :] == jnp.arange(3)[:, None]) & (con.dist < contact_dist)[None, :]
    return jnp.any(hit, axis=1).astype(d.qpos.dtype)


def finger_contacts_native(d: mujoco.MjData, ids: Ids, contact_dist: float) -> np.ndarray:
    """:func:`finger_contacts_mjx` in C MuJoCo."""
    out = np.zeros(3)
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if c.dist >= contact_dist or ids.obj_geom not in (g1, g2):
            continue
        f = ids.finger_of_geom[g2 if g1 == ids.obj_geom else g1]
        if f >= 0:
            out[f] = 1.0
    return out


def lowest_z(xp, geom_xpos, geom_xmat, geom_size, ids: Ids):
    """[] the lowest point (m) of the hand's collision capsules.

    Args:
        geom_xpos: [ngeom, 3]; geom_xmat: [ngeom, 3, 3] or [ngeom, 9]; geom_size: [ngeom, 3].
    """
    g = ids.hand_geoms
    axis_z = xp.reshape(geom_xmat[g], (len(g), 9))[:, 8]  # z component of each capsule's axis
    half, radius = geom_size[g, 1], geom_size[g, 0]
    return xp.min(geom_xpos[g, 2] - xp.abs(axis_z) * half - radius)
