"""Exploration that sets itself: the DMP's own noise scale, cumulative step-size adaptation
(``covariance='csa'``) and trials at several exploration levels (``covariance='levels'``),
against loop transcriptions of their formulas; the suite's tasks; the config hook."""

import math
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import config as config_lib, dmp, exploration, learner, tasks
from pi2jax.exploration import Noise
from pi2jax.tasks import toy, via

pytestmark = [pytest.mark.medium, pytest.mark.usefixtures("x64")]


# ----------------------------------------------------------------------------- CSA


def _csa_reference(path, step, explored, mu_eff):
    """Hansen (2016), "The CMA Evolution Strategy: A Tutorial", Eq. 43-44 and Table 1, a loop
    over the parameters, with the identity as C^(-1/2) (the step is already whitened)."""
    n = max(int(sum(bool(e) for e in explored)), 1)
    c = (mu_eff + 2.0) / (n + mu_eff + 5.0)
    d = 1.0 + 2.0 * max(0.0, math.sqrt((mu_eff - 1.0) / (n + 1.0)) - 1.0) + c
    chi = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
    new, sq = [], 0.0
    for p, y, e in zip(path, step, explored):
        y = y if e else 0.0
        v = (1.0 - c) * p + math.sqrt(c * (2.0 - c) * mu_eff) * y
        new.append(v)
        sq += v * v
    return np.array(new), math.exp((c / d) * (math.sqrt(sq) / chi - 1.0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_csa_factor_matches_the_tutorial(seed):
    rng = np.random.default_rng(seed)
    n = 13
    path, step = rng.normal(size=n), rng.normal(size=n) * 0.7
    explored = rng.uniform(size=n) > 0.2
    mu_eff = float(rng.uniform(1.0, 6.0))
    want_path, want_factor = _csa_reference(path, step, explored, mu_eff)
    got_path, got_factor = jax.jit(exploration.csa_factor)(jnp.asarray(path), jnp.asarray(step),
                                                          jnp.asarray(explored), jnp.asarray(mu_eff))
    np.testing.assert_allclose(got_path, want_path, rtol=1e-12, atol=1e-14)
    assert float(got_factor) == pytest.approx(want_factor, rel=1e-12)


@pytest.mark.parametrize("probs_kind", ["per step", "per trial", "uniform"])
def test_pi2_csa_step_has_csa_length_when_costs_carry_no_information(probs_kind):
    """PI²'s shape step in CSA's units (``Weighting.csa_units``) is N(0, I / mu_eff) when
    the probabilities do not depend on the noise: E |sqrt(mu_eff) y|^2 = n, as CSA assumes.
    (Over the standard deviations alone, as PI^BB's step is taken, it comes out near
    11 of 20 here: the projection and the average over time shorten it.)"""
    from types import SimpleNamespace

    from pi2jax import pi2 as eq
    from pi2jax.learners import path_integral

    dcfg = dmp.DmpConfig(n_dims=2, n_basis=10, duration=1.0, dt=0.01)
    w = dmp.kernels(dcfg, dmp.phase(dcfg))
    T, B, K, D = w.shape[0], 10, 10, 2
    u = eq.projection_vectors(w, jnp.eye(B))
    rng = np.random.default_rng(4)
    if probs_kind == "uniform":
        probs = jnp.full((1, K, T), 1.0 / K)
    elif probs_kind == "per trial":
        probs = jnp.broadcast_to(jax.nn.softmax(jnp.asarray(rng.normal(size=(1, K, 1))) * 3, axis=1), (1, K, T))
    else:
        probs = jax.nn.softmax(jnp.asarray(rng.normal(size=(1, K, T))) * 3, axis=1)
    std = jnp.asarray(rng.uniform(0.5, 2.0, size=(1, D, B)))
    mu_eff = 1.0 / jnp.sum(jnp.mean(probs, axis=(0, 2)) ** 2)
    ctg = SimpleNamespace(u=u, kernel_w=w)

    def length2(key):
        eps = jax.random.normal(key, (K, 1, D, B)) * std[None]
        coeff = jax.vmap(lambda e: eq.noise_coefficients(w, e), in_axes=1)(eps)  # [P, K, T, D]
        delta = jax.vmap(eq.shape_update, in_axes=(0, None, 0, None))(probs, u, coeff, w)
        y = path_integral.PER_STEP.csa_units(probs, ctg, std, delta, mu_eff)
        return mu_eff * jnp.sum(y**2)

    got = jax.jit(jax.vmap(length2))(jax.random.split(jax.random.key(0), 3000))
    assert float(jnp.mean(got)) == pytest.approx(D * B, rel=0.03)
    assert path_integral.EPISODE.csa_units is None  # PI^BB's step: over the standard deviations, exact


def test_csa_grows_on_consistent_steps_and_shrinks_on_none():
    n, mu = 20, jnp.asarray(3.0)
    explored = jnp.ones(n, bool)
    path = jnp.zeros(n)
    for _ in range(10):  # the same direction every update: steps too short
        path, f = exploration.csa_factor(path, jnp.ones(n) / jnp.sqrt(n) * 2.0, explored, mu)
    assert float(f) > 1.0
    _, f = exploration.csa_factor(jnp.zeros(n), jnp.zeros(n), explored, mu)  # no move at all
    assert float(f) < 1.0


# ----------------------------------------------------------------------------- levels and scale


@pytest.mark.parametrize("k", [2, 3, 10, 11])
def test_level_multipliers_are_unbiased_and_cycle(k):
    m = exploration.level_multipliers(k)
    assert m.shape == (k,) and np.mean(m**2) == pytest.approx(1.0)
    levels = np.array([exploration.LEVELS[i % 3] for i in range(k)])
    np.testing.assert_allclose(m / m[0], levels / levels[0])


@pytest.mark.parametrize("n_basis", [3, 6])
def test_dmp_gain_is_the_largest_position_response(n_basis):
    cfg = dmp.DmpConfig(n_dims=1, n_basis=n_basis, duration=0.6, dt=0.02, scaling="none")

    def path(theta):  # one dimension, start 0 and goal 0: linear in theta
        return dmp.integrate(cfg, jnp.zeros(1), jnp.zeros(1), theta[None]).x[:, 0]

    jac = np.asarray(jax.jacfwd(path)(jnp.zeros(n_basis)))  # [T, B]
    want = max(math.sqrt(sum(v * v for v in row)) for row in jac)
    assert exploration.dmp_gain(cfg) == pytest.approx(want, rel=1e-9)
    # amplitude scaling does not change the unit-amplitude gain
    assert exploration.dmp_gain(cfg.__class__(n_dims=2, n_basis=n_basis, duration=0.6, dt=0.02)) == pytest.approx(
        want, rel=1e-9)


def _dmp_noise_reference(dmp_cfg, x0, goals, reach):
    """Loop over primitives and dimensions: the std at which the largest position response
    (``dmp_gain``: d x_t / d theta for a unit amplitude) times the std, times Eq. 2's factor
    where there is one, is ``reach`` times the dimension's own motion (amplitude scaling; a
    dimension that does not move has no factor and takes the same std) or ``reach`` times
    the primitive's extent (no scaling)."""
    gain = exploration.dmp_gain(dmp_cfg)
    out = np.zeros_like(goals, dtype=float)
    start = np.asarray(x0, float)
    for p in range(goals.shape[0]):
        extent = math.sqrt(sum((goals[p, d] - start[d]) ** 2 for d in range(goals.shape[1]))) or 1.0
        for d in range(goals.shape[1]):
            a = goals[p, d] - start[d]
            if dmp_cfg.scaling == "amplitude":
                out[p, d] = reach * abs(a) / (gain * abs(a)) if abs(a) > 0 else reach / gain
            else:
                out[p, d] = reach * extent / gain
        start = goals[p]
    return out


@pytest.mark.parametrize("scaling", ["amplitude", "none"])
def test_dmp_noise_per_primitive_and_scaling(scaling):
    cfg = dmp.DmpConfig(n_dims=3, n_basis=4, duration=0.5, dt=0.02, scaling=scaling)
    # primitive 0 moves by 3 along x only; primitive 1 by (0, 0.4, 0.3): two units apart
    x0, goals = np.array([0.0, 1.0, 2.0]), np.array([[3.0, 1.0, 2.0], [3.0, 1.4, 2.3]])
    got = exploration.dmp_noise(cfg, x0, goals, reach=0.2)
    np.testing.assert_allclose(got, _dmp_noise_reference(cfg, x0, goals, 0.2), rtol=1e-12)
    g = exploration.dmp_gain(cfg)
    want = np.full((2, 3), 0.2 / g) if scaling == "amplitude" else np.array([[0.6] * 3, [0.1] * 3]) / g
    np.testing.assert_allclose(got, want, rtol=1e-12)


# ----------------------------------------------------------------------------- the learner modes


def _quadratic(theta_opt):
    """Costs of K trials: |theta - theta_opt|^2 at the first step."""

    def cost_fn(pol):
        k, p = pol.theta.shape[:2]
        imm = jnp.zeros((k, p, 8)).at[:, :, 0].set(jnp.sum((pol.theta - theta_opt) ** 2, axis=(2, 3)))
        return learner.Costs(imm, jnp.zeros((k, p)))

    return cost_fn


def _run(fields, theta0, theta_opt, n_updates=30, sigma=1.0):
    dcfg = dmp.DmpConfig(n_dims=2, n_basis=5, duration=8 * 0.05, dt=0.05)
    cfg = learner.LearnerConfig(dmp=dcfg, n_trials=10, strategy="shape", **fields)
    pol = learner.Policy(theta=jnp.full((1, 2, 5), theta0), goal=jnp.ones((1, 2)))
    cost_fn = _quadratic(theta_opt)

    @jax.jit
    def go(key):
        state = learner.init(key, pol, Noise(sigma, 0.0), cfg)
        return jax.lax.scan(lambda s, _: (learner.step(s, cost_fn, cfg), s.noise.shape[0, 0]), state, None, n_updates)

    return go(jax.random.key(0))


def test_csa_mode_grows_far_from_the_optimum_and_shrinks_at_it():
    fields = dict(weighting="pibb", covariance="csa", covariance_rate=0.3)
    state, stds = _run(fields, 0.0, 100.0)  # a long slope: the exploration must grow
    assert float(stds[-1]) > 3.0
    state, stds = _run(fields, 0.0, 0.0)  # at the optimum: it must shrink
    assert float(stds[-1]) < 0.3
    assert state.covar.path_shape.shape == (1, 2, 5) and state.covar.path_goal.shape == (1, 2)


def test_csa_state_is_none_in_the_other_modes():
    for mode in ("diagonal", "full", "levels"):
        state, _ = _run(dict(weighting="pibb", covariance=mode), 0.0, 1.0, n_updates=2)
        assert state.covar.path_shape is None and state.covar.path_goal is None
    state, _ = _run({}, 0.0, 1.0, n_updates=2)
    assert state.covar is None  # the paper's state, unchanged


def test_levels_mode_draws_at_its_multipliers():
    dcfg = dmp.DmpConfig(n_dims=2, n_basis=5, duration=8 * 0.05, dt=0.05)
    pol = learner.Policy(theta=jnp.zeros((1, 2, 5)), goal=jnp.ones((1, 2)))
    out = {}
    for mode in ("diagonal", "levels"):
        cfg = learner.LearnerConfig(dmp=dcfg, n_trials=7, strategy="greedy", covariance=mode)
        state = learner.init(jax.random.key(3), pol, Noise(2.0, 0.1), cfg)
        out[mode] = learner.ask(state, cfg)[0].eps
    m = exploration.level_multipliers(7)
    np.testing.assert_allclose(out["levels"].theta, out["diagonal"].theta * m[:, None, None, None], rtol=1e-12)
    np.testing.assert_allclose(out["levels"].goal, out["diagonal"].goal * m[:, None, None], rtol=1e-12)


@pytest.mark.slow  # a loop of eager CSA updates beside the jitted and batched ones
@pytest.mark.parametrize("weighting", ["pibb", "pi2"])
@pytest.mark.parametrize("strategy", ["shape", "sequence"])
def test_csa_mode_jit_and_vmap_match_a_loop(strategy, weighting):
    task = toy.make("two_primitives", dict(n_basis=4, dt=0.05))
    cfg = learner.LearnerConfig(dmp=task.dmp, n_primitives=2, n_trials=6, strategy=strategy, weighting=weighting,
                                covariance="csa", covariance_rate=0.3)
    noise = Noise(5.0, 0.05)

    def cost_fn(pol):
        r = jax.vmap(lambda p: task.rollout(p, task.contexts[0]))(pol)
        return learner.Costs(r.immediate, r.terminal)

    def session(key):
        state = learner.init(key, task.initial_policy(), noise, cfg)
        for _ in range(3):
            state = learner.step(state, cost_fn, cfg)
        return state

    keys = jax.random.split(jax.random.key(1), 3)
    batched = jax.jit(jax.vmap(session))(keys)
    for i in range(3):
        one = session(keys[i])
        for a, b in zip(jax.tree.leaves(jax.tree.map(lambda x: x[i], batched)), jax.tree.leaves(one)):
            if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating):
                np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10)


