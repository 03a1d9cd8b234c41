"""Tests of the grasping-under-uncertainty MJX task (envs/grasp).

One jitted, vmapped rollout in a test mode (DMP dt 0.02 s, so T = 200, with 4 substeps: the
default 5 ms physics step, which the hand's impact on the table needs) is compiled once per
module and shared: the MJX model is
an argument of that program, so the nominal and the 10 kg bottle run through the same
compiled function. The tuning claims (initial expected cost, a grasp that succeeds at all
offsets) are checked at full resolution in C MuJoCo, which is much faster than MJX on a CPU.
"""

import copy
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pi2jax.tasks
from pi2jax_envs.grasp import ROBUST_GRASP, GraspConfig, GraspTask, make
from pi2jax_envs.grasp.native import NativeGrasp
from pi2jax import strict

pytestmark = pytest.mark.slow

TEST_MODE = {"dmp_dt": 0.02, "substeps": 4}
MISS = jnp.array([0.0, 0.35, 0.0])  # bottle 35 cm to the side: the hand closes on air
HEAVY = {"bottle_mass": 10.0}  # 98 N: more than the arm's 40 N
BELOW_TABLE = {"grasp_pos": (-0.10, 0.0, -0.02)}  # palm goal 2 cm below the table top
N = 10  # rows per batch
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def task():
    return GraspTask(GraspConfig(**TEST_MODE))


@pytest.fixture(scope="module")
def rollout(task):
    """jit(vmap over rows) of ``task.rollout`` with the MJX model as an argument."""

    def one(mjx_model, policy, context):
        t = copy.copy(task)
        t.mjx_model = mjx_model
        return t.rollout(policy, context)

    f = jax.jit(jax.vmap(one, in_axes=(None, 0, 0)))
    return lambda model, pols, ctx: jax.tree.map(np.asarray, f(model, _stack(pols), jnp.stack(ctx)))


def _stack(pols):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *pols)


@pytest.fixture(scope="module")
def policies(task):
    init = task.initial_policy()
    return {"init": init,
            "robust": GraspTask(GraspConfig(**TEST_MODE, **ROBUST_GRASP)).initial_policy(),
            "nan": init._replace(theta=init.theta.at[0, 0, 3].set(jnp.nan)),
            "huge": init._replace(theta=jnp.full_like(init.theta, 1e9)),
            "below": GraspTask(GraspConfig(**TEST_MODE, **BELOW_TABLE)).initial_policy()}


@pytest.fixture(scope="module")
def batch(task, rollout, policies):
    """Rows 0-4: initial policy at the 5 x offsets; 5-9: the robust grasp at the 5 offsets."""
    p = policies
    return rollout(task.mjx_model, [p["init"]] * 5 + [p["robust"]] * 5, list(task.contexts) * 2)


@pytest.fixture(scope="module")
def special(task, rollout, policies):
    """Rows: 0 initial policy with the bottle out of reach; 1 NaN theta; 2 theta 1e9 (the arm
    is told to fly off); 3 palm goal 2 cm below the table top; 4-9 initial policy at 0."""
    p, z = policies, jnp.zeros(3)
    pols = [p["init"], p["nan"], p["huge"], p["below"]] + [p["init"]] * 6
    return rollout(task.mjx_model, pols, [MISS] + [z] * 9)


@pytest.fixture(scope="module")
def heavy(task, rollout, policies):
    """The robust grasp at the 5 offsets (rows 0-4, repeated in 5-9) with a 10 kg bottle."""
    heavy_task = GraspTask(GraspConfig(**TEST_MODE, **HEAVY))
    return rollout(heavy_task.mjx_model, [policies["robust"]] * N, list(task.contexts) * 2)


def test_rollout_shapes_and_finite(task, batch, special):
    T = task.dmp.n_steps
    for b in (batch, special):
        assert b.immediate.shape == (N, 1, T) and b.terminal.shape == (N, 1)
        assert np.all(np.isfinite(b.immediate)) and np.all(np.isfinite(b.terminal))
        for k, v in b.metrics.items():
            assert v.shape == (N,) and np.all(np.isfinite(v)), k
    assert np.all(batch.metrics["blowup"] == 0)
    # Eq. 24: terminal = 1 - mean of the per-finger contact fractions.
    per_finger = np.stack([batch.metrics[k] for k in ("contact_f1", "contact_f2", "contact_thumb")])
    np.testing.assert_allclose(batch.terminal[:, 0], 1 - per_finger.mean(0), atol=1e-6)


def test_initial_policy_fails_somewhere_and_succeeds_at_perceived_position(batch):
    s = batch.metrics["success"][:5]
    assert s[2] == pytest.approx(1.0)  # offset 0: the demonstrated grasp works
    assert 0.2 < 1 - s.mean() < 0.7  # but not everywhere


