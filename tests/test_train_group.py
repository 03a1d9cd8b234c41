"""Experiments trained in one batch (``pi2jax.train_group``, ``train.py --batch-over``):
the four PI²SEQ strategies of the two-primitive toy task as one batch give each run the
numbers of training it alone (float32 reduction order aside), each run directory is a
complete run that resumes on its own, configs that cannot share one program are refused
naming the field before anything is written, and so is the C MuJoCo engine. Slow: the
grasp along x and along y (another field, contexts only) in one MJX batch.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pi2jax import ConfigError, train, train_group
from pi2jax.trainer import check_group
from toyrun import REPO

STRATEGIES = ("shape", "goal", "greedy", "sequence")
OVER = ["run.n_updates=4", "run.checkpoint_every=2", "run.plots=false", "run.n_sessions=3"]


def _toy(s):
    return f"{REPO}/configs/two_primitives_{s}.yaml"


def _rows(run):
    with open(os.path.join(run, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


@pytest.fixture(scope="module")
def strategies(tmp_path_factory):
    root = tmp_path_factory.mktemp("group")
    out = train_group([(_toy(s), root / "batch" / s, OVER) for s in STRATEGIES])
    alone = [train(_toy(s), out_dir=root / "alone" / s, overrides=OVER) for s in STRATEGIES]
    return root, out, alone


@pytest.mark.medium  # trains the toy task's runs, as a batch and alone
def test_each_run_of_a_batch_equals_its_run_alone(strategies):
    root, out, alone = strategies
    for s, (states, hist), (states1, hist1) in zip(STRATEGIES, out, alone):
        a, b = _rows(root / "batch" / s), _rows(root / "alone" / s)
        assert [r["update"] for r in a] == [r["update"] for r in b] == list(range(5))
        for key in ("cost", "explore_cost", "noise_shape", "goal"):
            for ra, rb in zip(a, b):
                if ra[key] is None:
                    assert rb[key] is None
                    continue
                np.testing.assert_allclose(ra[key], rb[key], rtol=2e-5, atol=1e-6, err_msg=f"{s} {key}")
        np.testing.assert_allclose(np.asarray(states.policy.theta), np.asarray(states1.policy.theta),
                                   rtol=2e-5, atol=1e-5)
        np.testing.assert_allclose(hist["cost"], hist1["cost"], rtol=2e-5, atol=1e-6)
    # the strategies learn differently: the batch did not give every member one experiment's numbers
    finals = [np.asarray(h["cost"][-1]) for _, h in out]
    assert len({tuple(np.round(f, 6)) for f in finals}) == len(STRATEGIES)


@pytest.mark.medium  # trains the toy task's runs, as a batch and alone
def test_a_fused_evaluation_batch_equals_its_runs_alone(tmp_path):
    over = [*OVER, "run.evaluation=fused"]
    out = train_group([(_toy(s), tmp_path / "b" / s, over) for s in ("shape", "sequence")])
    for s, (_, hist) in zip(("shape", "sequence"), out):
        _, alone = train(_toy(s), out_dir=tmp_path / "a" / s, overrides=over)
        np.testing.assert_allclose(hist["cost"], alone["cost"], rtol=2e-5, atol=1e-6)
        np.testing.assert_allclose(hist["explore_cost"][1:], alone["explore_cost"][1:], rtol=2e-5, atol=1e-6)


@pytest.mark.medium  # trains the toy task's runs, as a batch and alone
def test_a_batch_member_is_a_complete_run_that_resumes_alone(strategies):
    root, _, _ = strategies
    run = root / "batch" / "goal"
    for name in ("config.yaml", "meta.json", "metrics.jsonl", "metrics.csv", "final_policy.npz", "checkpoints"):
        assert (run / name).exists(), name
    meta = json.loads((run / "meta.json").read_text())
    assert meta["sessions"][-1]["status"] == "done"
    assert meta["sessions"][-1]["batch"] == [f"two_primitives_{s}" for s in STRATEGIES]
    _, hist = train(None, out_dir=run, resume=True, overrides=["run.n_updates=6"])
    assert np.asarray(hist["cost"]).shape[0] == 7


def test_configs_that_need_another_program_are_refused_before_anything_is_written(tmp_path):
    runs = [(_toy("sequence"), tmp_path / "a", OVER), (_toy("sequence"), tmp_path / "b", [*OVER, "learner.n_trials=6"])]
    assert any("learner.n_trials is 6" in w for w in check_group(runs))
    with pytest.raises(ConfigError, match=r"cannot train in one batch: .*learner.n_trials is 6"):
        train_group(runs)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    with pytest.raises(ConfigError, match="distinct run directories"):
        train_group([(_toy("shape"), tmp_path / "c", OVER), (_toy("goal"), tmp_path / "c", OVER)])


def test_the_c_mujoco_engine_is_refused_in_a_batch(tmp_path):
    cfg = f"{REPO}/configs/test_grasp.yaml"
    runs = [(cfg, tmp_path / ax, ["run.backend=native", f"env.axis={ax}"]) for ax in ("x", "y")]
    assert any("run.backend=native" in w for w in check_group(runs))
    # the grasp declares its axis as choosing only contexts: on MJX the two share one program
    assert check_group([(cfg, tmp_path / ax, ["run.backend=mjx", f"env.axis={ax}"]) for ax in ("x", "y")]) == []


@pytest.mark.parametrize("flag, message", [
    ("learner.strategy", "expects KEY=V1,V2"),
    ("learner.strategy=shape,shape", "distinct values"),
    ("learner.strategy=../x", "names a run directory"),
])
def test_batch_over_refuses_a_bad_value_naming_it(tmp_path, flag, message):
    res = subprocess.run([sys.executable, f"{REPO}/train.py", _toy("sequence"), "--batch-over", flag,
                          "--out-dir", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and message in res.stderr, res.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # compiles the grasp's MJX programs (test size)
def test_the_grasp_along_x_and_y_in_one_mjx_batch_matches_each_alone(tmp_path):
    """Contact-rich float32 physics: a batch of E x S sessions is another XLA program than S
    sessions, whose different rounding tips borderline grasps (the same happens between two
    compilations of one config), so the runs are compared on the initial policy's costs per
    session, which stay within 0.02 (costs in [0, 1]; 0.002-0.004 measured), not bit for bit."""
    cfg = f"{REPO}/configs/test_grasp.yaml"
    over = ["run.backend=mjx", "run.plots=false", "run.n_updates=1"]
    out = train_group([(cfg, tmp_path / "b" / ax, [*over, f"env.axis={ax}"]) for ax in ("x", "y")])
    for ax, (_, hist) in zip(("x", "y"), out):
        _, alone = train(cfg, out_dir=tmp_path / "a" / ax, overrides=[*over, f"env.axis={ax}"])
        assert np.all(np.isfinite(hist["cost"]))
        np.testing.assert_allclose(hist["cost"][0], alone["cost"][0], atol=0.02)
        assert json.loads((tmp_path / "b" / ax / "meta.json").read_text())["sessions"][-1]["batch"] == [
            "test_grasp", "test_grasp"]
