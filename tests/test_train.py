"""Training runs end to end: outputs, exact resume (also after SIGKILL / SIGTERM / Ctrl-C),
refusals, determinism. Toy via-point task with a tiny DMP; compiled functions are shared
by every in-process run of the same experiment."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from pi2jax import plots
from pi2jax.checkpoint import Checkpoints, to_arrays
from pi2jax.strict import ConfigError
from pi2jax.trainer import Interrupted, RunDirError, load_history, train
from pi2jax.types import Capabilities

from toyrun import OVERRIDES, REPO, TEST_CONFIG, TRAIN, config  # noqa: E402,F401

N = 8

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


def run(out, n=N, resume=False, **kw):
    return train(config(n_updates=n, **kw.pop("run", {})) if not resume else None, out_dir=out,
                 resume=resume, overrides=OVERRIDES + kw.pop("overrides", []), **kw)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of N updates (checkpoints every 4)."""
    out = tmp_path_factory.mktemp("ref") / "run"
    states, history = train(config(n_updates=N, checkpoint_every=4), out_dir=out, overrides=OVERRIDES[:-1])
    return states, history, out


def metrics_rows(run_dir):
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


def assert_same_run(states, history, ref_states, ref_history):
    a, b = to_arrays(states), to_arrays(ref_states)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k
    for k in ("update", "cost", "explore_cost", "goal", "noise_shape", "noise_goal"):
        np.testing.assert_array_equal(history[k], ref_history[k][: len(history[k])], err_msg=k)
    for k, v in history["components"].items():
        np.testing.assert_array_equal(v, ref_history["components"][k][: len(v)], err_msg=k)


def test_end_to_end(reference):
    states, history, out = reference
    for name in ("config.yaml", "metrics.jsonl", "final_policy.npz", "learning_curve.png",
                 "cost_components.png"):
        assert (out / name).is_file(), name
    assert not (out / "goals.png").exists()  # shape-only learning: the goal never moves
    assert not (out / "metrics.png").exists()  # acc, via, control_cost: all are cost terms
    assert sorted(os.listdir(out / "checkpoints")) == ["4", "8"]
    assert [r["update"] for r in metrics_rows(out)] == list(range(N + 1))
    assert history["cost"].shape == (N + 1, 3) and history["goal"].shape == (N + 1, 3, 1, 2)
    assert np.isnan(history["explore_cost"][0]).all() and np.isfinite(history["explore_cost"][1:]).all()
    assert set(history["components"]) >= {"acc", "via", "control_cost"}
    assert history["cost"][-1].mean() < 0.8 * history["cost"][0].mean()  # learning works
    assert len(set(history["cost"][-1].tolist())) == 3  # sessions explore independently
    final = np.load(out / "final_policy.npz")
    np.testing.assert_array_equal(final["theta"], np.asarray(states.policy.theta))
    assert final["update"].tolist() == [N] * 3
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["learner"]["reuse"] == "best" and saved["run"]["out_dir"] == str(out)


def test_resume_redoes_lost_updates_bitwise(reference, tmp_path):
    out = tmp_path / "run"
    run(out, n=5, run=dict(checkpoint_every=3))  # checkpoints 3 and 5, metrics 0..5
    shutil.rmtree(out / "checkpoints" / "5")  # as if killed after update 5 but before its save
    states, history = run(out, resume=True, overrides=[f"run.n_updates={N}"])
    assert [r["update"] for r in metrics_rows(out)] == list(range(N + 1))  # no duplicates
    assert_same_run(states, history, *reference[:2])


def test_extend_finished_run_bitwise(reference, tmp_path):
    out = tmp_path / "run"
    run(out, n=4, run=dict(checkpoint_every=10))
    states, history = run(out, resume=True, overrides=[f"run.n_updates={N}"])
    assert_same_run(states, history, *reference[:2])
    assert yaml.safe_load((out / "config.yaml").read_text())["run"]["n_updates"] == N


def test_ctrl_c_saves_then_resume_bitwise(reference, tmp_path):
    out = tmp_path / "run"

    def log(msg):  # Ctrl-C arrives while the run is going
        if msg.startswith("update 2/"):
            os.kill(os.getpid(), signal.SIGINT)

    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when pytest was started in the background
    with pytest.raises(Interrupted) as e:
        run(out, run=dict(checkpoint_every=2), log=log, handle_signals=True)
    assert e.value.signum == signal.SIGINT and e.value.update == 2
    assert signal.getsignal(signal.SIGINT) is before  # whatever handler was there is restored
    with Checkpoints(out / "checkpoints") as ck:
        assert ck.latest() == 2
    states, history = run(out, resume=True)
    assert_same_run(states, history, *reference[:2])


def test_determinism(reference, tmp_path):
    states, history = run(tmp_path / "a", run=dict(checkpoint_every=4))
    assert_same_run(states, history, *reference[:2])
    _, other = run(tmp_path / "b", run=dict(seed=1))
    assert not np.array_equal(other["cost"][1:], reference[1]["cost"][1:])


@pytest.mark.parametrize(
    "override,field",
    [
        ("learner.n_trials=6", "learner.n_trials"),
        ("run.n_sessions=2", "run.n_sessions"),
        ("env.n_basis=6", "n_basis"),
        ("env.dt=0.05", "n_steps"),
        ("env.name=goal_target", "env.name"),
        ("learner.reuse=none", "learner.reuse"),
        ("learner.n_reuse=3", "learner.n_reuse"),
        ("run.n_updates=3", "run.n_updates"),  # below the latest checkpoint
    ],
)
def test_refuse_incompatible_resume(reference, override, field):
    out = reference[2]
    before = (out / "metrics.jsonl").read_bytes()
    with pytest.raises(ConfigError, match=field):
        train(None, out_dir=out, resume=True, overrides=[override])
    assert (out / "metrics.jsonl").read_bytes() == before


