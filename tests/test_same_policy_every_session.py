"""The same policy in every session of a batch gets bitwise the same score from the trainer's
vectorised evaluation (``batch.functions(exp).evaluate``, ``run.evaluation=fused``'s
``update_evaluating``, and ``evaluate.batched_per_context`` behind ``--evaluate``), wherever
it stands in the batch: the batch's DMP trajectories are rounded alike in every session, so
a borderline grasp contact cannot turn the last session's into another outcome. The initial
states of a run give every session the same policy."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import batch, evaluate
from pi2jax import config as config_lib

pytestmark = pytest.mark.medium

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _experiment(config: str, backend: str, n_sessions: int):
    return config_lib.build(config_lib.load(os.path.join(REPO, config),
                                            [f"run.backend={backend}", f"run.n_sessions={n_sessions}"]))


def _assert_alike(name: str, values) -> None:
    """Every session's entry of ``values`` [S, ...] has the bits of session 0's."""
    v = np.asarray(values)
    differ = [s for s in range(v.shape[0]) if v[s].tobytes() != v[0].tobytes()]
    assert not differ, f"{name}: sessions {differ} of {v.shape[0]} differ from session 0 ({v[differ[0]]!r} vs {v[0]!r})"


def _assert_evaluation_alike(ev) -> None:
    _assert_alike("cost", ev.cost)
    for k, v in (ev.components if hasattr(ev, "components") else ev.metrics).items():
        _assert_alike(k, v)


# viapoint.yaml: B = 10 kernels, so the batch's matrix-vector product has whole vectors of
# its rows (test_viapoint.yaml's B = 5 has none, and is rounded alike either way)
CASES = [pytest.param("configs/viapoint.yaml", "mjx", id="viapoint"),
         pytest.param("configs/test_grasp.yaml", "native", id="grasp-native", marks=pytest.mark.slow)]


@pytest.mark.parametrize("n_sessions", [3, pytest.param(50, marks=pytest.mark.slow)])
@pytest.mark.parametrize("config, backend", CASES)
def test_the_trainers_evaluation_scores_the_same_policy_alike_in_every_session(config, backend, n_sessions):
    exp = _experiment(config, backend, n_sessions)
    fns = batch.functions(exp)
    states = fns.init(0)
    _assert_alike("initial theta", states.policy.theta)  # the premise: one policy, S copies
    _assert_evaluation_alike(jax.device_get(fns.evaluate(states)))
    if backend == "mjx":  # run.evaluation=fused: the policy beside the K exploratory motions
        _assert_evaluation_alike(jax.device_get(fns.update_evaluating(states)[2]))


def _leaves(tree):
    """(path, value) of every leaf, PRNG keys as their data."""
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        yield jax.tree_util.keystr(path), leaf


@pytest.mark.parametrize("config, backend, n_sessions, n_updates", [
    pytest.param("configs/viapoint.yaml", "mjx", 3, 2, id="viapoint-3"),
    pytest.param("configs/viapoint.yaml", "mjx", 50, 2, id="viapoint-50", marks=pytest.mark.slow),
    pytest.param("configs/test_grasp.yaml", "native", 50, 1, id="grasp-native-50", marks=pytest.mark.slow),
])
def test_sessions_that_start_alike_stay_alike_through_the_updates(config, backend, n_sessions, n_updates):
    """Session 0's state (its PRNG key too) in every slot: every update and evaluation of the
    trainer (``Functions.step``) keeps every session bit for bit the same."""
    exp = _experiment(config, backend, n_sessions)
    fns = batch.functions(exp)
    states = jax.tree.map(lambda a: jnp.broadcast_to(a[:1], a.shape), fns.init(0))
    for u in range(n_updates):
        states, info = fns.step(states)
        for name, leaf in _leaves((states, info)):
            _assert_alike(f"update {u + 1} {name}", jax.device_get(leaf))


@pytest.mark.parametrize("config, backend", CASES)
def test_evaluate_scores_the_same_policy_alike_in_every_session(config, backend):
    """``--evaluate``'s vectorised batch (``evaluate.batched_per_context``) too; its numbers
    are those of evaluating the policy on its own (``evaluate.per_policy``, another program,
    whose sums may round the last bit otherwise)."""
    exp = _experiment(config, backend, 50)
    task = batch.backend_task(exp.task, backend)
    policies = batch.functions(exp).init(0).policy
    got = jax.device_get(evaluate.batched_per_context(task, exp.learner)(policies))
    _assert_evaluation_alike(got)
    alone = jax.device_get(evaluate.per_policy(task, exp.learner)(jax.tree.map(lambda a: a[:1], policies)))
    np.testing.assert_allclose(np.asarray(got.cost)[0], np.asarray(alone.cost)[0], rtol=1e-5, atol=1e-7)
    for k, v in alone.metrics.items():
        np.testing.assert_allclose(np.asarray(got.metrics[k])[0], np.asarray(v)[0], rtol=1e-5, atol=1e-7, err_msg=k)
