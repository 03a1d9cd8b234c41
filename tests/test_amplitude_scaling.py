"""Amplitude scaling of the forcing term (Eq. 2's ``(g - x0)`` or none): the DMP against a
loop-by-loop transcription under both choices, jit / vmap, the config and its deprecated
alias, the zero-amplitude check and its warning, and learning when a start equals its goal."""

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference as ref
from pi2jax import config as config_lib
from pi2jax import dmp, learner, tasks
from pi2jax.exploration import Noise
from pi2jax.strict import ConfigError
from pi2jax.tasks import toy

pytestmark = pytest.mark.medium

SCALINGS = ("amplitude", "none")


def _loop_integrate(x0, g, theta, c, h, tau, dt, n, alpha, beta, alpha_s, scaling):
    """Eq. 1-4 one dimension and one step at a time, with Eq. 2's factor (g - x0) or without
    it; returns x [T, D], a [T, D], f [T, D]."""
    D = len(x0)
    xs, accs, fs = np.zeros((n, D)), np.zeros((n, D)), np.zeros((n, D))
    for d in range(D):
        x, v, s = x0[d], 0.0, 1.0
        for i in range(n):
            if scaling == "amplitude":
                gt = ref.basis_vector(s, c, h, x0[d], g[d])
            else:  # the same basis with the amplitude factor left out
                w = ref.kernels(s, c, h)
                gt = np.array([w[j] * s / np.sum(w) for j in range(len(c))])
            f = float(np.dot(gt, theta[d]))
            a = (alpha * (beta * (g[d] - x) - tau * v) + f) / tau**2
            xs[i, d], accs[i, d], fs[i, d] = x, a, f
            v = v + dt * a
            x = x + dt * v
            s = s * np.exp(-alpha_s * dt / tau)
    return xs, accs, fs


