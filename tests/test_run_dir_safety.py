"""A run directory cannot be turned against its user: links planted in it are refused and
their targets stay byte-identical, reads are bounded, metrics rows that do not fit the run
are refused at resume time with their line, leftovers of killed writers are cleaned, a
damaged newest checkpoint falls back to the previous one, and ``--evaluate`` never reads a
run while it is written. Toy via-point task, in-process runs (compiled once per module)."""

import fcntl
import json
import os
import shutil
import time

import numpy as np
import pytest

from pi2jax import batch, cli, evaluate
from pi2jax.metrics import MetricsShape, read_metrics
from pi2jax.run_dir import RunDir, RunDirError, remove_leftovers
from pi2jax.safe_io import UnsafePath, read_bytes, write_atomic

from toyrun import N_UPDATES as N, OVERRIDES, digest, resume

S = 3  # run.n_sessions in OVERRIDES

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


def lines_of(path):
    return (path / "metrics.jsonl").read_text().splitlines(keepends=True)


def one_line_refusal(capsys, argv, status=2):
    assert cli.main([*map(str, argv), "--quiet"]) == status
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


# ----------------------------------------------------------------------------- links


@pytest.mark.parametrize("entry", [".lock", "metrics.jsonl", "config.yaml", "metrics.csv", "final_policy.npz"])
def test_a_linked_file_is_refused_and_its_target_unchanged(copy, outside, entry, capsys):
    target = outside / "data.txt"
    (copy / entry).unlink()
    (copy / entry).symlink_to(target)
    before = digest(outside)
    err = one_line_refusal(capsys, ["--resume", copy, f"run.n_updates={N + 1}"])
    assert entry in err and "symbolic link" in err
    if entry not in ("config.yaml",):  # a new run over it is refused too (the lock of the old run is never followed)
        err = one_line_refusal(capsys, ["configs/test_viapoint.yaml", *OVERRIDES, "--out-dir", copy, "--overwrite"])
        assert "symbolic link" in err
    assert digest(outside) == before and target.read_text() == "IMPORTANT DATA\n"


def test_a_linked_checkpoint_dir_or_step_is_refused_and_its_target_unchanged(copy, outside, capsys):
    before = digest(outside)
    step = copy / "checkpoints" / "12"
    step.symlink_to(outside / "12")  # a step of the run pointing outside
    err = one_line_refusal(capsys, ["--resume", copy, f"run.n_updates={N + 1}"])
    assert "checkpoints/12" in err and "symbolic link" in err
    step.unlink()
    shutil.rmtree(copy / "checkpoints")
    (copy / "checkpoints").symlink_to(outside)  # the whole folder
    for argv in (["--resume", copy, f"run.n_updates={N + 1}"],
                 ["configs/test_viapoint.yaml", *OVERRIDES, "--out-dir", copy, "--overwrite"]):
        assert cli.main([*map(str, argv), "--quiet"]) == 2
    capsys.readouterr()
    assert digest(outside) == before


def test_a_linked_eval_dir_is_refused_by_evaluate(copy, outside, capsys):
    (copy / "eval").symlink_to(outside)
    before = digest(outside)
    assert evaluate.main([str(copy)]) == 2
    err = capsys.readouterr().err.strip()
    assert "eval" in err and "symbolic link" in err and len(err.splitlines()) == 1
    assert digest(outside) == before


def test_plots_replace_a_planted_link_instead_of_writing_through_it(copy, outside):
    target = outside / "data.txt"
    (copy / "learning_curve.png").symlink_to(target)
    with pytest.raises(RunDirError, match="learning_curve.png.*symbolic link"):
        resume(copy, [f"run.n_updates={N + 1}"])
    # written by the library itself: the link is replaced, the target untouched
    write_atomic(copy / "learning_curve.png", b"png")
    assert (copy / "learning_curve.png").read_bytes() == b"png" and not (copy / "learning_curve.png").is_symlink()
    assert target.read_text() == "IMPORTANT DATA\n"


