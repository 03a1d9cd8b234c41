"""Experiment trackers for a run (``run.loggers``): the rows of ``metrics.jsonl`` as scalars.

Each logger gets every metrics row the trainer writes, update 0 (the initial policy) first,
as a few scalars with stable tags (:func:`scalars`): ``cost/mean``, ``cost/std``,
``components/<name>`` (the mean over sessions), ``explore_cost/mean``,
``noise/shape/<p>_<d>``, ``noise/goal/<p>_<d>``, ``time/update`` (not at update 0) and
``time/elapsed``. They write into the run directory:

* ``tensorboard``: ``RUN_DIR/tensorboard/`` (``pip install -e ".[tensorboard]"``, tensorboardX);
  ``tensorboard --logdir RUN_DIR/tensorboard``. Each session of work (the start, each resume)
  writes a new event file, which marks its first update as a restart: the updates a resume
  redoes (those after the checkpoint it resumed from) hide the ones logged before.
* ``wandb``: Weights & Biases, offline unless ``WANDB_MODE`` says otherwise, its files under
  ``RUN_DIR/wandb/`` (``pip install -e ".[wandb]"``; ``wandb sync RUN_DIR/wandb/offline-run-*``
  uploads them). Each session of work is a W&B run of its own, named after the run directory.

A logger whose package is missing is refused when the experiment is built
(:func:`check_available`), before anything is compiled or written. Library users who want
the rows in their own tracker pass ``progress_fn`` to :func:`pi2jax.trainer.train` instead.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from pi2jax.strict import ConfigError

__all__ = ["LOGGERS", "Logger", "TensorBoardLogger", "WandbLogger", "scalars", "check_available", "make_loggers"]

# name -> (module imported, extra of pyproject.toml that installs it)
LOGGERS = {"tensorboard": ("tensorboardX", "tensorboard"), "wandb": ("wandb", "wandb")}


class Logger(Protocol):
    """Where the rows of a run go besides ``metrics.jsonl``."""

    def log(self, update: int, row: Mapping[str, Any]) -> None:
        """Record the metrics row of ``update`` (a row of ``metrics.jsonl``)."""

    def close(self) -> None:
        """Flush and release (called once, at the end of the session or on its failure)."""


def _flat(prefix: str, values) -> dict[str, float]:
    """``noise/shape`` [P, D] -> ``{"noise/shape/0_0": ..., ...}`` (one value: the prefix alone)."""
    a = np.asarray(values, dtype=float)
    if a.size == 1:
        return {prefix: float(a.reshape(()))}
    return {f"{prefix}/{'_'.join(map(str, i))}": float(a[i]) for i in np.ndindex(a.shape)}


def scalars(row: Mapping[str, Any]) -> dict[str, float]:
    """The scalars a logger records for one metrics row (tag -> value)."""
    out = {"cost/mean": float(row["cost_mean"]), "cost/std": float(row["cost_std"])}
    for name, values in (row.get("components") or {}).items():
        out[f"components/{name}"] = float(np.mean(values))
    if row.get("explore_cost") is not None:
        out["explore_cost/mean"] = float(np.mean(row["explore_cost"]))
    for key, tag in (("noise_shape", "noise/shape"), ("noise_goal", "noise/goal")):
        if row.get(key) is not None:
            out.update(_flat(tag, row[key]))
    if row.get("update_time") is not None:
        out["time/update"] = float(row["update_time"])
    if row.get("elapsed") is not None:
        out["time/elapsed"] = float(row["elapsed"])
    return out


def _install_hint(name: str) -> str:
    module, extra = LOGGERS[name]
    return (f"run.loggers: {name} needs the package {module}, which is not installed: "
            f'pip install -e ".[{extra}]" -c constraints.txt (or pip install {module})')


def check_available(names: Sequence[str]) -> None:
    """Refuse a logger whose package is not installed, in one line naming the extra.

    Raises:
        ConfigError: an unknown name, or a missing package.
    """
    for name in names:
        if name not in LOGGERS:
            raise ConfigError(f"run.loggers: {name!r} is not one of {list(LOGGERS)}")
        try:
            found = importlib.util.find_spec(LOGGERS[name][0]) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            raise ConfigError(_install_hint(name))


class TensorBoardLogger:
    """Scalars into ``RUN_DIR/tensorboard/``, one event file per session of work."""

    def __init__(self, run_dir: str, first_update: int):
        try:
            from tensorboardX import SummaryWriter
        except ImportError as e:
            raise ConfigError(_install_hint("tensorboard")) from e
        # the suffix keeps two sessions started in the same second apart (tensorboardX names
        # its files by the second, and would truncate the first); purge_step: this
        # session's first update hides those logged from it on by earlier sessions
        self.writer = SummaryWriter(
            logdir=os.path.join(run_dir, "tensorboard"), purge_step=first_update,
            filename_suffix=f".{os.getpid()}.u{first_update}", flush_secs=10)

    def log(self, update: int, row: Mapping[str, Any]) -> None:
        for tag, value in scalars(row).items():
            self.writer.add_scalar(tag, value, global_step=update)
        self.writer.flush()  # one row per update: seconds apart, and a killed run keeps them

    def close(self) -> None:
        self.writer.close()


class WandbLogger:
    """Scalars into a W&B run under ``RUN_DIR/wandb/``, offline unless ``WANDB_MODE`` is set."""

    def __init__(self, run_dir: str, first_update: int, config: Mapping[str, Any] | None = None):
        try:
            import wandb
        except ImportError as e:
            raise ConfigError(_install_hint("wandb")) from e
        name = os.path.basename(os.path.normpath(run_dir))
        self.run = wandb.init(project=os.environ.get("WANDB_PROJECT", "pi2jax"), name=name, group=name,
                              dir=run_dir, mode=os.environ.get("WANDB_MODE", "offline"),
                              config=dict(config or {}), job_type=f"from update {first_update}")

    def log(self, update: int, row: Mapping[str, Any]) -> None:
        self.run.log(scalars(row), step=update)

    def close(self) -> None:
        self.run.finish()


def make_loggers(names: Sequence[str], run_dir: str, first_update: int = 0,
                 config: Mapping[str, Any] | None = None) -> list[Logger]:
    """The loggers ``names`` (``run.loggers``) of the run in ``run_dir``, this session of
    work logging from ``first_update`` on; ``config``: the run's config (a plain dict), which
    W&B records. If one cannot start, those already made are closed."""
    check_available(names)
    made: list[Logger] = []
    try:
        for name in names:
            if name == "tensorboard":
                made.append(TensorBoardLogger(run_dir, first_update))
            else:
                made.append(WandbLogger(run_dir, first_update, config))
    except BaseException:
        close_all(made)
        raise
    return made


def close_all(loggers: Sequence[Logger]) -> None:
    """Close every logger, even if one fails to (the first failure is raised at the end)."""
    error = None
    for lg in loggers:
        try:
            lg.close()
        except Exception as e:  # the others must still close
            error = error or e
    if error is not None:
        raise error