def test_csa_mode_refuses_importance_mixing():
    with pytest.raises(ValueError, match="importance"):
        learner.LearnerConfig(dmp=dmp.DmpConfig(n_dims=1), covariance="csa", reuse="importance")


# ----------------------------------------------------------------------------- tasks


def _via3d_reference(task, policy):
    """Costs of via3d from its trajectory, a loop over the time steps."""
    c = task.config
    x = np.asarray(task.trajectory(policy).x)[0]
    xdd = np.asarray(task.trajectory(policy).xdd)[0]
    imm = np.zeros(x.shape[0])
    for t in range(x.shape[0]):
        imm[t] = c.acc_weight * sum(v * v for v in xdd[t])
    for v, tv in zip(c.vias, c.via_times):
        i = int(round(tv / c.dt))
        imm[i] += c.via_weight * sum((a - b) ** 2 for a, b in zip(x[i], v))
    return imm


def test_via3d_costs_match_a_loop():
    task = via.via3d({})
    rng = np.random.default_rng(0)
    pol = task.initial_policy()
    pol = pol._replace(theta=pol.theta + rng.normal(size=pol.theta.shape) * 30)
    r = task.rollout(pol, task.contexts[0])
    np.testing.assert_allclose(np.asarray(r.immediate)[0], _via3d_reference(task, pol), rtol=1e-9, atol=1e-12)
    assert task.dmp.n_dims == 3 and r.terminal.shape == (1,)
    tasks.check(task, "via3d")


