"""DMP behaviour: convergence, demonstration fitting, step == integrate, goal shifts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import dmp


pytestmark = pytest.mark.usefixtures("x64")


def _two_segment_demo(cfg):
    """3 s reach (min-jerk) then 1 s closing on other dims, like the grasp demo (Sec. IV-A)."""
    n_reach = int(0.75 * cfg.n_steps)
    reach = dmp.minimum_jerk(jnp.zeros(3), jnp.array([0.5, 0.3, -0.2]), n_reach)
    reach = jnp.concatenate([reach, jnp.tile(reach[-1:], (cfg.n_steps - n_reach, 1))])
    close = dmp.minimum_jerk(jnp.zeros(1), jnp.array([1.2]), cfg.n_steps - n_reach)
    close = jnp.concatenate([jnp.zeros((n_reach, 1)), close])
    return jnp.concatenate([reach, close], axis=1)


def test_converges_to_goal_without_forcing():
    cfg = dmp.DmpConfig(n_dims=2, duration=1.0, dt=0.005)
    tr = dmp.integrate(cfg, jnp.array([0.0, 1.0]), jnp.array([2.0, -1.0]), jnp.zeros((2, 20)), n_steps=2 * cfg.n_steps)
    np.testing.assert_allclose(tr.x[-1], [2.0, -1.0], atol=1e-4)
    np.testing.assert_allclose(tr.xd[-1], 0.0, atol=1e-3)


def test_converges_to_goal_with_forcing():
    cfg = dmp.DmpConfig(n_dims=2, duration=1.0, dt=0.005)
    theta = jax.random.normal(jax.random.key(0), (2, 20)) * 100
    tr = dmp.integrate(cfg, jnp.zeros(2), jnp.ones(2), theta, n_steps=8 * cfg.n_steps)
    np.testing.assert_allclose(tr.x[-1], 1.0, atol=1e-3)


def test_reproduces_demonstration():
    """Error bound: max |x - x_demo| < 1 % of the largest amplitude (1.2), here for a 4 s
    two-segment demonstration whose second segment happens while the phase is small."""
    cfg = dmp.DmpConfig(n_dims=4, n_basis=20, duration=4.0, dt=0.01)
    demo = _two_segment_demo(cfg)
    theta = dmp.fit(cfg, demo)
    tr = dmp.integrate(cfg, demo[0], demo[-1], theta)
    err = float(jnp.max(jnp.abs(tr.x - demo)))
    assert err < 0.012, err
    # a single smooth min-jerk reach is reproduced more tightly (< 0.2 % of amplitude)
    cfg2 = dmp.DmpConfig(n_dims=2, n_basis=20, duration=4.0, dt=0.01)
    demo1 = dmp.minimum_jerk(jnp.zeros(2), jnp.array([1.0, -0.5]), cfg2.n_steps)
    tr1 = dmp.integrate(cfg2, demo1[0], demo1[-1], dmp.fit(cfg2, demo1))
    assert float(jnp.max(jnp.abs(tr1.x - demo1))) < 2e-3


def test_zero_amplitude_dimension_gets_zero_theta():
    cfg = dmp.DmpConfig(n_dims=2, n_basis=8, duration=1.0, dt=0.01)
    demo = dmp.minimum_jerk(jnp.array([0.0, 0.3]), jnp.array([1.0, 0.3]), cfg.n_steps)
    theta = dmp.fit(cfg, demo)
    assert np.all(np.isfinite(theta)) and np.all(theta[1] == 0)


def test_step_repeated_equals_integrate():
    cfg = dmp.DmpConfig(n_dims=3, n_basis=10, duration=0.5, dt=0.01, alpha_g=15.0)
    key = jax.random.key(1)
    x0, g = jnp.array([0.1, 0.2, 0.3]), jnp.array([1.0, -1.0, 0.5])
    theta = jax.random.normal(key, (3, 10)) * 30
    coupling = jax.random.normal(jax.random.key(2), (cfg.n_steps, 3))
    tr = dmp.integrate(cfg, x0, g, theta, coupling)
    state = dmp.init_state(cfg, x0, g)
    xs, accs = [], []
    for i in range(cfg.n_steps):
        state, out = dmp.step(cfg, x0, g, theta, state, coupling[i])
        xs.append(out.x)
        accs.append(out.a)
    np.testing.assert_allclose(np.stack(xs), tr.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.stack(accs), tr.xdd, rtol=1e-12, atol=1e-12)


def test_coupling_term_adds_acceleration():
    cfg = dmp.DmpConfig(n_dims=1, n_basis=5, duration=1.0, dt=0.01)
    zero = dmp.integrate(cfg, jnp.zeros(1), jnp.ones(1), jnp.zeros((1, 5)))
    push = dmp.integrate(cfg, jnp.zeros(1), jnp.ones(1), jnp.zeros((1, 5)), jnp.full((cfg.n_steps, 1), 2.0))
    np.testing.assert_allclose(push.xdd[0] - zero.xdd[0], 2.0)
    assert float(push.x[-1, 0]) > float(zero.x[-1, 0])


def test_moving_the_goal_moves_the_end_point():
    cfg = dmp.DmpConfig(n_dims=2, n_basis=10, duration=1.0, dt=0.01)
    demo = dmp.minimum_jerk(jnp.zeros(2), jnp.ones(2), cfg.n_steps)
    theta = dmp.fit(cfg, demo)
    a = dmp.integrate(cfg, jnp.zeros(2), jnp.ones(2), theta, n_steps=3 * cfg.n_steps)
    b = dmp.integrate(cfg, jnp.zeros(2), jnp.array([1.5, 0.8]), theta, n_steps=3 * cfg.n_steps)
    np.testing.assert_allclose(a.x[-1], [1.0, 1.0], atol=2e-3)
    np.testing.assert_allclose(b.x[-1], [1.5, 0.8], atol=2e-3)


def test_goal_system_converges_to_goal():
    cfg = dmp.DmpConfig(n_dims=1, n_basis=5, duration=1.0, dt=0.01, alpha_g=20.0)
    tr = dmp.integrate(cfg, jnp.zeros(1), jnp.ones(1), jnp.zeros((1, 5)), n_steps=3 * cfg.n_steps)
    np.testing.assert_allclose(tr.x[-1], 1.0, atol=1e-3)
    instant = dmp.integrate(dmp.DmpConfig(n_dims=1, n_basis=5, duration=1.0, dt=0.01), jnp.zeros(1), jnp.ones(1), jnp.zeros((1, 5)))
    assert float(tr.x[10, 0]) < 0.6 * float(instant.x[10, 0])  # slower start than the instantaneous goal


def test_bad_config_names_field():
    with pytest.raises(ValueError, match="n_basis"):
        dmp.DmpConfig(n_dims=2, n_basis=0)
    with pytest.raises(ValueError, match="dt"):
        dmp.DmpConfig(n_dims=2, dt=-0.1)
    with pytest.raises(ValueError, match="x_demo"):
        dmp.fit(dmp.DmpConfig(n_dims=2, duration=1.0, dt=0.1), jnp.zeros((5, 2)))


def test_integrate_sequence_chains_goals():
    cfg = dmp.DmpConfig(n_dims=2, n_basis=5, duration=1.0, dt=0.01)
    goals = jnp.array([[1.0, 0.0], [1.0, 1.0]])
    tr = dmp.integrate_sequence(cfg, jnp.zeros(2), goals, jnp.zeros((2, 2, 5)))
    np.testing.assert_allclose(tr.x[1, 0], goals[0])
    np.testing.assert_allclose(tr.x[1, -1], goals[1], atol=0.02)
