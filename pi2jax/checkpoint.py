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
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

__all__ = ["CheckpointError", "to_arrays", "from_arrays", "Checkpoints", "set_aside_incomplete"]

METADATA_FILE = "_CHECKPOINT_METADATA"  # orbax writes it into every finalised step directory


class CheckpointError(RuntimeError):
    """A checkpoint could not be written, or is damaged / does not fit the run.

    Attributes:
        detail: the underlying error in full (orbax messages run to many lines), or None;
            the message itself stays one line.
        damaged: the files of the step are unreadable (a resume may fall back to an
            earlier step), as opposed to a step that reads but does not fit the run.
    """

    def __init__(self, message: str, detail: str | None = None, damaged: bool = False):
        super().__init__(message)
        self.detail = detail
        self.damaged = damaged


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
        raise CheckpointError(f"checkpoint has entries the run does not: {extra}")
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

    Args:
        directory: where the step directories live (created if missing and ``create``).
        keep: how many of the latest checkpoints to keep.
        create: create ``directory`` if it is missing; otherwise it must exist.
    """

    def __init__(self, directory: str | os.PathLike, keep: int = 2, create: bool = True):
        self.directory = os.path.abspath(os.fspath(directory))
        if not create and not os.path.isdir(self.directory):
            raise CheckpointError(f"no checkpoint directory {self.directory}")
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep,
            create=create,
            enable_async_checkpointing=False,
            cleanup_tmp_directories=True,  # partial saves of a killed run
        )
        self._manager = ocp.CheckpointManager(
            self.directory,
            options=options,
            item_handlers={"state": ocp.PyTreeCheckpointHandler(), "config": ocp.JsonCheckpointHandler()},
        )

    def steps(self) -> list[int]:
        """Steps of the complete checkpoints, ascending."""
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
        """
        arrays = to_arrays(state)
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
        if int(step) not in self.steps():
            raise CheckpointError(f"checkpoint step {step} in {self.directory} was not committed")

    def restore(self, step: int, template: Any) -> tuple[Any, dict]:
        """Restore checkpoint ``step`` into the structure of ``template``.

        Returns:
            (state, config dict it was saved with).

        Raises:
            CheckpointError: the step is missing or damaged, or does not fit ``template``
                (the message names the step and the entry).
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
        try:
            state = from_arrays(arrays, template)
        except CheckpointError as e:
            raise CheckpointError(f"checkpoint step {step} in {self.directory}: {e}") from None
        return state, config

    def saved_config(self, step: int) -> dict:
        """The config saved with checkpoint ``step`` (without restoring the state).

        Raises:
            CheckpointError: the step is missing or its config is unreadable.
        """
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
        path = os.path.join(self.directory, str(int(step)))
        target = f"{path}.damaged"
        if os.path.lexists(target):
            target = f"{target}-{os.getpid()}"
        os.rename(path, target)  # renames a link itself, never its target
        self._manager.reload()
        return target

    def close(self) -> None:
        self._manager.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _first_line(e: BaseException, limit: int = 200) -> str:
    line = (str(e).strip().splitlines() or [""])[0]
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _saved_names(meta: Any) -> list[str]:
    state = meta["state"] if not hasattr(meta, "state") else meta.state
    tree = getattr(state, "tree", state)
    if tree is None:
        raise CheckpointError("checkpoint has no state metadata")
    return list(dict(tree).keys())