@pytest.mark.parametrize("bad, match", [(dict(goal=(1.0, 1.0)), "goal"), (dict(via_times=(0.3,)), "via_times"),
                                        (dict(vias=((0.1, 0.2), (0.3, 0.4, 0.5))), "vias"),
                                        (dict(via_times=(0.3, 1.0)), "via_times")])
def test_via3d_config_errors_name_the_field(bad, match):
    with pytest.raises(ValueError, match=match):
        via.via3d(bad)


def test_suite_presets():
    moved = toy.viapoint_moved({})
    assert moved.config.via == (0.3, 0.2) and moved.config.via_time == 0.7
    disc = toy.reach_disc({})
    assert disc.config.goals == ((1.0, 1.0),) and disc.config.obstacle == (0.55, 0.45)
    r = disc.rollout(disc.initial_policy(), disc.contexts[0])  # the straight line crosses the disc
    assert float(r.metrics["obstacle"]) > 0 and float(r.metrics["success"]) == 0.0


def test_pyproject_names_the_new_tasks(repo_root):
    import importlib
    import tomllib

    eps = tomllib.loads((repo_root / "pyproject.toml").read_text())["project"]["entry-points"]["pi2jax.tasks"]
    for name in ("viapoint_moved", "reach_disc", "via3d"):
        module, attr = eps[name].split(":")
        task = getattr(importlib.import_module(module), attr)({})
        assert task.name == name


