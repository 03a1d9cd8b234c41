"""What the exploration decay multiplies (``decay_of``): the standard deviation (``sigma_u =
gamma^u sigma_0``) or the variance (``sigma_u^2 = gamma^u sigma_0^2``, the paper's ``Sigma =
gamma^u Sigma_init`` with Sigma a variance, the default), on the magnitudes exactly and on
the sampled noise."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from pi2jax import config as C
from pi2jax import dmp, exploration, learner, resume
from pi2jax.exploration import Noise, Schedule
from pi2jax.strict import ConfigError

pytestmark = [pytest.mark.medium, pytest.mark.usefixtures("x64")]

REPO = Path(__file__).resolve().parent.parent
GAMMA = 0.85
NOISE0 = Noise(shape=np.array([[3.0, 15.0]]), goal=np.array([[0.03, 0.07]]))  # float64


@pytest.mark.parametrize("decay", [GAMMA, Schedule.exponential(GAMMA), lambda u: GAMMA**u], ids=["gamma", "named", "function"])
def test_decayed_magnitudes_exactly(decay):
    for u in range(11):
        std = exploration.decayed(NOISE0, decay, jnp.asarray(u), "std")
        var = exploration.decayed(NOISE0, decay, jnp.asarray(u), "variance")
        for field in ("shape", "goal"):
            x0 = np.asarray(getattr(NOISE0, field))
            np.testing.assert_allclose(getattr(std, field), x0 * GAMMA**u, rtol=1e-14)
            np.testing.assert_allclose(getattr(var, field), x0 * GAMMA ** (u / 2), rtol=1e-13)
            # the variance reading: the variance is gamma^u times the initial variance
            np.testing.assert_allclose(np.asarray(getattr(var, field)) ** 2, x0**2 * GAMMA**u, rtol=1e-13)
    # the grasp's figures: after 10 updates 0.197 (std) against 0.444 (variance) of sigma_0
    assert round(float(exploration.decay_factor(GAMMA, jnp.asarray(10), "std")), 3) == 0.197
    assert round(float(exploration.decay_factor(GAMMA, jnp.asarray(10), "variance")), 3) == 0.444


def test_any_schedule_scales_the_variance_under_variance():
    sched = Schedule.cosine(steps=6, end=0.1)
    for u in range(8):
        f = float(optax.cosine_decay_schedule(1.0, 6, alpha=0.1)(u))
        np.testing.assert_allclose(exploration.decay_factor(sched, jnp.asarray(u), "std"), f, rtol=1e-6)
        np.testing.assert_allclose(exploration.decay_factor(sched, jnp.asarray(u), "variance"), np.sqrt(f), rtol=1e-6)
    with pytest.raises(ValueError, match="decay_of must be one of"):
        exploration.decay_factor(GAMMA, jnp.asarray(1), "var")


def _cfg(decay_of, **kw):
    fields = dict(dmp=dmp.DmpConfig(n_dims=2, n_basis=5, dt=0.1), n_trials=4000, decay=GAMMA, decay_of=decay_of)
    return learner.LearnerConfig(**{**fields, **kw})


def _costs(samples):
    """Cheap finite costs of K trials (any will do: the decay does not depend on them)."""
    k = samples.policy.goal.shape[0]
    total = jnp.sum(samples.eps.theta**2, axis=(2, 3))  # [K, P]
    return learner.Costs(immediate=jnp.zeros((k, 1, 10)) + total[:, :, None], terminal=jnp.zeros((k, 1)))


@jax.jit
def _after(state, cfg):
    """The state after 10 updates and the exploration ask draws then."""
    def one(s, _):
        samples, s = learner.ask(s, cfg)
        return learner.tell(s, samples, _costs(samples), cfg), None

    state = jax.lax.scan(one, state, None, length=10)[0]
    return state, learner.ask(state, cfg)[0]


def test_sampled_noise_after_u_updates():
    policy = learner.Policy(theta=jnp.zeros((1, 2, 5)), goal=jnp.zeros((1, 2)))
    for decay_of, factor in (("std", GAMMA**10), ("variance", GAMMA**5)):
        cfg = _cfg(decay_of)
        state = learner.init(jax.random.key(0), policy, NOISE0, cfg)
        state, samples = _after(state, cfg)
        assert int(state.update) == 10
        # the magnitudes: exactly those of exploration.decayed at the int32 update count, whose
        # factor is float32 (u / 1 of an int32, as optax computes it), so gamma^u to 1e-6
        want = exploration.decayed(NOISE0, GAMMA, jnp.asarray(10, jnp.int32), decay_of)
        np.testing.assert_array_equal(state.noise.shape, want.shape)
        np.testing.assert_array_equal(state.noise.goal, want.goal)
        np.testing.assert_allclose(state.noise.shape, NOISE0.shape * factor, rtol=1e-6)
        np.testing.assert_allclose(state.noise.goal, NOISE0.goal * factor, rtol=1e-6)
        np.testing.assert_array_equal(state.noise_init.shape, NOISE0.shape)
        # and the draws: 4000 trials x 5 weights per dimension, 4000 goals per dimension
        eps = samples.eps
        theta_std = np.std(np.asarray(eps.theta), axis=(0, 3)) / np.asarray(NOISE0.shape)  # [P, D]
        goal_std = np.std(np.asarray(eps.goal), axis=0) / np.asarray(NOISE0.goal)
        np.testing.assert_allclose(theta_std, factor, rtol=0.03)
        np.testing.assert_allclose(goal_std, factor, rtol=0.05)


@pytest.mark.slow  # jitted learners of every covariance mode
def test_decay_of_through_a_jitted_config_and_covariance_modes():
    policy = learner.Policy(theta=jnp.zeros((1, 2, 5)), goal=jnp.zeros((1, 2)))
    cfg = _cfg("variance", n_trials=8, decay=0.7)
    state = learner.init(jax.random.key(1), policy, NOISE0, cfg)
    samples, state = learner.ask(state, cfg)
    traced = jax.jit(learner.tell)(state, samples, _costs(samples), cfg)  # decay is a traced leaf here
    np.testing.assert_allclose(traced.noise.shape, NOISE0.shape * 0.7**0.5, rtol=1e-6)
    np.testing.assert_allclose(traced.noise.shape, learner.tell(state, samples, _costs(samples), cfg).noise.shape, rtol=1e-15)
    # the covariance modes apply no decay: decay_of does not act there
    outs = []
    for decay_of in ("std", "variance"):
        c = _cfg(decay_of, n_trials=8, covariance="diagonal")
        s = learner.init(jax.random.key(1), policy, NOISE0, c)
        x, s = learner.ask(s, c)
        outs.append(learner.tell(s, x, _costs(x), c))
    for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1])):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        np.testing.assert_array_equal(a, b)
    assert dataclasses.replace(cfg, decay_of="std").decay_of == "std"
    with pytest.raises(ValueError, match="decay_of must be one of"):
        dataclasses.replace(cfg, decay_of="sigma")


def test_decay_of_in_configs_runs_and_resumes():
    path = REPO / "configs" / "test_viapoint.yaml"
    var = C.load(path)
    assert var.learner.decay_of == "variance" and "decay_of: variance" in C.dump(var)  # the paper's reading
    default = C.load(path, ["learner.decay_of=std"])
    assert "decay_of: std" in C.dump(default)  # what a run writes as its config.yaml
    assert C.from_mapping(C.to_dict(default)) == default
    exp_std, exp_var = C.build(default), C.build(var)
    assert exp_var.learner.decay_of == "variance"
    assert resume.state_shaping_changes(exp_std, exp_var) == []  # a resume may switch it
    s_std = learner.init(jax.random.key(0), exp_std.policy, exp_std.noise, exp_std.learner)
    s_var = learner.init(jax.random.key(0), exp_var.policy, exp_var.noise, exp_var.learner)
    assert jax.tree.structure(s_std) == jax.tree.structure(s_var)
    with pytest.raises(ConfigError, match=r"learner.decay_of: 'var' is not one of \['std', 'variance'\]"):
        C.load(path, ["learner.decay_of=var"])
