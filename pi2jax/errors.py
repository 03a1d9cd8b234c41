"""The exceptions of pi2jax, in one place.

Each is also importable from the module that raises it (``pi2jax.strict.ConfigError``,
``pi2jax.tasks.TaskError``, ``pi2jax.metrics.RunDirError``, ...), as before. This module
imports only the standard library, so that the command line (:mod:`pi2jax.cli`, loaded
before JAX) can name them.

The command line's exit statuses: :class:`ConfigError` (with :class:`TaskError`) and
:class:`RunDirError` are the user's to fix (``error:``, exit 2); :class:`CheckpointError`
says what of a checkpoint failed; the others are the failures of one tool.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "TaskError",
    "RunDirError",
    "UnsafePath",
    "CheckpointError",
    "UnsafeCheckpoints",
    "EvaluateError",
    "RenderError",
    "Diverged",
]


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names the field."""


class TaskError(ConfigError):
    """A task does not keep the contract of :mod:`pi2jax.types`; the message names the task,
    the attribute and what is wrong (a :class:`ConfigError`: the command line refuses it
    with exit status 2)."""


class RunDirError(RuntimeError):
    """The run directory cannot be used as asked (missing, not a run, not empty, in use, no metrics)."""


class UnsafePath(OSError):
    """A path inside a run directory is a symlink, or not the kind of entry it must be."""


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


class UnsafeCheckpoints(RunDirError, CheckpointError):
    """The checkpoint directory is refused: a link, FIFO, socket or device in its tree (or
    too large or deep a tree), or its path no longer leads to the directory held.

    A :class:`RunDirError` (the command line's exit 2, ``error:``) and a
    :class:`CheckpointError` that is not ``damaged`` (a resume never sets the step aside:
    what was planted is refused, not taken for damage).
    """


class EvaluateError(RuntimeError):
    """The run directory cannot be evaluated (missing files, not a finished run)."""


class RenderError(RuntimeError):
    """Rendering is not possible here (no OpenGL backend, no encoder, no scene)."""


class Diverged(RuntimeError):
    """The noise-free cost of a session is not finite: its policy diverged (exploration far
    too large for the task, say). Training stops before the row is written; the
    checkpoints before it stay."""