# ----------------------------------------------------------------------------- config


def test_config_shape_scale_dmp(configs_dir):
    base = config_lib.build(config_lib.load(configs_dir / "viapoint.yaml"))
    exp = config_lib.build(config_lib.load(configs_dir / "viapoint.yaml",
                                           ["exploration.shape_scale=dmp", "exploration.shape_noise=[2.0]"]))
    own = exploration.dmp_noise(base.task.dmp, base.task.x0, base.policy.goal)
    np.testing.assert_allclose(exp.noise.shape, 2.0 * own)
    assert config_lib.load(configs_dir / "viapoint.yaml").exploration.shape_scale == "absolute"
    with pytest.raises(config_lib.ConfigError, match="shape_scale"):
        config_lib.load(configs_dir / "viapoint.yaml", ["exploration.shape_scale=auto"])


def test_config_shape_scale_dmp_on_a_task_without_a_trajectory(configs_dir):
    """The pick-and-place has no kinematic trajectory to take a start from: without amplitude
    scaling (its config's) the DMP scale needs the start and the error names the field;
    under amplitude scaling it needs none: 0.1 / dmp_gain in every explored dimension."""
    sets = ["exploration.shape_scale=dmp", "exploration.shape_noise=[1.0,0.0]"]  # position explored, not the quaternion
    with pytest.raises(config_lib.ConfigError, match="shape_scale.*without amplitude scaling.*'pickplace'"):
        config_lib.build(config_lib.load(configs_dir / "test_pickplace.yaml", sets))
    exp = config_lib.build(config_lib.load(configs_dir / "test_pickplace.yaml", sets + ["env.dmp_scaling=amplitude"]))
    want = np.zeros(exp.noise.shape.shape)
    want[:, :3] = 0.1 / exploration.dmp_gain(exp.task.dmp)
    np.testing.assert_allclose(exp.noise.shape, want, rtol=1e-12)


