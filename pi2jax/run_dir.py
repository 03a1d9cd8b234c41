"""The run directory: its files, its lock, its atomic creation, its metrics.

A run directory holds ``config.yaml`` (the resolved config that ran), ``metrics.jsonl`` (one
JSON row per update), ``checkpoints/`` (orbax, :mod:`pi2jax.checkpoint`),
``final_policy.npz``, ``meta.json`` (provenance: one record per session of work on the run,
:func:`session_record`), plots, ``report.html`` (:mod:`pi2jax.report`) and ``.lock``. One process at a time writes a run directory:
:meth:`RunDir.lock` takes an exclusive ``fcntl.flock`` on ``.lock`` (holding the writer's
PID) for the whole run; the OS releases it when the process ends, also on SIGKILL. A new run
directory appears atomically: it is filled in a temporary sibling and renamed into place, so
it is never seen without its ``config.yaml`` and ``checkpoints/``.

Metrics rows are appended and flushed one per update; reading them is :mod:`pi2jax.metrics`.

Nothing in a run directory is trusted to point where its name says (:mod:`pi2jax.safe_io`):
its files and folders are used only if they are what they are named for (a regular file, a
real directory), never through a symlink, so nothing outside the directory is read,
written, truncated, renamed or removed. Nothing under ``checkpoints/``, however deep, may
be a link, FIFO, socket or device (:func:`pi2jax.safe_io.check_tree`). The writer holds the
directory open from :meth:`RunDir.lock` / :meth:`RunDir.create` to :meth:`RunDir.close`:
its files are written relative to that descriptor, ``checkpoints/`` is opened relative to
it (:meth:`RunDir.checkpoints_fd`), and before each write :meth:`RunDir.check_held` makes
sure the path still leads to the directory held; a run whose directory was renamed and
replaced (by a link, another directory) stops with one line saying where its files are,
instead of writing into whatever the name leads to now. Leftovers of a creation or an
``--overwrite`` that was killed (``.NAME.tmp-*``, ``.NAME.old-*`` beside the directory,
``*.tmp-PID`` inside) are removed by the next run that owns the name.
"""

from __future__ import annotations

import datetime
import errno
import fcntl
import importlib.metadata
import io
import json
import os
import platform
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np

from pi2jax import config as config_lib
from pi2jax import safe_io
from pi2jax.config import ConfigError, ExperimentConfig
from pi2jax.metrics import METRICS_FILE, MetricsRead, MetricsShape, RunDirError, load_history, read_metrics, write_csv
from pi2jax.safe_io import UnsafePath, write_atomic
from pi2jax.signals import printable

__all__ = [
    "RunDirError",
    "MetricsRead",
    "MetricsShape",
    "CONFIG_FILE",
    "METRICS_FILE",
    "CHECKPOINT_DIR",
    "FINAL_POLICY_FILE",
    "LOCK_FILE",
    "META_FILE",
    "RunDir",
    "session_record",
    "engine_record",
    "versions",
    "git_state",
    "read_metrics",
    "load_history",
    "write_atomic",
]

CONFIG_FILE = "config.yaml"
CHECKPOINT_DIR = "checkpoints"
FINAL_POLICY_FILE = "final_policy.npz"
LOCK_FILE = ".lock"
CSV_FILE = "metrics.csv"
META_FILE = "meta.json"
REPORT_FILE = "report.html"  # pi2jax.report
METRICS_UNSHARE_LIMIT = 1 << 30  # bytes of a hard-linked metrics.jsonl copied (reading it bounds it lower)
META_LIMIT = 4 << 20  # bytes of meta.json read back (a session's record is about 1 kB)
# entries the tools write into a run directory: each must be what it is named for, never a link
FILES = (CONFIG_FILE, METRICS_FILE, CSV_FILE, FINAL_POLICY_FILE, LOCK_FILE, META_FILE, REPORT_FILE)
DIRS = (CHECKPOINT_DIR, "eval", "render", "tensorboard", "wandb")  # the last two: run.loggers
LEFTOVER_AGE_S = 60.0  # a leftover without its lock is removed only when older than this
# what checkpoints/ of a run holds: steps, steps set aside (damaged / incomplete), orbax's temporaries
STEP_ENTRY = re.compile(r"^\d+(\.(damaged|incomplete)(-\d+)?|\.orbax-checkpoint-tmp-.*)?$")
# other entries a run's writers make: backups of the metrics, temporaries of atomic writes
_RUN_EXTRA = re.compile(r"^(.+\.png|metrics\.jsonl\.\d{8}T\d{6}\.bak|.+\.tmp-\d+)$")


