"""Experiment configs: one YAML file per experiment, loaded strictly, with dotted overrides.

Schema (see ``configs/viapoint.yaml``)::

    name: viapoint
    env: {name: viapoint, ...}      # task name + that task's own config fields
    learner: {n_trials: 10, ...}     # LearnerConfig fields except dmp / n_primitives
    exploration: {shape_noise: [20.0], goal_noise: [0.0]}
    run: {n_updates: 50, n_sessions: 4, seed: 0, checkpoint_every: 5, out_dir: runs/x}

Loading never runs anything: :func:`load` checks keys and values, :func:`build` also
builds the task and checks the initial policy and noise against its DMP (P, D, B) and its
noise groups. Every error is a :class:`~pi2jax.strict.ConfigError` naming the dotted field.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np
import yaml

from pi2jax import dmp, exploration, strict, tasks
from pi2jax.exploration import Noise
from pi2jax.learner import LearnerConfig, Policy
from pi2jax.strict import ConfigError

__all__ = [
    "ConfigError",
    "LearnerSection",
    "ExplorationConfig",
    "RunConfig",
    "ExperimentConfig",
    "Experiment",
    "parse_overrides",
    "apply_overrides",
    "from_mapping",
    "load",
    "to_dict",
    "dump",
    "build",
    "state_shaping_changes",
]

_NoiseValues = tuple[float, ...] | tuple[tuple[float, ...], ...]


@dataclasses.dataclass(frozen=True)
class LearnerSection:
    """The ``learner:`` section: :class:`~pi2jax.learner.LearnerConfig` without ``dmp`` and
    ``n_primitives`` (both come from the task). Field meanings are LearnerConfig's.

    Attributes:
        n_trials: K, new exploratory motions per update (>= 2).
        strategy: ``shape`` | ``goal`` | ``greedy`` | ``sequence`` (PI²SEQ).
        reuse: ``none`` | ``best`` | ``importance``.
        n_reuse: trials kept by ``reuse: best``.
        eliteness: h of Eq. 8 (> 0), used when ``temperature`` is null.
        temperature: explicit lambda of Eq. 8 (> 0), or null.
        decay: gamma in (0, 1], exploration decays as ``gamma^u``.
        control_cost: r of ``R = r I`` (>= 0).
        min_refresh: minimal refresh rate of importance mixing, in (0, 1].
    """

    n_trials: int = 10
    strategy: str = "sequence"
    reuse: str = "none"
    n_reuse: int = 0
    eliteness: float = 10.0
    temperature: float | None = None
    decay: float = 0.9
    control_cost: float = 0.0
    min_refresh: float = 0.01

    def __post_init__(self):
        self.learner_config(dmp.DmpConfig(n_dims=1))  # LearnerConfig validates every field

    def learner_config(self, dmp_config: dmp.DmpConfig, n_primitives: int = 1) -> LearnerConfig:
        """The full LearnerConfig for a task's DMP and P."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return LearnerConfig(dmp=dmp_config, n_primitives=n_primitives, **fields)


def _check_noise(name: str, values: _NoiseValues) -> None:
    flat = [v for row in values for v in (row if isinstance(row, tuple) else (row,))]
    for v in flat:
        if not np.isfinite(v) or v < 0:
            raise ConfigError(f"exploration.{name}: noise magnitudes must be finite and >= 0, got {v!r}")