def test_yaml_takes_the_new_modes(configs_dir):
    for mode in ("csa", "levels"):
        exp = config_lib.build(config_lib.load(configs_dir / "viapoint.yaml", [f"learner.covariance={mode}"]))
        assert exp.learner.covariance == mode


# ----------------------------------------------------------------------------- the benchmark


@pytest.mark.slow
def test_suite_benchmark_runs_and_ranks(repo_root, tmp_path, capsys, monkeypatch):
    """bench/peers.py --suite at a tiny size: every sigma of the grid and the untuned run in one
    program per method, sigma_0 chosen per budget on the tuning seeds, ratios to the best peer."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("bench_peers", repo_root / "bench" / "peers.py")
    peers = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench_peers", peers)  # dataclasses look their module up
    spec.loader.exec_module(peers)
    methods = ["pi2", "pibb-csa"] + (["evosax:CMA_ES"] if importlib.util.find_spec("evosax") else [])
    out = tmp_path / "suite.json"
    peers.main(["--suite", "via3d", "--seeds", "2", "--tune-seeds", "2", "--updates", "3", "--at", "1,3",
                "--sigmas", "5,80", "--methods", ",".join(methods), "--out", str(out), "env.n_basis=4"])
    assert "### via3d" in capsys.readouterr().out
    rec = json.loads(out.read_text())["tasks"]["via3d"]["methods"]
    csa = rec["PI^BB-CSA (untuned: DMP scale)"]
    task = via.via3d({"n_basis": 4})
    own = exploration.dmp_noise(task.dmp, task.x0, task.initial_policy().goal)
    assert csa["untuned"]["sigma_0"] == pytest.approx(float(np.max(own)), rel=1e-6)
    for label, r in rec.items():
        for u in ("1", "3"):
            tuning = r["tuning"][u]
            assert r["tuned"][u]["sigma_0"] == float(min(tuning, key=tuning.get))
            ratio = r["tuned"][u]["to_best_peer" if label.startswith("evosax") else "to_best_pi2jax"]
            assert ratio >= 1.0 - 1e-9


def test_single_sigma_is_the_worst_task_of_one_setting(repo_root, monkeypatch):
    """peers.single_sigma on a record written by hand: each variant's sigma_0 over the per-task
    best of every variant on the tuning seeds, worst over the tasks; the peers are left out."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_peers", repo_root / "bench" / "peers.py")
    peers = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench_peers", peers)
    spec.loader.exec_module(peers)
    tuning = {  # task -> label -> sigma -> cost after 10 updates
        "a": {"A": {"5": 1.0, "20": 2.0}, "B": {"5": 4.0, "20": 1.5}, "pycma CMA-ES": {"5": 0.1, "20": 0.1}},
        "b": {"A": {"5": 9.0, "20": 3.0}, "B": {"5": 6.0, "20": 6.0}, "pycma CMA-ES": {"5": 0.1, "20": 0.1}},
    }
    record = {"protocol": {"at": [10]}, "tasks": {
        t: {"methods": {lab: {"tuning": {"10": c}} for lab, c in m.items()}} for t, m in tuning.items()}}
    assert peers.pi2jax_labels(record) == ["A", "B"]
    res = peers.single_sigma(record)["10"]
    want = {("A", 5.0): (3.0, "b"), ("A", 20.0): (2.0, "a"), ("B", 5.0): (4.0, "a"), ("B", 20.0): (2.0, "b")}
    assert len(res["rows"]) == len(want)
    for lab, sig, ratio, task in res["rows"]:
        assert (ratio, task) == (pytest.approx(want[(lab, sig)][0]), want[(lab, sig)][1])
    assert res["best"][2] == pytest.approx(2.0)
    assert "One σ₀ for every task" in peers.single_sigma_table(record)


