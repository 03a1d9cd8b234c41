"""The WAM arm that carries the hand with ``env.arm=wam`` (``envs/assets/wam.xml``,
``envs/hand.py``, its controller ``envs/arm_control.py``): the MJX and C MuJoCo arm steps agree, MJX's Jacobian is ``mj_jac``'s, the
inverse kinematics reaches the initial hand pose, the hand cannot leave the arm's workspace,
the base placement gives the pick-and-place shelves the reach the docstring states, the
engines agree on costs of random pick-and-place policies, and a bad ``env.arm`` is refused.
Test-mode sizes (configs/test_*.yaml with ``env.arm=wam``).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pi2jax import config as config_lib, strict
from pi2jax_envs import hand, hand_mjx
from pi2jax_envs.grasp.env import GraspTask
from pi2jax_envs.grasp.config import GraspConfig
from pi2jax_envs.pickplace import scene as pp_scene
from pi2jax_envs.pickplace.config import PickPlaceConfig
from pi2jax_envs.pickplace.env import PickPlaceTask
from toyrun import REPO, perturbed_policies

PP_CONFIG = f"{REPO}/configs/test_pickplace.yaml"
REACH = pp_scene.WAM_REACH + pp_scene.WAM_PALM  # shoulder -> palm face, at most (m)


@pytest.fixture(scope="module")
def pickplace():
    return PickPlaceTask(PickPlaceConfig(arm="wam", duration=1.0, dmp_dt=0.02, substeps=4, n_basis=10))


@pytest.fixture(scope="module")
def grasp():
    return GraspTask(GraspConfig(arm="wam", dmp_dt=0.02))


def _pose_error(m, d, ids, pos, quat):
    """(position error (m), rotation error (rad)) of the palm against ``pos`` / ``quat``."""
    b = ids.hand_body
    dq = np.zeros(3)
    mujoco.mju_subQuat(dq, np.asarray(quat, float), d.xquat[b])
    return float(np.linalg.norm(d.xpos[b] - pos)), float(np.linalg.norm(dq))


def _shoulder(m, d):
    return d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "wam_link2")]


def test_the_model_has_the_wam_chain_and_the_hand_at_its_wrist(pickplace):
    m, ids = pickplace.mj_model, pickplace.ids
    assert ids.arm == "wam" and ids.hand_qadr is None and len(ids.arm_qadr) == 7
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hand_free") < 0
    assert m.body_parentid[ids.hand_body] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "wam_link7")
    np.testing.assert_allclose(ids.arm_range, [[-2.6, 2.6], [-2.0, 2.0], [-2.8, 2.8], [-0.9, 3.1],
                                               [-4.76, 1.24], [-1.6, 1.6], [-3.0, 3.0]])
    assert np.all(m.jnt_limited[[m.dof_jntid[a] for a in ids.arm_dadr]] == 1)
    np.testing.assert_allclose(ids.torque_limit, [40, 40, 20, 20, 5, 5, 2])
    arm_bodies = [m.dof_bodyid[a] for a in ids.arm_dadr]
    assert np.all(m.body_gravcomp[arm_bodies] == 1)
    # the hand keeps its servos and the spread coupling
    assert m.nu == 4 and m.neq == 1
    # the arm's geoms: only the forearm and the wrist collide, with the hand's bits
    for i in range(m.ngeom):
        if m.geom_bodyid[i] in arm_bodies and (m.geom_contype[i] or m.geom_conaffinity[i]):
            assert m.geom(i).name in ("wam_forearm_col", "wam_wrist_col")
            assert (m.geom_contype[i], m.geom_conaffinity[i]) == (2, 0)


@pytest.mark.parametrize("scene", ["pickplace", "grasp"])
def test_the_ik_reaches_the_initial_hand_pose_in_every_context(scene, request):
    task = request.getfixturevalue(scene)
    m, ids, d = task.mj_model, task.ids, mujoco.MjData(task.mj_model)
    if scene == "pickplace":
        pos, quat, fingers, objs = task.x_rest[:3], pp_scene.HAND_QUAT, task.x_rest[3:], [task.tube_start]
    else:
        x0 = task.scene.x0
        pos, quat, fingers = x0[:3], x0[3:7], x0[7:]
        objs = task.scene.bottle_rest[None] + task.scene.contexts
    for obj in objs:
        hand.reset_native(m, d, ids, pos, quat, fingers, obj)
        ep, er = _pose_error(m, d, ids, pos, quat)
        assert ep < 1e-3 and er < 1e-2, (ep, er)
        assert np.all(d.qpos[ids.arm_qadr] >= ids.arm_range[:, 0]) and np.all(d.qpos[ids.arm_qadr] <= ids.arm_range[:, 1])


def test_the_pickplace_base_puts_the_extreme_shelves_near_the_edge_of_the_workspace(pickplace):
    """The placement of :func:`wam_base`: the highest and the lowest demonstrated palm point
    are reachable, 6 cm beyond either is not (the palm at its fixed orientation, at the grasp
    depth), and shelf1 is out of reach."""
    m, ids, c = pickplace.mj_model, pickplace.ids, pickplace.config
    tops = pickplace.shelves_np[:, 3]
    y = pickplace.tube_start[1] - pp_scene.TUBE_RADIUS - c.palm_gap
    hi, lo = tops[3] + c.grasp_height + c.clearance, tops[1] + c.grasp_height
    for z in (hi, lo, tops[2] + c.grasp_height):
        hand.solve_ik(m, ids, [0.0, y, z], pp_scene.HAND_QUAT)
    for z in (hi + 0.06, lo - 0.06, tops[0] + c.grasp_height):
        with pytest.raises(ValueError, match="cannot reach"):
            hand.solve_ik(m, ids, [0.0, y, z], pp_scene.HAND_QUAT)


@pytest.mark.parametrize("scene", ["pickplace", "grasp"])
def test_the_hand_cannot_leave_the_workspace(scene, request):
    """Commands 3 m above and far out of reach: the palm stays within the arm's reach of
    the shoulder and every joint within its range (MuJoCo's limit constraints)."""
    task = request.getfixturevalue(scene)
    m, ids, arm = task.mj_model, task.ids, task.arm
    d = mujoco.MjData(m)
    x0 = task.x_rest if scene == "pickplace" else task.scene.x0
    quat = pp_scene.HAND_QUAT if scene == "pickplace" else x0[3:7]
    fingers = x0[3:] if scene == "pickplace" else x0[7:]
    obj = task.tube_start if scene == "pickplace" else task.scene.bottle_rest
    for far in ([0.0, 0.0, 3.0], [3.0, -3.0, 0.5], [-2.0, 2.0, -1.0]):
        hand.reset_native(m, d, ids, x0[:3], quat, fingers, obj)
        cmd = hand.native_command(x0[:3] + np.asarray(far), quat, np.zeros(3), fingers)
        far_dist, worst = [], 0.0
        for _ in range(150):  # 0.75 s at the 5 ms physics step
            hand.step_native(m, d, ids, arm, cmd, 1)
            far_dist.append(np.linalg.norm(d.xpos[ids.hand_body] - _shoulder(m, d)))
            q = d.qpos[ids.arm_qadr]
            worst = max(worst, np.max(ids.arm_range[:, 0] - q), np.max(q - ids.arm_range[:, 1]))
        assert max(far_dist) <= REACH + 1e-3, max(far_dist)
        # rad: the controller's reference stays inside the ranges and the soft limit
        # constraints give way by little (measured, grasp scene: 0.022 rad at the 5 ms
        # physics step, 0.079 rad at this fixture's 10 ms)
        assert worst < 0.09, worst
        assert np.all(np.isfinite(d.qpos))


@pytest.mark.parametrize("layout", ["dense", "compressed rows"])
def test_mul_m_is_mj_mulM_in_either_layout_of_M(pickplace, layout):
    """The JAX implementation keeps ``M`` dense with this model's Jacobian option, Warp in
    MuJoCo's compressed rows whatever the option (tests/test_warp_engine.py checks Warp's)."""
    from types import SimpleNamespace

    m = pickplace.scene.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    d.qpos[:] = m.qpos0 + 0.2 * rng.normal(size=m.nq)
    mujoco.mj_forward(m, d)
    v = rng.normal(size=m.nv)
    want = np.zeros(m.nv)
    mujoco.mj_mulM(m, d, want, v)
    if layout == "dense":
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
    else:
        M = d.M.copy()
    got = hand_mjx.mul_m(m, SimpleNamespace(_impl=SimpleNamespace(M=jnp.asarray(M))), jnp.asarray(v))
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-6 * np.abs(want).max())  # float32


