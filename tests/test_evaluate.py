"""``pi2jax.evaluate``: a finished run evaluated per context, with overrides, without touching
the run's own files. Toy via-point runs made with the trainer (seconds); the grasp (MJX) evaluation is tested in
``test_grasp_env.py`` on the run its trainer test makes (one compilation of the trainer)."""

import hashlib
import json
import os

import numpy as np
import pytest
import yaml

from pi2jax import evaluate
from pi2jax.strict import ConfigError
from pi2jax.trainer import evaluate_policy, load_history, train

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOY = os.path.join(REPO, "configs", "test_viapoint.yaml")

pytestmark = [pytest.mark.medium, pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")]


def file_hashes(run_dir, skip=(evaluate.EVAL_DIR,)):
    """sha256 of every file under run_dir (relative path -> digest), ``eval/`` left out."""
    out = {}
    for root, _dirs, files in os.walk(run_dir):
        rel = os.path.relpath(root, run_dir)
        if rel.split(os.sep)[0] in skip:
            continue
        for f in files:
            with open(os.path.join(root, f), "rb") as fh:
                out[os.path.join(rel, f)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    with open(TOY) as f:
        d = yaml.safe_load(f)
    d["run"].update(n_updates=4, n_sessions=3, plots=False)
    out = tmp_path_factory.mktemp("toy") / "run"
    train(d, out_dir=out)
    return str(out)


def test_toy_matches_the_trainers_evaluation_and_leaves_the_run_alone(toy_run):
    before = file_hashes(toy_run)
    report = evaluate.evaluate_run(toy_run)
    assert file_hashes(toy_run) == before
    assert sorted(os.listdir(os.path.join(toy_run, "eval"))) == ["run_config.csv", "run_config.json"]
    h = load_history(toy_run)
    learned = report["all_contexts"]["learned"]["cost"]["values"]
    np.testing.assert_allclose(learned, h["cost"][-1], rtol=1e-5)  # the learning curve's last point
    np.testing.assert_allclose(report["all_contexts"]["initial"]["cost"]["values"], h["cost"][0, :1], rtol=1e-5)
    for name in ("acc", "via", "control_cost"):
        np.testing.assert_allclose(report["contexts"][0]["learned"]["metrics"][name]["values"],
                                   h["components"][name][-1], rtol=1e-5, atol=1e-9, err_msg=name)
    assert report["final_updates"] == [4, 4, 4]
    with open(report["json"]) as f:
        assert json.load(f)["contexts"][0]["learned"]["cost"]["values"] == learned
    with open(report["csv"]) as f:
        rows = f.read().splitlines()
    assert rows[0].startswith("context,label,policy,quantity,mean")
    assert len(rows) == 1 + 2 * 2 * len(report["quantities"])  # (context 0, all) x (initial, learned)


def test_per_context_mean_is_the_trainers_evaluate_policy(toy_run):
    run = evaluate.load_run(toy_run)
    exp = run.experiment
    pol = exp.policy
    ev = evaluate.per_context_evaluation(exp.task, exp.learner, pol)
    ref = evaluate_policy(exp.task, exp.learner, pol)
    np.testing.assert_allclose(np.mean(ev.cost), ref.cost, rtol=1e-6)
    for k, v in ref.components.items():
        np.testing.assert_allclose(np.mean(ev.metrics[k]), v, rtol=1e-6, atol=1e-12, err_msg=k)


def test_override_changes_the_evaluation_and_names_the_file(toy_run):
    base = evaluate.evaluate_run(toy_run, write=False)
    before = file_hashes(toy_run)
    rep = evaluate.evaluate_run(toy_run, ["env.via_weight=2.0"])
    assert file_hashes(toy_run) == before
    assert os.path.basename(rep["json"]) == "env.via_weight=2.0.json"
    for kind in ("initial", "learned"):
        via0 = np.asarray(base["contexts"][0][kind]["metrics"]["via"]["values"])
        via1 = np.asarray(rep["contexts"][0][kind]["metrics"]["via"]["values"])
        np.testing.assert_allclose(via1, 2 * via0, rtol=1e-5)
    assert rep["env"]["via_weight"] == 2.0


def test_refusals_name_the_field(toy_run, tmp_path):
    with pytest.raises(ConfigError, match="env.n_basis=7.*policy shape"):
        evaluate.load_run(toy_run, ["env.n_basis=7"])
    with pytest.raises(ConfigError, match="env.name"):
        evaluate.load_run(toy_run, ["env.name=goal_target"])
    with pytest.raises(ConfigError, match="via_wieght"):
        evaluate.load_run(toy_run, ["env.via_wieght=1.0"])
    with pytest.raises(evaluate.EvaluateError, match="no such directory"):
        evaluate.load_run(tmp_path / "missing")
    os.makedirs(tmp_path / "unfinished")
    with open(os.path.join(toy_run, "config.yaml")) as f, open(tmp_path / "unfinished" / "config.yaml", "w") as g:
        g.write(f.read())
    with pytest.raises(evaluate.EvaluateError, match="final_policy.npz"):
        evaluate.load_run(tmp_path / "unfinished")


def test_cli(toy_run, capsys):
    assert evaluate.main([toy_run, "env.via_weight=0.5", "--no-write"]) == 0
    out = capsys.readouterr().out
    assert "context 0" in out and "all contexts" in out and "via" in out and "env.via_weight=0.5" in out
    assert not os.path.exists(os.path.join(toy_run, "eval", "env.via_weight=0.5.json"))
    assert evaluate.main([toy_run, "env.n_basis=3"]) == 2
    assert "env.n_basis=3" in capsys.readouterr().err


def test_eval_name():
    assert evaluate.eval_name([]) == "run_config"
    assert (evaluate.eval_name(["env.offsets=[-0.05,-0.03]", "env.axis=y"])
            == "env.offsets=-0.05,-0.03__env.axis=y")
    assert evaluate.eval_name(["env.offsets=[[0.01, 0.02],[0.03,0.04]]"]) == "env.offsets=0.01,0.02_0.03,0.04"
    assert evaluate.eval_name(["env.x=a/b"]) == "env.x=a-b"
    long = [f"env.offsets=[{','.join(['0.01'] * 60)}]"]
    other = [f"env.offsets=[{','.join(['0.01'] * 61)}]"]
    assert len(evaluate.eval_name(long)) <= 120 and evaluate.eval_name(long) != evaluate.eval_name(other)
