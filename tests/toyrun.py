"""What the run-directory tests share: the toy via-point config, its CLI overrides, paths."""

import os

import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(REPO, "train.py")
TEST_CONFIG = os.path.join(REPO, "configs", "test_viapoint.yaml")
# reuse of the best trials, so the checkpointed state has a non-empty trial buffer
OVERRIDES = ["learner.reuse=best", "learner.n_reuse=2", "run.n_sessions=3", "run.plots=false"]


def config(**run):
    """The toy config as a dict, with ``run`` fields replaced."""
    with open(TEST_CONFIG) as f:
        d = yaml.safe_load(f)
    d["run"].update(run)
    return d


def perturbed_policies(exp, n: int, seed: int = 20261216):
    """The experiment's initial policy and ``n`` draws of its exploration noise around it,
    stacked [1 + n, ...] (the engines' parity tests roll these out in both engines)."""
    import jax
    import jax.numpy as jnp

    from pi2jax.types import Policy

    pol, noise = exp.policy, exp.noise
    k1, k2 = jax.random.split(jax.random.key(seed))
    theta = pol.theta[None] + jax.random.normal(k1, (n, *pol.theta.shape)) * noise.shape[None, :, :, None]
    goal = pol.goal[None] + jax.random.normal(k2, (n, *pol.goal.shape)) * noise.goal[None]
    return Policy(theta=jnp.concatenate([pol.theta[None], theta]), goal=jnp.concatenate([pol.goal[None], goal]))
