"""The shape-only drift of the physics-free toys (docs/formulation.md), shown as a mechanism.

On ``configs/two_primitives_shape.yaml`` the noise-free cost falls to ~0.82 of its start
within ~8 updates and then climbs back above the start. Cause: Eq. 8 is evaluated per time
step, and with the default normalised exponent ``exp(-h (S - min S) / (max S - min S))``
every time step gets equally sharp weights, however little its cost-to-go varies. Late in
the movement the spread of ``S_t`` over trials is ~2 % of the total cost's, so near one-hot
weights (K_eff ~ 2 of K = 10) pick the trial whose *earlier* kernels left the best state at
t, and the kernels active at t take that trial's (unrelated) exploration: a random walk of
full exploration size. The same sharp weights applied to the total cost at every step, or a
softer exponent (h = 2, or a fixed temperature), do not drift. The JAX update on a drifting
state agrees with the loop transcription of Eq. 7-10 (tests/reference.py): not a defect.

Fast tier: physics-free, fixed seeds, one compiled scan per variant.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference as ref
from pi2jax import config as config_lib
from pi2jax import dmp, exploration, learner, pi2, trainer
from pi2jax.learner import Costs

pytestmark = pytest.mark.slow  # 40-update learning studies (about half a minute)

CONFIG = "configs/two_primitives_shape.yaml"
N_UPDATES, N_SESSIONS, LATE = 40, 4, 0.3


def _experiment(*overrides):
    # the drift study's figures (docs/formulation.md, scripts/drift_study.py) decay the std by
    # gamma^u; the variance decay keeps more exploration late, where the drift happens
    return config_lib.build(config_lib.load(CONFIG, [f"run.n_sessions={N_SESSIONS}", "learner.decay_of=std", *overrides]))


def _costs(task, samples):
    r = jax.vmap(jax.vmap(task.rollout, (None, 0)), (0, None))(samples.policy, task.contexts)
    return learner.expected_costs(Costs(r.immediate, r.terminal), axis=1)


def _run(exp, total_cost_weights=False, n_updates=N_UPDATES):
    """S sessions of shape learning; returns the noise-free cost [N+1, S], the late-step
    effective number of trials ``1 / sum_k P_k^2`` [N, S] and the late span of the
    cost-to-go relative to the span of the total cost [N, S] (primitive 0), and the states."""
    task, cfg = exp.task, exp.learner
    t_late = int(round((1 - LATE) * cfg.dmp.n_steps))

    def tell_total(state, samples, costs):  # the sharp weights of the total cost, at every step
        ev = learner.evaluate_costs(state.policy, samples.policy, costs, cfg)
        P_t = jax.vmap(lambda S: jnp.broadcast_to(pi2.probabilities(S[:, :1], ev.valid, cfg.eliteness), S.shape))(
            ev.per_step
        )
        d_theta = jax.vmap(pi2.shape_update, in_axes=(0, None, 0, None))(P_t, ev.u, ev.coeff, ev.kernel_w)
        return state._replace(
            policy=state.policy._replace(theta=state.policy.theta + d_theta),
            update=state.update + 1,
            noise=exploration.decayed(state.noise_init, cfg.decay, state.update + 1),
        )

    def one(state):
        samples, state = learner.ask(state, cfg)
        costs = _costs(task, samples)
        S = learner.evaluate_costs(state.policy, samples.policy, costs, cfg).per_step[0]  # [K, T]
        P = pi2.probabilities(S, None, cfg.eliteness, cfg.temperature)
        span = jnp.max(S, 0) - jnp.min(S, 0)
        diag = (jnp.mean(1.0 / jnp.sum(P[:, t_late:] ** 2, 0)), jnp.mean(span[t_late:]) / span[0])
        state = tell_total(state, samples, costs) if total_cost_weights else learner.tell(state, samples, costs, cfg)
        return state, (trainer.evaluate_policy(task, cfg, state.policy).cost, diag)

    @jax.jit
    def run(states):
        c0 = jax.vmap(lambda s: trainer.evaluate_policy(task, cfg, s.policy).cost)(states)
        states, (c, diag) = jax.lax.scan(lambda s, _: jax.vmap(one)(s), states, None, length=n_updates)
        return states, jnp.concatenate([c0[None], c]), diag

    states = trainer.init_sessions(jax.random.key(0), exp.policy, exp.noise, cfg, N_SESSIONS)
    states, cost, (k_eff, span) = run(states)
    return np.asarray(cost), np.asarray(k_eff), np.asarray(span), states


def _rise(cost):
    """(end - minimum) / start of the session-mean learning curve, and the minimum's update."""
    c = cost.mean(1)
    return (c[-1] - c.min()) / c[0], int(np.argmin(c))


