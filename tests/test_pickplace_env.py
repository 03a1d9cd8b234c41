"""Tests of the pick-and-place task (envs/pickplace) in its CPU test mode (T = 50 per primitive).

One jitted, vmapped MJX rollout of K = 5 trials is compiled once (module fixture) and shared
by the scripted-transport, missed-grasp, native-agreement and per-strategy tests.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax_envs.pickplace.env import PickPlaceConfig, avoidance, make, tube_silhouette
from pi2jax import config as config_lib
from pi2jax import dmp, learner, pi2, strict
from pi2jax.learner import Costs

pytestmark = pytest.mark.slow

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TEST_CONFIG = os.path.join(ROOT, "configs", "test_pickplace.yaml")
K = 5


@pytest.fixture(scope="module")
def experiment():
    return config_lib.build(config_lib.load(TEST_CONFIG))


@pytest.fixture(scope="module")
def task(experiment):
    return experiment.task


@pytest.fixture(scope="module")
def rollout_k(task):
    """jit(vmap over K trials) of the MJX rollout, shared by every test below."""
    return jax.jit(jax.vmap(task.rollout, in_axes=(0, None)))


@pytest.fixture(scope="module")
def scripted(task, rollout_k):
    """Trial 0: the demonstrated (initial) policy; trial 1: g1 12 cm short of the tube (the
    grasp misses); trials 2-4: copies of trial 0."""
    pol = task.initial_policy()
    miss = pol._replace(goal=pol.goal.at[0, 1].add(-0.12))
    batch = jax.tree.map(lambda a, b: jnp.stack([a, b, a, a, a]), pol, miss)
    return jax.tree.map(np.asarray, rollout_k(batch, task.contexts[0]))


def test_reset_is_finite_and_places_the_tube(task, scripted):
    """MJX reset puts the tube on its shelf; the physics steps after it stay finite (the
    scripted rollouts, whose scan holds the physics step: no second compilation of it)."""
    d = jax.jit(task.reset)()
    assert np.all(np.isfinite(np.asarray(d.qpos))) and np.all(np.isfinite(np.asarray(d.qvel)))
    assert np.allclose(np.asarray(task.tube_pose(d)[:3]), task.tube_start, atol=2e-3)
    assert np.all(np.isfinite(scripted.immediate)) and np.all(np.isfinite(scripted.terminal))
    assert np.all(scripted.metrics["blowup"] == 0)


def test_reach_limit_and_amplitude_factor_switches():
    """env.reach_limit saturates the arm's commanded height (or not); env.dmp_scaling (or
    its older name env.amplitude_factor) is Eq. 2's (g - x0) factor of both DMPs."""
    cfg = {"duration": 1.0, "dmp_dt": 0.02, "n_basis": 10}
    assert make(cfg).dmp.scaling == "none"  # this task's default
    for switch in ({"amplitude_factor": True}, {"dmp_scaling": "amplitude"}):
        t = make({**cfg, **switch})
        assert t.dmp.scaling == t.config.dmp_scaling == "amplitude" and t.config.amplitude_factor is True
    with pytest.raises(strict.ConfigError, match="env.dmp_scaling: 'unit' is not one of"):
        make({**cfg, "dmp_scaling": "unit"})
    for on in (True, False):
        t = make({**cfg, "reach_limit": on, "amplitude_factor": on})
        assert t.dmp.scaling == ("amplitude" if on else "none")
        pol = t.initial_policy()
        high = pol._replace(goal=pol.goal.at[0, 2].set(2.5))  # DMP 1 sent 0.5 m above the reach
        state = dmp.init_state(t.dmp, jnp.asarray(t.x_rest), high.goal[0])
        for j in range(t.dmp.n_steps):
            ctl = t.control(0, j, high, state, jnp.asarray(np.r_[t.tube_start, 1, 0, 0, 0]))
            state = ctl.state
        assert float(ctl.x[2]) > 2.3
        if on:
            assert float(ctl.target[2]) <= t.config.reach_max_z + 1e-6
        else:
            assert float(ctl.target[2]) == pytest.approx(float(ctl.x[2]))


