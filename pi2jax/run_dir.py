"""The run directory: its files, its lock, its atomic creation, its metrics.

A run directory holds ``config.yaml`` (the resolved config that ran), ``metrics.jsonl`` (one
JSON row per update), ``checkpoints/`` (orbax, :mod:`pi2jax.checkpoint`),
``final_policy.npz``, plots, and ``.lock``. One process at a time writes a run directory:
:meth:`RunDir.lock` takes an exclusive ``fcntl.flock`` on ``.lock`` (holding the writer's
PID) for the whole run; the OS releases it when the process ends, also on SIGKILL. A new run
directory appears atomically: it is filled in a temporary sibling and renamed into place, so
it is never seen without its ``config.yaml`` and ``checkpoints/``.

Metrics rows are appended and flushed one per update; reading them is :mod:`pi2jax.metrics`.
"""

from __future__ import annotations

import errno
import fcntl
import io
import json
import os
import shutil
import tempfile
import time

import numpy as np

from pi2jax import config as config_lib
from pi2jax.config import ExperimentConfig
from pi2jax.metrics import METRICS_FILE, MetricsRead, RunDirError, load_history, read_metrics, write_csv

__all__ = [
    "RunDirError",
    "MetricsRead",
    "CONFIG_FILE",
    "METRICS_FILE",
    "CHECKPOINT_DIR",
    "FINAL_POLICY_FILE",
    "LOCK_FILE",
    "RunDir",
    "read_metrics",
    "load_history",
    "write_atomic",
]

CONFIG_FILE = "config.yaml"
CHECKPOINT_DIR = "checkpoints"
FINAL_POLICY_FILE = "final_policy.npz"
LOCK_FILE = ".lock"


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Write a file so that it is either the old or the complete new one, even after a kill."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "wb" if isinstance(data, bytes) else "w") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _why_not_creatable(path: str) -> str | None:
    """Why ``path`` cannot be created (a file on the way, no permission, read-only), or None."""
    ancestor = os.path.dirname(path)
    while not os.path.exists(ancestor):
        ancestor = os.path.dirname(ancestor)
    if not os.path.isdir(ancestor):
        return f"{ancestor} is a file, not a directory"
    try:
        if os.statvfs(ancestor).f_flag & os.ST_RDONLY:
            return f"{ancestor} is on a read-only file system"
    except OSError:
        pass
    if not os.access(ancestor, os.W_OK | os.X_OK):
        return f"no permission to write in {ancestor}"
    return None


