"""The batched programs (:func:`pi2jax.batch.batched`) run every trial of the batch,
sessions x trials x contexts, in one ``vmap`` over a flat trial axis
(:func:`pi2jax.batch.flat_rollouts`): the same numbers as the one-session functions
vmapped over the sessions (the reference), on fresh states of several seeds, with and
without jit. The toy task has no contact solver, so the numbers agree to float rounding."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import batch
from pi2jax import config as config_lib

from toyrun import perturbed_policies

pytestmark = pytest.mark.medium

S = 3


class _InContexts:
    """The toy task in three contexts that change its costs (the toy itself has one), so that
    a trial paired with another trial's context would show."""

    def __init__(self, task):
        self._task = task
        self.contexts = jnp.asarray([[0.0], [1.0], [2.5]])

    def __getattr__(self, name):
        return getattr(self._task, name)

    def rollout(self, policy, context):
        r = self._task.rollout(policy, context)
        return r._replace(immediate=r.immediate * (1.0 + context[0]), terminal=r.terminal + context[0])


def _experiment():
    return config_lib.build(config_lib.load(os.path.join(os.path.dirname(__file__), "..", "configs",
                                                         "test_viapoint.yaml"),
                                            ["learner.reuse=best", "learner.n_reuse=2", f"run.n_sessions={S}"]))


def _plain(x):
    return jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x


def _close(a, b):
    jax.tree.map(lambda x, y: np.testing.assert_allclose(np.asarray(_plain(x)), np.asarray(_plain(y)), rtol=2e-6,
                                                         atol=1e-9), a, b)


def test_flat_rollouts_are_the_nested_vmaps_of_one_trial():
    exp = _experiment()
    task = _InContexts(exp.task)
    pols = perturbed_policies(exp, 5, seed=7)  # [6]
    pols = jax.tree.map(lambda x: jnp.reshape(x, (2, 3) + x.shape[1:]), pols)  # [2, 3]
    flat = jax.jit(lambda p, c: batch.flat_rollouts(task, p, c))(pols, task.contexts)
    one = jax.vmap(jax.vmap(jax.vmap(task.rollout, in_axes=(None, 0)), in_axes=(0, None)), in_axes=(0, None))
    nested = jax.jit(one)(pols, task.contexts)
    assert flat.immediate.shape[:3] == (2, 3, task.contexts.shape[0])
    _close(flat, nested)


@pytest.mark.parametrize("jit", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_the_batched_programs_are_the_one_session_functions_over_the_sessions(jit):
    exp = _experiment()
    task, cfg = _InContexts(exp.task), exp.learner
    fns = batch.batched(task, cfg, exp.policy, exp.noise, S)
    over_s = lambda f: jax.vmap(f)  # noqa: E731
    ref_up = over_s(lambda s: batch.session_update(task, cfg, s))
    ref_ue = over_s(lambda s: batch.session_update_evaluating(task, cfg, s))
    ref_ev = over_s(lambda s: batch.evaluate_policy(task, cfg, s.policy))
    progs = {k: v.__wrapped__ if not jit else v for k, v in fns.programs.items()}
    if jit:
        ref_up, ref_ue, ref_ev = jax.jit(ref_up), jax.jit(ref_ue), jax.jit(ref_ev)
    for seed in (0, 5):
        states = fns.init(seed)
        states, _ = fns.update(states)  # a filled trial buffer
        _close(progs["update"](states, fns.contexts, fns.params), ref_up(states))
        _close(progs["update_evaluating"](states, fns.contexts, fns.params), ref_ue(states))
        _close(progs["evaluate"](states, fns.contexts, fns.params), ref_ev(states))


def test_a_batch_of_experiments_is_each_experiment_alone():
    # two experiments that differ in their contexts (and seeds), as the grasp axes do: the
    # programs with an experiment axis give each its own programs' numbers
    exp = _experiment()
    task, cfg = _InContexts(exp.task), exp.learner
    fns = batch.batched(task, cfg, exp.policy, exp.noise, S)
    bodies = fns.grouped()
    other = jnp.asarray([[3.0], [0.5], [1.0]])
    contexts = jnp.stack([fns.contexts, other])
    params = jax.tree.map(lambda x: jnp.stack([x, x]), fns.params)
    states = [fns.update(fns.init(seed))[0] for seed in (1, 2)]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *states)
    for name in ("evaluate", "update", "update_evaluating"):
        together = jax.jit(bodies[name])(stacked, contexts, params)
        for i, c in enumerate((fns.contexts, other)):
            _close(jax.tree.map(lambda x: x[i], together), fns.programs[name](states[i], c, fns.params))
