"""Reliability of a run directory: one writer at a time, atomic creation, metrics
that survive damaged lines, resumes that run the config they record, signals at any moment,
and refusals (exit 2, one line) before anything is compiled or written. Toy via-point task;
in-process runs share their compiled functions."""

import csv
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

from pi2jax import batch, cli, trainer
from pi2jax.checkpoint import CheckpointError, Checkpoints
from pi2jax.run_dir import RunDir, RunDirError, read_metrics
from pi2jax.strict import ConfigError
from pi2jax.trainer import Interrupted, train

from toyrun import OVERRIDES, REPO, TEST_CONFIG, TRAIN, config  # noqa: E402,F401

N = 6

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


def start(out, n=N, overrides=(), **kw):
    return train(config(n_updates=n, checkpoint_every=3), out_dir=out, overrides=OVERRIDES + list(overrides), **kw)


def resume(out, overrides=(), **kw):
    return train(None, out_dir=out, resume=True, overrides=list(overrides), **kw)


def updates(run_dir):
    return [r["update"] for r in read_metrics(os.path.join(run_dir, "metrics.jsonl")).rows]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run of N updates with checkpoints 3 and 6."""
    out = tmp_path_factory.mktemp("finished") / "run"
    states, history = start(out)
    return states, history, out


@pytest.fixture
def copy(finished, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished[2], out)
    return out


# ----------------------------------------------------------------------------- one writer


@pytest.mark.medium
def test_second_writer_refused_with_pid_and_first_keeps_every_row(tmp_path):
    out = tmp_path / "run"
    out.mkdir()  # two fresh runs on one empty --out-dir
    refused = []

    def second_writers(update, row):
        if update != 2:
            return
        for attempt in (lambda: resume(out), lambda: start(out), lambda: start(out, overwrite=True)):
            with pytest.raises(RunDirError, match=f"in use by another run \\(PID {os.getpid()}\\)") as e:
                attempt()
            refused.append(str(e.value))

    start(out, progress_fn=second_writers)
    assert len(refused) == 3
    assert updates(out) == list(range(N + 1))
    with open(out / "metrics.jsonl") as f:
        assert [json.loads(line)["update"] for line in f] == list(range(N + 1))  # each once, in order
    assert (out / ".lock").read_text().strip() == str(os.getpid())
    resume(out)  # released at the end: the next writer gets it


def test_lock_names_the_holder_and_is_released(tmp_path):
    rd = RunDir(tmp_path / "run")
    rd.create(trainer._as_config(config(), OVERRIDES))
    other = RunDir(tmp_path / "run")
    with pytest.raises(RunDirError, match=f"PID {os.getpid()}"):
        other.lock()
    rd.close()
    other.lock()
    other.close()


# ----------------------------------------------------------------------------- metrics


def test_read_metrics_skips_only_damaged_lines(tmp_path):
    rows = [json.dumps({"update": u, "cost": [float(u)]}) + "\n" for u in range(11)]
    damaged = rows[:4] + ["garbage\n"] + rows[4:5] + [rows[5][:12] + "\n"] + rows[6:] + [rows[7], rows[8][:10]]
    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(damaged))
    read = read_metrics(path)
    assert [r["update"] for r in read.rows] == [0, 1, 2, 3, 4, 6, 7, 8, 9, 10]
    assert len(read.problems) == 4, read.problems  # garbage, half row, repeated 7, cut last line
    assert any("line 5: not JSON" in p for p in read.problems)
    assert any("incomplete last line" in p for p in read.problems)


@pytest.mark.medium
def test_resume_after_damaged_metrics_keeps_every_good_row(copy):
    lines = (copy / "metrics.jsonl").read_text().splitlines(keepends=True)
    original = [json.loads(line) for line in lines]
    damaged = lines[:4] + ["not json at all\n"] + lines[4:5] + [lines[5][: len(lines[5]) // 2] + "\n"] + lines[6:]
    (copy / "metrics.jsonl").write_text("".join(damaged))
    messages = []
    resume(copy, [f"run.n_updates={N + 2}"], log=messages.append)
    assert updates(copy) == [0, 1, 2, 3, 4, 6, 7, 8]  # only the damaged row 5 is missing
    kept = {r["update"]: r for r in read_metrics(copy / "metrics.jsonl").rows}
    for row in original:
        if row["update"] != 5:
            assert kept[row["update"]] == row
    backups = [p for p in os.listdir(copy) if p.startswith("metrics.jsonl.") and p.endswith(".bak")]
    assert len(backups) == 1 and (copy / backups[0]).read_text() == "".join(damaged)
    assert any("line 5: not JSON" in m for m in messages) and any("gaps" in m for m in messages)


# ----------------------------------------------------------------------------- resume config


@pytest.mark.parametrize("override,field", [
    ("run.seed=1", "run.seed"),
    ("exploration.shape_noise=[5.0]", "exploration.shape_noise"),
    ("exploration.goal_noise=[1.0]", "exploration.goal_noise"),
])
def test_no_effect_change_on_resume_refused(finished, override, field):
    out = finished[2]
    before = [(out / name).read_bytes() for name in ("metrics.jsonl", "config.yaml")]
    with pytest.raises(ConfigError, match=f"{field}.*no effect"):
        resume(out, [override, f"run.n_updates={N + 2}"])
    assert [(out / name).read_bytes() for name in ("metrics.jsonl", "config.yaml")] == before


def test_hand_edited_config_refused_override_applied_and_recorded(copy):
    cfg = yaml.safe_load((copy / "config.yaml").read_text())
    cfg["learner"]["decay"] = 0.5
    (copy / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    with pytest.raises(ConfigError, match="learner.decay: 0.95 -> 0.5"):
        resume(copy, [f"run.n_updates={N + 1}"])
    messages = []
    resume(copy, ["learner.decay=0.5", f"run.n_updates={N + 1}"], log=messages.append)
    assert any("changed settings" in m and "learner.decay" in m for m in messages)
    assert yaml.safe_load((copy / "config.yaml").read_text())["learner"]["decay"] == 0.5
    with Checkpoints(copy / "checkpoints") as ck:
        assert ck.saved_config(N + 1)["learner"]["decay"] == 0.5


def test_checkpoint_update_count_must_match_its_step(finished, copy):
    with Checkpoints(copy / "checkpoints") as ck:
        states, cfg = ck.restore(N, finished[0])
        ck.save(N + 1, states, cfg)  # holds update N under step N + 1
    with pytest.raises(CheckpointError, match=f"holds update counts \\[{N}\\], not {N + 1}"):
        resume(copy, [f"run.n_updates={N + 3}"])


def test_empty_step_directory_is_not_the_latest_checkpoint(copy):
    (copy / "checkpoints" / "99").mkdir()
    messages = []
    resume(copy, [f"run.n_updates={N + 1}"], log=messages.append)
    assert any(f"resumed {copy} at update {N}" in m for m in messages)
    assert any("empty checkpoint directory" in m for m in messages)
    assert not (copy / "checkpoints" / "99").exists()


# ----------------------------------------------------------------------------- creation and signals


def wait_for(path, proc, timeout=120):
    t = time.time()
    while not os.path.exists(path):
        if proc.poll() is not None:
            raise AssertionError(f"train.py ended early: {proc.communicate()}")
        if time.time() - t > timeout:
            raise AssertionError(f"{path} did not appear")
        time.sleep(0.001)


@pytest.mark.slow  # train.py subprocess
def test_kill_right_after_the_run_dir_appears_then_resume_or_overwrite(tmp_path, finished):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, TRAIN, TEST_CONFIG, *OVERRIDES, f"run.n_updates={N}",
                             "run.checkpoint_every=3", "--out-dir", str(out), "--quiet"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_for(out, proc)
    proc.kill()
    proc.wait()
    assert (out / "config.yaml").is_file() and (out / "checkpoints").is_dir()  # never half made
    states, history = resume(out)
    assert updates(out) == list(range(N + 1))
    np.testing.assert_array_equal(history["cost"], finished[1]["cost"])
    start(out, overwrite=True)
    assert updates(out) == list(range(N + 1))


@pytest.mark.slow  # train.py subprocess
def test_sigint_during_startup_exits_130_with_a_message(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, TRAIN, TEST_CONFIG, *OVERRIDES, "--out-dir", str(out)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wait_for(out, proc)  # the directory appears before the compile
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "stopped by SIGINT before the first checkpoint" in err and "Traceback" not in err


def test_sigterm_after_the_loop(tmp_path, monkeypatch):
    out = tmp_path / "run"
    real = trainer.plots.write_all

    def plots_then_sigterm(*args, **kw):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kw)

    monkeypatch.setattr(trainer.plots, "write_all", plots_then_sigterm)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Interrupted) as e:
        start(out, overrides=["run.plots=true"], handle_signals=True)
    assert e.value.signum == signal.SIGTERM and e.value.update == N
    assert signal.getsignal(signal.SIGTERM) is before
    assert (out / "final_policy.npz").is_file() and updates(out) == list(range(N + 1))


# ----------------------------------------------------------------------------- refusals


def cli_refusal(capsys, *args, status=2):
    compiled = len(batch._COMPILED)
    assert cli.main([*map(str, args), "--quiet"]) == status
    assert len(batch._COMPILED) == compiled  # refused before anything was compiled
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize("overrides,needle", [
    (["learner.eliteness=.inf"], "learner.eliteness"),
    (["env.acc_weight=.nan"], "env.acc_weight"),
    (["env.via_weight=.inf"], "env.via_weight"),
    (["learner.temperature=.inf"], "learner.temperature"),
    (["learner.reuse=best", "learner.n_reuse=50"], "learner.n_reuse"),
    (["run.seed=100000000000000000000000"], "run.seed"),
    (["run.seed=-1"], "run.seed"),
    (["run.distributed=true"], "run.distributed"),
    (["learner.n_trials=1000000000"], "GiB"),
    (["run.n_sessions=1000000000"], "GiB"),
    (["run.out_dir=''"], "run.out_dir"),
])
def test_bad_values_exit_2_one_line_nothing_written(tmp_path, capsys, overrides, needle):
    out = tmp_path / "run"
    err = cli_refusal(capsys, TEST_CONFIG, *overrides, "--out-dir", out)
    assert needle in err and not out.exists()


@pytest.mark.parametrize("content,needle", [
    (b"- 1\n- 2\n", "must be a mapping"),
    (b"name: \xff\xfe\n", "not UTF-8"),
    (b"name: a\nname: b\n", "duplicate key 'name'"),
    (b"name: [1,\n", "not valid YAML"),
])
def test_bad_config_files_exit_2(tmp_path, capsys, content, needle):
    path = tmp_path / "c.yaml"
    path.write_bytes(content)
    assert needle in cli_refusal(capsys, path, "--out-dir", tmp_path / "run")
    assert "is a directory" in cli_refusal(capsys, tmp_path, "--out-dir", tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_bad_out_dirs_exit_2(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert "is a file, not a directory" in cli_refusal(capsys, TEST_CONFIG, "--out-dir", tmp_path / "file" / "run")
    assert "is a file, not a run directory" in cli_refusal(capsys, TEST_CONFIG, "--out-dir", tmp_path / "file")
    if os.geteuid() != 0:  # root may write anywhere
        (tmp_path / "locked").mkdir(mode=0o500)
        assert "no permission" in cli_refusal(capsys, TEST_CONFIG, "--out-dir", tmp_path / "locked" / "run")
    for args in (["--out-dir", ""], ["--resume", str(tmp_path), "--overwrite"]):
        with pytest.raises(SystemExit) as e:
            cli.parse_args([TEST_CONFIG, *args])
        assert e.value.code == 2
    with pytest.raises(RunDirError, match="must not be empty"):
        train(config(), out_dir="")


def test_every_checkpoint_damaged_is_one_line_and_both_are_kept_aside(copy, capsys):
    for step in (3, N):
        os.remove(copy / "checkpoints" / str(step) / "state" / "manifest.ocdbt")
    assert cli.main(["--resume", str(copy), "--quiet"]) == 1
    *warnings, err = capsys.readouterr().err.strip().splitlines()  # --quiet keeps the warnings
    assert [f"checkpoint step {s} " in w and "damaged" in w for s, w in zip((N, 3), warnings)] == [True, True]
    assert "no readable checkpoint left" in err and "--overwrite" in err, err
    assert len(err) < 400, err
    assert sorted(os.listdir(copy / "checkpoints")) == ["3.damaged", f"{N}.damaged"]


def test_progress_lines_callback_and_long_csv(tmp_path):
    out = tmp_path / "run"
    messages, seen = [], []
    _, history = start(out, overrides=["run.log_every=2"], log=messages.append,
                       progress_fn=lambda u, row: seen.append((u, row["cost"])))
    lines = [m for m in messages if m.startswith("update ")]
    assert [m.split()[1] for m in lines] == ["0/6", "2/6", "4/6", "6/6"]  # update 0: the initial policy
    assert [u for u, _ in seen] == list(range(N + 1))
    assert [c for _, c in seen] == history["cost"].tolist()
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == (N + 1) * 3 and {"update", "session", "cost", "acc", "via", "control_cost"} <= set(rows[0])
    got = np.asarray([float(r["cost"]) for r in rows]).reshape(N + 1, 3)
    np.testing.assert_array_equal(got, history["cost"])
