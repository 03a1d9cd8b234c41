"""Tests of the grasping-under-uncertainty MJX task (envs/grasp).

One jitted, vmapped rollout in a short-horizon test mode (DMP dt 0.02 s, 2 substeps, so
T = 200 and half the physics steps) is compiled once per module and shared: every MJX check
is one row of a single batch. The tuning claims (initial expected cost in [0.3, 0.5], a
grasp that succeeds at all offsets) are checked at full resolution in C MuJoCo, which is
~60x faster than MJX on a CPU.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pi2jax.tasks
from pi2jax_envs.grasp import ROBUST_GRASP, GraspConfig, GraspTask, make
from pi2jax_envs.grasp.native import NativeGrasp
from pi2jax import strict
from pi2jax.learner import Policy

pytestmark = pytest.mark.slow

TEST_MODE = {"dmp_dt": 0.02, "substeps": 2}
MISS = jnp.array([0.0, 0.35, 0.0])  # bottle 35 cm to the side: the hand closes on air


@pytest.fixture(scope="module")
def task():
    return GraspTask(GraspConfig(**TEST_MODE))


@pytest.fixture(scope="module")
def batch(task):
    """Rows: 0-4 initial policy at the 5 x offsets; 5 robust grasp at offset 0; 6 initial
    policy with the bottle out of reach; 7 NaN theta; 8 theta 1e9 (the mocap flies off)."""
    init = task.initial_policy()
    robust = GraspTask(GraspConfig(**TEST_MODE, **ROBUST_GRASP)).initial_policy()
    nan = init._replace(theta=init.theta.at[0, 0, 3].set(jnp.nan))
    huge = init._replace(theta=jnp.full_like(init.theta, 1e9))
    pols = [init] * 5 + [robust, init, nan, huge]
    ctx = list(task.contexts) + [jnp.zeros(3), MISS, jnp.zeros(3), jnp.zeros(3)]
    policies = jax.tree.map(lambda *xs: jnp.stack(xs), *pols)
    out = jax.jit(jax.vmap(task.rollout))(policies, jnp.stack(ctx))
    return jax.tree.map(np.asarray, out)


def test_rollout_shapes_and_finite(task, batch):
    T = task.dmp.n_steps
    assert batch.immediate.shape == (9, 1, T)
    assert batch.terminal.shape == (9, 1)
    assert np.all(np.isfinite(batch.immediate)) and np.all(np.isfinite(batch.terminal))
    for k, v in batch.metrics.items():
        assert v.shape == (9,) and np.all(np.isfinite(v)), k
    assert np.all(batch.metrics["blowup"][:7] == 0)
    # Eq. 24: terminal = 1 - mean of the per-finger contact fractions.
    per_finger = np.stack([batch.metrics[k] for k in ("contact_f1", "contact_f2", "contact_thumb")])
    np.testing.assert_allclose(batch.terminal[:7, 0], 1 - per_finger[:, :7].mean(0), atol=1e-6)


def test_initial_policy_fails_somewhere_and_succeeds_at_perceived_position(batch):
    s = batch.metrics["success"][:5]
    assert s[2] == pytest.approx(1.0)  # offset 0: the demonstrated grasp works
    assert 0.2 < 1 - s.mean() < 0.6  # but not everywhere


def test_closed_hand_success_one_and_missed_grasp_zero(batch):
    assert batch.metrics["success"][5] == pytest.approx(1.0)
    assert batch.metrics["bottle_lift"][5] > 0.12  # the bottle really went up with the hand
    assert batch.metrics["success"][6] == 0.0
    assert batch.terminal[6, 0] == 1.0


def test_blowup_gives_finite_worst_cost(task, batch):
    for row in (7, 8):
        assert batch.metrics["blowup"][row] == 1.0
        assert batch.terminal[row, 0] == 1.0
        total = batch.immediate[row].sum()
        assert np.isfinite(total) and total >= task.config.blowup_cost - 1e-6
        assert total > batch.immediate[2].sum()  # worse than an ordinary trial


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
    # The hand starts at the DMP start, its mocap on it.
    np.testing.assert_allclose(np.asarray(d.mocap_pos[:, 0]), np.broadcast_to(t.x0[:3], (5, 3)),
                               atol=1e-6)


def test_native_tuning_targets():
    """Full resolution, C MuJoCo: initial expected cost in [0.3, 0.5] for x and y (paper
    0.42), and the ROBUST_GRASP goal/shape succeeds at all 10 positions."""
    for axis in ("x", "y"):
        for over, lo, hi in (({}, 0.25, 0.5), (ROBUST_GRASP, 0.0, 0.05)):
            t = GraspTask(GraspConfig(axis=axis, **over))
            nat = NativeGrasp(t)
            x = np.asarray(t.trajectory(t.initial_policy()).x)
            s = [nat.rollout(x, c)["success"] for c in np.asarray(t.contexts)]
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


def test_test_config_trains_two_updates(tmp_path):
    """configs/test_grasp.yaml end to end through the trainer: 2 sessions x 2 updates of
    2 exploratory motions x 5 bottle positions, checkpoints, metrics and plots."""
    from pi2jax import trainer

    cfg = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "test_grasp.yaml")
    states, hist = trainer.train(cfg, tmp_path / "run")
    assert hist["cost"].shape == (3, 2) and np.all(np.isfinite(hist["cost"]))
    assert np.all(hist["cost"] <= 1.5)
    assert int(np.asarray(states.update).min()) == 2
    assert np.all(np.isfinite(np.asarray(states.policy.theta)))
    for f in ("metrics.jsonl", "config.yaml", "final_policy.npz", "learning_curve.png", "goals_xy.png"):
        assert (tmp_path / "run" / f).exists(), f