def test_reads_are_bounded_and_never_follow_links(tmp_path):
    path = tmp_path / "metrics.jsonl"
    with open(path, "wb") as f:
        f.truncate(10 << 20)  # a sparse 10 MB file
    shape = MetricsShape(n_sessions=3, n_primitives=1, n_dims=2, max_update=6)
    assert shape.max_bytes() < 10 << 20
    t = time.perf_counter()
    with pytest.raises(RunDirError, match="more than"):
        read_metrics(path, shape)
    assert time.perf_counter() - t < 1.0
    link = tmp_path / "full"
    link.symlink_to("/dev/full" if os.path.exists("/dev/full") else "/dev/zero")
    with pytest.raises(RunDirError, match="symbolic link"):
        read_metrics(link)
    with pytest.raises(UnsafePath, match="device"):
        read_bytes("/dev/zero", 100)


# ----------------------------------------------------------------------------- kinds and faults


@pytest.mark.parametrize("entry", ["metrics.csv", "final_policy.npz", "metrics.jsonl"])
def test_a_directory_where_a_file_belongs_is_refused_before_the_first_update(copy, entry, capsys):
    (copy / entry).unlink()
    (copy / entry).mkdir()
    compiled = len(batch._COMPILED)
    err = one_line_refusal(capsys, ["--resume", copy, f"run.n_updates={N + 1}"])
    assert entry in err and "directory" in err
    assert len(batch._COMPILED) == compiled


def test_garbage_final_policy_is_one_line(copy, capsys):
    (copy / "final_policy.npz").write_bytes(b"PK\x03\x04 not a zip at all")
    assert evaluate.main([str(copy), "--no-write"]) == 2
    err = capsys.readouterr().err.strip()
    assert "final_policy.npz is damaged" in err and len(err.splitlines()) == 1


def test_threshold_must_be_finite(copy, capsys):
    for bad in ("nan", "inf", "x"):
        with pytest.raises(SystemExit) as e:
            evaluate.main([str(copy), "--threshold", bad])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip()
        assert "--threshold" in err and len(err.splitlines()) == 1


# ----------------------------------------------------------------------------- metrics rows


def edit_row(copy, update, fn):
    lines = lines_of(copy)
    row = json.loads(lines[update])
    fn(row)
    lines[update] = json.dumps(row) + "\n"
    (copy / "metrics.jsonl").write_text("".join(lines))


@pytest.mark.parametrize("damage,needle", [
    (lambda r: r.update(cost=r["cost"][:-1]), "line 3 (update 2): cost has 2 values, the run has 3 sessions"),
    (lambda r: r.pop("components"), "line 3 (update 2): 'components' is missing"),
    (lambda r: r["cost"].__setitem__(1, float("nan")), "line 3 (update 2): cost[1] is nan"),
    (lambda r: r.update(goal=[[0.0]]), "line 3 (update 2): 'goal' is missing or not of shape"),
])
def test_a_row_that_does_not_fit_is_refused_at_resume_naming_its_line(copy, damage, needle, capsys):
    edit_row(copy, 2, damage)
    before = digest(copy)
    compiled = len(batch._COMPILED)
    err = one_line_refusal(capsys, ["--resume", copy, f"run.n_updates={N + 1}"])
    assert needle in err, err
    assert digest(copy) == before and len(batch._COMPILED) == compiled


def test_a_duplicate_is_resolved_by_the_checkpoint(copy):
    lines = lines_of(copy)
    wrong = json.loads(lines[N])
    wrong["goal"] = (np.asarray(wrong["goal"]) + 1.0).tolist()
    wrong["cost"] = [9.0] * S
    (copy / "metrics.jsonl").write_text("".join(lines) + json.dumps(wrong) + "\n")  # the later copy is wrong
    messages = []
    resume(copy, [f"run.n_updates={N + 1}"], log=messages.append)
    kept = {r["update"]: r for r in read_metrics(copy / "metrics.jsonl").rows}
    assert kept[N] == json.loads(lines[N])
    assert any(f"kept line {N + 1}" in m and "checkpoint" in m for m in messages), messages


def test_an_undecidable_duplicate_is_refused(copy):
    lines = lines_of(copy)
    other = json.loads(lines[2])
    other["cost"] = [9.0] * S
    (copy / "metrics.jsonl").write_text("".join(lines) + json.dumps(other) + "\n")
    with pytest.raises(RunDirError, match=f"lines 3, {N + 2} hold update 2 with different values"):
        resume(copy, [f"run.n_updates={N + 1}"])


# ----------------------------------------------------------------------------- lock, leftovers, fallback


