"""Learners beyond the paper (PI^BB, covariance adaptation, the evosax baseline) against
loop transcriptions of their published equations (tests/reference.py), in float64, with and
without jit, vmap against a Python loop; and the default learner left as it was."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference as ref
from pi2jax import checkpoint, config as config_lib, dmp, exploration, learner, pi2, tasks
from pi2jax.exploration import Covariance, Noise

TOL = dict(rtol=1e-9, atol=1e-11)

pytestmark = [pytest.mark.medium, pytest.mark.usefixtures("x64")]


@pytest.fixture(params=[0, 1, 2])
def rng(request):
    """Fresh random inputs per test: the seed mixes the test's name with the parameter."""
    name = request.node.name
    return np.random.default_rng([request.param, sum(map(ord, name))])


def _setup(rng, K=6, P=2, D=2, B=4, T=12):
    cfg = dmp.DmpConfig(n_dims=D, n_basis=B, duration=T * 0.05, dt=0.05)
    c, h = (np.asarray(a) for a in dmp.centers_and_widths(cfg))
    s = np.asarray(dmp.phase(cfg))
    theta = rng.normal(size=(P, D, B)) * 10
    goal = rng.uniform(0.5, 2.0, size=(P, D)) * rng.choice([-1, 1], size=(P, D))
    eps_theta = rng.normal(size=(K, P, D, B)) * 3
    eps_goal = rng.normal(size=(K, P, D)) * 0.1
    r = rng.uniform(0, 1, size=(K, P, T))
    phi = rng.uniform(0, 2, size=(K, P))
    return cfg, c, h, s, theta, goal, eps_theta, eps_goal, r, phi


def _random_psd(rng, B, scale=1.0):
    a = rng.normal(size=(B, B)) * scale
    return a @ a.T + 0.1 * np.eye(B)


def _maybe_jit(f, jit, **kw):
    return jax.jit(f, **kw) if jit else f


# ------------------------------------------------------------------------------ equations


@pytest.mark.parametrize("jit", [False, True])
def test_episode_update_is_pibb(rng, jit):
    P0 = ref.probabilities(rng.uniform(0, 3, size=(7, 1)))[:, 0]
    eps = rng.normal(size=(7, 3, 5))
    got = _maybe_jit(pi2.episode_update, jit)(P0, eps)
    np.testing.assert_allclose(got, ref.pibb_update(P0, eps), **TOL)


@pytest.mark.parametrize("n_steps", [1, 9])
@pytest.mark.parametrize("jit", [False, True])
def test_covariance_estimate_is_pi2_cma(rng, n_steps, jit):
    K, D, B = 6, 3, 4
    P = ref.probabilities(rng.uniform(0, 3, size=(K, n_steps)))
    eps = rng.normal(size=(K, D, B)) * 2
    got = _maybe_jit(pi2.covariance_estimate, jit)(P, eps)
    for d in range(D):
        np.testing.assert_allclose(got[d], ref.pi2_cma_covariance(P, eps[:, d]), **TOL)


