"""Learning without physics on the toy tasks (a Python loop vs lax.scan too)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import learner, tasks
from pi2jax.exploration import Noise

pytestmark = pytest.mark.medium


def _rollout_costs(task):
    """Policy [K, ...] -> Costs [K, ...] of the task's rollouts in its first context."""

    def costs(policies):
        roll = jax.vmap(lambda p: task.rollout(p, task.contexts[0]))(policies)
        return learner.Costs(roll.immediate, roll.terminal)

    return costs


def _run(task_name, strategy, shape_noise, goal_noise, n_updates=50, n_sessions=3, decay=0.95, reuse="none", n_reuse=0):
    task = tasks.make(task_name)
    P, D = task.n_primitives, task.dmp.n_dims
    cfg = learner.LearnerConfig(
        dmp=task.dmp, n_primitives=P, n_trials=10, strategy=strategy, decay=decay, reuse=reuse, n_reuse=n_reuse
    )
    noise = Noise(shape=jnp.full((P, D), shape_noise), goal=jnp.full((P, D), goal_noise))
    policy0 = task.initial_policy()

    def total(policy):
        r = task.rollout(policy, task.contexts[0])
        return jnp.sum(r.immediate) + jnp.sum(r.terminal)

    def update(state, _):
        return learner.step(state, _rollout_costs(task), cfg), None

    @jax.jit
    def session(key):
        state = learner.init(key, policy0, noise, cfg)
        state, _ = jax.lax.scan(update, state, None, length=n_updates)
        return state, total(state.policy)

    keys = jax.random.split(jax.random.key(0), n_sessions)
    states, final = jax.vmap(session)(keys)
    return task, float(total(policy0)), np.asarray(final), states


def test_viapoint_cost_falls_tenfold_in_50_updates():
    _, c0, final, _ = _run("viapoint", "shape", 20.0, 0.0)
    assert np.all(final < c0 / 10), (c0, final)


@pytest.mark.slow  # a learning study
def test_viapoint_with_reuse_and_importance_mixing_also_learn():
    for reuse, n in (("best", 3), ("importance", 0)):
        _, c0, final, _ = _run("viapoint", "shape", 20.0, 0.0, n_updates=30, n_sessions=2, reuse=reuse, n_reuse=n)
        assert np.all(final < c0 / 5), (reuse, c0, final)


def test_known_optimal_goal_is_recovered():
    """The optimal goal of ``goal_target`` is its target (0.7, 1.3); tolerance 1.5 cm."""
    task, c0, final, states = _run("goal_target", "goal", 0.0, 0.2, decay=0.95**2)  # std 0.95^u
    goals = np.asarray(states.policy.goal[:, 0])  # [S, D]
    np.testing.assert_allclose(goals, np.tile(task.config.target, (len(goals), 1)), atol=0.015)
    assert np.all(final < c0 / 100)


@pytest.mark.slow  # a 3-session study of two strategies
def test_greedy_subgoals_end_worse_than_pi2seq():
    """Fig. 15 in miniature: the first primitive's own cost pulls g1 to the start, the
    second's cost pulls it away; greedy ends with a higher total cost than PI²SEQ."""
    _, c0, greedy, s_g = _run("two_primitives", "greedy", 5.0, 0.1)
    _, _, seq, s_s = _run("two_primitives", "sequence", 5.0, 0.1)
    assert greedy.mean() > 1.3 * seq.mean(), (greedy, seq)
    assert seq.mean() < c0
    # greedy moved g1 towards the start, PI²SEQ kept it near the middle
    assert np.all(np.linalg.norm(np.asarray(s_g.policy.goal[:, 0]), axis=-1) < 0.5)
    assert np.all(np.linalg.norm(np.asarray(s_s.policy.goal[:, 0]), axis=-1) > 0.7)


def test_python_loop_equals_scan():
    task = tasks.make("viapoint")
    cfg = learner.LearnerConfig(dmp=task.dmp, n_trials=4, strategy="shape", reuse="best", n_reuse=2)
    noise = Noise(shape=jnp.full((1, 2), 20.0), goal=jnp.zeros((1, 2)))

    def update(state, _):
        return learner.step(state, _rollout_costs(task), cfg), None

    state0 = learner.init(jax.random.key(3), task.initial_policy(), noise, cfg)
    scanned, _ = jax.jit(lambda s: jax.lax.scan(update, s, None, length=5))(state0)
    step = jax.jit(update)
    looped = state0
    for _ in range(5):
        looped, _ = step(looped, None)
    np.testing.assert_allclose(scanned.policy.theta, looped.policy.theta, rtol=2e-5, atol=1e-3)
    np.testing.assert_allclose(scanned.policy.goal, looped.policy.goal, rtol=1e-6)