def _case(scaling, seed=0):
    cfg = dmp.DmpConfig(n_dims=3, n_basis=6, duration=0.8, dt=0.01, scaling=scaling)
    rng = np.random.default_rng(seed)
    x0 = np.array([0.1, -0.2, 0.4])
    g = np.array([1.0, -0.2, -0.5])  # dim 1: start == goal
    theta = rng.normal(size=(3, 6)) * 40
    return cfg, x0, g, theta


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("scaling", SCALINGS)
def test_forcing_and_motion_match_the_loop_transcription(scaling):
    cfg, x0, g, theta = _case(scaling)
    c, h = (np.asarray(a) for a in dmp.centers_and_widths(cfg))
    xs, accs, fs = _loop_integrate(x0, g, theta, c, h, cfg.duration, cfg.dt, cfg.n_steps, cfg.alpha,
                                   cfg.beta_, cfg.alpha_s, scaling)
    tr = dmp.integrate(cfg, jnp.asarray(x0), jnp.asarray(g), jnp.asarray(theta))
    np.testing.assert_allclose(tr.forcing, fs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(tr.x, xs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(tr.xdd, accs, rtol=1e-10, atol=1e-10)
    if scaling == "amplitude":  # the shared transcription of the paper agrees as well
        xr, ar = ref.dmp_integrate(x0, g, theta, c, h, cfg.duration, cfg.dt, cfg.n_steps, cfg.alpha,
                                   cfg.beta_, cfg.alpha_s)
        np.testing.assert_allclose(tr.x, xr, rtol=1e-10, atol=1e-10)
        assert np.all(tr.forcing[:, 1] == 0)  # start == goal: no forcing whatever theta is
    else:
        assert np.max(np.abs(tr.forcing[:, 1])) > 1.0 and np.max(np.abs(tr.x[:, 1] - x0[1])) > 1e-3
    # basis_vector (used by the learner's projections) carries the same factor
    G = dmp.basis_vector(cfg, dmp.phase(cfg), jnp.asarray(x0), jnp.asarray(g))  # [T, D, B]
    np.testing.assert_allclose(jnp.einsum("tdb,db->td", G, theta), fs, rtol=1e-10, atol=1e-10)


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("scaling", SCALINGS)
def test_jit_and_vmap_agree_with_eager_and_a_loop(scaling):
    cfg, x0, g, _ = _case(scaling)
    thetas = jax.random.normal(jax.random.key(3), (4, 3, 6)) * 30
    goals = jnp.asarray(g) + jax.random.normal(jax.random.key(4), (4, 3)) * 0.1
    run = lambda th, gl: dmp.integrate(cfg, jnp.asarray(x0), gl, th).x  # noqa: E731
    eager = np.stack([np.asarray(run(thetas[k], goals[k])) for k in range(4)])
    np.testing.assert_allclose(jax.jit(run)(thetas[0], goals[0]), eager[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jax.vmap(run)(thetas, goals), eager, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jax.jit(jax.vmap(run))(thetas, goals), eager, rtol=1e-12, atol=1e-12)


@pytest.mark.usefixtures("x64")
def test_fit_shapes_a_zero_amplitude_dimension_only_without_scaling():
    """y goes out and back (start == goal): only scaling 'none' can reproduce it."""
    errs = {}
    for scaling in SCALINGS:
        cfg = dmp.DmpConfig(n_dims=2, n_basis=20, duration=1.0, dt=0.01, scaling=scaling)
        u = np.linspace(0.0, 1.0, cfg.n_steps)
        demo = np.stack([10 * u**3 - 15 * u**4 + 6 * u**5, 0.3 * np.sin(np.pi * u) ** 2], axis=1)
        theta = dmp.fit(cfg, jnp.asarray(demo))
        tr = dmp.integrate(cfg, jnp.asarray(demo[0]), jnp.asarray(demo[-1]), theta)
        errs[scaling] = np.max(np.abs(np.asarray(tr.x) - demo), axis=0)
    assert errs["amplitude"][1] > 0.29  # the bump is lost: y stays at 0
    assert errs["none"][1] < 0.01 and errs["none"][0] < 0.01, errs


def test_scaling_is_strict_and_the_old_flag_is_an_alias():
    with pytest.raises(ValueError, match=r"DmpConfig.scaling .*'amp'"):
        dmp.DmpConfig(n_dims=2, scaling="amp")
    with pytest.warns(DeprecationWarning, match="scale_by_amplitude"):
        old = dmp.DmpConfig(n_dims=2, scale_by_amplitude=False)
    new = dmp.DmpConfig(n_dims=2, scaling="none")
    assert old == new and hash(old) == hash(new) and old.scaling == "none"
    assert old.scale_by_amplitude is False and dmp.DmpConfig(n_dims=2).scale_by_amplitude is True
    with pytest.warns(DeprecationWarning):
        assert dmp.DmpConfig(n_dims=2, scale_by_amplitude=True).scaling == "amplitude"
    with pytest.raises(ValueError, match="scale_by_amplitude"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        dmp.DmpConfig(n_dims=2, scaling="none", scale_by_amplitude=True)
    with pytest.raises(ValueError, match="scale_by_amplitude must be true or false, got 'yes'"):
        dmp.DmpConfig(n_dims=2, scale_by_amplitude="yes")
    # replace keeps the choice (the alias is not a field)
    assert dataclasses.replace(new, n_basis=5).scaling == "none"
    assert "scale_by_amplitude" not in {f.name for f in dataclasses.fields(dmp.DmpConfig)}


def test_toy_tasks_take_scaling_from_their_config():
    assert toy.make("viapoint").dmp.scaling == "amplitude"
    for name in toy.PRESETS:
        assert toy.make(name, {"dmp_scaling": "none"}).dmp.scaling == "none"
    with pytest.raises(ConfigError, match=r"env.dmp_scaling: 'off' is not one of \['amplitude', 'none'\]"):
        toy.make("viapoint", {"dmp_scaling": "off"})
    with pytest.raises(ValueError, match="dmp_scaling must be one of .*got True"):
        toy.PointConfig(dmp_scaling=True)


# ----------------------------------------------------------------- the zero-amplitude check


def test_zero_amplitude_dims_finds_only_flat_dims_with_shape_noise():
    amp = dmp.DmpConfig(n_dims=3)
    x0, goal = np.array([0.0, 0.0, 0.5]), np.array([[1.0, 0.0, 0.5], [1.0, 0.4, 0.5]])  # P = 2
    noise = np.full((2, 3), 20.0)
    # primitive 0: y and z do not move; primitive 1 starts at goal 0 and moves y, not x or z
    assert dmp.zero_amplitude_dims(amp, x0, goal, noise) == [(0, 1), (0, 2), (1, 0), (1, 2)]
    no_noise = noise.copy()
    no_noise[:, 2] = 0.0  # no shape noise on z: nothing is wasted there
    assert dmp.zero_amplitude_dims(amp, x0, goal, no_noise) == [(0, 1), (1, 0)]
    moving = np.array([[1.0, 0.3, -0.5]])
    assert dmp.zero_amplitude_dims(amp, x0, moving, noise[:1]) == []
    assert dmp.zero_amplitude_dims(dmp.DmpConfig(n_dims=3, scaling="none"), x0, goal, noise) == []
    # per-primitive starts may be given; the tolerance is relative to the dimension's size
    starts = np.array([[0.0, 0.0, 0.5], [1.0, 0.0, 0.5]])
    assert dmp.zero_amplitude_dims(amp, starts, goal, noise) == [(0, 1), (0, 2), (1, 0), (1, 2)]
    big = dmp.DmpConfig(n_dims=1)
    assert dmp.zero_amplitude_dims(big, [100.0], [[100.05]], [1.0]) == [(0, 0)]  # 5e-4 of 100
    assert dmp.zero_amplitude_dims(big, [100.0], [[100.5]], [1.0]) == []  # 5e-3 of 100
    assert dmp.zero_amplitude_dims(big, [0.0], [[1e-5]], [1.0], tol=0.0) == []
    with pytest.raises(ValueError, match="x0 has shape"):
        dmp.zero_amplitude_dims(amp, np.zeros(2), goal, noise)


def test_amplitude_warning_names_dims_values_and_the_fix():
    cfg = dmp.DmpConfig(n_dims=2)
    msg = dmp.amplitude_warning(cfg, [0.0, 0.0], [[1.0, 0.0]], [[20.0, 20.0]], dim_names=("x", "y"),
                                field="env.dmp_scaling")
    assert msg.startswith("warning: ") and "\n" not in msg
    assert "y (x0 = 0, g = 0, shape noise 20)" in msg and "x (" not in msg
    assert "env.dmp_scaling: none" in msg and "(g - x0)" in msg
    assert dmp.amplitude_warning(cfg, [0.0, 0.0], [[1.0, 0.5]], [[20.0, 20.0]]) is None
    assert dmp.amplitude_warning(dmp.DmpConfig(n_dims=2, scaling="none"), [0.0, 0.0], [[1.0, 0.0]], 20.0) is None
    two = dmp.amplitude_warning(cfg, [0.0, 0.0], [[1.0, 0.0], [1.0, 1.0]], 20.0)
    assert "primitive 0 d1" in two and "primitive 1 d0 (x0 = 1, g = 1" in two


# ------------------------------------------------------------------------------- learning


def _learn(task, noise, n_updates, n_sessions):
    cfg = learner.LearnerConfig(dmp=task.dmp, n_primitives=task.n_primitives, n_trials=10, strategy="shape",
                                decay=0.95)

    def costs(policies):
        roll = jax.vmap(lambda p: task.rollout(p, task.contexts[0]))(policies)
        return learner.Costs(roll.immediate, roll.terminal)

    @jax.jit
    def session(key):
        state = learner.init(key, task.initial_policy(), noise, cfg)
        state, _ = jax.lax.scan(lambda st, _: (learner.step(st, costs, cfg), None), state, None, length=n_updates)
        return state.policy

    policies = jax.vmap(session)(jax.random.split(jax.random.key(0), n_sessions))
    paths = jax.vmap(lambda th, g: dmp.integrate_sequence(task.dmp, task.x0, g, th).x)(policies.theta, policies.goal)
    metrics = jax.vmap(lambda p: task.rollout(p, task.contexts[0]).metrics)(policies)
    return np.asarray(paths), {k: np.asarray(v) for k, v in metrics.items()}


@pytest.mark.slow  # two toy trainings
def test_start_equal_to_goal_learns_only_without_scaling_and_the_warning_says_so():
    """reach_obstacle: y starts and ends at 0, the disc sits on the straight line."""
    tasks.register("reach_obstacle", toy.reach_obstacle)
    out = {}
    for scaling in SCALINGS:
        exp = config_lib.build(config_lib.from_mapping({
            "name": "t", "env": {"name": "reach_obstacle", **({"dmp_scaling": scaling} if scaling == "none" else {})},
            "exploration": {"shape_noise": [20.0]}}))
        assert len(exp.warnings) <= 1  # config.build runs the check; the trainer and --check print it
        warning = exp.warnings[0] if exp.warnings else None
        paths, metrics = _learn(exp.task, Noise(jnp.asarray(exp.noise.shape), jnp.asarray(exp.noise.goal)), 40, 3)
        out[scaling] = (warning, paths, metrics)
    warning, paths, metrics = out["amplitude"]
    # amplitude by default (stated, it is a choice: no warning, tests/test_first_hour.py)
    assert warning is not None and "point position y unshapeable" in warning and "env.dmp_scaling" in warning
    assert np.all(paths[..., 1] == 0)  # y never leaves the line: its noise had no effect
    assert np.all(metrics["success"] == 0)
    warning, paths, metrics = out["none"]
    assert warning is None
    assert np.all(np.max(np.abs(paths[..., 1]), axis=(1, 2)) > 0.15)  # around the disc (r = 0.2)
    assert np.all(metrics["obstacle"] < 0.1 * out["amplitude"][2]["obstacle"]), (metrics, out["amplitude"][2])


def test_amplitude_warning_says_where_only_the_explored_goal_gives_an_amplitude():
    cfg = dmp.DmpConfig(n_dims=2)
    msg = dmp.amplitude_warning(cfg, [0.0, 0.0], [[1.0, 0.0]], 20.0, goal_noise=[[0.0, 0.05]])
    assert "d1 (x0 = 0, g = 0, shape noise 20, goal noise 0.05: only the goal's exploration scales it)" in msg
    assert "goal noise" not in dmp.amplitude_warning(cfg, [0.0, 0.0], [[1.0, 0.0]], 20.0)
    with pytest.raises(ValueError, match="dim_names has 1 names for D = 2"):
        dmp.amplitude_warning(cfg, [0.0, 0.0], [[1.0, 0.0]], 20.0, dim_names=("x",))