@dataclasses.dataclass(frozen=True)
class ExplorationConfig:
    """The ``exploration:`` section: initial noise magnitudes (standard deviations).

    Attributes:
        shape_noise: one value per noise group of the task (``task.noise_groups``), shared
            by all primitives, or ``[P][G]`` nested, one row per primitive.
        goal_noise: same layout, for the goals; all zeros when omitted.
    """

    shape_noise: _NoiseValues
    goal_noise: _NoiseValues | None = None

    def __post_init__(self):
        _check_noise("shape_noise", self.shape_noise)
        if self.goal_noise is not None:
            _check_noise("goal_noise", self.goal_noise)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """The ``run:`` section.

    Attributes:
        n_updates: PI² updates per session (>= 1).
        n_sessions: S independent learning sessions run in one batch (>= 1).
        seed: PRNG seed; session s uses ``fold_in(key(seed), s)``.
        checkpoint_every: save a checkpoint every this many updates (>= 1); one is always
            saved before the first update and after the last.
        keep_checkpoints: how many of the latest checkpoints to keep (>= 1).
        out_dir: run directory (``--out-dir`` on the command line overrides it), or null.
        plots: write PNG plots at the end of the run.
        devices: number of devices the session axis S is sharded over (a 1-D
            ``jax.sharding.Mesh``); 1 = a single device (the default), 0 = every device
            (all local devices, or all devices of all hosts with ``distributed``).
            ``n_sessions`` must be a multiple of it.
        distributed: call ``jax.distributed.initialize()`` first (multi-host runs; the
            coordinator is taken from the environment, e.g. SLURM or JAX_COORDINATOR_ADDRESS).
    """

    n_updates: int = 50
    n_sessions: int = 1
    seed: int = 0
    checkpoint_every: int = 10
    keep_checkpoints: int = 2
    out_dir: str | None = None
    plots: bool = True
    devices: int = 1
    distributed: bool = False

    def __post_init__(self):
        for name in ("n_updates", "n_sessions", "checkpoint_every", "keep_checkpoints"):
            if getattr(self, name) < 1:
                raise ConfigError(f"run.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.devices < 0:
            raise ConfigError(f"run.devices must be >= 0 (0 = all devices), got {self.devices!r}")
        if self.devices > 1 and self.n_sessions % self.devices:
            raise ConfigError(
                f"run.n_sessions={self.n_sessions} must be a multiple of run.devices={self.devices}"
            )


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """A whole experiment (one YAML file in ``configs/``).

    Attributes:
        name: experiment name (for plots and logs).
        env: ``name`` of a registered task plus that task's own config fields.
        learner: learner settings.
        exploration: initial noise magnitudes.
        run: run length, batch size, seed, checkpoints, output directory.
    """

    name: str
    env: dict[str, Any]
    exploration: ExplorationConfig
    learner: LearnerSection = LearnerSection()
    run: RunConfig = RunConfig()

    def __post_init__(self):
        if not isinstance(self.env.get("name"), str):
            raise ConfigError(f"env.name must name a registered task, got {self.env.get('name')!r}")


_REQUIRED = {"": ("name", "env", "exploration"), "exploration": ("shape_noise",)}


def _require(data: Mapping[str, Any]) -> None:
    for section, keys in _REQUIRED.items():
        sub = data.get(section) if section else data
        if section and not isinstance(sub, Mapping):
            continue  # reported by from_dict with the right field name
        for k in keys:
            if k not in (sub or {}):
                raise ConfigError(f"missing required config key {'.'.join(filter(None, [section, k]))!r}")


def from_mapping(data: Mapping[str, Any]) -> ExperimentConfig:
    """Strictly build an :class:`ExperimentConfig` from plain data (parsed YAML)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"a config must be a mapping, got {type(data).__name__}")
    _require(data)
    if not isinstance(data["env"], Mapping):
        raise ConfigError(f"env: expected a mapping, got {data['env']!r}")
    return strict.from_dict(ExperimentConfig, data)


def parse_overrides(items: Sequence[str]) -> list[tuple[str, Any]]:
    """``["learner.n_trials=20", ...]`` -> ``[("learner.n_trials", 20), ...]``, values parsed as YAML."""
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"override {item!r} is not of the form dotted.key=value")
        try:
            out.append((key, yaml.safe_load(value) if value != "" else None))
        except yaml.YAMLError as e:
            raise ConfigError(f"override {key}: cannot parse {value!r} as YAML ({e})") from None
    return out


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str] | Sequence[tuple[str, Any]]) -> dict:
    """A copy of ``data`` with dotted overrides set (sections are created as needed).

    Keys are not checked here; :func:`from_mapping` rejects unknown ones.
    """
    import copy

    data = copy.deepcopy(dict(data))
    pairs = parse_overrides(overrides) if overrides and isinstance(overrides[0], str) else list(overrides)
    for key, value in pairs:
        node = data
        parts = key.split(".")
        for i, part in enumerate(parts[:-1]):
            sub = node.get(part)
            if sub is None:
                sub = node[part] = {}
            if not isinstance(sub, dict):
                raise ConfigError(f"override {key}: {'.'.join(parts[: i + 1])} is not a section")
            node = sub
        node[parts[-1]] = value
    return data


def load(path: str | os.PathLike, overrides: Sequence[str] = ()) -> ExperimentConfig:
    """Read a YAML config, apply ``key=value`` overrides, validate it strictly."""
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except FileNotFoundError:
        raise ConfigError(f"config file {os.fspath(path)!r} does not exist") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{os.fspath(path)}: not valid YAML ({e})") from None
    return from_mapping(apply_overrides(data or {}, overrides))


_ORDER = ("name", "env", "learner", "exploration", "run")


def to_dict(cfg: ExperimentConfig) -> dict:
    """Plain YAML/JSON-safe dict of a config, sections in the documented order."""
    d = strict.to_dict(cfg)
    return {k: d[k] for k in _ORDER}


def dump(cfg: ExperimentConfig) -> str:
    """YAML text of a config (what is saved as ``config.yaml``)."""
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


class Experiment(NamedTuple):
    """A config with everything built from it.

    Attributes:
        config: the config, ``env`` completed with the task's resolved fields.
        task: the task.
        learner: full learner settings (the task's DMP and P).
        policy: initial policy (theta [P, D, B], goal [P, D]).
        noise: initial noise magnitudes (fields [P, D]).
    """

    config: ExperimentConfig
    task: tasks.Task
    learner: LearnerConfig
    policy: Policy
    noise: Noise


def _noise_matrix(name: str, values: _NoiseValues | None, groups: Sequence[int], p: int) -> np.ndarray:
    d = sum(groups)
    if values is None:
        return np.zeros((p, d))
    nested = len(values) > 0 and isinstance(values[0], tuple)
    if nested and not all(isinstance(v, tuple) for v in values):
        raise ConfigError(f"exploration.{name}: mix of numbers and lists in {list(values)!r}")
    rows = list(values) if nested else [values] * p
    if len(rows) != p:
        raise ConfigError(
            f"exploration.{name}: {len(rows)} rows given but the task has P = {p} primitives"
        )
    out = []
    for i, row in enumerate(rows):
        if len(row) != len(groups):
            where = f"exploration.{name}" + (f"[{i}]" if nested else "")
            raise ConfigError(
                f"{where}: {len(row)} values given but the task has {len(groups)} noise groups "
                f"of sizes {tuple(groups)}"
            )
        out.append(exploration.group_noise(row, groups))
    return np.stack(out)


def _resolved_env(task: Any, env: Mapping[str, Any]) -> dict[str, Any]:
    """The env section completed with the task's config fields (if it exposes them)."""
    task_cfg = getattr(task, "config", None)
    if task_cfg is not None and dataclasses.is_dataclass(task_cfg):
        return {"name": env["name"], **strict.to_dict(task_cfg)}
    return dict(env)


def build(cfg: ExperimentConfig) -> Experiment:
    """Build the task, learner settings, initial policy and noise; check they fit together.

    Raises:
        ConfigError: unknown task or bad task field (named ``env.<field>``), noise lists
            that do not match the task's groups or P, an initial policy whose shape does not
            match the DMP (P, D, B).
    """
    env = dict(cfg.env)
    name = env.pop("name")
    known = tasks.names()
    if name not in known:
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"env.name: unknown task {name!r}{hint} (known: {', '.join(known)})")
    try:
        task = tasks.make(name, env)
    except ConfigError as e:
        msg = str(e)
        raise ConfigError(msg if msg.startswith("env") or "'env." in msg else f"env: {msg}") from None
    except (ValueError, TypeError) as e:
        raise ConfigError(f"env ({name}): {e}") from None

    p, groups = task.n_primitives, tuple(task.noise_groups)
    d, b = task.dmp.n_dims, task.dmp.n_basis
    if sum(groups) != d:
        raise ConfigError(f"env ({name}): noise_groups {groups} sum to {sum(groups)}, not D = {d}")
    lcfg = cfg.learner.learner_config(task.dmp, p)
    policy = task.initial_policy()
    for field, want in (("theta", (p, d, b)), ("goal", (p, d))):
        got = tuple(np.shape(getattr(policy, field)))
        if got != want:
            raise ConfigError(
                f"env ({name}): initial policy {field} has shape {got}, but the DMP needs "
                f"(P, D{', B' if field == 'theta' else ''}) = {want}"
            )
    noise = Noise(
        shape=_noise_matrix("shape_noise", cfg.exploration.shape_noise, groups, p),
        goal=_noise_matrix("goal_noise", cfg.exploration.goal_noise, groups, p),
    )
    resolved = dataclasses.replace(cfg, env=_resolved_env(task, cfg.env))
    return Experiment(config=resolved, task=task, learner=lcfg, policy=policy, noise=noise)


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
    }
    return [f"{k}: {a!r} -> {b!r}" for k, (a, b) in pairs.items() if a != b]