def test_resume_needs_a_run_dir(tmp_path):
    with pytest.raises(RunDirError, match="no such directory"):
        train(None, out_dir=tmp_path / "missing", resume=True)
    assert not (tmp_path / "missing").exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(RunDirError, match="not a run directory"):
        train(None, out_dir=tmp_path / "other", resume=True)
    with pytest.raises(RunDirError, match="refusing to overwrite"):
        run(tmp_path / "other", overwrite=True)
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine"


def test_existing_run_needs_resume_or_overwrite(reference, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(reference[2], out)
    with pytest.raises(RunDirError, match="--resume"):
        run(out)
    states, history = run(out, overwrite=True, run=dict(checkpoint_every=4))
    assert_same_run(states, history, *reference[:2])


def test_damaged_checkpoint_named_and_the_previous_one_resumed_bitwise(reference, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(reference[2], out)
    os.remove(out / "checkpoints" / "8" / "state" / "manifest.ocdbt")
    shutil.rmtree(out / "checkpoints" / "8" / "state" / "ocdbt.process_0")
    messages = []
    states, history = run(out, resume=True, log=messages.append)
    assert any("checkpoint step 8" in m and "damaged" in m and "resume from step 4" in m for m in messages), messages
    assert_same_run(states, history, *reference[:2])  # updates 5-8 redone from step 4, bitwise


def test_task_plot_hook(reference, tmp_path):
    history = reference[1]
    calls = []

    def plot(run_dir, hist):
        calls.append((run_dir, hist["cost"].shape))

    # the task's capabilities (pi2jax.tasks.capabilities): a plot hook and nothing else
    assert plots.write_all(str(tmp_path), history, Capabilities(name="fake", plot=plot), title="t") == []
    assert calls == [(str(tmp_path), history["cost"].shape)]
    assert (tmp_path / "learning_curve.png").stat().st_size > 1000


# ------------------------------------------------------------------------------ CLI


@pytest.fixture(scope="module")
def cli_env(tmp_path_factory):
    """Environment for train.py subprocesses: they share a persistent compilation cache."""
    cache = tmp_path_factory.mktemp("jax_cache")
    return dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
                JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")


def cli(env, *args):
    return subprocess.Popen([sys.executable, TRAIN, *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def wait_for_lines(path, n, proc, timeout=120):
    t = time.time()
    while time.time() - t < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"train.py ended early: {proc.communicate()}")
        if os.path.exists(path):
            with open(path) as f:
                if sum(1 for _ in f) >= n:
                    return
        time.sleep(0.002)
    raise AssertionError("train.py made no progress")


@pytest.mark.slow
def test_cli_sigkill_then_resume_bitwise(tmp_path, cli_env):
    out = tmp_path / "run"
    # checkpoint every update: most of the time is spent saving, so the kill lands mid-save often
    proc = cli(cli_env, TEST_CONFIG, *OVERRIDES, "run.n_updates=100000", "run.checkpoint_every=1", "--out-dir", str(out))
    wait_for_lines(out / "metrics.jsonl", 4, proc)
    with pytest.raises(RunDirError, match=f"in use by another run \\(PID {proc.pid}\\)"):  # one writer
        train(None, out_dir=out, resume=True)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL  # the OS released its lock: the resume below gets it
    with Checkpoints(out / "checkpoints") as ck:
        last = ck.latest()
    n = last + 3
    res = subprocess.run([sys.executable, TRAIN, "--resume", str(out), f"run.n_updates={n}", "--quiet"],
                         cwd=REPO, capture_output=True, text=True, env=cli_env)
    assert res.returncode == 0, res.stderr
    assert [r["update"] for r in metrics_rows(out)] == list(range(n + 1))
    ref_states, ref_history = run(tmp_path / "ref", n=n)
    with Checkpoints(out / "checkpoints") as ck:
        states, _ = ck.restore(n, ref_states)
    assert_same_run(states, load_history(str(out)), ref_states, ref_history)


@pytest.mark.slow
def test_cli_sigterm_saves_and_exits_nonzero(tmp_path, cli_env):
    out = tmp_path / "run"
    proc = cli(cli_env, TEST_CONFIG, *OVERRIDES, "run.n_updates=100000", "run.checkpoint_every=100000", "--out-dir", str(out))
    wait_for_lines(out / "metrics.jsonl", 3, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "SIGTERM" in err
    last = metrics_rows(out)[-1]["update"]
    with Checkpoints(out / "checkpoints") as ck:
        assert ck.latest() == last
    states, history = run(out, resume=True, overrides=[f"run.n_updates={last + 2}"])
    ref_states, ref_history = run(tmp_path / "ref", n=last + 2)
    assert_same_run(states, history, ref_states, ref_history)


@pytest.mark.slow
def test_cli_errors(tmp_path):
    res = subprocess.run([sys.executable, TRAIN, "--resume", str(tmp_path / "missing")], cwd=REPO,
                         capture_output=True, text=True)
    assert res.returncode == 2 and "no such directory" in res.stderr
    assert not (tmp_path / "missing").exists()
    res = subprocess.run([sys.executable, TRAIN, "--help"], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0 and "learner.n_trials=20" in res.stdout and "--resume" in res.stdout