class RunDir:
    """One run directory: paths, lock, atomic creation, config, metrics, final policy.

    Args:
        path: the directory (made absolute); an empty path is refused.
    """

    def __init__(self, path: str | os.PathLike):
        if path is None or not os.fspath(path).strip():
            raise RunDirError("the run directory (--out-dir / run.out_dir) must not be empty")
        self.path = os.path.abspath(os.fspath(path))
        self.config_path = os.path.join(self.path, CONFIG_FILE)
        self.metrics_path = os.path.join(self.path, METRICS_FILE)
        self.checkpoint_dir = os.path.join(self.path, CHECKPOINT_DIR)
        self.final_policy_path = os.path.join(self.path, FINAL_POLICY_FILE)
        self._lock_fd: int | None = None
        self._metrics_file = None

    # ------------------------------------------------------------------ state and checks

    def is_run(self) -> bool:
        """Whether the directory holds a pi2jax run (``config.yaml`` and ``checkpoints/``)."""
        return os.path.isfile(self.config_path) and os.path.isdir(self.checkpoint_dir)

    def check_new(self, overwrite: bool) -> None:
        """Check that a new run can be created here, before anything is compiled or written.

        Raises:
            RunDirError: the path is a file, a non-empty directory (without ``overwrite``),
                not a run (with ``overwrite``), in use, or cannot be created.
        """
        p = self.path
        if os.path.exists(p) and not os.path.isdir(p):
            raise RunDirError(f"{p} is a file, not a run directory")
        if os.path.isdir(p) and os.listdir(p):
            if self.is_run():
                self._raise_if_locked()
            if not overwrite:
                raise RunDirError(f"{p} exists and is not empty; pass --resume to continue it or --overwrite to replace it")
            if not self.is_run():
                raise RunDirError(f"refusing to overwrite {p}: it does not hold a pi2jax run")
        why = _why_not_creatable(p) if not os.path.isdir(p) else _why_not_creatable(os.path.join(p, "x"))
        if why:
            raise RunDirError(f"cannot create the run directory {p}: {why}")

    def check_existing(self) -> None:
        """Check that the directory holds a run that can be resumed (does not lock it)."""
        if not os.path.exists(self.path):
            raise RunDirError(f"cannot resume {self.path}: no such directory")
        if not os.path.isdir(self.path):
            raise RunDirError(f"cannot resume {self.path}: it is a file, not a run directory")
        if not self.is_run():
            raise RunDirError(f"cannot resume {self.path}: not a run directory (no {CONFIG_FILE} and {CHECKPOINT_DIR}/)")

    # ------------------------------------------------------------------ lock

    def _raise_if_locked(self) -> None:
        fd = self._try_lock(os.path.join(self.path, LOCK_FILE), create=False)
        if fd is not None:
            os.close(fd)

    def _try_lock(self, lock_path: str, create: bool = True) -> int | None:
        try:
            fd = os.open(lock_path, os.O_RDWR | (os.O_CREAT if create else 0), 0o644)
        except FileNotFoundError:
            return None
        except OSError as e:
            raise RunDirError(f"cannot lock {self.path}: {e.strerror} ({lock_path})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirError(
                f"{self.path} is in use by another run (PID {holder}); wait for it to end or stop it first"
            ) from None
        return fd

    def lock(self) -> None:
        """Take the exclusive lock of the directory for this process (kept until :meth:`close`).

        Raises:
            RunDirError: another process holds it (its PID named), or the directory was
                replaced while locking.
        """
        if self._lock_fd is not None:
            return
        lock_path = os.path.join(self.path, LOCK_FILE)
        fd = self._try_lock(lock_path)
        try:
            same = os.fstat(fd).st_ino == os.stat(lock_path).st_ino
        except OSError:
            same = False
        if not same:  # replaced by an --overwrite between open and lock
            os.close(fd)
            raise RunDirError(f"{self.path} was replaced by another run while locking it; try again")
        self._hold(fd)

    def _hold(self, fd: int) -> None:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def close(self) -> None:
        """Close the metrics file and release the lock."""
        if self._metrics_file is not None:
            self._metrics_file.close()
            self._metrics_file = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ creation

    def create(self, cfg: ExperimentConfig, overwrite: bool = False) -> None:
        """Create the run directory atomically, locked, holding ``config.yaml`` and ``checkpoints/``.

        It is filled in a temporary sibling and renamed into place (replacing an empty
        directory, or with ``overwrite`` the run there, whose lock is taken first).

        Raises:
            RunDirError: as :meth:`check_new`, or another run created it first.
        """
        self.check_new(overwrite)
        parent, name = os.path.split(self.path)
        try:
            os.makedirs(parent, exist_ok=True)
            tmp = tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=parent)
        except OSError as e:
            raise RunDirError(f"cannot create the run directory {self.path}: {e.strerror}") from None
        try:
            write_atomic(os.path.join(tmp, CONFIG_FILE), config_lib.dump(cfg))
            os.mkdir(os.path.join(tmp, CHECKPOINT_DIR))
            fd = self._try_lock(os.path.join(tmp, LOCK_FILE))
            self._hold(fd)
            self._move_into_place(tmp, overwrite)
        except BaseException:
            self.close()
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def _move_into_place(self, tmp: str, overwrite: bool) -> None:
        if not (overwrite and os.path.isdir(self.path) and os.listdir(self.path)):
            self._rename_into_place(tmp)
            return
        with RunDir(self.path) as previous:
            previous.lock()  # nobody else writes the run we replace
            trash = tempfile.mkdtemp(prefix=f".{os.path.basename(self.path)}.old-", dir=os.path.dirname(self.path))
            os.rename(self.path, os.path.join(trash, "run"))
            try:
                self._rename_into_place(tmp)
            except BaseException:
                os.rename(os.path.join(trash, "run"), self.path)  # put the old run back
                raise
            finally:
                shutil.rmtree(trash, ignore_errors=True)

    def _rename_into_place(self, tmp: str) -> None:
        try:
            os.rename(tmp, self.path)  # replaces an empty directory, never a non-empty one
        except OSError as e:
            if e.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise RunDirError(f"cannot create the run directory {self.path}: {e.strerror}") from None
            self._raise_if_locked()
            raise RunDirError(f"{self.path} was created by another run meanwhile; pass --resume or --overwrite") from None

    # ------------------------------------------------------------------ contents

    def read_config(self) -> ExperimentConfig:
        """The run's ``config.yaml``, strictly validated."""
        return config_lib.load(self.config_path)

    def write_config(self, cfg: ExperimentConfig) -> None:
        write_atomic(self.config_path, config_lib.dump(cfg))

    def metrics(self) -> MetricsRead:
        return read_metrics(self.metrics_path)

    def keep_metrics_until(self, step: int) -> tuple[list[dict], list[str]]:
        """Cut the metrics back to updates ``<= step`` (a resume redoes the later ones).

        Damaged lines are skipped, duplicates dropped. The file is rewritten only if that
        changes it; if any line is dropped other than rows the resume recomputes, the
        original is kept beside it as ``metrics.jsonl.<time>.bak``.

        Returns:
            (rows kept, one message per thing to report).
        """
        read = self.metrics()
        kept = [r for r in read.rows if r["update"] <= step]
        notes = [f"{METRICS_FILE} {p}: skipped" for p in read.problems]
        if len(kept) == read.n_lines:
            return kept, notes
        if read.problems:
            backup = f"{self.metrics_path}.{time.strftime('%Y%m%dT%H%M%S')}.bak"
            shutil.copy2(self.metrics_path, backup)
            notes.append(f"the original {METRICS_FILE} is kept as {backup}")
        write_atomic(self.metrics_path, "".join(json.dumps(r) + "\n" for r in kept))
        return kept, notes

    def append_metrics(self, row: dict) -> None:
        """Append one row and flush it (a kill loses at most the row being written)."""
        if self._metrics_file is None:
            self._metrics_file = open(self.metrics_path, "a")
        self._metrics_file.write(json.dumps(row) + "\n")
        self._metrics_file.flush()

    def write_metrics_csv(self) -> str:
        """``metrics.csv`` in long format from ``metrics.jsonl``; returns its path."""
        path = os.path.join(self.path, "metrics.csv")
        write_csv(load_history(self.path), path)
        return path

    def save_final_policy(self, states) -> None:
        """``final_policy.npz``: theta [S, P, D, B], goal [S, P, D], noise [S, P, D], update [S]."""
        buf = io.BytesIO()
        np.savez(
            buf,
            theta=np.asarray(states.policy.theta),
            goal=np.asarray(states.policy.goal),
            noise_shape=np.asarray(states.noise.shape),
            noise_goal=np.asarray(states.noise.goal),
            update=np.asarray(states.update),
        )
        write_atomic(self.final_policy_path, buf.getvalue())
