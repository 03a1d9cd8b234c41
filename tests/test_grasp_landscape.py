"""scripts/grasp_landscape.py without simulation: the shifted batch and the summary counts."""

import importlib.util
import os

import jax.numpy as jnp
import numpy as np

from pi2jax.learner import Policy

_spec = importlib.util.spec_from_file_location(
    "grasp_landscape", os.path.join(os.path.dirname(__file__), "..", "scripts", "grasp_landscape.py"))
gl = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gl)


def test_shifted_moves_one_goal_coordinate_policy_major():
    rng = np.random.default_rng(0)
    theta = jnp.asarray(rng.normal(size=(2, 1, 4, 3)))
    goal = jnp.asarray(rng.normal(size=(2, 1, 4)))
    shifts = np.array([-0.01, 0.0, 0.02])
    out = gl.shifted(Policy(theta=theta, goal=goal), 1, shifts)
    assert out.theta.shape == (6, 1, 4, 3) and out.goal.shape == (6, 1, 4)
    for n in range(2):
        for h, dz in enumerate(shifts):
            want = np.array(goal[n])
            want[:, 1] += dz
            np.testing.assert_allclose(out.goal[3 * n + h], want)
            np.testing.assert_array_equal(out.theta[3 * n + h], theta[n])


def test_summarise_counts_fixes_descents_and_plateaus():
    shifts = np.array([-0.02, -0.01, 0.0, 0.01, 0.02, 0.03])
    ok, bad = np.ones(5), np.array([1, 1, 1, 0, 0.0])
    cost = np.array([
        [0.4, 0.4, 0.4, 0.4, 0.2, 0.02],   # plateau, then a descent to a fix at +3 cm
        [0.4, 0.3, 0.2, 0.3, 0.02, 0.02],  # fixed at +2 cm, but the cost rises on the way
        [0.4, 0.4, 0.4, 0.4, 0.4, 0.4],    # flat and never fixed: not a plateau (no better shift)
    ])
    succ = np.stack([
        np.stack([bad] * 5 + [ok]),
        np.stack([bad] * 4 + [ok, ok]),
        np.stack([bad] * 6),
    ])
    assert gl.summarise(cost, succ, shifts) == dict(fixed=2, monotone=1, plateau=1)