@pytest.mark.parametrize("diagonal", [False, True])
@pytest.mark.parametrize("rate,low,high", [(1.0, 0.0, None), (0.3, 0.5, None), (0.6, 0.2, 0.8), (1.0, 1.5, 2.0)])
@pytest.mark.parametrize("jit", [False, True])
def test_adapted_covariance_is_dmpbbo_covar_adaptation(rng, diagonal, rate, low, high, jit):
    P, D, B = 2, 3, 4
    old = np.stack([[_random_psd(rng, B) for _ in range(D)] for _ in range(P)])
    est = np.stack([[_random_psd(rng, B, 1.5) for _ in range(D)] for _ in range(P)])
    init_std = rng.uniform(0.5, 2.0, size=(P, D))
    goal_old, goal_est = rng.uniform(0.1, 1, size=(P, D)), rng.uniform(0.1, 2, size=(P, D))
    covar_init = exploration.initial_covariance(Noise(shape=jnp.asarray(init_std), goal=jnp.asarray(init_std)), B, True)

    def f(old, est, goal_old, goal_est, covar_init):
        return exploration.adapted_covariance(
            Covariance(old, goal_old), Covariance(est, goal_est), covar_init, rate, diagonal, low, high
        )

    got = _maybe_jit(f, jit)(old, est, goal_old, goal_est, covar_init)
    for p in range(P):
        for d in range(D):
            want = ref.covariance_adaptation(
                old[p, d], est[p, d], np.asarray(covar_init.shape[p, d]), rate, diagonal, low, high
            )
            np.testing.assert_allclose(got.shape[p, d], want, **TOL)
            want_g = ref.covariance_adaptation(
                goal_old[p, d, None, None], goal_est[p, d, None, None], init_std[p, d, None, None] ** 2, rate, False, low, high
            )
            np.testing.assert_allclose(got.goal[p, d], want_g[0, 0], **TOL)
            assert np.all(np.linalg.eigvalsh(np.asarray(got.shape[p, d])) > -1e-12)


def test_samples_follow_the_covariance(rng):
    P, D, B, n = 1, 2, 3, 200_000
    C = np.stack([[_random_psd(rng, B) for _ in range(D)] for _ in range(P)])
    C[0, 1] = 0.0  # a dimension that is not explored samples exact zeros
    goal_var = np.array([[0.25, 0.0]])
    eps_theta, eps_goal = exploration.sample_covariance(jax.random.key(3), Covariance(jnp.asarray(C), jnp.asarray(goal_var)), n)
    emp = np.einsum("kb,kc->bc", np.asarray(eps_theta[:, 0, 0]), np.asarray(eps_theta[:, 0, 0])) / n
    np.testing.assert_allclose(emp, C[0, 0], atol=0.03 * np.abs(C[0, 0]).max())
    assert np.all(eps_theta[:, 0, 1] == 0) and np.all(eps_goal[:, 0, 1] == 0)
    np.testing.assert_allclose(np.var(np.asarray(eps_goal[:, 0, 0])), 0.25, rtol=0.02)


# ------------------------------------------------------------------------------ whole updates


def _learner_case(rng, strategy, **fields):
    cfg_d, c, h, s, theta, goal, eps_theta, eps_goal, r, phi = _setup(rng)
    K, P = eps_theta.shape[:2]
    if strategy == "goal":
        eps_theta = np.zeros_like(eps_theta)
    if strategy == "shape":
        eps_goal = np.zeros_like(eps_goal)
    r_ctrl = 1e-3
    cfg = learner.LearnerConfig(dmp=cfg_d, n_primitives=P, n_trials=K, strategy=strategy, control_cost=r_ctrl, **fields)
    policy = learner.Policy(theta=jnp.asarray(theta), goal=jnp.asarray(goal))
    noise = Noise(shape=jnp.asarray(rng.uniform(1, 3, (P, cfg_d.n_dims))), goal=jnp.asarray(rng.uniform(0.05, 0.2, (P, cfg_d.n_dims))))
    state = learner.init(jax.random.key(0), policy, noise, cfg)
    if cfg.adapts_covariance:  # a covariance with correlations, as after some updates
        B, D = cfg_d.n_basis, cfg_d.n_dims
        cov = np.stack([[_random_psd(rng, B) for _ in range(D)] for _ in range(P)])
        state = state._replace(covar=Covariance(jnp.asarray(cov), jnp.asarray(rng.uniform(0.01, 0.05, (P, D)))))
    eps = learner.Policy(theta=jnp.asarray(eps_theta), goal=jnp.asarray(eps_goal))
    samples = learner.Samples(policy=jax.tree.map(lambda m, e: m[None] + e, policy, eps), eps=eps)
    costs = learner.Costs(immediate=jnp.asarray(r), terminal=jnp.asarray(phi))
    args = (theta, goal, np.zeros(cfg_d.n_dims), eps_theta, eps_goal, r, phi, c, h, s, r_ctrl * np.eye(cfg_d.n_basis))
    return cfg, state, samples, costs, args