@pytest.mark.slow  # compiles MJX
def test_the_mjx_jacobian_is_mj_jac(pickplace):
    from mujoco import mjx

    from mujoco.mjx._src import smooth

    m, ids, mm = pickplace.mj_model, pickplace.ids, pickplace.mjx_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)

    @jax.jit
    def jacobian(dx):  # only the kinematics the Jacobian reads (xpos, subtree_com, cdof), then the Jacobian
        return hand_mjx.palm_jacobian_mjx(mm, smooth.com_pos(mm, smooth.kinematics(mm, dx)), ids)

    for _ in range(3):
        d.qpos[ids.arm_qadr] = rng.uniform(ids.arm_range[:, 0], ids.arm_range[:, 1])
        mujoco.mj_forward(m, d)
        jp, jr = hand.palm_jacobian_native(m, d, ids)
        jpx, jrx = jacobian(mjx.put_data(m, d))
        np.testing.assert_allclose(np.asarray(jpx), jp, atol=1e-5)
        np.testing.assert_allclose(np.asarray(jrx), jr, atol=1e-5)


@pytest.mark.slow  # compiles MJX
@pytest.mark.parametrize("scene", ["pickplace", "grasp"])
def test_the_mjx_and_c_mujoco_arm_steps_agree(scene, request):
    """Same state, same command, 40 physics steps (0.2 s) in free space: the WAM's joints
    agree to 2 mrad (MJX float32 against C MuJoCo float64)."""
    task = request.getfixturevalue(scene)
    m, ids, arm = task.mj_model, task.ids, task.arm
    if scene == "pickplace":
        pos, quat, fingers, obj = task.x_rest[:3], pp_scene.HAND_QUAT, task.x_rest[3:], task.tube_start
    else:
        x0 = task.scene.x0
        pos, quat, fingers, obj = x0[:3], x0[3:7], x0[7:], task.scene.bottle_rest
    cmd = hand.native_command(pos + np.array([0.05, 0.05, -0.05]), quat, np.array([0.1, 0.1, -0.1]), fingers)
    n, substeps = 10, 4
    d = mujoco.MjData(m)
    hand.reset_native(m, d, ids, pos, quat, fingers, obj)
    native = []
    for _ in range(n):
        hand.step_native(m, d, ids, arm, cmd, substeps)
        native.append(d.qpos[ids.arm_qadr].copy())
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    jcmd = hand.Command(*(f32(a) for a in cmd))

    @jax.jit
    def run(d):
        def body(d, _):
            d = hand_mjx.step_mjx(task.mjx_model, d, ids, arm, jcmd, substeps)
            return d, d.qpos[ids.arm_qadr]
        return jax.lax.scan(body, d, None, length=n)[1]

    d0 = hand_mjx.reset_mjx(task.mjx_model, task._data0, ids, f32(pos), f32(quat), f32(fingers), f32(obj))
    mjx_q = np.asarray(run(d0))
    moved = np.max(np.abs(np.asarray(native) - ids.arm_home))
    assert moved > 0.01  # the arm did move
    np.testing.assert_allclose(mjx_q, np.asarray(native), atol=2e-3)


