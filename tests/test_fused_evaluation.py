"""``run.evaluation=fused``: the noise-free evaluation simulated in the batch of the next
update's exploratory motions. The same learning and the same learning curve as the default
``separate`` evaluation (the toy task has no contact solver to amplify batch-composition
differences), and an exact resume."""

import os
import shutil

import jax
import numpy as np
import pytest

from pi2jax import batch, learner
from pi2jax import config as config_lib
from pi2jax.strict import ConfigError
from pi2jax.trainer import train

from toyrun import OVERRIDES, config  # noqa: E402

from test_train import N, assert_same_run, metrics_rows, run  # noqa: E402

FUSED = ["run.evaluation=fused"]

pytestmark = [pytest.mark.medium, pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")]


@pytest.fixture(scope="module")
def fused_reference(tmp_path_factory):
    """An uninterrupted fused run of N updates (checkpoints every 4)."""
    out = tmp_path_factory.mktemp("fused") / "run"
    states, history = train(config(n_updates=N, checkpoint_every=4), out_dir=out, overrides=OVERRIDES + FUSED)
    return states, history, out


@pytest.fixture(scope="module")
def separate_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("separate") / "run"
    return train(config(n_updates=N, checkpoint_every=4), out_dir=out, overrides=OVERRIDES)


def _experiment(*overrides):
    return config_lib.build(config_lib.load(os.path.join(os.path.dirname(__file__), "..", "configs",
                                                         "test_viapoint.yaml"), list(overrides)))


@pytest.mark.parametrize("jit", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_update_evaluating_is_update_plus_evaluation_of_the_input(jit):
    """One session: the next state is :func:`session_update`'s, the evaluation is that of the
    policy before the update (fresh states of a few seeds, jit and no jit)."""
    exp = _experiment("learner.reuse=best", "learner.n_reuse=2")
    task, cfg = exp.task, exp.learner
    fused = (lambda s: batch.session_update_evaluating(task, cfg, s))
    sep = (lambda s: batch.session_update(task, cfg, s))
    ev = (lambda s: batch.evaluate_policy(task, cfg, s.policy))
    if jit:
        fused, sep, ev = jax.jit(fused), jax.jit(sep), jax.jit(ev)
    for seed in (0, 3):
        state = jax.jit(lambda k: learner.init(k, exp.policy, exp.noise, cfg))(jax.random.key(seed))
        state, _ = sep(state)  # a state with a filled trial buffer
        nxt, explore, evaluation = fused(state)
        nxt_ref, explore_ref = sep(state)
        ev_ref = ev(state)
        for a, b in zip(jax.tree.leaves(nxt.policy), jax.tree.leaves(nxt_ref.policy)):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(explore, explore_ref, rtol=1e-6)
        np.testing.assert_allclose(evaluation.cost, ev_ref.cost, rtol=1e-6)
        assert evaluation.components.keys() == ev_ref.components.keys()
        for k in ev_ref.components:
            np.testing.assert_allclose(evaluation.components[k], ev_ref.components[k], rtol=1e-6, atol=1e-12)
        assert int(nxt.update) == int(state.update) + 1


def test_fused_run_matches_separate_run(fused_reference, separate_reference):
    """Same rows (update 0 .. N), the same learning and learning curve as the default mode."""
    states, history, out = fused_reference
    ref_states, ref_history = separate_reference
    assert [r["update"] for r in metrics_rows(out)] == list(range(N + 1))
    assert np.isnan(history["explore_cost"][0]).all() and np.isfinite(history["explore_cost"][1:]).all()
    for k in ("cost", "explore_cost", "goal", "noise_shape"):
        np.testing.assert_allclose(history[k], ref_history[k], rtol=1e-5, atol=1e-9, err_msg=k)
    for k, v in ref_history["components"].items():
        np.testing.assert_allclose(history["components"][k], v, rtol=1e-5, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(states.policy.theta, ref_states.policy.theta, rtol=1e-5, atol=1e-7)
    assert np.asarray(states.update).tolist() == [N] * 3  # the discarded batch after the last update left no trace
    assert history["cost"][-1].mean() < 0.8 * history["cost"][0].mean()


def test_fused_resume_is_bitwise(fused_reference, tmp_path):
    """Killed after update 5 before its checkpoint: the resume redoes the lost updates and the
    update the checkpoint's batch held, exactly; a resume may also switch the mode."""
    out = tmp_path / "run"
    run(out, n=5, run=dict(checkpoint_every=3), overrides=FUSED)
    shutil.rmtree(out / "checkpoints" / "5")
    states, history = run(out, resume=True, overrides=FUSED + [f"run.n_updates={N}"])
    assert [r["update"] for r in metrics_rows(out)] == list(range(N + 1))
    assert_same_run(states, history, *fused_reference[:2])


def test_bad_evaluation_mode_names_the_field():
    with pytest.raises(ConfigError, match=r"run.evaluation: 'both' is not one of"):
        config_lib.from_mapping(config(evaluation="both"))