def _reference_covariance(state, cfg, Ps, Pg, eps_theta, eps_goal):
    """PI²-CMA / dmpbbo covariance of the next state: Ps [P, K, T'] shape probs, Pg [K, P]."""
    P, D = state.policy.goal.shape
    init = exploration.initial_covariance(state.noise_init, cfg.dmp.n_basis, True)
    shape, goal = np.zeros(state.covar.shape.shape), np.zeros(state.covar.goal.shape)
    args = (cfg.covariance_rate, cfg.covariance == "diagonal", cfg.covariance_min, cfg.covariance_max)
    for p in range(P):
        for d in range(D):
            old, g_old = np.asarray(state.covar.shape[p, d]), np.asarray(state.covar.goal[p, d])
            shape[p, d] = old  # a part the strategy does not learn keeps its covariance
            if cfg.explores_shape:
                est = ref.pi2_cma_covariance(Ps[p], eps_theta[:, p, d])
                shape[p, d] = ref.covariance_adaptation(old, est, np.asarray(init.shape[p, d]), *args)
            goal[p, d] = g_old
            if cfg.explores_goal:
                g_est = ref.pi2_cma_covariance(Pg[:, p, None], eps_goal[:, p, d, None])
                goal[p, d] = ref.covariance_adaptation(
                    g_old[None, None], g_est, np.asarray(init.goal[p, d])[None, None], args[0], False, *args[2:]
                )[0, 0]
    return shape, goal