@pytest.fixture(scope="module")
def default_run():
    return _run(_experiment())


def test_default_drifts_after_an_early_minimum(default_run):
    cost, _, _, _ = default_run
    rise, u_min = _rise(cost)
    assert u_min <= 12, u_min  # the minimum comes early ...
    assert cost.mean(1)[u_min] < 0.85 * cost.mean(1)[0]
    assert rise > 0.10, rise  # ... and the cost climbs back by > 10 % of the start


def test_late_weights_are_sharp_although_the_late_spread_is_tiny(default_run):
    cost, k_eff, span, _ = default_run
    _, u_min = _rise(cost)
    after = slice(u_min, None)
    assert np.mean(span[after]) < 0.05  # late cost-to-go varies by < 5 % of the total's spread
    assert np.mean(k_eff[after]) < 3.0  # yet the late weights are near one-hot (K = 10)


def test_softer_exponent_does_not_drift(default_run):
    cost_h10, k_h10, _, _ = default_run
    cost_h2, k_h2, _, _ = _run(_experiment("learner.eliteness=2.0"))
    rise_h2, _ = _rise(cost_h2)
    assert rise_h2 < 0.02, rise_h2
    assert np.mean(k_h2) > 2 * np.mean(k_h10)
    assert cost_h2.mean(1)[-1] < 0.85 * cost_h10.mean(1)[-1]


def test_fixed_temperature_softens_late_steps_and_removes_most_drift(default_run):
    cost_h10, _, _, _ = default_run
    lam = 0.0454  # the initial total-cost span (~0.45) / h: the default sharpness at t = 0 of update 0
    cost, k_eff, _, _ = _run(_experiment(f"learner.temperature={lam}"))
    rise, _ = _rise(cost)
    assert rise < 0.05, rise
    assert np.mean(k_eff) > 8.0  # late weights near uniform: the late steps barely move theta
    assert cost.mean(1)[-1] < 0.9 * cost_h10.mean(1)[-1]


def test_equally_sharp_total_cost_weights_do_not_drift(default_run):
    """Same h = 10 (K_eff ~ 2 at every step), but one weighting for all steps: no drift, so
    the per-time-step weighting of a barely varying late cost-to-go is what drifts."""
    cost_h10, _, _, _ = default_run
    cost, _, _, _ = _run(_experiment(), total_cost_weights=True)
    c = cost.mean(1)
    assert np.all(np.diff(c[5:]) < 1e-3 * c[0])  # never rises (beyond rounding) after update 5
    assert c[-1] < 0.8 * c[0] and c[-1] < 0.8 * cost_h10.mean(1)[-1]


def test_drifting_update_matches_the_loop_transcription(default_run):
    """One update from a drifting state (after 40 updates, h = 10) equals Eq. 7-10 written as loops."""
    *_, states = default_run
    with jax.enable_x64(True):
        exp = _experiment()
        task, cfg = exp.task, exp.learner
        f64 = lambda x: jnp.asarray(x, jnp.float64) if jnp.issubdtype(x.dtype, jnp.floating) else x  # noqa: E731
        state = jax.tree.map(lambda x: f64(x[0]), states)  # session 0, in float64
        samples, state = learner.ask(state, cfg)
        costs = _costs(task, samples)
        got = learner.tell(state, samples, costs, cfg).policy.theta

        theta = np.asarray(state.policy.theta)
        eps = np.asarray(samples.eps.theta)  # [K, P, D, B]
        r, phi = np.asarray(costs.immediate), np.asarray(costs.terminal)  # [K, P, T], [K, P]
        c, h = (np.asarray(a) for a in dmp.centers_and_widths(cfg.dmp))
        s = np.asarray(dmp.phase(cfg.dmp))
        w = np.array([ref.kernels(si, c, h) for si in s])
        K, P, N = r.shape
        want = theta.copy()
        for p in range(P):
            S = np.array([[phi[k, p] + sum(r[k, p, j] for j in range(i, N)) for i in range(N)] for k in range(K)])
            # M_t is invariant to the amplitude (g - x0) of Eq. 2, which is 0 along y for the
            # first primitive (0/0 in M_t); unit amplitude, as pi2jax uses w_t
            G = np.array([[ref.basis_vector(si, c, h, 0.0, 1.0) for _ in range(2)] for si in s])
            Pt = ref.probabilities(S, cfg.eliteness)
            want[p] += ref.shape_update(Pt, eps[:, p], G, np.eye(cfg.dmp.n_basis), w)
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9, atol=1e-9)
