"""Invariants of the learner: bad costs, convex hull, reuse, importance mixing, vmap == loop."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.optimize import linprog

import reference as ref
from pi2jax import dmp, exploration, learner, pi2
from pi2jax.exploration import Noise


pytestmark = [pytest.mark.medium, pytest.mark.usefixtures("x64")]


P_, D_, B_, T_ = 2, 2, 4, 10


def _cfg(**kw):
    d = dmp.DmpConfig(n_dims=D_, n_basis=B_, duration=T_ * 0.05, dt=0.05)
    base = dict(dmp=d, n_primitives=P_, n_trials=5, strategy="sequence", control_cost=1e-3)
    base.update(kw)
    return learner.LearnerConfig(**base)


def _state(cfg, seed=0):
    rng = np.random.default_rng(seed)
    policy = learner.Policy(theta=jnp.asarray(rng.normal(size=(P_, D_, B_)) * 5), goal=jnp.asarray(rng.normal(size=(P_, D_)) + 2))
    noise = Noise(shape=jnp.full((P_, D_), 2.0), goal=jnp.full((P_, D_), 0.3))
    return learner.init(jax.random.key(seed), policy, noise, cfg)


def _costs(rng, K):
    return learner.Costs(immediate=jnp.asarray(rng.uniform(0, 1, (K, P_, T_))), terminal=jnp.asarray(rng.uniform(0, 1, (K, P_))))


def _reference_update(state, trials, costs, cfg):
    """Reference update from absolute trial parameters (eps = trial - mean)."""
    theta, goal = np.asarray(state.policy.theta), np.asarray(state.policy.goal)
    c, h = (np.asarray(a) for a in dmp.centers_and_widths(cfg.dmp))
    s = np.asarray(dmp.phase(cfg.dmp))
    return ref.pi2seq_update(
        theta, goal, np.zeros(D_), np.asarray(trials.theta) - theta, np.asarray(trials.goal) - goal,
        np.asarray(costs.immediate), np.asarray(costs.terminal), c, h, s, cfg.control_cost * np.eye(B_), cfg.strategy,
    )


def test_nan_and_inf_trials_get_zero_weight():
    cfg = _cfg()
    state = _state(cfg)
    samples, state = learner.ask(state, cfg)
    costs = _costs(np.random.default_rng(1), cfg.n_trials)
    bad = costs._replace(
        immediate=costs.immediate.at[0, 1, 3].set(jnp.nan), terminal=costs.terminal.at[2, 0].set(jnp.inf)
    )
    new = learner.tell(state, samples, bad, cfg)
    assert np.all(np.isfinite(new.policy.theta)) and np.all(np.isfinite(new.policy.goal))
    keep = np.array([1, 3, 4])
    sub = jax.tree.map(lambda x: x[keep], samples.policy)
    exp_theta, exp_goal = _reference_update(state, sub, jax.tree.map(lambda x: x[keep], costs), cfg)
    np.testing.assert_allclose(new.policy.theta, exp_theta, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(new.policy.goal, exp_goal, rtol=1e-8, atol=1e-10)


def test_all_bad_trials_leave_parameters_unchanged():
    cfg = _cfg()
    state = _state(cfg)
    samples, state = learner.ask(state, cfg)
    costs = _costs(np.random.default_rng(2), cfg.n_trials)
    costs = costs._replace(terminal=jnp.full_like(costs.terminal, jnp.nan))
    new = learner.tell(state, samples, costs, cfg)
    np.testing.assert_array_equal(new.policy.theta, state.policy.theta)
    np.testing.assert_array_equal(new.policy.goal, state.policy.goal)


def test_probabilities_sum_to_one_and_ignore_invalid():
    S = jnp.asarray(np.random.default_rng(3).uniform(0, 4, (6, 7))).at[2].set(jnp.nan)
    P = pi2.probabilities(S)
    np.testing.assert_allclose(jnp.sum(P, 0), 1.0, rtol=1e-12)
    assert np.all(P[2] == 0)
    assert np.all(pi2.probabilities(jnp.full((3, 2), jnp.inf)) == 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_goal_update_stays_in_convex_hull(seed):
    cfg = _cfg(strategy="goal", n_trials=6)
    state = _state(cfg, seed)
    samples, state = learner.ask(state, cfg)
    new = learner.tell(state, samples, _costs(np.random.default_rng(seed), cfg.n_trials), cfg)
    for p in range(P_):
        pts = np.asarray(samples.policy.goal[:, p])  # [K, D] explored goals
        target = np.asarray(new.policy.goal[p])
        # feasibility LP: lambda >= 0, sum lambda = 1, pts^T lambda = target
        A_eq = np.vstack([pts.T, np.ones(len(pts))])
        res = linprog(np.zeros(len(pts)), A_eq=A_eq, b_eq=np.append(target, 1.0), bounds=(0, None))
        assert res.status == 0, f"goal of primitive {p} left the convex hull"


def test_vmap_over_sessions_equals_loop():
    cfg = _cfg(reuse="best", n_reuse=2)
    states = [_state(cfg, s) for s in range(3)]
    batched = jax.tree.map(lambda *x: jnp.stack(x), *states)

    def one_update(state, costs):
        return learner.step(state, lambda _: costs, cfg)

    costs = [_costs(np.random.default_rng(10 + s), cfg.n_trials) for s in range(3)]
    out_v = jax.jit(jax.vmap(one_update))(batched, jax.tree.map(lambda *x: jnp.stack(x), *costs))
    for s in range(3):
        out_s = one_update(states[s], costs[s])
        for a, b in zip(jax.tree.leaves(jax.tree.map(lambda x: x[s], out_v)), jax.tree.leaves(out_s)):
            if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
                a, b = jax.random.key_data(a), jax.random.key_data(b)
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_reused_trials_are_reexpressed_relative_to_new_parameters():
    cfg = _cfg(reuse="best", n_reuse=2, n_trials=4)
    rng = np.random.default_rng(4)
    state = _state(cfg)
    s1, state = learner.ask(state, cfg)
    c1 = _costs(rng, 4)
    state = learner.tell(state, s1, c1, cfg)
    # the buffer holds the 2 best trials of update 1 (lowest total sequence cost), with their costs
    assert np.all(state.buffer.valid)
    s2, state2 = learner.ask(state, cfg)
    c2 = _costs(rng, 4)
    new = learner.tell(state2, s2, c2, cfg)
    trials = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), s2.policy, state.buffer.policy)
    costs = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), c2, state.buffer.costs)
    exp_theta, exp_goal = _reference_update(state2, trials, costs, cfg)  # eps' = theta_old + eps - theta_new
    np.testing.assert_allclose(new.policy.theta, exp_theta, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(new.policy.goal, exp_goal, rtol=1e-8, atol=1e-10)


def test_best_trials_selected_and_invalid_never_kept():
    cfg = _cfg(reuse="best", n_reuse=3, n_trials=4)
    state = _state(cfg)
    samples, state = learner.ask(state, cfg)
    costs = _costs(np.random.default_rng(5), 4)
    costs = costs._replace(immediate=costs.immediate.at[1].set(jnp.nan), terminal=costs.terminal.at[3, 1].set(jnp.inf))
    new = learner.tell(state, samples, costs, cfg)
    # only trials 0 and 2 are valid: two valid slots, one empty
    assert int(new.buffer.valid.sum()) == 2
    kept = np.asarray(new.buffer.policy.goal[new.buffer.valid])
    for k in (1, 3):
        assert not np.any(np.all(np.isclose(kept, np.asarray(samples.policy.goal[k])), axis=(1, 2)))
    assert np.all(np.isfinite(new.buffer.costs.terminal[new.buffer.valid]))


def test_importance_mixing_keeps_set_size_and_rates():
    key = jax.random.key(0)
    K, N = 200, 3
    mean, std = jnp.zeros(N), jnp.ones(N)
    z_old = jax.random.normal(jax.random.key(1), (K, N))
    z_new = jax.random.normal(jax.random.key(2), (K, N))
    keep, take = exploration.importance_mixing(key, z_old, jnp.ones(K, bool), mean, std, z_new, mean, std, 0.1)
    assert int(keep.sum() + take.sum()) == K
    # identical distributions: old samples kept with probability 1 - alpha
    assert 0.8 < float(keep.mean()) < 0.97
    # a far-away new distribution keeps (almost) nothing old
    keep2, take2 = exploration.importance_mixing(key, z_old, jnp.ones(K, bool), mean, std, z_new + 10, mean + 10, std, 0.1)
    assert int(keep2.sum()) <= 2 and int(keep2.sum() + take2.sum()) == K


def test_importance_mixing_update_runs_and_refills_buffer():
    cfg = _cfg(reuse="importance", n_trials=6)
    state = _state(cfg)
    rng = np.random.default_rng(6)
    for _ in range(3):
        state = learner.step(state, lambda _: _costs(rng, 6), cfg)
    assert state.buffer.valid.shape == (6,) and bool(state.buffer.valid.all())
    assert np.all(np.isfinite(state.policy.theta))


def test_ask_respects_strategy_and_decay():
    for strategy, shape_zero, goal_zero in [("shape", False, True), ("goal", True, False), ("sequence", False, False)]:
        cfg = _cfg(strategy=strategy, decay=0.5, decay_of="std")
        state = _state(cfg)
        samples, state = learner.ask(state, cfg)
        assert samples.eps.theta.shape == (5, P_, D_, B_) and samples.eps.goal.shape == (5, P_, D_)
        assert bool(jnp.all(samples.eps.theta == 0)) == shape_zero
        assert bool(jnp.all(samples.eps.goal == 0)) == goal_zero
        state = learner.tell(state, samples, _costs(np.random.default_rng(0), 5), cfg)
        np.testing.assert_allclose(state.noise.shape, 2.0 * 0.5)
        np.testing.assert_allclose(state.noise.goal, 0.3 * 0.5)


def test_learner_config_errors_name_the_field():
    d = dmp.DmpConfig(n_dims=2)
    for kw, field in [
        (dict(n_trials=1), "n_trials"),
        (dict(decay=1.5), "decay"),
        (dict(decay=0.0), "decay"),
        (dict(eliteness=0.0), "eliteness"),
        (dict(temperature=-1.0), "temperature"),
        (dict(strategy="greedyy"), "strategy"),
        (dict(reuse="best", n_reuse=0), "n_reuse"),
    ]:
        with pytest.raises(ValueError, match=field):
            learner.LearnerConfig(dmp=d, **kw)
    with pytest.raises(ValueError, match="policy.theta"):
        cfg = learner.LearnerConfig(dmp=d)
        learner.init(jax.random.key(0), learner.Policy(jnp.zeros((1, 2, 3)), jnp.zeros((1, 2))), Noise(jnp.ones((1, 2)), jnp.ones((1, 2))), cfg)
    with pytest.raises(ValueError, match=">= 0"):
        exploration.group_noise([1.0, -2.0], [1, 1])


@pytest.mark.parametrize(
    "immediate, terminal, needle",
    [
        ((5, T_), (5, P_), r"costs.immediate has shape \(5, 10\), expected \[K, P, T\] = \(5, 2, 10\); the primitive axis P is missing"),
        ((5, P_, T_ + 1), (5, P_), r"costs.immediate has shape \(5, 2, 11\), expected \[K, P, T\] = \(5, 2, 10\)"),
        ((5, 3, P_, T_), (5, 3, P_), r"a context axis C\? average it first"),
        ((5, P_, T_), (5,), r"costs.terminal has shape \(5,\), expected \[K, P\] = \(5, 2\); the primitive axis P"),
        ((4, P_, T_), (4, P_), r"costs.immediate has shape \(4, 2, 10\), expected \[K, P, T\] = \(5, 2, 10\)"),
    ],
)
def test_tell_names_the_expected_cost_shape(immediate, terminal, needle):
    cfg = _cfg()
    samples, state = learner.ask(_state(cfg), cfg)
    bad = learner.Costs(jnp.zeros(immediate), jnp.zeros(terminal))
    with pytest.raises(ValueError, match=needle):
        learner.tell(state, samples, bad, cfg)
    with pytest.raises(ValueError, match=needle):  # shapes are static: the same under jit
        jax.jit(learner.tell, static_argnums=3)(state, samples, bad, cfg)


def test_learner_config_accepts_numpy_integers():
    cfg = _cfg(n_trials=np.int64(6), n_primitives=np.int32(P_), reuse="best", n_reuse=np.int16(2))
    assert (cfg.n_trials, cfg.n_primitives, cfg.n_reuse) == (6, P_, 2)
    assert all(type(v) is int for v in (cfg.n_trials, cfg.n_primitives, cfg.n_reuse))
    assert cfg == _cfg(n_trials=6, reuse="best", n_reuse=2)  # same static config, same jit cache entry
    for bad in (np.float64(6.0), True, 6.0):
        with pytest.raises(ValueError, match="n_trials"):
            _cfg(n_trials=bad)


def test_noise_decay_takes_any_schedule():
    """gamma is the schedule gamma^u; any other ``u -> multiplier`` (here optax's linear and
    cosine schedules) scales Sigma_init the same way, and tell applies the config's."""
    noise0 = Noise(shape=jnp.full((P_, D_), 2.0), goal=jnp.full((P_, D_), 0.3))
    schedules = {
        "linear": optax.linear_schedule(1.0, 0.2, transition_steps=4),
        "cosine": optax.cosine_decay_schedule(1.0, decay_steps=5, alpha=0.1),
        "gamma": lambda u: 0.7**u,
    }
    for name, f in schedules.items():
        decay = 0.7 if name == "gamma" else f
        for u in range(4):
            noise = exploration.decayed(noise0, decay, jnp.asarray(u), "std")
            # optax schedules compute in float32
            np.testing.assert_allclose(noise.shape, 2.0 * f(u), rtol=1e-6, err_msg=name)
            np.testing.assert_allclose(noise.goal, 0.3 * f(u), rtol=1e-6, err_msg=name)
    cfg = _cfg(decay=schedules["linear"], decay_of="std")
    state = _state(cfg)
    for u in range(1, 3):
        state = learner.step(state, lambda _: _costs(np.random.default_rng(u), cfg.n_trials), cfg)
        np.testing.assert_allclose(state.noise.shape, 2.0 * schedules["linear"](u), rtol=1e-6)
    with pytest.raises(ValueError, match="decay"):
        _cfg(decay="fast")