@pytest.mark.parametrize("strategy", ["shape", "goal", "greedy", "sequence"])
@pytest.mark.parametrize("jit", [False, pytest.param(True, marks=pytest.mark.slow)])  # jitted: the slow tier
def test_pibb_update_matches_reference(rng, strategy, jit):
    cfg, state, samples, costs, args = _learner_case(rng, strategy, weighting="pibb")
    new = _maybe_jit(learner.tell, jit, static_argnums=3)(state, samples, costs, cfg)
    exp_theta, exp_goal, _, _ = ref.pibb_seq_update(*args, strategy)
    np.testing.assert_allclose(new.policy.theta, exp_theta, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(new.policy.goal, exp_goal, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(new.noise.shape, exploration.decayed(state.noise_init, cfg.decay, state.update + 1).shape, **TOL)


@pytest.mark.parametrize("weighting", ["pi2", "pibb"])
@pytest.mark.parametrize("mode,rate,low,high", [("full", 1.0, 0.0, None), ("full", 0.4, 0.1, 3.0), ("diagonal", 0.3, 0.2, None)])
@pytest.mark.parametrize("strategy", ["shape", "goal", "sequence"])
@pytest.mark.parametrize("jit", [False, pytest.param(True, marks=pytest.mark.slow)])  # jitted: the slow tier
def test_covariance_adaptation_update_matches_reference(rng, weighting, mode, rate, low, high, strategy, jit):
    fields = dict(weighting=weighting, covariance=mode, covariance_rate=rate, covariance_min=low, covariance_max=high)
    cfg, state, samples, costs, args = _learner_case(rng, strategy, **fields)
    new = _maybe_jit(learner.tell, jit, static_argnums=3)(state, samples, costs, cfg)
    if weighting == "pi2":  # the mean: the paper's PI² (Eq. 7-11, 14-22), unchanged
        exp_theta, exp_goal = ref.pi2seq_update(*args, strategy)
        Ps = ref.per_step_probabilities(*args[:4], *args[5:])
        _, _, _, Pg = ref.pibb_seq_update(*args, strategy)
    else:
        exp_theta, exp_goal, Ps0, Pg = ref.pibb_seq_update(*args, strategy)
        Ps = np.transpose(Ps0)[:, :, None]  # [P, K, 1]
    np.testing.assert_allclose(new.policy.theta, exp_theta, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(new.policy.goal, exp_goal, rtol=1e-8, atol=1e-10)
    exp_shape, exp_goal_var = _reference_covariance(state, cfg, Ps, Pg, args[3], args[4])
    np.testing.assert_allclose(new.covar.shape, exp_shape, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(new.covar.goal, exp_goal_var, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(new.noise.shape, np.sqrt(np.mean(np.diagonal(exp_shape, axis1=-2, axis2=-1), -1)), **TOL)


def test_no_valid_trial_keeps_the_covariance(rng):
    cfg, state, samples, costs, _ = _learner_case(rng, "sequence", weighting="pibb", covariance="full")
    bad = costs._replace(terminal=jnp.full_like(costs.terminal, jnp.nan))
    new = learner.tell(state, samples, bad, cfg)
    np.testing.assert_array_equal(new.covar.shape, state.covar.shape)
    np.testing.assert_array_equal(new.policy.theta, state.policy.theta)


# ------------------------------------------------------------------------------ learner API


VARIANTS = [
    dict(weighting="pibb"),
    dict(covariance="full", covariance_rate=0.5),
    dict(weighting="pibb", covariance="diagonal", covariance_rate=0.3),
    dict(weighting="pibb", covariance="full", covariance_rate=0.3, reuse="best", n_reuse=2),
]


def _api_setup(fields, P=2, D=2, B=4, T=10, K=5):
    d = dmp.DmpConfig(n_dims=D, n_basis=B, duration=T * 0.05, dt=0.05)
    cfg = learner.LearnerConfig(dmp=d, n_primitives=P, n_trials=K, strategy="sequence", control_cost=1e-3, **fields)
    rng = np.random.default_rng(7)
    policy = learner.Policy(theta=jnp.asarray(rng.normal(size=(P, D, B)) * 5), goal=jnp.asarray(rng.normal(size=(P, D)) + 2))
    noise = Noise(shape=jnp.full((P, D), 2.0), goal=jnp.full((P, D), 0.3))

    def cost_fn(pol):  # a smooth cost of the parameters, immediate [K, P, T], terminal [K, P]
        imm = jnp.broadcast_to(jnp.sum(pol.theta**2, axis=-1).mean(-1)[..., None] * 1e-2, pol.theta.shape[:2] + (T,))
        return learner.Costs(immediate=imm, terminal=jnp.sum((pol.goal - 1.0) ** 2, -1))

    return cfg, policy, noise, cost_fn


@pytest.mark.parametrize("fields", [VARIANTS[0], *(pytest.param(v, marks=pytest.mark.slow) for v in VARIANTS[1:])])
def test_step_jit_and_vmap_match_loop(fields):
    cfg, policy, noise, cost_fn = _api_setup(fields)
    keys = jax.random.split(jax.random.key(5), 3)

    def run(key, n=4):
        state = learner.init(key, policy, noise, cfg)
        for _ in range(n):
            state = learner.step(state, cost_fn, cfg)
        return state

    def scanned(key, n=4):
        state = learner.init(key, policy, noise, cfg)
        return jax.lax.scan(lambda s, _: (learner.step(s, cost_fn, cfg), None), state, None, n)[0]

    loop = [run(k) for k in keys]
    jitted = [jax.jit(run)(k) for k in keys]
    batched = jax.jit(jax.vmap(scanned))(keys)
    for i, want in enumerate(loop):
        for a, b in ((jitted[i], want), (jax.tree.map(lambda x: x[i], batched), want)):
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
                if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
                    x, y = jax.random.key_data(x), jax.random.key_data(y)
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-10)
    assert want.covar.shape.shape == (2, 2, 4, 4) if cfg.adapts_covariance else want.covar is None


def test_default_state_and_checkpoint_unchanged():
    """The paper's learner stores no covariance: its checkpoint holds the same arrays as before."""
    cfg, policy, noise, cost_fn = _api_setup({})
    state = learner.step(learner.init(jax.random.key(0), policy, noise, cfg), cost_fn, cfg)
    names = set(checkpoint.to_arrays(state))
    assert not any(n.startswith(("covar", "baseline")) for n in names)
    assert names == {"policy.theta", "policy.goal", "noise.shape", "noise.goal", "noise_init.shape",
                     "noise_init.goal", "update", "key", "buffer.mean.theta", "buffer.mean.goal",
                     "buffer.noise.shape", "buffer.noise.goal"}
    back = checkpoint.from_arrays(checkpoint.to_arrays(state), state)
    assert jax.tree.structure(back) == jax.tree.structure(state)


@pytest.mark.parametrize("fields", [VARIANTS[1], *(pytest.param(v, marks=pytest.mark.slow) for v in VARIANTS[2:])])
def test_covariance_state_checkpoints_bitwise(fields):
    cfg, policy, noise, cost_fn = _api_setup(fields)
    state = learner.step(learner.init(jax.random.key(0), policy, noise, cfg), cost_fn, cfg)
    arrays = checkpoint.to_arrays(state)
    assert arrays["covar.shape"].shape == (2, 2, 4, 4)
    back = checkpoint.from_arrays(arrays, learner.init(jax.random.key(1), policy, noise, cfg))
    nxt_a, nxt_b = learner.step(state, cost_fn, cfg), learner.step(back, cost_fn, cfg)
    for x, y in zip(jax.tree.leaves(nxt_a), jax.tree.leaves(nxt_b)):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    "fields,match",
    [
        (dict(weighting="pi3"), "weighting"),
        (dict(covariance="eigen"), "covariance"),
        (dict(covariance_rate=0.0), "covariance_rate"),
        (dict(covariance_min=-1.0), "covariance_min"),
        (dict(covariance_min=2.0, covariance_max=1.0), "covariance_max"),
        (dict(covariance="full", reuse="importance"), "importance"),
        (dict(optimizer="cma_es", covariance="full"), "optimizer"),
        (dict(optimizer="nelder_mead"), "optimizer"),
    ],
)
def test_config_checks(fields, match):
    with pytest.raises(ValueError, match=match):
        learner.LearnerConfig(dmp=dmp.DmpConfig(n_dims=1), **fields)


def test_yaml_exposes_the_new_fields(configs_dir):
    cfg = config_lib.load(
        configs_dir / "test_viapoint.yaml",
        ["learner.weighting=pibb", "learner.covariance=diagonal", "learner.covariance_rate=0.3", "learner.covariance_max=4"],
    )
    exp = config_lib.build(cfg)
    assert (exp.learner.weighting, exp.learner.covariance, exp.learner.covariance_rate) == ("pibb", "diagonal", 0.3)
    assert config_lib.to_dict(cfg)["learner"]["covariance_max"] == 4.0
    with pytest.raises(config_lib.ConfigError, match="covariance"):
        config_lib.build(config_lib.load(configs_dir / "test_viapoint.yaml", ["learner.covariance=eigen"]))


def _viapoint_costs(fields, n_updates, sigma=20.0, n_sessions=3):
    task = tasks.make("viapoint", dict(n_basis=5, dt=0.02))
    cfg = learner.LearnerConfig(dmp=task.dmp, n_trials=10, strategy="shape", decay=0.95, **fields)
    noise = Noise(shape=jnp.full((1, 2), sigma), goal=jnp.zeros((1, 2)))

    def cost_fn(pol):
        r = jax.vmap(lambda p: task.rollout(p, task.contexts[0]))(pol)
        return learner.Costs(r.immediate, r.terminal)

    def total(pol):
        r = task.rollout(pol, task.contexts[0])
        return jnp.sum(r.immediate) + jnp.sum(r.terminal)

    def session(key):
        state = learner.init(key, task.initial_policy(), noise, cfg)
        state = jax.lax.scan(lambda s, _: (learner.step(s, cost_fn, cfg), None), state, None, n_updates)[0]
        return total(task.initial_policy()), total(state.policy)

    return jax.jit(jax.vmap(session))(jax.random.split(jax.random.key(0), n_sessions))


@pytest.mark.parametrize("fields", [dict(weighting="pibb", covariance="diagonal", covariance_rate=0.3),
                                    dict(weighting="pibb", covariance="full", covariance_rate=0.3)])
@pytest.mark.slow  # a learning study
def test_covariance_adaptation_learns_the_viapoint(fields):
    before, after = _viapoint_costs(fields, 40)
    assert np.all(np.asarray(after) < 0.2 * np.asarray(before))


# ------------------------------------------------------------------------------ evosax baseline


@pytest.mark.parametrize("name", ["cma_es", "sep_cma_es"])
def test_evosax_baseline_learns_and_batches(name):
    pytest.importorskip("evosax")
    before, after = _viapoint_costs(dict(optimizer=name), 40)
    assert np.all(np.asarray(after) < 0.2 * np.asarray(before))


@pytest.mark.parametrize("name,n_same", [pytest.param("sep_cma_es", 3, marks=pytest.mark.slow), ("cma_es", 1)])
def test_evosax_baseline_jit_vmap_loop_and_checkpoint(name, n_same):
    """jit == vmap == loop, over 3 updates for Sep_CMA_ES but one for CMA_ES: evosax's
    CMA_ES samples with the eigenvectors of C, whose signs the eigensolver picks anew in
    each compiled program (batched or not): same distribution, other samples."""
    pytest.importorskip("evosax")
    cfg, policy, noise, cost_fn = _api_setup(dict(optimizer=name))
    keys = jax.random.split(jax.random.key(2), 2)

    def run(key, n=n_same):
        state = learner.init(key, policy, noise, cfg)
        for _ in range(n):
            state = learner.step(state, cost_fn, cfg)
        return state

    loop = [run(k) for k in keys]
    for batched in (jax.vmap(run)(keys), jax.jit(jax.vmap(run))(keys)):
        for i, want in enumerate(loop):
            np.testing.assert_allclose(batched.policy.theta[i], want.policy.theta, rtol=1e-9, atol=1e-10)
            np.testing.assert_allclose(batched.policy.goal[i], want.policy.goal, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(jax.jit(run)(keys[0]).policy.theta, loop[0].policy.theta, rtol=1e-9, atol=1e-10)
    assert int(loop[0].update) == n_same and loop[0].noise.shape.shape == (2, 2)
    batched = jax.jit(jax.vmap(lambda k: run(k, 3)))(keys)
    arrays = checkpoint.to_arrays(batched)
    assert any(k.startswith("es.") for k in arrays)
    back = checkpoint.from_arrays(arrays, jax.vmap(lambda k: learner.init(k, policy, noise, cfg))(keys))
    a = jax.vmap(lambda s: learner.step(s, cost_fn, cfg))(batched)
    b = jax.vmap(lambda s: learner.step(s, cost_fn, cfg))(back)
    np.testing.assert_array_equal(a.policy.theta, b.policy.theta)


def test_switching_covariance_or_optimizer_on_resume_is_a_config_error(tmp_path):
    from pi2jax.strict import ConfigError
    from pi2jax.trainer import train

    from toyrun import TEST_CONFIG

    out = tmp_path / "run"
    # a run as train.py makes it, in float32 (this module's tests are float64 otherwise; a
    # float32 toy policy traced under x64 after the C MuJoCo tests in the same process meets
    # float64 DMP constants)
    with jax.enable_x64(False):
        train(TEST_CONFIG, out_dir=out, overrides=["run.n_updates=2", "run.plots=false"])
        for change in ("learner.covariance=diagonal", "learner.optimizer=sep_cma_es"):
            with pytest.raises(ConfigError, match=f"shape of the learner state: .*{change.split('=')[0]}"):
                train(None, out_dir=out, resume=True, overrides=[change, "run.n_updates=3"])