def test_first_update_probe_reads_a_level_off_the_costs(repo_root, capsys):
    """bench/first_update_probe.py on one task at a few seeds: the weighted level lies in the
    spread, the best trial's level is one of the K levels, the table names the task."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_probe", repo_root / "bench" / "first_update_probe.py")
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    exp = config_lib.build(config_lib.load(str(repo_root / "configs" / "viapoint.yaml"), ["env.name=viapoint"]))
    levels = 0.25 * 64.0 ** (np.arange(6) / 5)
    r = probe.probe(exp, levels, n_seeds=5)
    assert r["weighted"].shape == (5,) and np.all((r["weighted"] >= 0.25 - 1e-6) & (r["weighted"] <= 16 + 1e-5))
    assert all(np.isclose(levels, b, rtol=1e-5).any() for b in r["best"])
    probe.main(["--tasks", "viapoint", "--seeds", "4"])
    assert "| viapoint |" in capsys.readouterr().out


def test_docs_yaml_of_the_self_setting_learner_builds(repo_root, configs_dir):
    import re

    import yaml

    text = (repo_root / "docs" / "learners.md").read_text()
    block = yaml.safe_load(re.findall(r"```yaml\n(.*?)```", text, re.S)[0])
    overrides = [f"{section}.{k}={v}" for section, fields in block.items() for k, v in fields.items()]
    exp = config_lib.build(config_lib.load(configs_dir / "viapoint.yaml", overrides))
    assert (exp.learner.weighting, exp.learner.covariance) == ("pibb", "csa")
    np.testing.assert_allclose(exp.noise.shape, exploration.dmp_noise(exp.task.dmp, exp.task.x0, exp.policy.goal))


def test_csa_mode_keeps_the_bounds():
    fields = dict(weighting="pibb", covariance="csa", covariance_rate=0.3, covariance_min=0.5, covariance_max=2.0)
    _, stds = _run(fields, 0.0, 100.0)  # grows, but not past 2 sigma_init
    assert float(np.max(stds)) <= 2.0 + 1e-9 and float(stds[-1]) > 1.9
    _, stds = _run(fields, 0.0, 0.0)  # shrinks, but not below 0.5 sigma_init
    assert float(np.min(stds)) >= 0.5 - 1e-9
