"""Checkpoints from anyone are safe to open, and a run directory swapped during training
cannot turn the run against what lies outside it.

No entry under ``checkpoints/`` may be a link, a FIFO, a socket or a device: it is found by
a bounded walk (``lstat`` only) before orbax opens anything, and a resume refuses it in one
line. While training, the run directory and ``checkpoints/`` are held open and orbax works
on the directory held (``/proc/self/fd``); a swap of either for a link is found before the
next write, and the run stops with one line, having written nothing outside. Toy via-point
task, in-process runs (compiled once per module) except the FIFO resumes, which run
``train.py`` in a subprocess so that a regression fails by a timeout instead of hanging.
"""

import os
import shutil
import subprocess
import sys

import pytest

from pi2jax import checkpoint, cli, safe_io
from pi2jax.checkpoint import Checkpoints
from pi2jax.run_dir import RunDir, RunDirError

from toyrun import N_UPDATES as N, REPO, TRAIN, resume, start
from toyrun import digest as _digest


def digest(path):
    return _digest(path, dirs=True)  # a new folder outside counts too


pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")




def swap_at(update, swap):
    """A ``progress_fn`` that calls ``swap()`` once, after update ``update``."""
    def progress_fn(u, row):
        if u == update:
            swap()
    return progress_fn


def one_line(e) -> str:
    msg = str(e.value)
    assert len(msg.splitlines()) == 1, msg
    return msg


def steps_in(directory):
    with Checkpoints(directory, create=False) as ck:
        return ck.steps()


# ----------------------------------------------------------------------------- checkpoints/ swapped during training


def test_checkpoints_swapped_for_a_link_during_training(tmp_path, outside):
    """``checkpoints/`` removed and replaced by a link to a directory with numeric folders:
    orbax used to save into it and its clean-up deleted a "checkpoint" there."""
    out = tmp_path / "run"
    before = digest(outside)

    def swap():
        shutil.rmtree(out / "checkpoints")
        (out / "checkpoints").symlink_to(outside)

    with pytest.raises(RunDirError) as e:
        start(out, progress_fn=swap_at(1, swap))
    msg = one_line(e)
    assert f"{out / 'checkpoints'} was replaced" in msg and "symbolic link" in msg, msg
    assert digest(outside) == before


# ----------------------------------------------------------------------------- links inside a step