def test_success_means_lifted(batch):
    """A trial that succeeds lifted the bottle >= 10 cm; one that fails did not."""
    s, lift, lifted = (batch.metrics[k] for k in ("success", "bottle_lift", "lifted"))
    assert np.all(s[5:] > 0.9) and np.all(lift[5:] > 0.12) and np.all(lifted[5:] == 1)
    assert np.all((s > 0.5) == (lifted == 1))


def test_heavy_bottle_is_not_lifted_mjx(batch, heavy):
    """A 10 kg bottle scores mean success < 0.1 with a grasp that lifts the nominal one."""
    assert batch.metrics["success"][5:].mean() > 0.9
    assert heavy.metrics["success"].mean() < 0.1
    assert np.all(heavy.metrics["bottle_lift"] < 0.02) and np.all(heavy.metrics["lifted"] == 0)
    assert np.all(heavy.metrics["blowup"] == 0)


def test_missed_grasp_zero(special):
    assert special.metrics["success"][0] == 0.0 and special.terminal[0, 0] == 1.0


def test_blowup_gives_finite_worst_cost(task, batch, special):
    for row in (1, 2):
        assert special.metrics["blowup"][row] == 1.0
        assert special.terminal[row, 0] == 1.0
        total = special.immediate[row].sum()
        assert np.isfinite(total) and total >= task.config.blowup_cost - 1e-6
        assert total > batch.immediate[2].sum()  # worse than an ordinary trial


def test_hand_stays_on_the_table_mjx(special, batch):
    """With the palm's goal 2 cm below the table top, no hand geom goes more than
    5 mm below the table surface at any time of the trial."""
    assert special.metrics["lowest_hand_z"][3] > -0.005
    assert np.all(batch.metrics["lowest_hand_z"] > -0.005)


def test_hand_stays_on_the_table_native():
    t = GraspTask(GraspConfig(**BELOW_TABLE))
    r = t.native_replay(t.initial_policy(), np.zeros(3))
    assert r["lowest_hand_z"] > -0.005


def test_heavy_bottle_is_not_lifted_native():
    """Full resolution, C MuJoCo: the robust grasp lifts the nominal bottle at all 5 offsets
    and none of them a 10 kg one."""
    for over, check in (({}, lambda s: np.mean(s) > 0.9), (HEAVY, lambda s: np.mean(s) < 0.1)):
        t = GraspTask(GraspConfig(**ROBUST_GRASP, **over))
        s = [t.native_replay(t.initial_policy(), c)["success"] for c in np.asarray(t.contexts)]
        assert check(s), (over, s)


def test_native_replay_calls_back_once_per_step():
    t = GraspTask(GraspConfig(**TEST_MODE))
    seen = []
    r = t.native_replay(t.initial_policy(), np.zeros(3), on_step=lambda m, d: seen.append(d.time))
    assert len(seen) == t.dmp.n_steps + t.config.n_lift
    assert np.allclose(np.diff(seen), t.config.dmp_dt)
    assert {"success", "bottle_lift", "lifted"} <= set(r) and r["success"] == pytest.approx(1.0)


def test_mass_and_friction_change_the_model():
    import mujoco

    m = GraspTask(GraspConfig(bottle_mass=2.5, bottle_friction=0.7)).mj_model
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "bottle")
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "bottle")
    assert m.body_mass[b] == pytest.approx(2.5) and m.geom_friction[g, 0] == pytest.approx(0.7)
    with pytest.raises(ValueError, match="mass"):
        GraspTask(GraspConfig(bottle_mass=-1.0))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_offsets_place_the_bottle(axis):
    t = GraspTask(GraspConfig(axis=axis, **TEST_MODE))
    offsets = np.array(t.config.offsets)
    assert t.contexts.shape == (5, 3)
    d = jax.jit(jax.vmap(t.reset))(t.contexts)
    pos = np.asarray(jax.vmap(t.bottle_pos)(d))
    expected = np.zeros((5, 3)) + np.asarray(t.bottle_rest)
    expected[:, "xy".index(axis)] += offsets
    np.testing.assert_allclose(pos, expected, atol=1e-6)
    np.testing.assert_allclose(offsets, [-0.06, -0.04, 0.0, 0.04, 0.06])
    # The hand starts at the DMP start.
    h = t.ids.hand_qadr
    np.testing.assert_allclose(np.asarray(d.qpos[:, h:h + 3]), np.broadcast_to(t.x0[:3], (5, 3)), atol=1e-6)


def test_two_d_offsets_make_a_grid():
    grid = [[dx, dy] for dx in (-0.04, 0.0, 0.04) for dy in (-0.02, 0.03)]
    t = make({"offsets": grid, "axis": "y", **TEST_MODE})
    assert t.contexts.shape == (6, 3)
    np.testing.assert_allclose(np.asarray(t.contexts[:, :2]), grid)
    assert np.all(np.asarray(t.contexts[:, 2]) == 0)
    with pytest.raises(strict.ConfigError, match="offsets"):
        make({"offsets": [0.01, [0.0, 0.02]]})


