"""``pi2jax.evaluate.per_policy``: the score of a policy is a function of that policy alone,
not of where it stands in the batch or of how many policies are evaluated beside it (a
last-bit difference in a DMP trajectory can turn a borderline grasp contact into another
outcome; the vectorised evaluation: tests/test_same_policy_every_session.py)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import batch, evaluate
from pi2jax import config as config_lib
from pi2jax.learner import Policy

pytestmark = pytest.mark.medium

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _mixed(policy: Policy, other: Policy, pattern: str) -> Policy:
    """A batch of policies: ``a`` is ``policy``, ``b`` is ``other``, in the order of ``pattern``."""
    pick = [policy if c == "a" else other for c in pattern]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *pick)


@pytest.mark.parametrize("config, backend", [("configs/test_grasp.yaml", "native"),
                                             ("configs/test_viapoint.yaml", "mjx")])
def test_the_same_policy_gets_the_same_score_wherever_it_stands(config, backend):
    exp = config_lib.build(config_lib.load(os.path.join(REPO, config), [f"run.backend={backend}"]))
    task = batch.backend_task(exp.task, backend)
    p = exp.policy
    q = Policy(theta=p.theta + 0.5 * jnp.sin(jnp.arange(p.theta.size, dtype=p.theta.dtype)).reshape(p.theta.shape),
               goal=p.goal)
    fn = evaluate.per_policy(task, exp.learner)
    alone = jax.device_get(fn(_mixed(p, q, "a")))
    pattern = "abaaabaaaba"  # the first policy at the start, the middle and the end, over two chunks of 8
    mixed = jax.device_get(fn(_mixed(p, q, pattern)))
    cost = np.asarray(mixed.cost)
    for i, c in enumerate(pattern):
        want = np.asarray(alone.cost[0]) if c == "a" else cost[pattern.index("b")]
        np.testing.assert_array_equal(cost[i], want, err_msg=f"position {i}")
        for k, v in mixed.metrics.items():
            ref = alone.metrics[k][0] if c == "a" else v[pattern.index("b")]
            np.testing.assert_array_equal(np.asarray(v[i]), np.asarray(ref), err_msg=f"{k} at position {i}")
    # the numbers are those of the one-policy evaluation (the trainer's cost of one policy)
    one = evaluate.per_context_evaluation(task, exp.learner, p)
    np.testing.assert_allclose(cost[0], np.asarray(one.cost), rtol=1e-5, atol=1e-7)
