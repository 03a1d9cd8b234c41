"""``run.backend=native`` for pick-and-place: the trials in C MuJoCo, stepped in lockstep on
all cores, with the scene's own control law and costs.

Checked at the test-mode size (configs/test_pickplace.yaml, T = 50 per primitive): the
batched lockstep over 2 worker processes equals the in-process batch bitwise, and the
one-trial replay to float32 rounding; the two engines agree on the demonstrated policy and on most random
policies (the disagreements counted against a stated tolerance); a blow-up is a finite
worst cost; ``auto`` picks the C MuJoCo engine on a CPU; the trainer learns with it.
"""

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from pi2jax import batch, config as config_lib
from pi2jax.types import Policy
from pi2jax_envs.pickplace.native import NativePickPlace, Trace

from toyrun import REPO, perturbed_policies

pytestmark = pytest.mark.medium

CONFIG = f"{REPO}/configs/test_pickplace.yaml"
N_RANDOM = 11  # random policies besides the demonstration
# C MuJoCo and MJX collide the 12-sided tube with the hand and the shelves through different
# routines (float64 against float32), so a borderline grasp or a graze of a shelf edge can go
# differently; a trial counts as a disagreement when its total cost differs by more than
# COST_RTOL of the larger one or the tube is placed in one engine only. At most this share:
PARITY_TOLERANCE = 0.3
COST_RTOL = 0.25


@pytest.fixture(scope="module")
def exp():
    return config_lib.build(config_lib.load(CONFIG))


@pytest.fixture(scope="module")
def policies(exp):
    """The demonstrated policy and N_RANDOM draws of the config's exploration noise."""
    return perturbed_policies(exp, N_RANDOM)


def per_trial(task, rollout, policies):
    return jax.tree.map(np.asarray, jax.jit(jax.vmap(rollout, in_axes=(0, None)))(policies, task.contexts[0]))


@pytest.fixture(scope="module")
def native(exp, policies):
    return per_trial(exp.task, exp.task.native_rollout, policies)


@pytest.mark.slow
def test_lockstep_over_workers_is_the_in_process_batch_bitwise_and_the_replay_closely(exp, policies):
    task = exp.task
    theta, goal = np.asarray(policies.theta[:8]), np.asarray(policies.goal[:8])
    one = NativePickPlace(task.scene, workers=1).traces(theta, goal)
    two_engine = NativePickPlace(task.scene, workers=2)
    try:
        two = two_engine.traces(theta, goal)  # 2 chunks of 4 trials, one per worker process
    finally:
        two_engine.close()
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)
    # the one-trial replay: XLA compiles the control of one trial apart from that of a
    # batch, which may round the last float32 bit differently; the trial stays the same
    r, tr = NativePickPlace(task.scene, workers=1).rollout(Policy(theta=theta[2], goal=goal[2]))
    batched = task.costs_from_trace(Trace(*(jnp.asarray(a[2]) for a in one)), Policy(theta[2], goal[2]))
    assert r.immediate.shape == (2, task.dmp.n_steps) and bool(tr.ok) == bool(one.ok[2])
    np.testing.assert_allclose(r.immediate, np.asarray(batched.immediate), rtol=1e-3, atol=1e-7)
    np.testing.assert_allclose(tr.tube, one.tube[2], atol=1e-4)


@pytest.mark.slow
def test_the_engines_agree_on_the_demonstration_and_most_random_policies(exp, policies, native):
    task = exp.task
    mjx = per_trial(task, task.rollout, policies)
    cm, cn = mjx.metrics["cost_total"], native.metrics["cost_total"]
    pm, pn = task.scene.placed(np, mjx.metrics), task.scene.placed(np, native.metrics)
    assert pm[0] == pn[0] == 1.0 and cn[0] == pytest.approx(cm[0], rel=0.05)  # the demonstration
    for k in ("blowup", "dropped_frac"):
        np.testing.assert_array_equal(mjx.metrics[k][0], native.metrics[k][0])
    np.testing.assert_array_equal(mjx.metrics["F1"], native.metrics["F1"])  # the goals' features: shared JAX
    disagree = (np.abs(cm - cn) > COST_RTOL * np.maximum(cm, cn)) | (pm != pn)
    print(f"engines disagree on {disagree.sum()} of {disagree.size} trials; total cost mjx "
          f"{np.round(cm, 3)}, native {np.round(cn, 3)}; placed mjx {pm.sum():.0f}, native {pn.sum():.0f}")
    for k in ("cost_G", "cost_avoid", "cost_acc", "terminal"):
        print(f"  {k}: mjx {np.round(mjx.metrics[k], 3)} native {np.round(native.metrics[k], 3)}")
    assert disagree.mean() <= PARITY_TOLERANCE, (cm, cn, pm, pn)
    agree = ~disagree  # where they agree, they agree closely on average
    assert abs(cm[agree].mean() - cn[agree].mean()) <= 0.05 * cm[agree].mean()


def test_a_blowup_is_a_finite_worst_cost(exp, policies):
    task = exp.task
    bad = jax.tree.map(lambda a: a[:1], policies)._replace(goal=policies.goal[:1].at[:, :, 0].set(jnp.nan))
    r = per_trial(task, task.native_rollout, bad)
    assert np.all(r.metrics["blowup"] == 1.0)
    assert np.all(r.immediate == task.worst_step_cost) and np.all(r.terminal[:, 1] == task.config.terminal_cap)


def test_auto_picks_the_c_mujoco_engine_on_a_cpu(exp):
    assert batch.resolve_backend(exp.task, "auto") == ("native" if jax.default_backend() == "cpu" else "mjx")
    assert batch.resolve_backend(exp.task, "native") == "native"


@pytest.mark.slow  # a training run
def test_the_trainer_learns_with_it(tmp_path):
    from pi2jax.trainer import train

    _, hist = train(CONFIG, out_dir=tmp_path / "run", overrides=["run.backend=native", "run.plots=false"])
    assert hist["cost"].shape == (3, 2) and np.all(np.isfinite(hist["cost"]))
