"""The WAM's controller (``envs/arm_control.py``): its kinematics are MuJoCo's, its
reference step is a loop-by-loop NumPy transcription of the damped pseudo-inverse, its
feed-forward is MuJoCo's inverse dynamics (``mj_inverse``), NumPy and JAX give the same
torques, it tracks a commanded palm path in free space, and with it the pick-and-place
demonstration places the tube in both directions (C MuJoCo, full size) and the grasp lifts
the bottle where the free hand does. The MJX side is in ``tests/test_arm.py`` (slow)."""

import copy
import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pi2jax_envs import arm_control, hand
from pi2jax_envs.grasp.config import GraspConfig
from pi2jax_envs.grasp.env import GraspTask
from pi2jax_envs.pickplace import scene as pp_scene
from pi2jax_envs.pickplace.config import PickPlaceConfig
from pi2jax_envs.pickplace.env import PickPlaceTask

pytestmark = pytest.mark.medium


@pytest.fixture(scope="module")
def scene():
    return pp_scene.PickPlaceScene(PickPlaceConfig(arm="wam"))


def _random_state(scene, seed):
    m, ids = scene.mj_model, scene.ids
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    hand.reset_native(m, d, ids, scene.x_rest[:3], pp_scene.HAND_QUAT, scene.x_rest[3:], scene.tube_start)
    d.qpos[ids.arm_qadr] = ids.arm_home + rng.normal(0, 0.1, 7)
    d.qvel[ids.arm_dadr] = rng.normal(0, 0.5, 7)
    mujoco.mj_forward(m, d)
    return d, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_forward_is_mujocos_kinematics_and_jacobian(scene, seed):
    m, ids, ctl = scene.mj_model, scene.ids, scene.arm.wam
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(m)
    q = rng.uniform(ids.arm_range[:, 0], ids.arm_range[:, 1])
    d.qpos[ids.arm_qadr] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    jp0, jr0 = hand.palm_jacobian_native(m, d, ids)
    b = ids.hand_body
    for xp in (np, jnp):
        pos, rot, jp, jr = (np.asarray(a) for a in arm_control.forward(xp, ctl.chain, xp.asarray(q)))
        tol = 1e-12 if xp is np else 1e-5
        np.testing.assert_allclose(pos, d.xpos[b], atol=tol)
        np.testing.assert_allclose(rot, d.xmat[b].reshape(3, 3), atol=tol)
        np.testing.assert_allclose(jp, jp0, atol=tol)
        np.testing.assert_allclose(jr, jr0, atol=tol)
    # batched: leading axes
    qs = rng.uniform(ids.arm_range[:, 0], ids.arm_range[:, 1], (4, 2, 7))
    pos = arm_control.forward(np, ctl.chain, qs)[0]
    assert pos.shape == (4, 2, 3)
    np.testing.assert_allclose(pos[1, 0], arm_control.forward(np, ctl.chain, qs[1, 0])[0], atol=1e-14)


def _reference_loop(m, ids, ctl, q_r, qd_r, pos, vel, rot):
    """:func:`arm_control.reference_step` for one trial, written out with MuJoCo's own
    kinematics and Jacobian at ``q_r`` and explicit loops."""
    g, h = ctl.gains, ctl.h
    d = mujoco.MjData(m)
    d.qpos[ids.arm_qadr] = q_r
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    jp, jr = hand.palm_jacobian_native(m, d, ids)
    j = np.vstack([jp, jr])
    x, r = d.xpos[ids.hand_body], d.xmat[ids.hand_body].reshape(3, 3)
    e_rot = np.zeros(3)
    for k in range(3):
        e_rot += 0.5 * np.cross(r[:, k], rot[:, k])
    u = np.r_[vel + g.ik_gain * (pos - x), g.ik_gain * e_rot]
    pinv = j.T @ np.linalg.inv(j @ j.T + g.lam ** 2 * np.eye(6))
    null = np.eye(7) - pinv @ j
    qd = pinv @ u + null @ (g.null_gain * (ctl.home - q_r))
    q_new, qd_new = np.zeros(7), np.zeros(7)
    for i in range(7):
        v = min(max(qd[i], -g.max_speed), g.max_speed)
        q_new[i] = min(max(q_r[i] + h * v, ctl.lo[i]), ctl.hi[i])
        qd_new[i] = (q_new[i] - q_r[i]) / h
    return q_new, qd_new, (qd_new - qd_r) / h


def test_the_reference_step_is_its_loop_transcription(scene):
    m, ids, ctl = scene.mj_model, scene.ids, scene.arm.wam
    rng = np.random.default_rng(3)
    for _ in range(4):
        q_r = ids.arm_home + rng.normal(0, 0.3, 7)
        qd_r = rng.normal(0, 0.5, 7)
        pos = arm_control.forward(np, ctl.chain, q_r)[0] + rng.normal(0, 0.02, 3)
        vel = rng.normal(0, 0.5, 3)
        rot = arm_control.quat_to_mat(np, hand.normalize_quat(np, pp_scene.HAND_QUAT + rng.normal(0, 0.05, 4)))
        want = _reference_loop(m, ids, ctl, q_r, qd_r, pos, vel, rot)
        got = arm_control.reference_step(np, ctl, q_r, qd_r, pos, vel, rot)
        for a, b in zip(got, want):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    # the joint speed bound and the joint range hold
    far = arm_control.reference_step(np, ctl, ids.arm_home, np.zeros(7), np.array([0.0, 5.0, 5.0]), np.zeros(3),
                                     np.eye(3))
    assert np.all(np.abs(far[1]) <= ctl.gains.max_speed + 1e-9)
    assert np.all(far[0] >= ctl.lo) and np.all(far[0] <= ctl.hi)


