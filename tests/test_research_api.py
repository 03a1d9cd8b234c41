"""The learner from a researcher's own JAX code: the config as a jit argument, vmap sweeps
over its hyperparameters, comparable schedules, update metrics, noise broadcasting, plain
orbax checkpoints, what the reuse modes keep, and the docs' snippet executed as written."""

import dataclasses
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
import pytest

import pi2jax
from pi2jax import config as C
from pi2jax import dmp, exploration, learner
from pi2jax.exploration import Noise, Schedule
from pi2jax.strict import ConfigError

pytestmark = [pytest.mark.medium, pytest.mark.usefixtures("x64"), pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")]

REPO = Path(__file__).resolve().parent.parent
P, D, B, K = 2, 2, 4, 6
DMP = dmp.DmpConfig(n_dims=D, n_basis=B, dt=0.1)  # T = 10
T = DMP.n_steps


def _cfg(**kw):
    return learner.LearnerConfig(**{"dmp": DMP, "n_primitives": P, "n_trials": K, "control_cost": 1e-3, **kw})


def _policy():
    rng = np.random.default_rng(0)
    return learner.Policy(theta=jnp.asarray(rng.normal(size=(P, D, B))), goal=jnp.asarray(rng.normal(size=(P, D))))


NOISE = Noise(shape=jnp.full((P, D), 2.0), goal=jnp.full((P, D), 0.3))


def _cost_fn(policies):
    """Costs of K parameter sets: quadratic in theta and goal, spread over the time steps."""
    k = policies.goal.shape[0]
    per_p = jnp.sum((policies.theta - 1.0) ** 2, axis=(2, 3)) + jnp.sum((policies.goal + 0.5) ** 2, axis=2)  # [K, P]
    ramp = jnp.linspace(0.0, 2.0, T) / T
    return learner.Costs(immediate=per_p[:, :, None] * ramp, terminal=0.1 * per_p + jnp.zeros((k, P)))


def _leaves_close(a, b, rtol=1e-12, atol=1e-12):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def _one_update(cfg, seed=0):
    state = learner.init(jax.random.key(seed), _policy(), NOISE, cfg)
    samples, state = learner.ask(state, cfg)
    return state, samples, _cost_fn(samples.policy)


# --- 1. the config as a plain jit argument ---------------------------------------------


@pytest.mark.parametrize("fields", [{}, *(pytest.param(f, marks=pytest.mark.slow)
                                          for f in ({"reuse": "best", "n_reuse": 2}, {"covariance": "diagonal", "weighting": "pibb"}))])
def test_jit_takes_the_config_as_a_plain_argument(fields):
    cfg = _cfg(**fields)
    key = jax.random.key(3)
    state = jax.jit(pi2jax.init)(key, _policy(), NOISE, cfg)
    _leaves_close(state, pi2jax.init(key, _policy(), NOISE, cfg))
    samples, asked = jax.jit(pi2jax.ask)(state, cfg)
    want_samples, want_asked = pi2jax.ask(state, cfg)
    _leaves_close((samples, asked), (want_samples, want_asked))
    costs = _cost_fn(samples.policy)
    _leaves_close(jax.jit(pi2jax.tell)(asked, samples, costs, cfg), pi2jax.tell(asked, samples, costs, cfg))
    stepped = jax.jit(lambda s, c: pi2jax.step(s, _cost_fn, c))(state, cfg)
    _leaves_close(stepped, pi2jax.step(state, _cost_fn, cfg))
    ctx = learner.Costs(jnp.stack([costs.immediate] * 3, 1), jnp.stack([costs.terminal] * 3, 1))
    _leaves_close(jax.jit(pi2jax.expected_costs)(ctx), costs)


def test_config_leaves_and_static_structure():
    cfg = _cfg(temperature=0.5, decay=0.8)
    leaves = jax.tree.leaves(cfg)
    assert leaves == [10.0, 0.5, 1e-3, 0.01, 1.0, 0.0, 0.8]  # TRACEABLE, then a numeric decay
    back = jax.tree.unflatten(jax.tree.structure(cfg), leaves)
    assert back == cfg and hash(back) == hash(cfg)
    sched = _cfg(decay=Schedule.cosine(steps=5, end=0.1))
    assert len(jax.tree.leaves(sched)) == 5  # a schedule is static structure (and temperature None)
    assert jax.tree.structure(sched) == jax.tree.structure(_cfg(decay=Schedule.cosine(steps=5, end=0.1)))
    # a config is still a valid static argument (the previous way of jitting tell)
    state, samples, costs = _one_update(cfg)
    static = jax.jit(learner.tell, static_argnums=3)(state, samples, costs, cfg)
    _leaves_close(static, learner.tell(state, samples, costs, cfg))


# --- 2. traceable hyperparameters: a sweep is one program -------------------------------


def _learn(cfg, n=3):
    state = learner.init(jax.random.key(1), _policy(), NOISE, cfg)
    return jax.lax.scan(lambda s, _: (learner.step(s, _cost_fn, cfg), None), state, None, n)[0]


def test_vmap_over_eliteness_is_one_program_and_matches_separate_runs():
    cfg = _cfg()
    traces = []

    def sweep(h):
        traces.append(h)
        return _learn(dataclasses.replace(cfg, eliteness=h))

    run = jax.jit(jax.vmap(sweep))
    out = run(jnp.array([2.0, 10.0]))
    out_again = run(jnp.array([3.0, 7.0]))
    assert len(traces) == 1  # traced (and compiled) once for both sweeps
    for i, h in enumerate((2.0, 10.0)):
        _leaves_close(jax.tree.map(lambda x: x[i], out), _learn(_cfg(eliteness=h)), rtol=1e-10, atol=1e-10)
    assert not np.allclose(out.policy.theta[0], out.policy.theta[1])  # h matters
    _leaves_close(jax.tree.map(lambda x: x[1], out_again), _learn(_cfg(eliteness=7.0)), rtol=1e-10, atol=1e-10)


def _counted_tell():
    """A jitted ``tell`` and the list that grows by one each time it is traced."""
    traces = []

    def counted(state, samples, costs, cfg):
        traces.append(1)
        return learner.tell(state, samples, costs, cfg)

    return jax.jit(counted), traces


def test_configs_differing_in_a_leaf_share_one_compiled_tell():
    tell, traces = _counted_tell()
    state, samples, costs = _one_update(_cfg())
    for kw in ({"eliteness": 2.0}, {"eliteness": 10.0}, {"control_cost": 0.0}, {"control_cost": 0.5}, {"decay": 0.7}):
        cfg = _cfg(**kw)
        _leaves_close(tell(state, samples, costs, cfg), learner.tell(state, samples, costs, cfg), rtol=1e-11, atol=1e-12)
    assert len(traces) == 1


def test_vmap_over_temperature_and_control_cost():
    cfg = _cfg(temperature=1.0)
    state, samples, costs = _one_update(cfg)
    lam, r = jnp.array([0.1, 5.0]), jnp.array([0.0, 0.3])
    out = jax.jit(jax.vmap(lambda a, b: learner.tell(state, samples, costs, dataclasses.replace(cfg, temperature=a, control_cost=b))))(lam, r)
    for i in range(2):
        want = learner.tell(state, samples, costs, _cfg(temperature=float(lam[i]), control_cost=float(r[i])))
        _leaves_close(jax.tree.map(lambda x: x[i], out), want, rtol=1e-10, atol=1e-12)


def test_concrete_values_are_still_checked_traced_ones_are_not():
    for kw, field in [
        (dict(eliteness=0.0), "eliteness"),
        (dict(eliteness=jnp.array([2.0, -1.0])), "eliteness"),
        (dict(temperature=-1.0), "temperature"),
        (dict(control_cost=-0.1), "control_cost"),
        (dict(decay=1.5), "decay"),
        (dict(decay=True), "decay"),
        (dict(decay_of="var"), "decay_of"),
        (dict(min_refresh=0.0), "min_refresh"),
        (dict(covariance_rate=2.0), "covariance_rate"),
        (dict(eliteness="high"), "eliteness"),
    ]:
        with pytest.raises(ValueError, match=field):
            _cfg(**kw)
    _cfg(eliteness=np.array([2.0, 10.0]))  # the values of a sweep, checked
    # traced: no check (and no error) inside the program
    jax.jit(lambda h: jax.tree.leaves(dataclasses.replace(_cfg(), eliteness=h))[0])(-1.0)


# --- 3. schedules compare by value --------------------------------------------------------


def test_named_schedules_are_values_and_match_optax():
    assert exploration.decay_schedule(0.85) == Schedule.exponential(0.85) == Schedule("exponential", rate=0.85)
    assert hash(exploration.decay_schedule(0.85)) == hash(Schedule.exponential(0.85))
    assert _cfg(decay=exploration.decay_schedule(0.85)) == _cfg(decay=exploration.decay_schedule(0.85))
    assert Schedule.exponential(0.85) != Schedule.exponential(0.9)
    for u in range(6):
        u_ = jnp.asarray(u)
        assert float(Schedule.exponential(0.85)(u_)) == float(optax.exponential_decay(1.0, 1, 0.85)(u_))
        assert float(Schedule.cosine(4, 0.1)(u_)) == float(optax.cosine_decay_schedule(1.0, 4, alpha=0.1)(u_))
        assert float(Schedule.linear(4, 0.2)(u_)) == float(optax.linear_schedule(1.0, 0.2, 4)(u_))
    for kw, msg in [
        (dict(schedule="cosin", steps=3), "schedule must be one of"),
        (dict(schedule="exponential"), "needs rate"),
        (dict(schedule="exponential", rate=1.5), "needs rate"),
        (dict(schedule="exponential", rate=0.9, steps=3), "not steps"),
        (dict(schedule="cosine", rate=0.9, steps=3), "not rate"),
        (dict(schedule="linear", steps=0), "needs steps"),
        (dict(schedule="linear", steps=4, end=2.0), "needs end"),
    ]:
        with pytest.raises(ValueError, match=msg):
            Schedule(**kw)


def test_equal_schedules_do_not_recompile():
    tell, traces = _counted_tell()
    state, samples, costs = _one_update(_cfg())
    for _ in range(2):  # two configs built separately, equal schedules
        tell(state, samples, costs, _cfg(decay=Schedule.cosine(steps=8, end=0.1)))
    assert len(traces) == 1
    tell(state, samples, costs, _cfg(decay=Schedule.cosine(steps=9, end=0.1)))
    assert len(traces) == 2


def _yaml(tmp_path, decay_line):
    text = (REPO / "configs" / "test_viapoint.yaml").read_text().replace("  decay: 0.95", decay_line)
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def test_yaml_names_a_decay_schedule(tmp_path):
    cfg = C.load(_yaml(tmp_path, "  decay: {schedule: exponential, rate: 0.85}"))
    assert cfg.learner.decay == Schedule.exponential(0.85)
    exp = C.build(cfg)
    assert exp.learner.decay == Schedule.exponential(0.85)
    again = C.from_mapping(C.to_dict(cfg))  # the run's config.yaml loads back to the same config
    assert again == cfg and C.build(again).learner == exp.learner
    cos = C.load(_yaml(tmp_path, "  decay: {schedule: cosine, steps: 20, end: 0.1}"))
    assert cos.learner.decay == Schedule.cosine(20, 0.1)
    assert C.load(_yaml(tmp_path, "  decay: 0.85")).learner.decay == 0.85
    override = C.load(_yaml(tmp_path, "  decay: 0.9"), ["learner.decay={schedule: linear, steps: 5}"])
    assert override.learner.decay == Schedule("linear", steps=5)


@pytest.mark.parametrize(
    "line, msg",
    [
        ("  decay: {schedule: cosin, steps: 20}", r"learner\.decay: schedule must be one of \('exponential', 'cosine', 'linear'\), got 'cosin'"),
        ("  decay: {schedule: exponential, rte: 0.85}", r"unknown config key 'learner\.decay\.rte'; did you mean 'learner\.decay\.rate'"),
        ("  decay: {schedule: exponential, rate: 1.5}", r"learner\.decay: schedule 'exponential' needs rate"),
        ("  decay: {schedule: cosine, steps: 20, rate: 0.9}", r"learner\.decay: schedule 'cosine' takes steps and end, not rate"),
        ("  decay: {schedule: linear, steps: ten}", r"learner\.decay\.steps: expected an integer"),
        ("  decay: fast", r"learner\.decay: expected a number"),
    ],
)
def test_yaml_schedule_errors_name_the_field(tmp_path, line, msg):
    with pytest.raises(ConfigError, match=msg):
        C.load(_yaml(tmp_path, line))


# --- 4. metrics of an update -------------------------------------------------------------


def _total_costs(state, trials, costs, cfg):
    return np.asarray(learner.evaluate_costs(state.policy, trials, costs, cfg).sequence[:, 0])


def test_tell_with_metrics_reports_valid_trials_and_costs():
    cfg = _cfg()
    state, samples, costs = _one_update(cfg)
    costs = costs._replace(immediate=costs.immediate.at[1, 0, 3].set(jnp.nan), terminal=costs.terminal.at[4, 1].set(jnp.inf))
    new, m = learner.tell_with_metrics(state, samples, costs, cfg)
    assert isinstance(learner.tell(state, samples, costs, cfg), learner.LearnerState)
    _leaves_close(new, learner.tell(state, samples, costs, cfg))
    total = _total_costs(state, samples.policy, costs, cfg)
    ok = np.array([True, False, True, True, False, True])
    assert int(m.n_trials) == K and int(m.n_valid) == 4 and int(m.n_valid_new) == 4 and not bool(m.skipped)
    np.testing.assert_allclose(float(m.best_cost), total[ok].min(), rtol=1e-12)
    np.testing.assert_allclose(float(m.mean_cost), total[ok].mean(), rtol=1e-12)
    # the control cost is part of the total: without it the costs are the plain sums
    plain = np.asarray(jnp.sum(costs.immediate, axis=(1, 2)) + jnp.sum(costs.terminal, axis=1))
    assert np.all(total[ok] > plain[ok])


def test_all_invalid_update_is_skipped_and_reported():
    for fields in ({}, {"covariance": "diagonal"}, {"reuse": "best", "n_reuse": 2}):
        cfg = _cfg(**fields)
        state, samples, _ = _one_update(cfg)
        nan = learner.Costs(jnp.full((K, P, T), jnp.nan), jnp.full((K, P), jnp.nan))
        new, m = learner.tell_with_metrics(state, samples, nan, cfg)
        assert bool(m.skipped) and int(m.n_valid) == 0 and int(m.n_valid_new) == 0
        assert np.isinf(float(m.best_cost)) and np.isnan(float(m.mean_cost))
        np.testing.assert_array_equal(new.policy.theta, state.policy.theta)
        np.testing.assert_array_equal(new.policy.goal, state.policy.goal)
        assert int(new.update) == 1  # the update count still advances (and the decay with it)
        if cfg.adapts_covariance:
            np.testing.assert_array_equal(new.covar.shape, state.covar.shape)
        else:
            np.testing.assert_allclose(new.noise.shape, state.noise_init.shape * exploration.decay_factor(cfg.decay, 1, cfg.decay_of))
        # jitted, the same
        _, mj = jax.jit(learner.tell_with_metrics)(state, samples, nan, cfg)
        assert bool(mj.skipped)


def test_baseline_all_invalid_update_keeps_its_distribution():
    pytest.importorskip("evosax")
    cfg = _cfg(optimizer="sep_cma_es", control_cost=0.0)
    state = learner.init(jax.random.key(0), _policy(), NOISE, cfg)
    samples, state = learner.ask(state, cfg)
    nan = learner.Costs(jnp.full((K, P, T), jnp.nan), jnp.full((K, P), jnp.nan))
    new, m = learner.tell_with_metrics(state, samples, nan, cfg)
    assert bool(m.skipped) and int(new.update) == 1
    _leaves_close(new.es, state.es, rtol=0, atol=0)
    np.testing.assert_allclose(new.policy.theta, state.policy.theta, rtol=1e-12)
    good, m = learner.tell_with_metrics(state, samples, _cost_fn(samples.policy), cfg)
    assert not bool(m.skipped) and int(m.n_valid) == K
    assert not np.allclose(good.policy.theta, state.policy.theta)


# --- 5. noise: broadcasting and per-group magnitudes ---------------------------------------


def test_noise_broadcasts_to_p_d():
    cfg = _cfg()
    for noise, shape_want, goal_want in [
        (Noise(20.0, 0.0), np.full((P, D), 20.0), np.zeros((P, D))),
        (Noise([1.0, 2.0], 0.5), np.array([[1.0, 2.0]] * P), np.full((P, D), 0.5)),
        (Noise(np.array([[1.0], [3.0]]), np.zeros((P, D))), np.array([[1.0, 1.0], [3.0, 3.0]]), np.zeros((P, D))),
    ]:
        state = learner.init(jax.random.key(0), _policy(), noise, cfg)
        np.testing.assert_array_equal(state.noise.shape, shape_want)
        np.testing.assert_array_equal(state.noise_init.goal, goal_want)
        assert state.noise.shape.dtype == state.policy.theta.dtype
        samples, _ = learner.ask(state, cfg)
        assert samples.eps.theta.shape == (K, P, D, B)
    for noise, field in [(Noise(jnp.ones(3), 0.0), "noise.shape"), (Noise(1.0, jnp.ones((3, D))), "noise.goal")]:
        with pytest.raises(ValueError, match=rf"{field} has shape .* does not broadcast to \(P, D\) = \(2, 2\)"):
            learner.init(jax.random.key(0), _policy(), noise, cfg)


def test_noise_per_group_is_what_configs_build():
    noise = Noise.per_group([3.0, 15.0, 30.0], [0.03, 0.07, 0.03], groups=(3, 4, 4), n_primitives=2)
    assert noise.shape.shape == (2, 11) and noise.goal.shape == (2, 11)
    np.testing.assert_array_equal(noise.shape[1], [3.0] * 3 + [15.0] * 4 + [30.0] * 4)
    nested = Noise.per_group([[1.0, 2.0], [3.0, 4.0]], groups=(1, 2), n_primitives=2)
    np.testing.assert_array_equal(nested.shape, [[1.0, 2.0, 2.0], [3.0, 4.0, 4.0]])
    np.testing.assert_array_equal(nested.goal, np.zeros((2, 3)))
    for args, kw, msg in [
        (([1.0, 2.0],), dict(groups=(1, 1, 1)), r"noise\.shape: 2 values given but the task has 3 noise groups"),
        (([[1.0], [2.0]],), dict(groups=(2,), n_primitives=3), r"noise\.shape: 2 rows given but the task has P = 3"),
        (([[1.0], 2.0],), dict(groups=(2,), n_primitives=2), r"noise\.shape: mix of numbers and lists"),
        (([1.0], [-1.0]), dict(groups=(2,)), r"noise\.goal: noise magnitudes must be finite and >= 0"),
        (([np.nan],), dict(groups=(2,)), r"noise\.shape: noise magnitudes must be finite"),
    ]:
        with pytest.raises(ValueError, match=msg):
            Noise.per_group(*args, **kw)
    exp = C.build(C.load(REPO / "configs" / "test_viapoint.yaml"))
    want = Noise.per_group(exp.config.exploration.shape_noise, exp.config.exploration.goal_noise,
                           groups=exp.task.noise_groups, n_primitives=exp.task.n_primitives)
    _leaves_close(exp.noise, want, rtol=0, atol=0)


# --- 6. a plain orbax StandardCheckpointer ---------------------------------------------------


@pytest.mark.parametrize(
    "fields",
    [pytest.param(f, id=n, marks=() if n == "none" else pytest.mark.slow)
     for f, n in [({}, "none"), ({"reuse": "best", "n_reuse": 2}, "best"), ({"reuse": "importance"}, "importance"),
                  ({"covariance": "full"}, "covariance"), ({"covariance": "csa"}, "csa"), ({"covariance": "levels"}, "levels")]],
)
def test_state_saves_with_a_plain_standard_checkpointer(tmp_path, fields):
    cfg = _cfg(**fields)
    state = learner.init(jax.random.key(0), _policy(), NOISE, cfg)
    state = learner.step(learner.step(state, _cost_fn, cfg), _cost_fn, cfg)
    assert all(np.size(x) > 0 for x in jax.tree.leaves(state))
    ck = ocp.StandardCheckpointer()
    try:
        ck.save(tmp_path / "state", state)
        ck.wait_until_finished()
        back = ck.restore(tmp_path / "state", jax.tree.map(ocp.utils.to_shape_dtype_struct, state))
    finally:
        ck.close()
    assert jax.tree.structure(back) == jax.tree.structure(state)
    _leaves_close(back, state, rtol=0, atol=0)
    # the restored state goes on as the original
    _leaves_close(learner.step(back, _cost_fn, cfg), learner.step(state, _cost_fn, cfg), rtol=0, atol=0)


# --- 8. what the reuse modes keep --------------------------------------------------------------


def test_reuse_best_carries_the_best_trials_with_their_costs():
    cfg = _cfg(reuse="best", n_reuse=2)
    state, samples, costs = _one_update(cfg)
    new, m = learner.tell_with_metrics(state, samples, costs, cfg)
    assert int(m.n_trials) == K + 2 and int(m.n_valid) == K  # the empty slots are not valid
    total = _total_costs(state, samples.policy, costs, cfg)
    best = np.argsort(total)[:2]
    np.testing.assert_array_equal(new.buffer.valid, [True, True])
    _leaves_close(new.buffer.policy, jax.tree.map(lambda x: x[best], samples.policy), rtol=0, atol=0)
    _leaves_close(new.buffer.costs, jax.tree.map(lambda x: x[best], costs), rtol=0, atol=0)
    _leaves_close((new.buffer.mean, new.buffer.noise), (state.policy, state.noise), rtol=0, atol=0)
    # the next update learns from its K samples and the 2 kept ones, at their old costs
    samples2, asked = learner.ask(new, cfg)
    costs2 = _cost_fn(samples2.policy)
    after, m2 = learner.tell_with_metrics(asked, samples2, costs2, cfg)
    assert int(m2.n_trials) == K + 2 and int(m2.n_valid) == K + 2
    trials = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), samples2.policy, new.buffer.policy)
    all_costs = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), costs2, new.buffer.costs)
    ctg = learner.evaluate_costs(asked.policy, trials, all_costs, cfg)
    valid = jnp.ones(K + 2, bool)
    np.testing.assert_allclose(after.policy.theta, learner.shape_step(asked.policy.theta, ctg, valid, cfg), rtol=1e-12)
    np.testing.assert_allclose(after.policy.goal, learner.goal_step(asked.policy.goal, ctg, valid, cfg), rtol=1e-12)
    # and keeps the 2 best of all K + 2
    best2 = np.argsort(np.asarray(ctg.sequence[:, 0]))[:2]
    _leaves_close(after.buffer.costs, jax.tree.map(lambda x: x[best2], all_costs), rtol=0, atol=0)