def test_a_tube_knocked_off_the_shelves_lands_on_the_floor(task):
    """The floor collides with the tube (only): a tube dropped beside the shelves lies on it
    instead of falling on (which the blow-up test took for exploding physics)."""
    import mujoco

    m = task.mj_model
    d = mujoco.MjData(m)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tube")
    adr = m.jnt_qposadr[m.body_jntadr[b]]
    d.qpos[adr:adr + 3] = [0.8, -0.6, 1.0]  # beside the cupboard, 1 m up
    d.qvel[m.jnt_dofadr[m.body_jntadr[b]]:][:3] = [1.0, 0.5, 0.0]  # knocked sideways
    for _ in range(int(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    z = d.xpos[b, 2]
    assert 0.0 < z < 0.2, z  # lying or standing on the floor (radius 4 cm, half-height 15 cm)
    assert task.scene.moved_ok(np, np.array([0.0, 0.12, 1.45]), d.xpos[b])  # not a blow-up


def test_native_replay_calls_back_once_per_step(task):
    seen = []
    r = task.native_replay(task.initial_policy(), on_step=lambda m, d: seen.append(d.time))
    assert len(seen) == 2 * task.dmp.n_steps
    assert np.allclose(np.diff(seen), task.config.dmp_dt)
    assert r["placed"] == 1.0 and r["success"] == 1.0 and r["trace"].tube.shape == (2 * task.dmp.n_steps, 7)


def test_scripted_transport_keeps_tube_in_hand(task, scripted):
    m = {k: v[0] for k, v in scripted.metrics.items()}
    assert m["blowup"] == 0
    assert m["cost_G"] == 0 and m["dropped_frac"] == 0  # G(t) = 0 throughout the transport
    assert m["terminal"] < 0.02  # placed on shelf4 (up), bottom within 2 cm of its top
    assert np.all(np.isfinite(scripted.immediate)) and scripted.immediate.shape == (K, 2, task.dmp.n_steps)
    assert np.all(scripted.terminal[:, 0] == 0)  # no terminal cost for DMP 1


def test_missed_grasp_gives_g_one(task, scripted):
    m = {k: v[1] for k, v in scripted.metrics.items()}
    assert m["dropped_frac"] == 1.0
    n_transport = task.release_index
    assert m["cost_G"] == pytest.approx(4.0 * n_transport / task.dmp.n_steps, rel=1e-5)
    assert scripted.metrics["cost_total"][1] > 5 * scripted.metrics["cost_total"][0]


def test_mjx_matches_native_on_one_trial(task, scripted):
    from pi2jax_envs.pickplace.native import NativePickPlace

    r, _ = NativePickPlace(task.scene).rollout(task.initial_policy())
    for k in ("cost_G", "dropped_frac"):
        assert float(r.metrics[k]) == float(scripted.metrics[k][0])
    # different mesh colliders (C MuJoCo vs MJX): the avoidance path differs a little
    assert float(r.metrics["cost_total"]) == pytest.approx(float(scripted.metrics["cost_total"][0]), rel=0.15)


def _sil_at(y, z_bottom):
    """Silhouette of an upright tube with axis at depth y and bottom at z_bottom."""
    return tube_silhouette(jnp.array([0.0, y, z_bottom + 0.15, 1.0, 0.0, 0.0, 0.0]))


def test_coupling_zero_far_from_shelves(task):
    cfg = task.config
    acc, dist = avoidance(_sil_at(-0.40, 1.40), task.shelves, cfg)  # 36 cm in front of the boards
    assert np.all(np.asarray(acc) == 0) and float(dist) > cfg.avoid_range
    # standing on a shelf (its top face is not avoided) and far from the others
    acc, _ = avoidance(_sil_at(0.2, 0.80), task.shelves, PickPlaceConfig())
    assert np.all(np.asarray(acc) == 0)


def test_coupling_points_away_from_a_near_shelf(task):
    cfg = task.config
    top4 = task.shelves_np[3, 3]
    # in front of shelf4's front face (tube back 5 cm before it), level with the board
    acc, dist = avoidance(_sil_at(-0.09, top4 - 0.10), task.shelves, cfg)
    acc = np.asarray(acc)
    assert float(dist) == pytest.approx(0.05, abs=1e-5)
    assert acc[1] == pytest.approx(-cfg.avoid_gain * (cfg.avoid_range - 0.05), rel=1e-5) and acc[2] == 0
    # under shelf4 (tube top 6 cm below its underside): pushed down, field divided by 3 in z
    bot4 = task.shelves_np[3, 2]
    acc, dist = avoidance(_sil_at(0.2, bot4 - 0.06 - 0.30), task.shelves, cfg)
    acc = np.asarray(acc)
    assert acc[1] == 0 and acc[2] == pytest.approx(-cfg.avoid_gain * (cfg.avoid_range - 0.06) / 3, rel=1e-4)
    # just above shelf4's front-top edge but still in front of it: pushed up and back
    acc, _ = avoidance(_sil_at(-0.05, top4 + 0.03), task.shelves, cfg)
    acc = np.asarray(acc)
    assert acc[1] < 0 and acc[2] > 0


@pytest.mark.parametrize("strategy", pi2.STRATEGIES)
def test_test_config_rolls_out_and_updates_for_each_strategy(experiment, task, rollout_k, strategy):
    exp = config_lib.build(config_lib.load(TEST_CONFIG, [f"learner.strategy={strategy}"]))
    cfg = exp.learner
    state = learner.init(jax.random.PRNGKey(0), exp.policy, exp.noise, cfg)
    samples, state = learner.ask(state, cfg)
    r = rollout_k(samples.policy, task.contexts[0])
    assert np.all(np.isfinite(np.asarray(r.immediate))) and np.all(np.isfinite(np.asarray(r.terminal)))
    new = learner.tell(state, samples, Costs(immediate=r.immediate, terminal=r.terminal), cfg)
    assert np.all(np.isfinite(np.asarray(new.policy.goal)))
    hand_moved = np.asarray(new.policy.goal[:, 3:] - exp.policy.goal[:, 3:])
    assert np.all(hand_moved == 0)  # the hand posture is not learned (noise group 2 is 0)


@pytest.mark.parametrize(
    "strategy", [s if s == "sequence" else pytest.param(s, marks=pytest.mark.very_slow) for s in pi2.STRATEGIES]
)
def test_trainer_trains_test_config(tmp_path, strategy):
    """2 updates x 2 sessions through pi2jax.trainer (and the task's plot hook). Each
    strategy compiles its own batched update (~1.5 min per strategy on 2 CPU cores), so the
    full suite trains only PI²SEQ (every strategy's update is checked on a shared rollout
    above); ``-m very_slow`` trains the test config with the other three."""
    trainer = pytest.importorskip("pi2jax.trainer")
    # run.evaluation=fused: one compiled program (update + evaluation in one batch) instead of
    # two; the separate evaluation is trained through MJX by the grasp tests
    _, hist = trainer.train(TEST_CONFIG, tmp_path / "run",
                            overrides=[f"learner.strategy={strategy}", "run.evaluation=fused"])
    assert hist["cost"].shape == (3, 2) and np.all(np.isfinite(hist["cost"]))
    assert (tmp_path / "run" / "features.png").exists() and (tmp_path / "run" / "paths.png").exists()


def test_hand_stays_on_the_source_shelf(task):
    """The hand collides with the shelves: DMP 1's goal 5 cm into shelf3's board (palm centre
    below its top) leaves every hand capsule at most 5 mm below the top (C MuJoCo replay)."""
    from pi2jax_envs import hand

    pol = task.initial_policy()
    low = pol._replace(goal=pol.goal.at[0, 2].set(task.source_top - 0.05))
    zs = []
    task.native_replay(low, on_step=lambda m, d: zs.append(
        float(hand.lowest_z(np, d.geom_xpos, d.geom_xmat, m.geom_size, task.ids))))
    assert min(zs[: task.dmp.n_steps]) > task.source_top - 0.005