@pytest.mark.slow  # compiles the MJX rollout
def test_the_engines_agree_on_pickplace_costs_with_the_arm():
    """As ``tests/test_pickplace_native.py`` for the free hand: the demonstration and random
    policies in both engines; a trial disagrees when its total cost differs by more than 25 %
    or the tube is placed in one engine only; at most 30 % of the trials may. (The test
    mode's 1 s primitives run the demonstration 2.5 times faster than the full-size 2.5 s,
    with 6 times its accelerations: within its torque limits the arm does not place the tube
    in either engine there, and dropping is where the engines part most. At full size it
    does, ``tests/test_arm_control.py``.)"""
    exp = config_lib.build(config_lib.load(PP_CONFIG, ["env.arm=wam"]))
    task = exp.task
    assert task.ids.arm == "wam"
    policies = perturbed_policies(exp, 7)
    per_trial = lambda f: jax.tree.map(np.asarray, jax.jit(jax.vmap(f, in_axes=(0, None)))(  # noqa: E731
        policies, task.contexts[0]))
    mjx_r, nat = per_trial(task.rollout), per_trial(task.native_rollout)
    task.native.close()
    cm, cn = mjx_r.metrics["cost_total"], nat.metrics["cost_total"]
    pm, pn = task.scene.placed(np, mjx_r.metrics), task.scene.placed(np, nat.metrics)
    print(f"total cost mjx {np.round(cm, 3)}, native {np.round(cn, 3)}; placed mjx {pm}, native {pn}; "
          f"blowup mjx {mjx_r.metrics['blowup']}, native {nat.metrics['blowup']}")
    assert np.all(np.isfinite(cm)) and np.all(np.isfinite(cn))
    assert cn[0] == pytest.approx(cm[0], rel=0.25)  # the demonstration
    np.testing.assert_array_equal(mjx_r.metrics["F1"], nat.metrics["F1"])
    disagree = (np.abs(cm - cn) > 0.25 * np.maximum(cm, cn)) | (pm != pn)
    assert disagree.mean() <= 0.3, (cm, cn, pm, pn)


def test_a_bad_arm_is_a_config_error_naming_the_field():
    with pytest.raises(strict.ConfigError, match=r"env\.arm.*bogus"):
        config_lib.build(config_lib.load(PP_CONFIG, ["env.arm=bogus"]))
    with pytest.raises(strict.ConfigError, match=r"env\.arm.*bogus"):
        GraspConfig(arm="bogus")
    assert PickPlaceConfig().arm == "free" and GraspConfig().arm == "free"


@pytest.mark.slow  # compiles the full-size MJX rollout (~3 min on a 2-core CPU)
def test_the_demonstration_places_the_tube_in_mjx_at_full_size():
    """The gate of ``tests/test_arm_control.py`` in MJX, moving up (the harder direction):
    the tube placed, and the total cost within 5 % of C MuJoCo's (measured: 0.254 and
    0.259; moving down 0.315 and 0.323)."""
    task = PickPlaceTask(PickPlaceConfig(arm="wam", direction="up"))
    r = jax.tree.map(np.asarray, jax.jit(task.rollout)(task.initial_policy(), task.contexts[0]))
    assert task.scene.placed(np, r.metrics) == 1.0, r.metrics
    native = task.native_replay(task.initial_policy())
    assert float(r.metrics["cost_total"]) == pytest.approx(native["cost_total"], rel=0.05)
