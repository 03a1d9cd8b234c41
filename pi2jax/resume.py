"""What a resume may change: the config that continues a run must be the one that runs.

A checkpoint stores the config it was made with. A resume compares three configs: that one
(what ran up to the checkpoint), the run's ``config.yaml``, and the config it would run
(``config.yaml`` or a given file, plus overrides). Fields split three ways:

* free (:data:`FREE`): they steer the run, not the learning (``run.n_updates`` to extend it,
  checkpoints, plots, devices, loggers);
* without effect (:data:`NO_EFFECT`): ``run.seed`` and ``exploration.*`` set the initial PRNG
  keys and noise magnitudes, which the checkpoint restores, so a change is refused;
* the rest (learner and env settings) act on the updates that follow: allowed when given as
  overrides, and recorded in ``config.yaml`` and in every later checkpoint.

A field of ``config.yaml`` edited by hand (so it differs from the checkpoint's config and is
not an override) is refused: it would silently change the rest of the run.
"""

from __future__ import annotations

import os
from typing import Any, Mapping, Sequence

from pi2jax import config as config_lib
from pi2jax.config import ConfigError, Experiment, ExperimentConfig

__all__ = ["FREE", "NO_EFFECT", "diff", "listed", "check_same_task", "check_resume_config", "saved_experiment",
           "state_shaping_changes"]

FREE = ("name", "run.n_updates", "run.checkpoint_every", "run.keep_checkpoints", "run.out_dir",
        "run.plots", "run.devices", "run.distributed", "run.log_every", "run.evaluation", "run.cache_dir",
        "run.loggers")
NO_EFFECT = ("run.seed", "exploration.")


def _flat(d: Mapping, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def diff(a: Mapping, b: Mapping) -> dict[str, tuple[Any, Any]]:
    """``{dotted.field: (value in a, value in b)}`` for every field that differs."""
    fa, fb = _flat(a), _flat(b)
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)}


def listed(changes: Mapping[str, tuple[Any, Any]]) -> str:
    """``"field: old -> new; ..."``."""
    return "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in changes.items())


def check_same_task(run_dir: str, run_cfg: ExperimentConfig, cfg: ExperimentConfig, source: Any = None) -> None:
    """Refuse a config of another task than the run's, first and in one line: any other
    difference (noise, groups, sizes) follows from it.

    Args:
        run_dir: the run directory (for messages).
        run_cfg: the run's ``config.yaml``.
        cfg: the config given to continue it (overrides applied).
        source: where ``cfg`` came from (a path is named).
    """
    have, want = run_cfg.env["name"], cfg.env["name"]
    if have == want:
        return
    where = f"{os.fspath(source)} is" if isinstance(source, (str, os.PathLike)) else "the config given is"
    raise ConfigError(
        f"cannot resume {run_dir}: it is a {have!r} run (env.name={have!r}) and {where} a {want!r} config "
        f"(env.name={want!r}); resume it with a {have!r} config, or with none (its own config.yaml)"
    )


def check_resume_config(run_dir: str, step: int, ckpt_cfg: dict, yaml_cfg: ExperimentConfig | None,
                        exp: Experiment, overrides: Sequence[str]) -> dict[str, tuple[Any, Any]]:
    """Refuse a resume whose config is not the one that will run; return the changes it makes.

    Args:
        run_dir: the run directory (for messages).
        step: the checkpoint resumed from.
        ckpt_cfg: the config saved with checkpoint ``step`` (what ran up to it).
        yaml_cfg: the run's ``config.yaml`` when it is the base of the resume, else None.
        exp: the experiment the resume would run.
        overrides: the ``key=value`` overrides given now.

    Raises:
        ConfigError: ``config.yaml`` was edited, or a change would have no effect (both
            name the fields).
    """
    keys = [o.partition("=")[0] for o in overrides]
    ckpt_cfg = _with_defaults(ckpt_cfg)  # a field the checkpoint predates counts at its default

    def covered(k):
        return any(k == o or k.startswith(o + ".") for o in keys)

    if yaml_cfg is not None:
        edited = {k: v for k, v in diff(ckpt_cfg, config_lib.to_dict(yaml_cfg)).items() if k not in FREE and not covered(k)}
        if edited:
            raise ConfigError(
                f"cannot resume {run_dir}: its config.yaml differs from the config saved with checkpoint {step} "
                f"({listed(edited)}); restore it, or pass the new values as overrides "
                f"(e.g. {next(iter(edited))}=...) so that the change is checked and recorded"
            )
    changes = diff(ckpt_cfg, config_lib.to_dict(exp.config))
    no_effect = {k: v for k, v in changes.items() if k.startswith(NO_EFFECT)}
    if no_effect:
        raise ConfigError(
            f"cannot resume {run_dir}: {listed(no_effect)} would have no effect (the noise magnitudes and PRNG keys "
            "of every session are restored from the checkpoint); start a new run to change them"
        )
    saved = _flat(ckpt_cfg)  # a field the checkpoint predates takes its default: not a change
    return {k: v for k, v in changes.items() if k != "run.out_dir" and k in saved}


def _with_defaults(ckpt_cfg: dict) -> dict:
    """A checkpoint's config with the fields it predates at their defaults (as is, if it
    no longer loads: the comparison then names the fields that differ)."""
    try:
        return config_lib.to_dict(config_lib.from_mapping(config_lib.as_recorded(ckpt_cfg)))
    except ConfigError:
        return ckpt_cfg


def saved_experiment(ckpt_cfg: dict, step: int) -> Experiment:
    """The experiment of a checkpoint's config (to compare the shape of its state)."""
    try:
        return config_lib.build(config_lib.from_mapping(config_lib.as_recorded(ckpt_cfg)))
    except ConfigError as e:
        raise ConfigError(f"the config saved with checkpoint {step} no longer builds: {e}") from None


def state_shaping_changes(old: Experiment, new: Experiment) -> list[str]:
    """Fields that differ between two experiments and change the shape of the learner
    state (so a checkpoint of ``old`` cannot be continued with ``new``).

    Returns:
        ``["field: old -> new", ...]``, empty if compatible.
    """
    pairs = {
        "env.name": (old.config.env["name"], new.config.env["name"]),
        "n_primitives (P)": (old.task.n_primitives, new.task.n_primitives),
        "DMP n_dims (D)": (old.task.dmp.n_dims, new.task.dmp.n_dims),
        "DMP n_basis (B)": (old.task.dmp.n_basis, new.task.dmp.n_basis),
        "DMP n_steps (T)": (old.task.dmp.n_steps, new.task.dmp.n_steps),
        "learner.n_trials": (old.config.learner.n_trials, new.config.learner.n_trials),
        "learner.reuse": (old.config.learner.reuse, new.config.learner.reuse),
        "learner.n_reuse (buffer size)": (old.learner.buffer_size, new.learner.buffer_size),
        "run.n_sessions": (old.config.run.n_sessions, new.config.run.n_sessions),
        "noise groups": (tuple(old.task.noise_groups), tuple(new.task.noise_groups)),
        "learner.covariance": (old.config.learner.covariance, new.config.learner.covariance),
        "learner.optimizer": (old.config.learner.optimizer, new.config.learner.optimizer),
    }
    return [f"{k}: {a!r} -> {b!r}" for k, (a, b) in pairs.items() if a != b]