def _written_by_a_run(name: str) -> bool:
    return name in FILES or name in DIRS or bool(_RUN_EXTRA.match(name))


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
        self.meta_path = os.path.join(self.path, META_FILE)
        self._lock_fd: int | None = None
        self._dir_fd: int | None = None  # the directory itself, held while locked (writer)
        self._metrics_file = None

    # ------------------------------------------------------------------ state and checks

    def is_run(self) -> bool:
        """Whether the directory holds a pi2jax run (``config.yaml`` and ``checkpoints/``,
        neither of them a symlink). Enough to resume or evaluate it (which check its files
        one by one); replacing it takes :meth:`why_not_a_run`."""
        return _lexists(self.config_path) and _lexists(self.checkpoint_dir)

    def why_not_a_run(self) -> str | None:
        """Why the directory is not recognisably a pi2jax run, or None if it is one.

        A run holds only what pi2jax writes (:data:`FILES`, :data:`DIRS`, ``*.png``,
        ``metrics.jsonl.*.bak``, temporaries of its writers); its ``config.yaml`` is a pi2jax
        config; ``checkpoints/`` holds only step directories (``3``, ``3.damaged``,
        ``3.incomplete``, orbax's ``3.orbax-checkpoint-tmp-*``); and it has a ``.lock``,
        ``meta.json`` or ``metrics.jsonl``. ``--overwrite`` replaces nothing else: a folder
        of a project that happens to hold a ``config.yaml`` and a ``checkpoints/`` is not a
        run. Nothing is opened but ``config.yaml`` (bounded, never through a link).
        """
        if not self.is_run():
            return f"it has no {CONFIG_FILE} and {CHECKPOINT_DIR}/"
        try:
            names = sorted(os.listdir(self.path))
            steps = sorted(os.listdir(self.checkpoint_dir))
        except OSError as e:
            return f"it cannot be listed ({e.strerror})"
        foreign = [n for n in names if not _written_by_a_run(n)]
        if foreign:
            more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
            return f"it holds {printable(foreign[0], 80)}{more}, which pi2jax does not write"
        strange = [n for n in steps if not STEP_ENTRY.match(n)]
        if strange:
            more = f" and {len(strange) - 1} more" if len(strange) > 1 else ""
            return (f"its {CHECKPOINT_DIR}/ holds {printable(strange[0], 80)}{more}, which is not a checkpoint "
                    "step of pi2jax")
        if not any(_lexists(os.path.join(self.path, n)) for n in (LOCK_FILE, META_FILE, METRICS_FILE)):
            return f"it has none of {LOCK_FILE}, {META_FILE}, {METRICS_FILE}"
        try:
            self.read_config()
        except (ConfigError, OSError) as e:
            return f"its {CONFIG_FILE} is not a pi2jax config ({printable(' '.join(str(e).split()), 160)})"
        return None

    def check_entries(self) -> None:
        """Refuse a run directory whose known entries are links or of the wrong kind (a
        directory where ``metrics.csv`` belongs, a symlinked ``checkpoints/`` or ``.lock``,
        a link, FIFO, socket or device anywhere under ``checkpoints/``), before anything is
        compiled or written.

        Raises:
            RunDirError: naming the entry.
        """
        try:
            for name in FILES:
                safe_io.check_entry(os.path.join(self.path, name), "file")
            for name in DIRS:
                safe_io.check_entry(os.path.join(self.path, name), "dir")
            for name in sorted(os.listdir(self.path)):
                if name.endswith(".png"):
                    safe_io.check_entry(os.path.join(self.path, name), "file")
            if os.path.isdir(self.checkpoint_dir):  # every entry, however deep (lstat only: no FIFO opened)
                fd = safe_io.open_dir(self.checkpoint_dir)
                try:
                    safe_io.check_tree(fd, self.checkpoint_dir)
                finally:
                    os.close(fd)
        except UnsafePath as e:
            raise RunDirError(f"{self.path}: {e.strerror}") from None

    def check_writable(self) -> None:
        """Check, by trying, that the directory and its metrics take writes (a read-only or
        immutable directory or file is found here, not after the first update).

        Raises:
            RunDirError: naming the path and the reason.
        """
        probe = os.path.join(self.path, f".write-probe.tmp-{os.getpid()}")
        try:
            os.close(safe_io.open_file(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL))
            os.unlink(probe)
            if _lexists(self.metrics_path):
                os.close(safe_io.open_file(self.metrics_path, os.O_WRONLY | os.O_APPEND))
        except OSError as e:
            where = e.filename if isinstance(e.filename, str) else self.path
            raise RunDirError(f"cannot write in the run directory {self.path}: {e.strerror or e} ({where})") from None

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
            if overwrite:
                self.check_entries()  # the lock of the run replaced is taken: never through a link
            if self.is_run():
                self._raise_if_locked()
            if not overwrite:
                raise RunDirError(f"{p} exists and is not empty; pass --resume to continue it or --overwrite to replace it")
            why = self.why_not_a_run()
            if why is not None:
                raise RunDirError(f"refusing to overwrite {p}: it is not a pi2jax run ({why}); nothing was changed")
        why = _why_not_creatable(p) if not os.path.isdir(p) else _why_not_creatable(os.path.join(p, "x"))
        if why:
            raise RunDirError(f"cannot create the run directory {p}: {why}")

    def check_existing(self) -> None:
        """Check that the directory holds a run that can be resumed (does not lock it)."""
        if not os.path.exists(self.path):
            left = _previous_runs(self.path)
            hint = (f" (an --overwrite that was stopped left the run it replaced in {left[0]}; move it back to "
                    "resume it)") if left else ""
            raise RunDirError(f"cannot resume {self.path}: no such directory{hint}")
        if not os.path.isdir(self.path):
            raise RunDirError(f"cannot resume {self.path}: it is a file, not a run directory")
        self.check_entries()
        if not self.is_run():
            raise RunDirError(f"cannot resume {self.path}: not a run directory (no {CONFIG_FILE} and {CHECKPOINT_DIR}/)")

    # ------------------------------------------------------------------ lock

    def _raise_if_locked(self) -> None:
        fd = self._try_lock(os.path.join(self.path, LOCK_FILE), create=False)
        if fd is not None:
            os.close(fd)

    def _try_lock(self, lock_path: str, create: bool = True) -> int | None:
        try:
            fd = safe_io.open_file(lock_path, os.O_RDWR | (os.O_CREAT if create else 0))
        except FileNotFoundError:
            return None
        except UnsafePath as e:
            raise RunDirError(f"cannot lock {self.path}: {e.strerror}") from None
        except OSError as e:
            raise RunDirError(f"cannot lock {self.path}: {e.strerror} ({lock_path})") from None
        if os.fstat(fd).st_nlink > 1:  # a hard link: its other name may lie outside the run
            os.close(fd)
            raise RunDirError(f"cannot lock {self.path}: {lock_path} has other hard links; refusing to write it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise RunDirError(f"{self.path} is in use by {holder}; wait for it to end or stop it first") from None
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
        dir_fd = self._open_dir(self.path)
        try:
            fd = self._try_lock(lock_path)
        except BaseException:
            os.close(dir_fd)
            raise
        try:
            held = os.stat(LOCK_FILE, dir_fd=dir_fd, follow_symlinks=False)
            same = os.path.samestat(os.fstat(fd), os.lstat(lock_path)) and os.path.samestat(os.fstat(fd), held)
        except OSError:
            same = False
        if not same:  # replaced by an --overwrite between open and lock
            os.close(fd)
            os.close(dir_fd)
            raise RunDirError(f"{self.path} was replaced by another run while locking it; try again")
        self._hold(fd)
        self._dir_fd = dir_fd

    def lock_shared(self) -> None:
        """A shared lock for a reader (``--evaluate``): refused while a run writes the
        directory, and it keeps a run from starting to write it meanwhile. A run without a
        ``.lock`` is read as it is. Nothing is written into ``.lock``.

        Raises:
            RunDirError: a run is writing the directory (its PID named), or ``.lock`` is a link.
        """
        if self._lock_fd is not None:
            return
        lock_path = os.path.join(self.path, LOCK_FILE)
        try:
            fd = safe_io.open_file(lock_path, os.O_RDONLY)
        except FileNotFoundError:
            return
        except OSError as e:
            raise RunDirError(f"cannot read {self.path}: {e.strerror} ({lock_path})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirError(f"{self.path} is being written by a run (PID {holder}); try again when that run ends") from None
        self._lock_fd = fd

    def _hold(self, fd: int) -> None:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def close(self) -> None:
        """Close the metrics file, release the lock and the directory held."""
        if self._metrics_file is not None:
            self._metrics_file.close()
            self._metrics_file = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = None
        if self._dir_fd is not None:
            os.close(self._dir_fd)
            self._dir_fd = None

    # ------------------------------------------------------------------ the directory held

    def _open_dir(self, path: str) -> int:
        try:
            return safe_io.open_dir(path, follow=True)  # the path the user named may be a link (runs/latest)
        except UnsafePath as e:
            raise RunDirError(f"cannot use {self.path}: {e.strerror}") from None
        except OSError as e:
            raise RunDirError(f"cannot open the run directory {self.path}: {e.strerror}") from None

    def check_held(self, writing: str = "it") -> None:
        """Make sure the run directory's path still leads to the directory this writer holds
        (locked or created); a reader, or a directory not held, passes.

        Args:
            writing: what is about to be written (a file name), in the message.

        Raises:
            RunDirError: one line: the path was renamed and replaced (now a link, another
                directory, nothing), and where the run's files are now when that can be told.
        """
        if self._dir_fd is None:
            return
        now = safe_io.replaced(self._dir_fd, self.path)
        if now is None:
            return
        raise RunDirError(f"{self.path} was replaced while the run was writing {writing} (now {now}); stopping: "
                          + safe_io.whereabouts(self._dir_fd, "the run's files and its last checkpoint"))

    def checkpoints_fd(self) -> int | None:
        """``checkpoints/`` opened relative to the directory held (never through a link), for
        :class:`pi2jax.checkpoint.Checkpoints` to hold; None when no directory is held (the
        caller opens it by its path).

        Raises:
            RunDirError: the directory was replaced, or ``checkpoints/`` is a link or missing.
        """
        if self._dir_fd is None:
            return None
        self.check_held(f"{CHECKPOINT_DIR}/")
        try:
            return safe_io.open_dir(CHECKPOINT_DIR, dir_fd=self._dir_fd, label=self.checkpoint_dir)
        except UnsafePath as e:
            raise RunDirError(f"{self.path}: {e.strerror}") from None
        except OSError as e:
            raise RunDirError(f"cannot open {self.checkpoint_dir}: {e.strerror}") from None

    def write_file(self, name: str, data: str | bytes) -> None:
        """``write_atomic`` of the run's file ``name``: into the directory held (relative to
        its descriptor), once :meth:`check_held` passed; by path when none is held."""
        self.check_held(name)
        if self._dir_fd is None:
            write_atomic(os.path.join(self.path, name), data)
        else:
            write_atomic(name, data, dir_fd=self._dir_fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ creation

    def create(self, cfg: ExperimentConfig, overwrite: bool = False, meta: dict | None = None) -> None:
        """Create the run directory atomically, locked, holding ``config.yaml``, ``checkpoints/``
        and, when given, ``meta`` as ``meta.json``.

        It is filled in a temporary sibling and renamed into place (replacing an empty
        directory, or with ``overwrite`` the run there, whose lock is taken first).

        Raises:
            RunDirError: as :meth:`check_new`, or another run created it first.
        """
        self.check_new(overwrite)
        parent, name = os.path.split(self.path)
        try:
            os.makedirs(parent, exist_ok=True)
            remove_leftovers(self.path)
            tmp = tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=parent)
        except OSError as e:
            raise RunDirError(f"cannot create the run directory {self.path}: {e.strerror}") from None
        try:
            fd = self._try_lock(os.path.join(tmp, LOCK_FILE))  # first: a locked leftover is never removed
            self._hold(fd)
            self._dir_fd = self._open_dir(tmp)  # held: the run directory once renamed into place
            write_atomic(os.path.join(tmp, CONFIG_FILE), config_lib.dump(cfg))
            if meta is not None:
                write_atomic(os.path.join(tmp, META_FILE), _meta_text(meta))
            os.mkdir(os.path.join(tmp, CHECKPOINT_DIR))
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
            why = previous.why_not_a_run()  # again, locked: it may have changed since check_new
            if why is not None:
                raise RunDirError(f"refusing to overwrite {self.path}: it is not a pi2jax run ({why}); nothing was changed")
            trash = tempfile.mkdtemp(prefix=f".{os.path.basename(self.path)}.old-", dir=os.path.dirname(self.path))
            write_atomic(os.path.join(trash, REPLACEMENT_FILE), _identity(tmp) + "\n")
            os.rename(self.path, os.path.join(trash, "run"))  # set aside, not deleted, until the new run is in
            try:
                self._rename_into_place(tmp)
            except BaseException:
                os.rename(os.path.join(trash, "run"), self.path)  # put the old run back
                shutil.rmtree(trash, ignore_errors=True)  # only the replacement note is left in it
                raise
            shutil.rmtree(trash, ignore_errors=True)  # the new run is in place: the old one goes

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
        """The run's ``config.yaml``, strictly validated (a field it predates that changed its
        default takes the value the run was made with, ``config.RECORDED_BEFORE``); read
        never through a link, at most ``config.CONFIG_LIMIT`` bytes.

        Raises:
            ConfigError: not a valid config, or too large.
            RunDirError: ``config.yaml`` is a link or not a regular file.
            OSError: it cannot be read.
        """
        try:
            data = safe_io.read_bytes(self.config_path, config_lib.CONFIG_LIMIT)
        except UnsafePath as e:
            raise RunDirError(f"{self.path}: {e.strerror}") from None
        except OSError as e:
            if e.errno == errno.EFBIG:
                raise ConfigError(f"{self.config_path} holds more than the {config_lib.CONFIG_LIMIT} bytes a config "
                                  "may hold; refused unread") from None
            raise
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ConfigError(f"{self.config_path} is not UTF-8 text (byte {e.start})") from None
        return config_lib.loads(text, self.config_path, recorded=True)

    def config_for_this_machine(self, overrides=()) -> tuple[dict, list[str]]:
        """The run's config as a dict, with the fields that name places on this machine
        (``run.cache_dir``) set by this process, not by the run directory
        (:func:`pi2jax.config.for_this_machine`); and one message per stored value not obeyed."""
        return config_lib.for_this_machine(config_lib.to_dict(self.read_config()), overrides)

    def write_config(self, cfg: ExperimentConfig) -> None:
        self.write_file(CONFIG_FILE, config_lib.dump(cfg))

    def read_meta(self) -> tuple[dict, str | None]:
        """``meta.json`` of the run, or a fresh one without sessions when it is missing or
        unreadable (a run made before it existed, a damaged file).

        Returns:
            (meta with a ``sessions`` list, None or why the file could not be used).

        Raises:
            RunDirError: ``meta.json`` is a link or not a regular file.
        """
        try:
            meta = json.loads(safe_io.read_bytes(self.meta_path, META_LIMIT))
        except FileNotFoundError:
            return {"sessions": []}, f"{META_FILE} was missing: the sessions before this one are not recorded"
        except UnsafePath as e:
            raise RunDirError(f"{self.path}: {e.strerror}") from None
        except RecursionError:
            return {"sessions": []}, f"{META_FILE} could not be read (nested too deeply): it is written anew"
        except (OSError, ValueError) as e:
            why = getattr(e, "strerror", None) or " ".join(str(e).split())[:120]
            return {"sessions": []}, f"{META_FILE} could not be read ({why}): it is written anew"
        if not isinstance(meta, dict) or not isinstance(meta.get("sessions"), list):
            return {"sessions": []}, f"{META_FILE} holds no list of sessions: it is written anew"
        return meta, None

    def write_meta(self, meta: dict) -> None:
        """Replace ``meta.json`` atomically (never through a link)."""
        self.write_file(META_FILE, _meta_text(meta))

    def metrics(self, shape: MetricsShape | None = None) -> MetricsRead:
        """The run's metrics rows (checked against ``shape`` when given; :func:`read_metrics`)."""
        return read_metrics(self.metrics_path, shape)

    def keep_metrics_until(self, step: int, shape: MetricsShape | None = None,
                           checkpoint_goal: np.ndarray | None = None) -> tuple[list[dict], list[str]]:
        """Cut the metrics back to updates ``<= step`` (a resume redoes the later ones).

        Damaged lines are skipped. With ``shape``, a row that does not fit the run (wrong
        number of sessions, missing field, NaN cost) at an update the resume keeps is
        refused, naming its line. An update held by lines that differ is resolved by the
        checkpoint: at ``step``, the copy whose ``goal`` is the checkpoint's
        (``checkpoint_goal`` [S, P, D]) is kept; a conflict nothing can decide is refused.
        The file is rewritten only if that changes it; if any line is dropped other than
        rows the resume recomputes, the original is kept beside it as
        ``metrics.jsonl.<time>.bak``.

        Returns:
            (rows kept, one message per thing to report).

        Raises:
            RunDirError: a row that does not fit, or an undecidable conflict (lines named).
        """
        read = self.metrics(shape)
        invalid = read.invalid_at_or_below(step)
        if invalid:
            more = f" (and {len(invalid) - 1} more)" if len(invalid) > 1 else ""
            raise RunDirError(f"cannot resume {self.path}: {METRICS_FILE} {invalid[0]}{more}; "
                              "remove or repair the line (a backup of the file first)")
        by_update = {r["update"]: r for r in read.rows}
        notes = [f"{METRICS_FILE} {p}" for p in read.problems if "with different values" not in p]
        notes += [f"{METRICS_FILE} {m}: dropped (after the checkpoint)" for m in read.invalid if m not in invalid]
        for u, held in sorted(read.conflicts.items()):
            if u > step:
                continue
            match = [(n, r) for n, r in held if checkpoint_goal is not None and u == step
                     and np.array_equal(np.asarray(r["goal"], np.float32), np.asarray(checkpoint_goal, np.float32))]
            if len(match) != 1:
                lines = ", ".join(str(n) for n, _ in held)
                raise RunDirError(f"cannot resume {self.path}: {METRICS_FILE} lines {lines} hold update {u} with "
                                  "different values and the checkpoint does not tell which is right; remove the wrong one")
            by_update[u] = match[0][1]
            notes.append(f"{METRICS_FILE} update {u} repeated on lines {', '.join(str(n) for n, _ in held)}: "
                         f"kept line {match[0][0]}, the one the checkpoint of update {step} agrees with")
        kept = [by_update[u] for u in sorted(by_update) if u <= step]
        if len(kept) == read.n_lines and not read.conflicts:
            return kept, notes
        if read.problems or read.invalid:
            backup = f"{self.metrics_path}.{time.strftime('%Y%m%dT%H%M%S')}.bak"
            write_atomic(backup, safe_io.read_bytes(self.metrics_path, max(read.n_bytes, 1)))
            notes.append(f"the original {METRICS_FILE} is kept as {backup}")
        write_atomic(self.metrics_path, "".join(json.dumps(r) + "\n" for r in kept))
        return kept, notes

    def unshare(self) -> list[str]:
        """Give the files a run appends to (``metrics.jsonl``) a name of their own: a file
        with other hard links (a run copied with ``cp -al``, a link to a file outside the
        run) is copied into a fresh file that replaces it, so the rows appended next reach
        this run only; the other names keep the old content. ``.lock`` is refused instead
        (:meth:`lock`); every other file of a run is replaced by a rename, never written in
        place.

        Returns:
            One message per file unshared.
        """
        notes = []
        try:
            links = os.lstat(self.metrics_path).st_nlink
        except FileNotFoundError:
            return notes
        if links > 1:
            write_atomic(self.metrics_path, safe_io.read_bytes(self.metrics_path, METRICS_UNSHARE_LIMIT))
            notes.append(f"{METRICS_FILE} had {links - 1} other hard link{'s' * (links > 2)} (a copy made with "
                         "cp -al, or a link to a file elsewhere): it is now a file of its own, the others keep their rows")
        return notes

    def append_metrics(self, row: dict) -> None:
        """Append one row and flush it (a kill loses at most the row being written).

        Raises:
            RunDirError: ``metrics.jsonl`` is a link, not a regular file, or has other hard
                links (their other names may lie outside the run; :meth:`unshare` first).
        """
        if self._metrics_file is None:
            try:
                fd = safe_io.open_file(self.metrics_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
            except UnsafePath as e:
                raise RunDirError(f"{self.path}: {e.strerror}") from None
            if os.fstat(fd).st_nlink > 1:
                os.close(fd)
                raise RunDirError(f"{self.metrics_path} has other hard links (their names may lie outside the run); "
                                  "refusing to append to it")
            self._metrics_file = os.fdopen(fd, "a")
        self._metrics_file.write(json.dumps(row) + "\n")
        self._metrics_file.flush()

    def write_metrics_csv(self) -> str:
        """``metrics.csv`` in long format from ``metrics.jsonl``; returns its path."""
        path = os.path.join(self.path, CSV_FILE)
        self.check_held(CSV_FILE)
        write_csv(load_history(self.path), path)
        return path

    def read_final_policy(self, max_values: int) -> dict[str, np.ndarray]:
        """``final_policy.npz``, the one reader of it: theta [S, P, D, B], goal [S, P, D] and,
        where present, update [S], noise_shape / noise_goal [S, P, D]; read as
        :func:`pi2jax.safe_io.read_npz` does (no link, bounded, headers checked before
        allocation, no pickle, floats finite).

        Args:
            max_values: the most values theta may hold (the run's S x P x D x B, with room).

        Raises:
            FileNotFoundError: there is none (the run has not finished).
            RunDirError: a link, too large, or not a final policy (one line, naming it).
        """
        wanted = {"theta": ("f", 4), "goal": ("f", 3), "update": ("iu", 1), "noise_shape": ("f", 3),
                  "noise_goal": ("f", 3)}
        where = self.final_policy_path
        try:
            got = safe_io.read_npz(where, wanted, max_values, limit=16 * max_values + (1 << 20))
        except FileNotFoundError:
            raise
        except UnsafePath as e:
            raise RunDirError(f"{self.path}: {e.strerror}") from None
        except OSError as e:
            raise RunDirError(f"{where}: {e.strerror or e}") from None
        except ValueError as e:
            raise RunDirError(f"{where} is damaged: {e}") from None
        for name in ("theta", "goal"):
            if name not in got:
                raise RunDirError(f"{where} is damaged: it holds no {name}")
        s = got["theta"].shape[0]
        for name in ("goal", "update", "noise_shape", "noise_goal"):
            if name in got and got[name].shape[0] != s:
                raise RunDirError(f"{where} is damaged: {name} has {got[name].shape[0]} sessions, theta {s}")
        if got["goal"].shape[1:] != got["theta"].shape[1:3]:
            raise RunDirError(f"{where} is damaged: goal {list(got['goal'].shape)} does not fit theta "
                              f"{list(got['theta'].shape)}")
        return got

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
        self.write_file(FINAL_POLICY_FILE, buf.getvalue())


def _meta_text(meta: dict) -> str:
    return json.dumps(meta, indent=1, default=str) + "\n"


# ---------------------------------------------------------------------------- provenance

PACKAGES = ("pi2jax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "warp-lang", "numpy", "orbax-checkpoint")


def versions(packages=PACKAGES) -> dict[str, str | None]:
    """Installed versions of ``packages`` (from their metadata; imports none), None if absent."""
    out = {}
    for name in packages:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


# tracked paths whose changes do not make a checkout "dirty" (git pathspecs): documentation,
# including the published result records, which nothing a run executes reads
NOT_CODE = (":(exclude)docs", ":(exclude)*.md")


def git_state(path: str | None = None) -> dict | None:
    """``{"commit", "dirty"}`` of the git checkout the code at ``path`` (default: this
    package's parent folder) is the top of, or None (no checkout, no git, or the folder is
    only inside some other repository). ``dirty``: tracked files differ from the commit,
    the documentation aside (:data:`NOT_CODE`: ``docs/`` and Markdown files, which no run
    reads), so that publishing results into ``docs/`` does not make the next run "dirty".

    Outside a checkout (a copy of one on another machine, without ``.git``) the commit is
    read from ``PI2JAX_GIT_COMMIT`` and the flag from ``PI2JAX_GIT_DIRTY`` (``0``: none)."""
    state = _git_checkout(os.path.dirname(os.path.dirname(os.path.abspath(__file__))) if path is None else path)
    if state is None and os.environ.get("PI2JAX_GIT_COMMIT"):
        state = {"commit": os.environ["PI2JAX_GIT_COMMIT"], "dirty": os.environ.get("PI2JAX_GIT_DIRTY", "1") != "0",
                 "from": "PI2JAX_GIT_COMMIT"}
    return state


def _git_checkout(root: str) -> dict | None:

    def git(*args):
        res = subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=10,
                             stdin=subprocess.DEVNULL)
        if res.returncode != 0:
            raise OSError(res.stderr.strip())
        return res.stdout.strip()

    try:
        if os.path.realpath(git("rev-parse", "--show-toplevel")) != os.path.realpath(root):
            return None
        return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain", "--untracked-files=no", "--", ".", *NOT_CODE))}
    except (OSError, subprocess.SubprocessError, ValueError):
        return None


def now() -> str:
    """The time now, UTC, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def session_record(first_update: int, simulator: str, devices: list[str], platform_name: str,
                   engine: dict | None = None) -> dict:
    """The provenance of one session of work on a run (a start or a resume), ``end``,
    ``status`` and ``last_update`` filled in when it ends.

    Args:
        first_update: the update it starts from (0 for a new run, the checkpoint's step).
        simulator: the resolved ``run.backend`` (``mjx`` / ``native``).
        devices: the devices used (``str`` of each); platform_name: JAX's backend.
        engine: what simulated the trials (:func:`engine_record`), or None.
    """
    return {
        "start": now(),
        "end": None,
        "status": "running",
        "first_update": first_update,
        "last_update": None,
        "command": list(sys.argv),
        "executable": sys.executable,
        "cwd": os.getcwd(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions(),
        "git": git_state(),
        "jax_backend": platform_name,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "devices": devices,
        "simulator": simulator,
        "engine": engine if engine is not None else {"simulator": simulator},
    }


def engine_record(simulator: str, env: dict, platform_name: str) -> dict:
    """The engine of a run for ``meta.json``: the resolved ``run.backend``, and for ``mjx``
    the MJX implementation (``env.impl``) and, for Warp, its CUDA graph mode
    (``env.warp_graph``; ``auto`` is ``warp`` on a GPU and ``jax`` on the CPU) and the
    platform Warp ran on."""
    out = {"simulator": simulator}
    if simulator == "mjx" and "impl" in env:
        out["impl"] = env["impl"]
        if env["impl"] == "warp":
            graph = env.get("warp_graph", "auto")
            out["warp_graph"] = graph if graph != "auto" else ("jax" if platform_name == "cpu" else "warp")
            out["warp_device"] = platform_name
    return out


def _holder(fd: int) -> str:
    """Who holds the lock that ``fd``'s exclusive ``flock`` was refused: a run (the PID it
    wrote into ``.lock``), or, when a shared lock can be taken beside it, readers (an
    evaluation or a render, which write nothing into ``.lock``: the PID there is a writer's
    that has ended), named by their PIDs where ``/proc/locks`` lists them."""
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return f"another run (PID {os.pread(fd, 32, 0).decode(errors='replace').strip() or 'unknown'})"
    fcntl.flock(fd, fcntl.LOCK_UN)
    st, pids = os.fstat(fd), set()
    inode = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:  # "1: FLOCK  ADVISORY  READ  1234 fd:01:5678 0 EOF" (a waiter's line has "->" in the second field)
        with open("/proc/locks", "rb") as f:
            for line in f.read(1 << 20).decode(errors="replace").splitlines():
                part = line.split()
                if part[1:2] == ["FLOCK"] and part[3:4] == ["READ"] and part[5:6] == [inode] and part[4].isdigit():
                    pids.add(int(part[4]))
    except OSError:
        pass
    named = f", PID {', '.join(map(str, sorted(pids - {0})))}" if pids - {0} else ""
    return f"an evaluation or render (shared lock{named})"


def _lexists(path: str) -> bool:
    """Whether ``path`` exists as itself: a symlink counts as absent (never used)."""
    try:
        return not os.path.islink(path) and os.path.exists(path)
    except (OSError, ValueError):
        return False


def _previous_runs(path: str) -> list[str]:
    """Runs set aside by an ``--overwrite`` of ``path`` that was stopped midway."""
    parent, name = os.path.split(path)
    try:
        names = sorted(os.listdir(parent))
    except OSError:
        return []
    return [os.path.join(parent, n, "run") for n in names
            if n.startswith(f".{name}.old-") and os.path.isdir(os.path.join(parent, n, "run"))]


def _abandoned(directory: str, lock_rel: str) -> bool:
    """Whether nobody holds the lock of a leftover directory (its writer has ended)."""
    try:
        fd = safe_io.open_file(os.path.join(directory, lock_rel), os.O_RDONLY)
    except FileNotFoundError:  # not locked yet: abandoned only if nobody touched it lately
        try:
            return time.time() - os.lstat(directory).st_mtime > LEFTOVER_AGE_S
        except OSError:
            return False
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


REPLACEMENT_FILE = "replacement"  # in .NAME.old-*/: the device and inode of the run that replaces it


def _identity(path: str) -> str:
    st = os.lstat(path)
    return f"{st.st_dev}:{st.st_ino}"


def _replaced(path: str, old: str) -> bool:
    """Whether the run set aside in ``old`` (``.NAME.old-*``) by an ``--overwrite`` of
    ``path`` has its replacement in place: ``path`` is the very directory (device and
    inode, recorded in ``old/replacement`` before the swap) that the overwrite moved in.
    An overwrite stopped between setting the old run aside and moving the new one in
    leaves the old run as the only copy: it is kept (and a resume of ``path`` points at it)."""
    try:
        recorded = safe_io.read_bytes(os.path.join(old, REPLACEMENT_FILE), 64).decode().strip()
        return recorded == _identity(path)
    except (OSError, UnicodeDecodeError):
        return False


def remove_leftovers(path: str | os.PathLike) -> list[str]:
    """Remove what a killed creation or ``--overwrite`` of run directory ``path`` left
    beside it (``.NAME.tmp-*``, ``.NAME.old-*``) and inside it (``*.tmp-PID`` files),
    when no live process holds their lock. A run set aside by an ``--overwrite`` is
    removed only once its replacement is in place (:func:`_replaced`). Only entries named after ``path`` are touched;
    ``shutil.rmtree`` never follows a link.

    Returns:
        The paths removed.
    """
    path = os.path.abspath(os.fspath(path))
    parent, name = os.path.split(path)
    removed = []
    try:
        names = sorted(os.listdir(parent))
    except OSError:
        return removed
    for n in names:
        full = os.path.join(parent, n)
        if os.path.islink(full) or not os.path.isdir(full):
            continue
        if n.startswith(f".{name}.tmp-"):
            lock_rel = LOCK_FILE
        elif n.startswith(f".{name}.old-") and _replaced(path, full):
            lock_rel = os.path.join("run", LOCK_FILE)
        else:
            continue
        if _abandoned(full, lock_rel):
            shutil.rmtree(full, ignore_errors=True)
            removed.append(full)
    if os.path.isdir(path) and not os.path.islink(path):
        removed += [os.path.join(path, n) for n in safe_io.remove_stale_temporaries(path)]
    return removed
