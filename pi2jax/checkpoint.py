"""Checkpoints of the batched learner state with orbax-checkpoint.

A checkpoint is one directory per update count under ``<run>/checkpoints/<step>/`` holding
the whole state of all S sessions (as a flat dict of NumPy arrays named by their pytree
path, e.g. ``policy.theta``) and the resolved config it was made with (JSON). Orbax
writes into ``<step>.orbax-checkpoint-tmp-*`` and renames it when complete, so a run
killed mid-save leaves only a temporary directory, which is never listed as a step and is
removed when the directory is opened again.

Arrays are stored without device shardings and restored as NumPy arrays, so a checkpoint
made on a GPU restores on a CPU. Typed PRNG keys are stored as their ``key_data``
(uint32) and rewrapped with the template's key implementation, bitwise.

Checkpoints may come from anyone, and the directory may be swapped while a run uses it.
:class:`Checkpoints` holds the directory open (``O_NOFOLLOW``) and, before orbax opens
anything, walks the whole tree (:func:`check_tree`: every step directory and every file
orbax reads, by ``lstat`` only, bounded): a link, FIFO, socket or device anywhere is
refused with :class:`UnsafeCheckpoints` naming it (planted, not damage: nothing is set aside,
followed or removed). Orbax is given ``/proc/self/fd/<fd>`` where ``/proc`` exists, so it
always works in the directory held, whatever happens to its name; elsewhere the real
path. Either way the path is checked to still lead to the directory held, and the tree
walked again, before and after every save (orbax's clean-up of old steps included),
restore and listing: a swap stops the run with one line instead of letting orbax write,
read or delete outside.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from pi2jax import safe_io
from pi2jax.errors import CheckpointError, UnsafeCheckpoints
from pi2jax.safe_io import UnsafePath

__all__ = ["CheckpointError", "UnsafeCheckpoints", "to_arrays", "from_arrays", "Checkpoints", "check_tree",
           "set_aside_incomplete"]

METADATA_FILE = "_CHECKPOINT_METADATA"  # orbax writes it into every finalised step directory
# where a process's open descriptors are paths (Linux); None: orbax gets the real path
PROC_FD = safe_io.PROC_FD


def set_aside_incomplete(directory: str | os.PathLike) -> list[str]:
    """Move step directories that orbax never finalised out of the way of the step list.

    A directory named like a step (``99/``) without orbax's metadata file is not a
    checkpoint (made by hand, or cut short outside orbax's temporary-directory protocol);
    listed as a step it would count as the latest one. Empty ones are removed, others are
    renamed ``<step>.incomplete`` (kept for inspection).

    Returns:
        One line per directory set aside, saying what was done.
    """
    directory = os.fspath(directory)
    done = []
    for name in sorted(os.listdir(directory)) if os.path.isdir(directory) else []:
        path = os.path.join(directory, name)
        if not (name.isdigit() and os.path.isdir(path)) or os.path.exists(os.path.join(path, METADATA_FILE)):
            continue
        if not os.listdir(path):
            os.rmdir(path)
            done.append(f"removed the empty checkpoint directory {path}")
        else:
            target = f"{path}.incomplete"
            if os.path.exists(target):
                target = f"{target}-{os.getpid()}"
            os.rename(path, target)
            done.append(f"{path} is not a complete checkpoint (no {METADATA_FILE}); moved it aside")
    return done


def _name(path) -> str:
    parts = []
    for p in path:
        if isinstance(p, jax.tree_util.GetAttrKey):
            parts.append(p.name)
        elif isinstance(p, jax.tree_util.DictKey):
            parts.append(str(p.key))
        elif isinstance(p, jax.tree_util.SequenceKey):
            parts.append(str(p.idx))
        else:
            parts.append(str(p).strip(".[]'"))
    return ".".join(parts) or "root"


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def to_arrays(tree: Any) -> dict[str, np.ndarray]:
    """Flat ``{path: np.ndarray}`` of a pytree; typed PRNG keys become their key data.

    Empty leaves (e.g. the trial buffer when nothing is reused) are left out: orbax cannot
    store them and they hold no data; :func:`from_arrays` takes them from the template.
    """
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    out = {}
    for path, x in leaves:
        if _is_key(x):
            x = jax.random.key_data(x)
        if isinstance(x, jax.Array) and not x.is_fully_addressable:  # sharded across hosts
            from jax.experimental import multihost_utils

            x = multihost_utils.process_allgather(x, tiled=True)
        a = np.asarray(jax.device_get(x))
        if a.size:
            out[_name(path)] = a
    return out


def from_arrays(arrays: dict[str, np.ndarray], template: Any) -> Any:
    """Inverse of :func:`to_arrays`: a pytree shaped like ``template``.

    Raises:
        CheckpointError: a leaf is missing or extra, or its shape / dtype differs from the
            template's (the message names the leaf).
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    names = [_name(p) for p, _ in leaves]
    extra = sorted(set(arrays) - set(names))
    if extra:
        hint = ""
        if any(n.startswith("baseline.") for n in extra):  # LearnerState.baseline, before EvosaxState
            hint = ("; its baseline.* entries are the earlier layout of the evosax learners' state (now "
                    "EvosaxState: es.*, origin.*), which this version does not continue: start the run afresh")
        raise CheckpointError(f"checkpoint has entries the run does not: {extra}{hint}")
    out = []
    for name, (_, t) in zip(names, leaves):
        want = jax.random.key_data(t) if _is_key(t) else t
        if name not in arrays and np.size(want) == 0:
            out.append(t)
            continue
        if name not in arrays:
            raise CheckpointError(f"checkpoint lacks {name!r}")
        a = arrays[name]
        if tuple(a.shape) != tuple(want.shape) or a.dtype != want.dtype:
            raise CheckpointError(
                f"checkpoint entry {name!r} is {a.dtype}{list(a.shape)}, the run needs "
                f"{want.dtype}{list(want.shape)}"
            )
        out.append(jax.random.wrap_key_data(a, impl=jax.random.key_impl(t)) if _is_key(t) else jax.numpy.asarray(a))
    return jax.tree_util.tree_unflatten(treedef, out)


class Checkpoints:
    """The checkpoints of one run directory (an ``ocp.CheckpointManager``, saving synchronously).

    The directory is held open for the life of the object; see the module's docstring for
    the checks made around every use.

    Args:
        directory: where the step directories live (created if missing and ``create``).
        keep: how many of the latest checkpoints to keep.
        create: create ``directory`` if it is missing; otherwise it must exist.
        fd: the directory already held open (e.g. opened relative to the run directory's
            descriptor, :meth:`pi2jax.run_dir.RunDir.checkpoints_fd`); it is closed by
            :meth:`close`. None: ``directory`` is opened here (never through a link).

    Raises:
        CheckpointError: ``directory`` is missing (without ``create``).
        UnsafeCheckpoints: it is a link or not a directory, or its tree holds a link, FIFO,
            socket or device, or is too large or deep to walk (the message names it).
    """

    def __init__(self, directory: str | os.PathLike, keep: int = 2, create: bool = True, *, fd: int | None = None):
        self.directory = os.path.abspath(os.fspath(directory))
        self._fd = self._open(create) if fd is None else fd
        self._manager = None
        try:
            self._check()  # before orbax opens anything: its constructor reads every step's metadata
            options = ocp.CheckpointManagerOptions(
                max_to_keep=keep,
                create=False,  # the directory exists: it is held
                enable_async_checkpointing=False,
                cleanup_tmp_directories=True,  # partial saves of a killed run
            )
            self._manager = ocp.CheckpointManager(
                self._orbax_path(),
                options=options,
                item_handlers={"state": ocp.PyTreeCheckpointHandler(), "config": ocp.JsonCheckpointHandler()},
            )
            self._check()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ the directory held

    def _open(self, create: bool) -> int:
        try:
            if create:
                os.makedirs(os.path.dirname(self.directory), exist_ok=True)
                safe_io.ensure_dir(self.directory)
            return safe_io.open_dir(self.directory)
        except FileNotFoundError:
            raise CheckpointError(f"no checkpoint directory {self.directory}") from None
        except UnsafePath as e:
            raise UnsafeCheckpoints(e.strerror) from None

    def _orbax_path(self) -> str:
        """``/proc/self/fd/<fd>`` (the directory held, whatever its name) where it is that
        directory, else the real path (checked around each use by :meth:`_check`)."""
        if PROC_FD is not None:
            proc = f"{PROC_FD}/{self._fd}"
            try:
                if os.path.samestat(os.stat(proc), os.fstat(self._fd)):
                    return proc
            except OSError:
                pass
        return self.directory

    def _check(self, doing: str = "the run was using it") -> None:
        """Refuse a directory whose path no longer leads to the one held, or whose tree
        holds anything but regular files and directories.

        Args:
            doing: what was being done, in the message.

        Raises:
            UnsafeCheckpoints: one line naming the path or the entry.
        """
        now = safe_io.replaced(self._fd, self.directory)
        if now is not None:
            raise UnsafeCheckpoints(f"{self.directory} was replaced while {doing} (now {now}); stopping: "
                                    + safe_io.whereabouts(self._fd, "the checkpoints saved"))
        try:
            check_tree(self._fd, self.directory)
        except UnsafePath as e:
            raise UnsafeCheckpoints(e.strerror) from None

    def steps(self) -> list[int]:
        """Steps of the complete checkpoints, ascending.

        Raises:
            UnsafeCheckpoints: as :meth:`_check`.
        """
        self._check()
        self._manager.reload()
        return sorted(self._manager.all_steps())

    def latest(self) -> int | None:
        """The newest complete step, or None."""
        steps = self.steps()
        return steps[-1] if steps else None

    def save(self, step: int, state: Any, config: dict) -> None:
        """Save ``state`` (any pytree) and its config as checkpoint ``step`` (blocking).

        Raises:
            CheckpointError: the save failed (disk full, permissions, ...).
            UnsafeCheckpoints: the directory was replaced, or holds a link, FIFO, ... (before
                or after the save).
        """
        arrays = to_arrays(state)
        self._check(f"saving checkpoint step {step}")  # orbax's clean-up of old steps runs inside save
        try:
            self._manager.save(
                int(step),
                args=ocp.args.Composite(state=ocp.args.PyTreeSave(arrays), config=ocp.args.JsonSave(config)),
                force=True,
            )
            self._manager.wait_until_finished()
        except Exception as e:  # noqa: BLE001 - any failure of the save is fatal for the run
            raise CheckpointError(
                f"saving checkpoint step {step} in {self.directory} failed ({type(e).__name__}: {_first_line(e)})",
                detail=f"{type(e).__name__}: {e}",
            ) from e
        self._check(f"saving checkpoint step {step}")
        if int(step) not in self.steps():
            raise CheckpointError(f"checkpoint step {step} in {self.directory} was not committed")

    def restore(self, step: int, template: Any) -> tuple[Any, dict]:
        """Restore checkpoint ``step`` into the structure of ``template``.

        Returns:
            (state, config dict it was saved with).

        Raises:
            CheckpointError: the step is missing or damaged, or does not fit ``template``
                (the message names the step and the entry).
            UnsafeCheckpoints: the directory was replaced, or holds a link, FIFO, ... (before
                or after the read).
        """
        if step not in self.steps():
            raise CheckpointError(f"no complete checkpoint step {step} in {self.directory} (have {self.steps()})")
        try:
            meta = self._manager.item_metadata(step)
            saved = _saved_names(meta)
            restore_args = {n: ocp.RestoreArgs(restore_type=np.ndarray) for n in saved}
            got = self._manager.restore(
                step,
                args=ocp.args.Composite(
                    state=ocp.args.PyTreeRestore(restore_args=restore_args), config=ocp.args.JsonRestore()
                ),
            )
            arrays = {k: np.asarray(v) for k, v in dict(got.state).items()}
            config = dict(got.config)
        except Exception as e:  # noqa: BLE001 - orbax raises many kinds for damaged files
            raise CheckpointError(
                f"checkpoint step {step} in {self.directory} is damaged or unreadable ({type(e).__name__})",
                detail=f"{type(e).__name__}: {e}", damaged=True,
            ) from e
        self._check(f"restoring checkpoint step {step}")  # what was read came from the directory held
        try:
            state = from_arrays(arrays, template)
        except CheckpointError as e:
            raise CheckpointError(f"checkpoint step {step} in {self.directory}: {e}") from None
        return state, config

    def saved_config(self, step: int) -> dict:
        """The config saved with checkpoint ``step`` (without restoring the state).

        Raises:
            CheckpointError: the step is missing or its config is unreadable.
            UnsafeCheckpoints: as :meth:`_check`.
        """
        self._check(f"reading checkpoint step {step}")
        try:
            return dict(self._manager.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore())).config)
        except Exception as e:  # noqa: BLE001 - orbax raises many kinds for damaged files
            raise CheckpointError(
                f"the config of checkpoint step {step} in {self.directory} is unreadable ({type(e).__name__})",
                detail=f"{type(e).__name__}: {e}", damaged=True,
            ) from e

    def set_aside(self, step: int) -> str:
        """Rename a damaged step ``<step>/`` to ``<step>.damaged`` (kept for inspection, no
        longer a step), so that the previous complete one is the latest.

        Returns:
            The new path.
        """
        self._check()
        name = str(int(step))
        target = f"{name}.damaged"
        try:
            os.stat(target, dir_fd=self._fd, follow_symlinks=False)
            target = f"{target}-{os.getpid()}"
        except FileNotFoundError:
            pass
        # in the directory held; renames a link itself, never its target
        os.rename(name, target, src_dir_fd=self._fd, dst_dir_fd=self._fd)
        self._manager.reload()
        return os.path.join(self.directory, target)

    def close(self) -> None:
        """Close orbax's manager and release the directory held."""
        if self._manager is not None:
            self._manager.close()
            self._manager = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def check_tree(directory: int | str | os.PathLike, label: str | None = None) -> int:
    """Refuse a checkpoint directory holding anything but regular files and directories,
    found by a bounded walk that never follows a link nor opens a FIFO
    (:func:`pi2jax.safe_io.check_tree`).

    Args:
        directory: the directory, held open (a descriptor) or its path (opened here,
            never through a link).
        label: its path in messages (default: ``directory`` itself).

    Returns:
        The number of entries walked.

    Raises:
        UnsafePath: naming the entry (or the bound passed).
    """
    if isinstance(directory, int):
        return safe_io.check_tree(directory, label or str(directory))
    fd = safe_io.open_dir(directory)
    try:
        return safe_io.check_tree(fd, label or os.fspath(directory))
    finally:
        os.close(fd)


def _first_line(e: BaseException, limit: int = 200) -> str:
    line = (str(e).strip().splitlines() or [""])[0]
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _saved_names(meta: Any) -> list[str]:
    state = meta["state"] if not hasattr(meta, "state") else meta.state
    tree = getattr(state, "tree", state)
    if tree is None:
        raise CheckpointError("checkpoint has no state metadata")
    return list(dict(tree).keys())