def test_reuse_best_never_keeps_invalid_trials():
    cfg = _cfg(reuse="best", n_reuse=3)
    state, samples, costs = _one_update(cfg)
    costs = costs._replace(immediate=costs.immediate.at[:4].set(jnp.nan))  # only trials 4 and 5 are valid
    new = learner.tell(state, samples, costs, cfg)
    np.testing.assert_array_equal(new.buffer.valid, [True, True, False])
    assert np.all(np.isfinite(new.buffer.costs.immediate[:2]))


def _importance_state(cfg, shift=0.0):
    """A state whose buffer holds K valid trials drawn around mean + shift with the current noise."""
    state = learner.init(jax.random.key(2), _policy(), NOISE, cfg)
    old, state = learner.ask(state, cfg)
    mean = jax.tree.map(lambda x: x + shift, state.policy)
    kept = jax.tree.map(lambda x: x + shift, old.policy)
    buffer = state.buffer._replace(policy=kept, costs=_cost_fn(kept), valid=jnp.ones(K, bool), mean=mean)
    samples, state = learner.ask(state._replace(buffer=buffer), cfg)
    return state, samples


def _flat(policy):
    k = policy.goal.shape[0]
    return jnp.concatenate([policy.theta.reshape(k, -1), policy.goal.reshape(k, -1)], axis=1)