@pytest.mark.parametrize("entry", ["state", "state/manifest.ocdbt"])
def test_a_linked_entry_inside_a_step_is_refused_at_resume(copy, outside, entry, capsys):
    """``checkpoints/6/state`` (or a file in it) a link to a copy outside: it used to be
    followed and read silently."""
    real = copy / "checkpoints" / str(N) / entry
    moved = outside / "planted"
    shutil.move(real, moved)
    real.symlink_to(moved)
    before = digest(outside)
    assert cli.main(["--resume", str(copy), f"run.n_updates={N + 1}", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"checkpoints/{N}/{entry} is a symbolic link" in err, err
    assert digest(outside) == before
    assert real.is_symlink() and not (copy / "checkpoints" / f"{N}.damaged").exists()


# ----------------------------------------------------------------------------- named pipes inside a step


@pytest.mark.parametrize("entry", ["_CHECKPOINT_METADATA", "state/manifest.ocdbt"])
def test_a_fifo_in_a_step_is_found_without_opening_it(copy, entry):
    fifo = copy / "checkpoints" / str(N) / entry
    fifo.unlink()
    os.mkfifo(fifo)
    with pytest.raises(RunDirError) as e:
        RunDir(copy).check_existing()
    assert f"checkpoints/{N}/{entry} is a named pipe" in one_line(e)


@pytest.mark.slow  # train.py subprocesses: a regression hangs, so it must fail by a timeout instead
@pytest.mark.parametrize("entry", ["_CHECKPOINT_METADATA", "state/manifest.ocdbt"])
def test_a_fifo_in_a_step_is_refused_at_resume_without_hanging(copy, entry):
    """A FIFO where orbax reads a file: the resume used to hang (the first SIGTERM
    ignored); it is refused in one line, exit 2, before anything is compiled."""
    fifo = copy / "checkpoints" / str(N) / entry
    fifo.unlink()
    os.mkfifo(fifo)
    try:
        proc = subprocess.run([sys.executable, TRAIN, "--resume", str(copy), f"run.n_updates={N + 1}", "--quiet"],
                              cwd=REPO, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the resume hung on the FIFO {fifo}")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert f"checkpoints/{N}/{entry} is a named pipe" in lines[0], proc.stderr


# ----------------------------------------------------------------------------- the run directory swapped during training


def test_run_dir_replaced_by_a_link_during_training(tmp_path, outside):
    """The run directory renamed and replaced by a link: final_policy.npz, meta.json and
    checkpoints used to be written into the link's target. The run stops with one line at
    its next write; what it wrote is in the directory held (renamed), resumable there."""
    out, moved = tmp_path / "run", tmp_path / "run.moved"
    before = digest(outside)

    def swap():
        os.rename(out, moved)
        out.symlink_to(outside)

    with pytest.raises(RunDirError) as e:
        start(out, progress_fn=swap_at(4, swap))
    msg = one_line(e)
    assert f"{out} was replaced while the run was writing" in msg and "symbolic link" in msg, msg
    assert str(moved) in msg, msg  # where its files are now
    assert digest(outside) == before
    assert steps_in(moved / "checkpoints") == [0, 3]
    assert not (moved / "final_policy.npz").exists()
    states, history = resume(moved)  # the last complete checkpoint is usable
    assert history["cost"].shape[0] == N + 1 and digest(outside) == before


def checkpoints_swapped_for(out, target):
    """What a swap of ``out/checkpoints`` for a link to ``target`` does (renamed aside first)."""
    def swap():
        os.rename(out / "checkpoints", out / "checkpoints.moved")
        (out / "checkpoints").symlink_to(target)

    return swap


def test_checkpoints_renamed_and_replaced_by_a_link_during_training(tmp_path, outside):
    """``checkpoints/`` renamed and replaced by a link: orbax used to save into the link's
    target and clean up there (only the last path component was guarded)."""
    out = tmp_path / "run"
    before = digest(outside)

    with pytest.raises(RunDirError) as e:
        start(out, progress_fn=swap_at(1, checkpoints_swapped_for(out, outside)))
    msg = one_line(e)
    assert f"{out / 'checkpoints'} was replaced" in msg and "symbolic link" in msg, msg
    assert digest(outside) == before
    assert steps_in(out / "checkpoints.moved") == [0]


def test_without_proc_the_path_is_checked_around_every_save(tmp_path, outside, monkeypatch):
    """Where ``/proc/self/fd`` is missing orbax gets the real path, checked against the
    directory held before and after each save: the swap is refused the same way."""
    monkeypatch.setattr(checkpoint, "PROC_FD", None)
    out = tmp_path / "run"
    before = digest(outside)

    with pytest.raises(RunDirError) as e:
        start(out, progress_fn=swap_at(1, checkpoints_swapped_for(out, outside)))
    assert f"{out / 'checkpoints'} was replaced" in one_line(e)
    assert digest(outside) == before


# ----------------------------------------------------------------------------- the walk is bounded


def test_the_walk_of_checkpoints_is_bounded(copy, monkeypatch):
    deep = copy / "checkpoints" / "deep"
    os.makedirs(deep / os.path.join(*["d"] * 40))
    with pytest.raises(RunDirError, match="nested more than"):
        RunDir(copy).check_existing()
    shutil.rmtree(deep)
    monkeypatch.setattr(safe_io, "TREE_MAX_ENTRIES", 20)
    with pytest.raises(RunDirError, match="more than 20 entries"):
        RunDir(copy).check_existing()


def test_a_run_named_through_a_link_of_its_own_still_resumes(copy, tmp_path):
    """The run directory the user names may itself be a link (``runs/latest``): it is held
    where it leads, and nothing is refused for it."""
    latest = tmp_path / "latest"
    latest.symlink_to(copy)
    states, history = resume(latest, [f"run.n_updates={N + 1}"])
    assert history["cost"].shape[0] == N + 2
    assert steps_in(copy / "checkpoints") == [N, N + 1]
