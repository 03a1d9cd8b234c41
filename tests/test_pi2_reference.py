"""The JAX PI² equations against the loop-by-loop NumPy transcription (tests/reference.py),
on random inputs of three fixed seeds, in float64, with and without jit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference as ref
from pi2jax import dmp, learner, learners, pi2
from pi2jax.exploration import Noise

TOL = dict(rtol=1e-9, atol=1e-11)


pytestmark = pytest.mark.usefixtures("x64")


@pytest.fixture(params=[0, 1, 2])
def rng(request):
    return np.random.default_rng(request.param)


def _setup(rng, K=5, P=2, D=2, B=4, T=12):
    cfg = dmp.DmpConfig(n_dims=D, n_basis=B, duration=T * 0.05, dt=0.05)
    c, h = (np.asarray(a) for a in dmp.centers_and_widths(cfg))
    s = np.asarray(dmp.phase(cfg))
    theta = rng.normal(size=(P, D, B)) * 10
    x0 = rng.normal(size=D)
    goal = x0 + rng.uniform(0.5, 2.0, size=(P, D)) * rng.choice([-1, 1], size=(P, D))
    eps_theta = rng.normal(size=(K, P, D, B)) * 3
    eps_goal = rng.normal(size=(K, P, D)) * 0.1
    r = rng.uniform(0, 1, size=(K, P, T))
    phi = rng.uniform(0, 2, size=(K, P))
    return cfg, c, h, s, theta, x0, goal, eps_theta, eps_goal, r, phi


@pytest.mark.parametrize("jit", [False, True])
def test_cost_to_go_eq7(rng, jit):
    cfg, c, h, s, theta, x0, goal, eps_theta, eps_goal, r, phi = _setup(rng, P=1)
    R = np.diag(rng.uniform(0.5, 2.0, size=cfg.n_basis))
    G = np.array([[ref.basis_vector(s[i], c, h, x0[d], goal[0, d]) for d in range(cfg.n_dims)] for i in range(len(s))])
    expected = ref.cost_to_go(r[:, 0], phi[:, 0], theta[0], eps_theta[:, 0], G, R)

    def f(theta, eps, r, phi):
        w = dmp.kernels(cfg, dmp.phase(cfg))
        u = pi2.projection_vectors(w, R)
        return pi2.cost_to_go(r, phi, pi2.control_cost(theta, u, pi2.noise_coefficients(w, eps), R))

    f = jax.jit(f) if jit else f
    got = f(theta[0], eps_theta[:, 0], r[:, 0], phi[:, 0])
    np.testing.assert_allclose(got, expected, **TOL)


@pytest.mark.parametrize("lam", [None, 0.7])
@pytest.mark.parametrize("jit", [False, True])
def test_probabilities_eq8(rng, lam, jit):
    S = rng.uniform(0, 5, size=(6, 9))
    f = jax.jit(pi2.probabilities, static_argnums=(2, 3)) if jit else pi2.probabilities
    got = f(S, None, 10.0, lam)
    np.testing.assert_allclose(got, ref.probabilities(S, 10.0, lam), **TOL)
    np.testing.assert_allclose(np.sum(got, axis=0), 1.0, **TOL)


def test_equal_costs_give_uniform_probabilities():
    P = pi2.probabilities(jnp.ones((4, 3)))
    np.testing.assert_allclose(P, 0.25, **TOL)


@pytest.mark.parametrize("jit", [False, True])
def test_shape_update_eq9_10(rng, jit):
    cfg, c, h, s, theta, x0, goal, eps_theta, eps_goal, r, phi = _setup(rng, P=1)
    R = np.eye(cfg.n_basis) * 0.3
    G = np.array([[ref.basis_vector(s[i], c, h, x0[d], goal[0, d]) for d in range(cfg.n_dims)] for i in range(len(s))])
    w = np.array([ref.kernels(si, c, h) for si in s])
    P = ref.probabilities(rng.uniform(0, 3, size=(eps_theta.shape[0], len(s))))
    expected = ref.shape_update(P, eps_theta[:, 0], G, R, w)

    def f(P, eps):
        wj = dmp.kernels(cfg, dmp.phase(cfg))
        u = pi2.projection_vectors(wj, R)
        return pi2.shape_update(P, u, pi2.noise_coefficients(wj, eps), wj)

    f = jax.jit(f) if jit else f
    np.testing.assert_allclose(f(P, eps_theta[:, 0]), expected, **TOL)


def test_goal_and_sequence_eq15_19(rng):
    S0 = rng.uniform(0, 3, size=(7, 3))
    np.testing.assert_allclose(pi2.sequence_cost_to_go(S0), ref.sequence_cost_to_go(S0), **TOL)
    P0 = ref.probabilities(S0[:, :1])[:, 0]
    eps_g = rng.normal(size=(7, 4))
    np.testing.assert_allclose(pi2.goal_update(P0, eps_g), ref.goal_update(P0, eps_g), **TOL)


@pytest.mark.parametrize("strategy", ["shape", "goal", "greedy", "sequence"])
@pytest.mark.parametrize("jit", [False, True, "traced strategy"])
def test_full_update_matches_reference(rng, strategy, jit):
    """learner.tell == Eq. 7-11 + 14-16 / 17-22 transcribed, for every strategy; also the
    learner value (``pi2jax.learners.pi2``) with its strategy traced (jit over the params)."""
    cfg_d, c, h, s, theta, x0, goal, eps_theta, eps_goal, r, phi = _setup(rng, K=5, P=2)
    K, P = eps_theta.shape[:2]
    if strategy == "goal":
        eps_theta = np.zeros_like(eps_theta)
    if strategy == "shape":
        eps_goal = np.zeros_like(eps_goal)
    r_ctrl = 1e-3
    cfg = learner.LearnerConfig(dmp=cfg_d, n_primitives=P, n_trials=K, strategy=strategy, control_cost=r_ctrl)
    policy = learner.Policy(theta=jnp.asarray(theta), goal=jnp.asarray(goal))
    noise = Noise(shape=jnp.ones((P, cfg_d.n_dims)), goal=jnp.ones((P, cfg_d.n_dims)))
    state = learner.init(jax.random.key(0), policy, noise, cfg)
    eps = learner.Policy(theta=jnp.asarray(eps_theta), goal=jnp.asarray(eps_goal))
    samples = learner.Samples(policy=jax.tree.map(lambda m, e: m[None] + e, policy, eps), eps=eps)
    costs = learner.Costs(immediate=jnp.asarray(r), terminal=jnp.asarray(phi))
    if jit == "traced strategy":
        lrn = learners.pi2(cfg)
        params = lrn.default_params._replace(strategy=lrn.default_params.strategy.traced())
        new = jax.jit(lambda s, x, c, p: lrn.tell(s, x, c, p)[0])(state, samples, costs, params)
    else:
        tell = jax.jit(learner.tell, static_argnums=3) if jit else learner.tell
        new = tell(state, samples, costs, cfg)
    exp_theta, exp_goal = ref.pi2seq_update(
        theta, goal, x0, eps_theta, eps_goal, r, phi, c, h, s, r_ctrl * np.eye(cfg_d.n_basis), strategy
    )
    np.testing.assert_allclose(new.policy.theta, exp_theta, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(new.policy.goal, exp_goal, rtol=1e-8, atol=1e-10)
    assert int(new.update) == 1


def test_dmp_integrate_matches_reference(rng):
    cfg = dmp.DmpConfig(n_dims=3, n_basis=6, duration=0.8, dt=0.01)
    c, h = (np.asarray(a) for a in dmp.centers_and_widths(cfg))
    x0, g = rng.normal(size=3), rng.normal(size=3)
    theta = rng.normal(size=(3, 6)) * 50
    xs, accs = ref.dmp_integrate(x0, g, theta, c, h, cfg.duration, cfg.dt, cfg.n_steps, cfg.alpha, cfg.beta_, cfg.alpha_s)
    for f in (dmp.integrate, jax.jit(dmp.integrate, static_argnums=0)):
        tr = f(cfg, x0, g, theta)
        np.testing.assert_allclose(tr.x, xs, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(tr.xdd, accs, rtol=1e-9, atol=1e-8)


def test_projected_noise_is_the_projection_matrix(rng):
    cfg, c, h, s, theta, x0, goal, eps_theta, *_ = _setup(rng, P=1)
    R = np.diag(rng.uniform(0.5, 2.0, size=cfg.n_basis))
    G = np.array([[ref.basis_vector(s[i], c, h, x0[d], goal[0, d]) for d in range(cfg.n_dims)] for i in range(len(s))])
    got = pi2.projected_noise(dmp.kernels(cfg, dmp.phase(cfg)), R, eps_theta[:, 0])
    for k in range(eps_theta.shape[0]):
        for i in range(len(s)):
            for d in range(cfg.n_dims):
                np.testing.assert_allclose(got[k, i, d], ref.projection(G[i, d], R) @ eps_theta[k, 0, d], **TOL)


@pytest.mark.parametrize("jit", [False, True])
def test_shape_update_matrices_and_covariance_eq9_10(rng, jit):
    """Eq. 9-10 as a linear map of the noise: A_k applied to eps is the shape update, and
    sum_k A_k diag(var) A_k^T is the covariance built column by column from the loop
    transcription (the update of a unit noise on one trial, dimension and basis function)."""
    cfg, c, h, s, theta, x0, goal, eps_theta, eps_goal, r, phi = _setup(rng, P=1)
    R = np.eye(cfg.n_basis) * 0.3
    G = np.array([[ref.basis_vector(s[i], c, h, x0[d], goal[0, d]) for d in range(cfg.n_dims)] for i in range(len(s))])
    w = np.array([ref.kernels(si, c, h) for si in s])
    K, D, B = eps_theta.shape[0], cfg.n_dims, cfg.n_basis
    P = ref.probabilities(rng.uniform(0, 3, size=(K, len(s))))
    var = rng.uniform(0.5, 2.0, size=(D, B))
    want = np.zeros((D, B, B))
    for k in range(K):
        for d in range(D):
            for b in range(B):
                unit = np.zeros((K, D, B))
                unit[k, d, b] = 1.0
                col = ref.shape_update(P, unit, G, R, w)[d]
                want[d] += var[d, b] * np.outer(col, col)

    def f(P, eps, var):
        wj = dmp.kernels(cfg, dmp.phase(cfg))
        u = pi2.projection_vectors(wj, R)
        a = pi2.shape_update_matrices(P, u, wj)
        return (jnp.einsum("kjb,kdb->dj", a, eps), pi2.shape_update(P, u, pi2.noise_coefficients(wj, eps), wj),
                pi2.shape_update_covariance(P, u, wj, var))

    f = jax.jit(f) if jit else f
    linear, update, cov = f(P, eps_theta[:, 0], var)
    np.testing.assert_allclose(linear, update, **TOL)
    np.testing.assert_allclose(update, ref.shape_update(P, eps_theta[:, 0], G, R, w), **TOL)
    np.testing.assert_allclose(cov, want, **TOL)