def _flat_std(noise):
    return jnp.concatenate([jnp.repeat(noise.shape[..., None], B, -1).reshape(-1), noise.goal.reshape(-1)])


def test_importance_mixing_as_documented():
    cfg = _cfg(reuse="importance", min_refresh=0.2)
    state, samples = _importance_state(cfg)
    costs = _cost_fn(samples.policy)
    buf = state.buffer
    one = jax.tree.map(lambda x: x[None], state.policy)
    n_kept = []
    for i in range(40):
        key = jax.random.key(i)
        trials = learner.gather_trials(key, state, samples, costs, cfg)
        keep_old, take_new = exploration.importance_mixing(
            key, _flat(buf.policy), buf.valid, _flat(jax.tree.map(lambda x: x[None], buf.mean))[0], _flat_std(buf.noise),
            _flat(samples.policy), _flat(one)[0], _flat_std(state.noise), 0.2,
        )
        keep_old, take_new = np.asarray(keep_old), np.asarray(take_new)
        assert keep_old.sum() + take_new.sum() == K  # always K trials
        n_kept.append(keep_old.sum())
        # the kept ones first, with their old costs, then the chosen new samples, each in order
        want = jax.tree.map(
            lambda old, new: jnp.concatenate([old[keep_old], new[take_new]]),
            learner.Trials(buf.policy, buf.costs, buf.valid),
            learner.Trials(samples.policy, costs, jnp.ones(K, bool)),
        )
        _leaves_close(trials, want, rtol=0, atol=0)
    # same distribution: an old trial is kept with probability 1 - min_refresh = 0.8
    assert 0.65 < np.mean(n_kept) / K < 0.92
    # a buffer drawn far from the current distribution keeps nothing: the K new samples
    far, samples_far = _importance_state(cfg, shift=50.0)
    trials = learner.gather_trials(jax.random.key(0), far, samples_far, _cost_fn(samples_far.policy), cfg)
    _leaves_close(trials.policy, samples_far.policy, rtol=0, atol=0)
    # tell keeps all K trials of the update, with the mean and noise they were drawn around
    new = learner.tell(state, samples, costs, cfg)
    assert new.buffer.valid.shape == (K,) and bool(new.buffer.valid.all())
    _leaves_close((new.buffer.mean, new.buffer.noise), (state.policy, state.noise), rtol=0, atol=0)


# --- the docs' snippet ---------------------------------------------------------------------------


@pytest.mark.slow  # the snippet trains as written
def test_docs_snippet_runs_as_written(capsys):
    text = (REPO / "docs" / "learners.md").read_text()
    section = text.split("## Using the learner in your own JAX code", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    with jax.enable_x64(False):  # as a reader runs it
        exec(compile(blocks[0], "docs/learners.md", "exec"), {"__name__": "docs_snippet"})
    assert "best cost per update" in capsys.readouterr().out