def test_native_tuning_targets():
    """Full resolution, C MuJoCo: the initial policy fails at some offsets along x and y
    (expected cost 0.4 and 0.5; paper 0.42), and the ROBUST_GRASP goal/shape lifts the
    bottle at all 10 positions."""
    for axis in ("x", "y"):
        for over, lo, hi in (({}, 0.25, 0.6), (ROBUST_GRASP, 0.0, 0.05)):
            t = GraspTask(GraspConfig(axis=axis, **over))
            nat = NativeGrasp(t.scene)
            tr = t.trajectory(t.initial_policy())
            s = [nat.rollout(np.asarray(tr.x), c, xd=np.asarray(tr.xd))["success"] for c in np.asarray(t.contexts)]
            assert lo <= 1 - np.mean(s) <= hi, (axis, over, s)


def test_initial_policy_reproduces_demonstration(task):
    pol = task.initial_policy()
    assert pol.theta.shape == (1, 11, task.dmp.n_basis) and pol.goal.shape == (1, 11)
    traj = task.trajectory(pol)
    assert float(jnp.max(jnp.abs(traj.x - task.demonstration()))) < 0.03
    np.testing.assert_allclose(np.asarray(traj.x[-1]), np.asarray(pol.goal[0]), atol=0.03)


def test_make_is_strict_and_registered():
    t = pi2jax.tasks.make("grasp", {"axis": "y", **TEST_MODE})
    assert isinstance(t, GraspTask) and t.config.axis == "y"
    assert isinstance(make({}), GraspTask)
    with pytest.raises(strict.ConfigError, match="axsi"):
        make({"axsi": "y"})
    with pytest.raises(strict.ConfigError):
        make({"axis": "z"})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """configs/test_grasp.yaml through the trainer (2 sessions x 2 updates), shared by the
    trainer and the evaluation tests: the trainer's MJX programs compile once."""
    from pi2jax import trainer

    out = tmp_path_factory.mktemp("grasp_trained") / "run"
    states, hist = trainer.train(os.path.join(REPO, "configs", "test_grasp.yaml"), out)
    return states, hist, str(out)


def test_test_config_trains_two_updates(trained):
    """configs/test_grasp.yaml end to end through the trainer: 2 sessions x 2 updates of
    2 exploratory motions x 5 bottle positions, checkpoints, metrics and plots."""
    states, hist, out = trained
    assert hist["cost"].shape == (3, 2) and np.all(np.isfinite(hist["cost"]))
    assert np.all(hist["cost"] <= 1.5)
    assert int(np.asarray(states.update).min()) == 2
    assert np.all(np.isfinite(np.asarray(states.policy.theta)))
    for f in ("metrics.jsonl", "config.yaml", "final_policy.npz", "learning_curve.png", "goals_xy.png"):
        assert os.path.exists(os.path.join(out, f)), f


def test_evaluate_per_offset_reproduces_the_learning_curve(trained):
    """``pi2jax.evaluate`` on the grasp run, with the run's own offsets given as an override:
    written under the override's name, the run's files untouched, the learning curve's first
    and last points reproduced. (The learned policies are evaluated as a batch of S, the
    trainer's shape: the same policy in a differently shaped batch can flip a borderline
    contact, a whole context's success. Overrides that change the evaluation, and the
    refusals, are tested on the toy in ``test_evaluate.py``.)"""
    from test_evaluate import file_hashes

    from pi2jax import evaluate
    from pi2jax.trainer import load_history

    _, _, run = trained
    before = file_hashes(run)
    offsets = [-0.06, -0.04, 0.0, 0.04, 0.06]
    rep = evaluate.evaluate_run(run, ["env.offsets=[-0.06,-0.04,0.0,0.04,0.06]"])
    assert file_hashes(run) == before
    assert os.path.basename(rep["json"]) == "env.offsets=-0.06,-0.04,0.0,0.04,0.06.json"
    assert [c["context"][0] for c in rep["contexts"]] == pytest.approx(offsets)
    assert rep["quantities"][:2] == ["cost", "success"] and "bottle_lift" in rep["quantities"]
    for c in rep["contexts"]:
        for kind in ("initial", "learned"):
            e = c[kind]
            assert 0 <= e["n_success"] <= e["n_sessions"] == (1 if kind == "initial" else 2)
            s = np.asarray(e["metrics"]["success"]["values"])
            assert np.all((s >= 0) & (s <= 1)) and e["n_success"] == int(np.sum(s >= 0.9))
            # cost = 1 - success + acceleration cost + control cost (Eq. 23-24)
            m = e["metrics"]
            np.testing.assert_allclose(
                e["cost"]["values"],
                np.asarray(m["terminal"]["values"]) + m["acc_cost"]["values"] + np.asarray(m["control_cost"]["values"]),
                rtol=1e-5)
    h = load_history(run)
    np.testing.assert_allclose(rep["all_contexts"]["learned"]["cost"]["values"], h["cost"][-1], rtol=1e-5)
    np.testing.assert_allclose(rep["all_contexts"]["initial"]["cost"]["values"], h["cost"][0, :1], rtol=1e-5)