def test_the_feedforward_is_mujocos_inverse_dynamics(scene):
    """At zero PD error, the torques are ``mj_inverse``'s (M qacc + bias - passive; the
    constraint forces are not the feed-forward's, so the reference model has them disabled)
    for qacc = qdd_r on the arm's joints and 0 elsewhere."""
    ids, ctl = scene.ids, scene.arm.wam
    m = copy.deepcopy(scene.mj_model)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d, rng = _random_state(scene, 4)
    mujoco.mj_forward(m, d)
    da, qa = ids.arm_dadr, ids.arm_qadr
    qdd = rng.normal(0, 3.0, 7)
    vec, res = np.zeros(m.nv), np.zeros(m.nv)
    vec[da] = qdd
    mujoco.mj_mulM(m, d, res, vec)
    big = dataclasses.replace(ctl, torque_limit=np.full(7, 1e9))
    tau = arm_control.torques(np, big, d.qpos[qa], d.qvel[da], res[da], d.qfrc_bias[da], d.qfrc_passive[da],
                              d.qpos[qa], d.qvel[da])
    d.qacc[:] = 0.0
    d.qacc[da] = qdd
    mujoco.mj_inverse(m, d)
    np.testing.assert_allclose(tau, d.qfrc_inverse[da], rtol=1e-9, atol=1e-9)
    assert np.all(ctl.kp > 0) and np.all(ctl.kd > 0)


def test_numpy_and_jax_give_the_same_control(scene):
    m, ids, ctl = scene.mj_model, scene.ids, scene.arm.wam
    d, rng = _random_state(scene, 5)
    da, qa = ids.arm_dadr, ids.arm_qadr
    ud = np.r_[d.qpos[qa] + rng.normal(0, 0.01, 7), rng.normal(0, 0.2, 7)]
    cmd = hand.native_command(d.xpos[ids.hand_body] + 0.01, pp_scene.HAND_QUAT, rng.normal(0, 0.3, 3), np.zeros(4))
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    mass = full[np.ix_(da, da)]
    args = (d.qpos[qa], d.qvel[da], d.qfrc_bias[da], d.qfrc_passive[da])
    tau, ud1 = arm_control.control(np, ctl, ud, cmd, 0, 2, *args, lambda v: v @ mass.T)
    f64 = jax.tree.map(jnp.asarray, cmd)
    tau_j, ud_j = arm_control.control(jnp, ctl, jnp.asarray(ud), f64, 0, 2, *map(jnp.asarray, args),
                                      lambda v: v @ jnp.asarray(mass).T)
    np.testing.assert_allclose(np.asarray(tau_j), tau, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(np.asarray(ud_j), ud1, rtol=1e-4, atol=1e-4)
    assert np.all(np.abs(tau) <= ids.torque_limit)


def test_the_arm_tracks_a_palm_path_in_free_space(scene):
    """A 20 cm minimum-jerk move in 1 s, commanded at the DMP rate: the palm stays within
    1 cm of the commanded path and ends within 2 mm of it (C MuJoCo)."""
    m, ids, arm, c = scene.mj_model, scene.ids, scene.arm, scene.config
    d = mujoco.MjData(m)
    x0 = scene.x_rest
    hand.reset_native(m, d, ids, x0[:3], pp_scene.HAND_QUAT, x0[3:], scene.tube_start)
    n = int(round(1.0 / c.dmp_dt))
    s = np.linspace(0.0, 1.0, n + 1)[1:]
    path = x0[:3] + np.outer(10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5, [0.1, -0.1, 0.141])
    prev, err = x0[:3], []
    for p in path:
        hand.step_native(m, d, ids, arm, hand.native_command(p, pp_scene.HAND_QUAT, (p - prev) / c.dmp_dt, x0[3:]),
                         c.substeps)
        prev = p
        err.append(np.linalg.norm(d.xpos[ids.hand_body] - p))
    assert max(err) < 0.01, max(err)
    assert err[-1] < 0.002, err[-1]


@pytest.mark.parametrize("direction", ["up", "down"])
def test_the_demonstration_places_the_tube_on_the_arm(direction):
    """Full size, C MuJoCo: the gate before learning (``scripts/arm_gate.py`` prints it over
    the sessions of a run; pick-and-place has one context, so each session's evaluation of
    the initial policy is this trial)."""
    task = PickPlaceTask(PickPlaceConfig(arm="wam", direction=direction))
    r = task.native_replay(task.initial_policy())
    assert r["placed"] == 1.0, {k: v for k, v in r.items() if k != "trace"}
    assert r["blowup"] == 0.0 and r["dropped_frac"] == 0.0
    assert r["terminal"] < 0.005
    # what the cost is made of (the demonstration's path passes within 15 cm of the boards)
    assert r["cost_avoid"] > r["cost_acc"] > 0.0


def test_the_grasp_lifts_on_the_arm_where_it_lifts_on_the_free_hand():
    """The grasp's demonstration, C MuJoCo: the WAM lifts the bottle at the offsets where the
    free hand does."""
    lifted = {}
    for arm in ("free", "wam"):
        task = GraspTask(GraspConfig(arm=arm, axis="x", dmp_dt=0.02))
        lifted[arm] = [task.native_replay(task.initial_policy(), ctx)["lifted"] for ctx in task.contexts]
    assert lifted["wam"] == lifted["free"], lifted
    assert sum(lifted["wam"]) >= 1