def test_a_refused_resume_leaves_the_lock_file_as_it_was(copy, capsys):
    (copy / ".lock").write_text("12345\n")
    one_line_refusal(capsys, ["--resume", copy, "learner.n_trials=0"])
    assert (copy / ".lock").read_text() == "12345\n"


def test_leftovers_of_killed_writers_are_cleaned_by_the_next_owner(tmp_path):
    out = tmp_path / "run"
    old = time.time() - 3600
    tmp = tmp_path / ".run.tmp-dead"
    (tmp / "checkpoints").mkdir(parents=True)
    trash = tmp_path / ".run.old-dead"
    (trash / "run").mkdir(parents=True)
    (trash / "run" / ".lock").write_text("1\n")
    live = tmp_path / ".run.tmp-live"
    live.mkdir()
    (live / ".lock").write_text("2\n")
    other = tmp_path / ".other.tmp-dead"
    other.mkdir()
    for d in (tmp, trash, live, other):
        os.utime(d, (old, old))
    fd = os.open(live / ".lock", os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a writer still alive
    orphan = tmp_path / ".run.old-orphan"  # an overwrite stopped before its new run was in: the only copy
    (orphan / "run").mkdir(parents=True)
    (orphan / "run" / "config.yaml").write_text("name: old\n")
    os.utime(orphan, (old, old))
    try:
        out.mkdir()
        (out / "config.yaml").write_text("name: new\n")
        (out / "checkpoints").mkdir()
        st = os.lstat(out)
        (trash / "replacement").write_text(f"{st.st_dev}:{st.st_ino}\n")  # the run that replaced it is in place
        (out / "metrics.csv.tmp-999999999").write_text("half")
        removed = remove_leftovers(out)
    finally:
        os.close(fd)
    assert sorted(map(os.path.basename, removed)) == [".run.old-dead", ".run.tmp-dead", "metrics.csv.tmp-999999999"]
    assert live.is_dir() and other.is_dir()
    assert (orphan / "run" / "config.yaml").read_text() == "name: old\n"


def test_resume_after_a_stopped_overwrite_points_at_the_run_set_aside(tmp_path):
    (tmp_path / ".run.old-x" / "run").mkdir(parents=True)
    with pytest.raises(RunDirError, match=r"no such directory \(an --overwrite that was stopped left the run"):
        resume(tmp_path / "run")


def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_one(copy, capsys):
    os.remove(copy / "checkpoints" / str(N) / "state" / "manifest.ocdbt")
    shutil.rmtree(copy / "checkpoints" / str(N) / "state" / "ocdbt.process_0")
    assert cli.main(["--resume", str(copy), f"run.n_updates={N + 1}"]) == 0
    err = capsys.readouterr().err
    assert f"checkpoint step {N}" in err and "damaged" in err and "resume from step 3" in err, err
    assert "Traceback" not in err and "Event loop" not in err, err
    assert (copy / "checkpoints" / f"{N}.damaged").is_dir()
    assert [r["update"] for r in read_metrics(copy / "metrics.jsonl").rows] == list(range(N + 2))


def test_evaluate_refuses_a_run_being_written(copy):
    with RunDir(copy) as writer:
        writer.lock()
        with pytest.raises(evaluate.EvaluateError, match=f"being written by a run \\(PID {os.getpid()}\\)"):
            evaluate.evaluate_run(copy, write=False)
    with RunDir(copy) as reader:
        reader.lock_shared()
        with pytest.raises(RunDirError, match=f"in use by an evaluation or render \\(shared lock, PID {os.getpid()}\\)"):
            resume(copy, [f"run.n_updates={N + 1}"])


@pytest.mark.slow  # train.py subprocesses
def test_the_fallback_is_said_in_one_line_without_library_noise(finished, tmp_path):
    """orbax's failed read leaves tensorstore callbacks on a closed event loop and an
    unretrieved asyncio task: each used to print a traceback (intermittently) under our line."""
    import subprocess
    import sys

    from toyrun import REPO, TRAIN

    for i in range(3):
        out = tmp_path / f"run{i}"
        shutil.copytree(finished, out)
        os.remove(out / "checkpoints" / str(N) / "state" / "manifest.ocdbt")
        proc = subprocess.run([sys.executable, TRAIN, "--resume", str(out), f"run.n_updates={N + 1}", "--quiet"],
                              cwd=REPO, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "damaged" in lines[0] and "resume from step 3" in lines[0], proc.stderr
