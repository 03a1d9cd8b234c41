"""The WAM's control law (``env.arm=wam``): the paper's arm controller, one definition for
both engines.

The paper's robot (its appendix): "Desired task-space position/orientation trajectories are
converted into joint space using the Jacobian pseudo-inverse. The resulting joint velocities
are integrated and differentiated, to get joint positions and accelerations respectively.
Feed-forward inverse dynamics torques for the arm are obtained from a recursive Newton Euler
algorithm. Feed-back joint torques are obtained from low-gain joint PD controllers. All our
controllers run at a rate of 300Hz." Here, every physics step (one control tick, h =
``dmp_dt / substeps``: 200 Hz at the scenes' defaults, 300 Hz with ``env.substeps=3``):

1. **Inverse kinematics of the reference** (closed-loop, damped pseudo-inverse). The joint
   reference ``q_r`` is a kinematic state of its own (not the measured joints); its palm pose
   ``x(q_r)``, ``R(q_r)`` and Jacobian ``J(q_r)`` [6, 7] are :func:`forward`'s (the arm's
   chain read from the MuJoCo model, :func:`chain_of`). With the commanded palm position
   ``p*`` interpolated within the DMP step (``p* - v* h (n - 1 - s)`` at substep ``s`` of
   ``n``), velocity ``v*`` and orientation ``R*``::

       u     = [v* + k_ik (p* - x(q_r));  k_ik e_R(R*, R(q_r))]          (task velocity)
       J+    = J^T (J J^T + lam^2 I)^-1                                   (damped pseudo-inverse)
       qd_r' = clip(J+ u + (I - J+ J) k_null (q_home - q_r), +-qd_max)   (posture in J's null space)
       q_r'  = clip(q_r + h qd_r', joint range),  qd_r' = (q_r' - q_r) / h   (integrated)
       qdd_r = (qd_r' - qd_r) / h                                         (differentiated)

   ``e_R = (r1 x r1* + r2 x r2* + r3 x r3*) / 2`` (columns of R and R*, sin(angle) times the
   axis). The posture term holds the one redundant degree of freedom (the elbow's swivel)
   near the posture the arm starts in.
2. **Feed-forward inverse dynamics**: MuJoCo's inverse dynamics of ``qdd_r`` at the current
   state without constraint forces, ``tau_ff = M(q) qdd_r + qfrc_bias - qfrc_passive`` on the
   arm's joints (``qfrc_bias`` is the recursive Newton-Euler bias, Coriolis, centrifugal and
   gravity; ``qfrc_passive`` holds the joint damping and the links' ``gravcomp``, so the
   gravity torque is applied by MuJoCo's gravity compensation and the joint torques below
   bound the rest).
3. **Low-gain joint PD**: ``tau = clip(tau_ff + Kp (q_r' - q) + Kd (qd_r' - qd), +-tau_max)``
   with ``Kp = M_ii(q_home) w^2``, ``Kd = 2 zeta M_ii(q_home) w`` (``w`` = 20 rad/s, a 3 Hz
   joint bandwidth, critically damped), ``tau_max`` the joints' torque limits. Written as the
   arm's ``qfrc_applied``.

The reference ``(q_r, qd_r)`` is carried in the data's ``userdata`` (14 numbers, set at reset
to the initial joints and zero), so each engine's physics step keeps its signature. ``M``,
``qfrc_bias`` and ``qfrc_passive`` are the data's: those of the state the last physics step
started from, in MJX and in C MuJoCo alike (``M(q) qdd_r`` is ``mj_mulM`` or MJX's
``support.mul_m``). The formulas take the array module ``xp`` (``numpy`` or ``jax.numpy``)
and any leading axes, so the MJX rollout (one trial, vmapped) and the C MuJoCo lockstep
engine (N trials in one NumPy call) run the same code; ``tests/test_arm_control.py`` checks
:func:`forward` against MuJoCo's kinematics and ``mj_jac``, the torques against ``mj_rne``,
and the two engines against each other.

Axis letters: ``N`` trials (any leading axes ``...``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import mujoco
import numpy as np

__all__ = ["Gains", "Chain", "WamControl", "N_USERDATA", "chain_of", "make", "forward", "reference_step",
           "torques", "control", "reset_userdata", "quat_to_mat"]

N_USERDATA = 14  # userdata layout: q_r [7], qd_r [7]


@dataclasses.dataclass(frozen=True)
class Gains:
    """Settings of the controller (module docstring).

    Attributes:
        omega: natural frequency of the joint PD on the inertia at the home posture (rad/s).
        zeta: its damping ratio.
        ik_gain: k_ik, the inverse kinematics' correction of the reference's palm error (1/s).
        lam: damping of the pseudo-inverse (units of J: m and 1).
        null_gain: k_null, the null-space pull towards the home posture (1/s).
        max_speed: qd_max, bound on the reference's joint speeds (rad/s).
        range_margin: the reference stays this far inside the joint ranges (rad).
    """

    omega: float = 20.0
    zeta: float = 1.0
    ik_gain: float = 50.0
    lam: float = 0.02
    null_gain: float = 2.0
    max_speed: float = 8.0
    range_margin: float = 0.02


class Chain(NamedTuple):
    """The WAM's kinematic chain from its base to the palm, read from a MuJoCo model.

    Attributes:
        base_pos: [3], base_rot: [3, 3] the base body's world pose.
        body_pos: [8, 3], body_rot: [8, 3, 3] each link's (1..7) and the palm's (the hand
            body's) pose in its parent's frame.
        jnt_pos: [7, 3], jnt_axis: [7, 3] each joint's anchor and axis in its link's frame.
    """

    base_pos: Any
    base_rot: Any
    body_pos: Any
    body_rot: Any
    jnt_pos: Any
    jnt_axis: Any


@dataclasses.dataclass(frozen=True, eq=False)
class WamControl:
    """Everything the controller needs of one scene's arm (:func:`make`).

    Attributes:
        gains: the settings. chain: the kinematic chain. home: [7] initial joints.
        lo, hi: [7] the range the reference stays in (the joint ranges less the margin).
        kp, kd: [7] the joint PD gains. torque_limit: [7] (N m). h: control period (s).
        arm_qadr, arm_dadr: [7] the arm joints' qpos and dof addresses.
    """

    gains: Gains
    chain: Chain
    home: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    torque_limit: np.ndarray
    h: float
    arm_qadr: np.ndarray
    arm_dadr: np.ndarray


def chain_of(m: mujoco.MjModel, ids) -> Chain:
    """The chain of the model's WAM (``ids``: :class:`envs.hand.Ids` with ``arm == 'wam'``)."""
    links = [int(m.dof_bodyid[a]) for a in ids.arm_dadr]
    if int(m.body_parentid[ids.hand_body]) != links[-1]:
        raise ValueError("the hand body is not attached to the WAM's last link")
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    base = int(m.body_parentid[links[0]])
    bodies = links + [ids.hand_body]
    rot = np.zeros((len(bodies), 9))
    for i, b in enumerate(bodies):
        mujoco.mju_quat2Mat(rot[i], m.body_quat[b])
    joints = [int(m.dof_jntid[a]) for a in ids.arm_dadr]
    return Chain(base_pos=d.xpos[base].copy(), base_rot=d.xmat[base].reshape(3, 3).copy(),
                 body_pos=np.array([m.body_pos[b] for b in bodies], float), body_rot=rot.reshape(-1, 3, 3),
                 jnt_pos=np.array([m.jnt_pos[j] for j in joints], float),
                 jnt_axis=np.array([m.jnt_axis[j] for j in joints], float))


def make(m: mujoco.MjModel, ids, timestep: float, gains: Gains = Gains()) -> WamControl:
    """The controller of a scene's WAM: its chain, the PD gains from the joint-space inertia
    at the home posture ``ids.arm_home``, the torque limits, the control period ``timestep``."""
    if ids.arm_home is None:
        raise ValueError("the WAM's controller needs its home posture: build Ids with home=(pos, quat)")
    d = mujoco.MjData(m)
    d.qpos[ids.arm_qadr] = ids.arm_home
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    inertia = np.diag(full)[ids.arm_dadr]
    margin = gains.range_margin
    return WamControl(gains=gains, chain=chain_of(m, ids), home=np.asarray(ids.arm_home, float),
                      lo=ids.arm_range[:, 0] + margin, hi=ids.arm_range[:, 1] - margin,
                      kp=inertia * gains.omega ** 2, kd=2.0 * gains.zeta * inertia * gains.omega,
                      torque_limit=np.asarray(ids.torque_limit, float), h=float(timestep),
                      arm_qadr=np.asarray(ids.arm_qadr), arm_dadr=np.asarray(ids.arm_dadr))


def reset_userdata(xp, ctl: WamControl, dtype=None):
    """[14] the reference at rest: ``q_r`` = the home posture, ``qd_r`` = 0."""
    home = xp.asarray(ctl.home) if dtype is None else xp.asarray(ctl.home, dtype)
    return xp.concatenate([home, xp.zeros_like(home)])


# ---------------------------------------------------------------------------- kinematics
def _matvec(xp, a, v):
    return xp.sum(a * v[..., None, :], axis=-1)


def _cross(xp, a, b):
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return xp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _axis_rot(xp, axis, angle):
    """[..., 3, 3] rotations by ``angle`` [...] about unit ``axis`` [3] (Rodrigues)."""
    x, y, z = (float(a) for a in axis)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    kk = k @ k
    s, c = xp.sin(angle)[..., None, None], xp.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * kk


def quat_to_mat(xp, q):
    """[..., 3, 3] rotation matrices of unit quaternions ``q`` [..., 4] (w, x, y, z)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return xp.stack([xp.stack(r, axis=-1) for r in rows], axis=-2)


def forward(xp, chain: Chain, q):
    """The palm of joints ``q`` [..., 7]: (pos [..., 3], rot [..., 3, 3], jacp [..., 3, 7],
    jacr [..., 3, 7]); the same quantities as MuJoCo's kinematics and ``mj_jac`` of the hand
    body's origin."""
    lead = q.shape[:-1]
    rot = xp.broadcast_to(xp.asarray(chain.base_rot, q.dtype), lead + (3, 3))
    pos = xp.broadcast_to(xp.asarray(chain.base_pos, q.dtype), lead + (3,))
    anchors, axes = [], []
    for i in range(7):
        pos = pos + _matvec(xp, rot, xp.asarray(chain.body_pos[i], q.dtype))
        rot = xp.matmul(rot, xp.asarray(chain.body_rot[i], q.dtype))
        anchor = pos + _matvec(xp, rot, xp.asarray(chain.jnt_pos[i], q.dtype))
        anchors.append(anchor)
        axes.append(_matvec(xp, rot, xp.asarray(chain.jnt_axis[i], q.dtype)))
        turn = _axis_rot(xp, chain.jnt_axis[i], q[..., i]).astype(q.dtype)  # about the local axis
        # rotating the frame about its joint's anchor: the origin moves unless the anchor is at it
        local = xp.asarray(chain.jnt_pos[i], q.dtype)
        pos = anchor - _matvec(xp, xp.matmul(rot, turn), local)
        rot = xp.matmul(rot, turn)
    pos = pos + _matvec(xp, rot, xp.asarray(chain.body_pos[7], q.dtype))
    rot = xp.matmul(rot, xp.asarray(chain.body_rot[7], q.dtype))
    a, p = xp.stack(anchors, axis=-1), xp.stack(axes, axis=-1)  # [..., 3, 7]
    jacr = p
    jacp = xp.swapaxes(_cross(xp, xp.swapaxes(p, -1, -2), pos[..., None, :] - xp.swapaxes(a, -1, -2)), -1, -2)
    return pos, rot, jacp, jacr


def _rot_error(xp, target, rot):
    """[..., 3] (r1 x r1* + r2 x r2* + r3 x r3*) / 2 of the columns of ``rot`` and ``target``
    [..., 3, 3]: sin(angle) times the axis of the rotation from ``rot`` to ``target``."""
    r, t = xp.swapaxes(rot, -1, -2), xp.swapaxes(target, -1, -2)  # rows = columns
    return 0.5 * xp.sum(_cross(xp, r, t), axis=-2)


# ---------------------------------------------------------------------------- the law
def reference_step(xp, ctl: WamControl, q_r, qd_r, pos, vel, rot):
    """One tick of the reference (module docstring, step 1): ``q_r``, ``qd_r`` [..., 7] and the
    palm command ``pos`` [..., 3] (at this tick), ``vel`` [..., 3], ``rot`` [..., 3, 3] ->
    ``(q_r', qd_r', qdd_r)`` [..., 7] each."""
    g, h = ctl.gains, ctl.h
    x, r, jp, jr = forward(xp, ctl.chain, q_r)
    u = xp.concatenate([vel + g.ik_gain * (pos - x), g.ik_gain * _rot_error(xp, rot, r)], axis=-1)
    j = xp.concatenate([jp, jr], axis=-2)  # [..., 6, 7]
    jt = xp.swapaxes(j, -1, -2)
    jjt = xp.matmul(j, jt) + (g.lam ** 2) * xp.eye(6, dtype=q_r.dtype)
    pinv = lambda v: _matvec(xp, jt, xp.linalg.solve(jjt, v[..., None])[..., 0])  # noqa: E731
    posture = g.null_gain * (xp.asarray(ctl.home, q_r.dtype) - q_r)
    qd = pinv(u) + posture - pinv(_matvec(xp, j, posture))
    qd = xp.clip(qd, -g.max_speed, g.max_speed)
    q_new = xp.clip(q_r + h * qd, xp.asarray(ctl.lo, q_r.dtype), xp.asarray(ctl.hi, q_r.dtype))
    qd = (q_new - q_r) / h
    return q_new, qd, (qd - qd_r) / h


def torques(xp, ctl: WamControl, q_r, qd_r, m_qdd, bias, passive, q, qd):
    """[..., 7] the arm's joint torques (module docstring, steps 2-3): the feed-forward
    ``m_qdd + bias - passive`` (``M(q) qdd_r``, ``qfrc_bias``, ``qfrc_passive`` of the arm's
    joints) plus the joint PD towards ``q_r``, ``qd_r``, clipped to the torque limits."""
    dt = q.dtype
    tau = m_qdd + bias - passive + xp.asarray(ctl.kp, dt) * (q_r - q) + xp.asarray(ctl.kd, dt) * (qd_r - qd)
    limit = xp.asarray(ctl.torque_limit, dt)
    return xp.clip(tau, -limit, limit)


def control(xp, ctl: WamControl, userdata, cmd, s: int, n: int, q, qd, bias, passive,
            mul_m: Callable) -> tuple[Any, Any]:
    """One control tick: ``(tau [..., 7], userdata' [..., 14])``.

    Args:
        xp: numpy or jax.numpy. ctl: the controller. userdata: [..., 14] the reference
            ``(q_r, qd_r)`` (:data:`N_USERDATA`).
        cmd: the DMP step's :class:`envs.hand.Command` (``pos``, ``quat``, ``vel``).
        s, n: this tick is physics step ``s`` of the ``n`` of the DMP step (the commanded
            position is interpolated back along ``vel`` to this tick).
        q, qd: [..., 7] the arm's joints. bias, passive: [..., 7] ``qfrc_bias``,
            ``qfrc_passive`` of the arm's joints.
        mul_m: ``qdd`` [..., 7] -> ``M(q) qdd`` [..., 7] on the arm's joints (the engine's
            ``mj_mulM`` / ``support.mul_m`` with the other dofs' accelerations zero).
    """
    dt = q.dtype
    pos = cmd.pos.astype(dt) - cmd.vel.astype(dt) * (ctl.h * (n - 1 - s))
    q_r, qd_r, qdd_r = reference_step(xp, ctl, userdata[..., :7].astype(dt), userdata[..., 7:].astype(dt), pos,
                                      cmd.vel.astype(dt), quat_to_mat(xp, cmd.quat.astype(dt)))
    tau = torques(xp, ctl, q_r, qd_r, mul_m(qdd_r), bias, passive, q, qd)
    return tau, xp.concatenate([q_r, qd_r], axis=-1)
