"""Experiment configs: one YAML file per experiment, loaded strictly, with dotted overrides.

Schema (see ``configs/viapoint.yaml``)::

    name: viapoint
    env: {name: viapoint, ...}      # task name + that task's own config fields
    learner: {n_trials: 10, ...}     # LearnerConfig fields except dmp / n_primitives
                                     # (decay: 0.9 or {schedule: exponential, rate: 0.9})
    exploration: {shape_noise: [20.0], goal_noise: [0.0]}
    run: {n_updates: 50, n_sessions: 4, seed: 0, checkpoint_every: 5, out_dir: runs/x}

Loading never runs anything: :func:`load` checks keys and values, :func:`build` also
builds the task and checks the initial policy and noise against its DMP (P, D, B) and its
noise groups. Every error is a :class:`~pi2jax.strict.ConfigError` naming the dotted field.
"""

from __future__ import annotations

import dataclasses
import difflib
import errno
import os
import stat
import typing
from typing import Any, Callable, Literal, Mapping, NamedTuple, Sequence

import jax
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
]

_NoiseValues = tuple[float, ...] | tuple[tuple[float, ...], ...]


_FROM_TASK = ("dmp", "n_primitives")  # LearnerConfig fields the task fixes
EVALUATION_MODES = ("separate", "fused")  # run.evaluation
BACKENDS = ("auto", "mjx", "native")  # run.backend
LOGGER_NAMES = ("tensorboard", "wandb")  # run.loggers (pi2jax.loggers.LOGGERS)


def _learner_post_init(self) -> None:
    self.learner_config(dmp.DmpConfig(n_dims=1))  # LearnerConfig validates every field
    if self.reuse == "best" and self.n_reuse > self.n_trials:
        raise ConfigError(
            f"learner.n_reuse={self.n_reuse} must be <= learner.n_trials={self.n_trials}: reuse 'best' keeps "
            "the n_reuse best of the K trials of an update"
        )


def _learner_config(self, dmp_config: dmp.DmpConfig, n_primitives: int = 1) -> LearnerConfig:
    """The full LearnerConfig for a task's DMP and P."""
    fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
    return LearnerConfig(dmp=dmp_config, n_primitives=n_primitives, **fields)


def _section_of(cls: type, name: str, skip: Sequence[str], namespace: dict) -> type:
    """A frozen dataclass with the fields (types, defaults) of dataclass ``cls`` except ``skip``."""
    hints = typing.get_type_hints(cls)
    fields = [
        (f.name, hints[f.name], dataclasses.field(default=f.default))
        for f in dataclasses.fields(cls)
        if f.name not in skip
    ]
    return dataclasses.make_dataclass(name, fields, frozen=True, namespace={"__module__": __name__, **namespace})


LearnerSection = _section_of(
    LearnerConfig,
    "LearnerSection",
    _FROM_TASK,
    {
        "__doc__": """The ``learner:`` section: the fields of :class:`~pi2jax.learner.LearnerConfig`
    (same names, types, defaults and checks) without ``dmp`` and ``n_primitives``, which come
    from the task; ``reuse: best`` also needs ``n_reuse <= n_trials``. ``decay`` is gamma or a
    named schedule (:class:`~pi2jax.exploration.Schedule`), e.g. ``decay: {schedule: cosine,
    steps: 20, end: 0.1}``; ``decay_of: std | variance`` says what it multiplies.""",
        "__post_init__": _learner_post_init,
        "learner_config": _learner_config,
    },
)


# The largest noise magnitude (standard deviation): its variance, which the learner computes
# (Eq. 11's covariance, the decay of the variance), must be a float32.
NOISE_LIMIT = float(np.sqrt(np.finfo(np.float32).max))


def _check_noise(name: str, values: _NoiseValues) -> None:
    flat = [v for row in values for v in (row if isinstance(row, tuple) else (row,))]
    for v in flat:
        if not np.isfinite(v) or v < 0:
            raise ConfigError(
                f"exploration.{name}: noise magnitudes must be finite and >= 0, got {strict.short_repr(v)}"
            )
        if v > NOISE_LIMIT:
            raise ConfigError(
                f"exploration.{name}: noise magnitude {strict.short_repr(v)} is too large: its variance overflows "
                f"float32 (at most {NOISE_LIMIT:.4g})"
            )


@dataclasses.dataclass(frozen=True)
class ExplorationConfig:
    """The ``exploration:`` section: initial noise magnitudes (standard deviations).

    Attributes:
        shape_noise: one value per noise group of the task (``task.noise_groups``), shared
            by all primitives, or ``[P][G]`` nested, one row per primitive.
        goal_noise: same layout, for the goals; all zeros when omitted.
        shape_scale: the unit of ``shape_noise``: ``absolute`` (standard deviations of the
            shape weights, the default) or ``dmp`` (multiples of the DMP's own scale,
            :func:`pi2jax.exploration.dmp_noise`: ``shape_noise: [1.0]`` explores so that a
            trial moves each dimension's path by about 10 % of its own motion under
            amplitude scaling, by 10 % of the motion's extent without; the latter needs a
            task with a ``trajectory``, whose first sample gives the start).
    """

    shape_noise: _NoiseValues
    goal_noise: _NoiseValues | None = None
    shape_scale: Literal["absolute", "dmp"] = "absolute"

    def __post_init__(self):
        if self.shape_scale not in ("absolute", "dmp"):
            raise ConfigError(f"exploration.shape_scale must be 'absolute' or 'dmp', got {strict.short_repr(self.shape_scale)}")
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
        log_every: without a progress bar (stdout not a terminal), log a line every this
            many updates (>= 1).
        devices: number of devices the session axis S is sharded over (a 1-D
            ``jax.sharding.Mesh``); 1 = a single device (the default), 0 = every device
            (all local devices, or all devices of all hosts with ``distributed``).
            ``n_sessions`` must be a multiple of it.
        distributed: call ``jax.distributed.initialize()`` first (multi-host runs; the
            coordinator is taken from the environment, e.g. SLURM or JAX_COORDINATOR_ADDRESS).
        evaluation: how the noise-free evaluation of each update's policy (the learning
            curve) is simulated. ``separate``: after each update, in a batch of its own (C
            trials per session: a second compiled program and a second sequential physics
            scan per update). ``fused``: in the batch of the next update's exploratory motions
            ((K + 1) x C trials, one program, one scan per update), plus one batch after the
            last update whose update is discarded. The same policies are evaluated and
            updated; figures can differ in the last digits (another batch composition, as
            with another device count), which can flip a borderline grasp.
        backend: the simulator of the trials. ``mjx``: the task's JAX rollout (MJX for the
            physics tasks), on any device. ``native``: C MuJoCo on the host's cores, for
            tasks that offer it (``native_rollout``: the grasp); the DMPs, costs and
            learner stay the same jitted JAX. ``auto``: native on a CPU where the task
            offers it, else mjx.
        cache_dir: JAX's persistent compilation cache, so that a second run of the same
            programs compiles nothing: ``auto`` (the default) is
            ``$XDG_CACHE_HOME/pi2jax/xla`` (``~/.cache/pi2jax/xla``), a path is used as
            given, ``null`` turns it off (``--no-cache``). A cache already chosen in the
            process (``JAX_COMPILATION_CACHE_DIR``, ``jax.config``) is left as it is.
        loggers: experiment trackers that get every metrics row too (the scalars of
            ``metrics.jsonl``: ``cost/mean``, ``components/<name>``, ...), writing into the
            run directory: ``tensorboard`` (``RUN_DIR/tensorboard/``, the ``tensorboard``
            extra), ``wandb`` (offline unless ``WANDB_MODE`` is set, ``RUN_DIR/wandb/``, the
            ``wandb`` extra); ``[]`` (the default): none. Free to change on resume.
    """

    n_updates: int = 50
    n_sessions: int = 1
    seed: int = 0
    checkpoint_every: int = 10
    keep_checkpoints: int = 2
    out_dir: str | None = None
    plots: bool = True
    log_every: int = 1
    devices: int = 1
    distributed: bool = False
    evaluation: Literal["separate", "fused"] = "separate"
    backend: Literal["auto", "mjx", "native"] = "auto"
    cache_dir: str | None = "auto"
    loggers: tuple[str, ...] = ()

    def __post_init__(self):
        for i, name in enumerate(self.loggers):
            if name not in LOGGER_NAMES:
                raise ConfigError(f"run.loggers[{i}]: {strict.short_repr(name)} is not a logger; "
                                  f"run.loggers takes {list(LOGGER_NAMES)}")
        if len(set(self.loggers)) != len(self.loggers):
            raise ConfigError(f"run.loggers names a logger twice: {list(self.loggers)}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"run.backend must be one of {BACKENDS}, got {strict.short_repr(self.backend)}")
        if self.evaluation not in EVALUATION_MODES:
            raise ConfigError(
                f"run.evaluation must be one of {EVALUATION_MODES}, got {strict.short_repr(self.evaluation)}"
            )
        for name in ("n_updates", "n_sessions", "checkpoint_every", "keep_checkpoints", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"run.{name} must be >= 1, got {strict.short_repr(getattr(self, name))}")
        if not 0 <= self.seed < strict.INT_LIMIT:
            raise ConfigError(f"run.seed must be an integer in [0, 2**31), got {strict.short_repr(self.seed)}")
        if self.out_dir is not None and not self.out_dir.strip():
            raise ConfigError("run.out_dir must not be empty (null: no default run directory)")
        if self.cache_dir is not None and (not self.cache_dir.strip() or "\0" in self.cache_dir):
            raise ConfigError(f"run.cache_dir must be a path, 'auto' or null, got {strict.short_repr(self.cache_dir)}")
        if self.devices < 0:
            raise ConfigError(f"run.devices must be >= 0 (0 = all devices), got {strict.short_repr(self.devices)}")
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
            raise ConfigError(f"env.name must name a registered task, got {strict.short_repr(self.env.get('name'))}")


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
        raise ConfigError(f"env: expected a mapping, got {strict.short_repr(data['env'])}")
    return strict.from_dict(ExperimentConfig, _named_schedule(data))


def _named_schedule(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """``learner.decay`` given as a mapping is a named schedule (``{schedule: exponential,
    rate: 0.85}``): built here, so that an unknown or misspelled key and a bad value are
    errors naming ``learner.decay.<field>``, not the number-or-function choice of the field."""
    section = data.get("learner")
    if not isinstance(section, Mapping) or not isinstance(section.get("decay"), Mapping):
        return data
    decay = strict.from_dict(exploration.Schedule, section["decay"], "learner.decay")
    return {**data, "learner": {**section, "decay": decay}}


def parse_overrides(items: Sequence[str]) -> list[tuple[str, Any]]:
    """``["learner.n_trials=20", ...]`` -> ``[("learner.n_trials", 20), ...]``, values parsed as YAML."""
    total = sum(len(item) for item in items if isinstance(item, str))
    if total > OVERRIDES_LIMIT:
        raise ConfigError(f"the overrides hold {total} characters, more than the {OVERRIDES_LIMIT} they may hold "
                          "together; put large settings in a config file")
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"override {strict.short_repr(item)} is not of the form dotted.key=value")
        try:
            out.append((key, strict.parse_yaml(value) if value != "" else None))
        except yaml.YAMLError as e:
            raise ConfigError(
                f"override {strict.clip(key)}: cannot parse {strict.short_repr(value)} as YAML "
                f"({strict.yaml_problem(e)})"
            ) from None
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
                section = strict.clip(".".join(parts[: i + 1]))
                raise ConfigError(f"override {strict.clip(key)}: {section} is not a section")
            node = sub
        node[parts[-1]] = value
    return data


CONFIG_LIMIT = 1 << 20  # bytes of a config file (the largest example is about 2 kB); larger is refused unread
OVERRIDES_LIMIT = 1 << 20  # characters of all overrides together, likewise


def _read_text(path: str) -> str:
    """A config file's text: a regular file (opened so that a named pipe cannot block) of at
    most :data:`CONFIG_LIMIT` bytes, refused before it is read otherwise."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(fd)
            if stat.S_ISDIR(st.st_mode):
                raise IsADirectoryError(errno.EISDIR, "Is a directory")
            if not stat.S_ISREG(st.st_mode):
                raise ConfigError(f"config file {strict.short_repr(path)} is not a regular file (a pipe or device)")
            if st.st_size > CONFIG_LIMIT:
                raise ConfigError(f"config file {strict.short_repr(path)} holds {st.st_size} bytes, more than the "
                                  f"{CONFIG_LIMIT} a config may hold; refused unread")
            os.set_blocking(fd, True)
            data = f.read(CONFIG_LIMIT + 1)
        if len(data) > CONFIG_LIMIT:
            raise ConfigError(f"config file {strict.short_repr(path)} holds more than the {CONFIG_LIMIT} bytes a "
                              "config may hold; refused")
        return data.decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file {strict.short_repr(path)} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {strict.short_repr(path)} is a directory, not a YAML file") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"config file {strict.short_repr(path)} is not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"config file {strict.short_repr(path)} cannot be read: {e.strerror}") from None


# Fields whose default changed, with the value a run that does not record them was made
# with: a run directory's config.yaml (or a checkpoint's config) without the field means it.
RECORDED_BEFORE = {("learner", "decay_of"): "std"}  # the default was std before it was variance


def as_recorded(data: Mapping[str, Any]) -> dict:
    """A run's saved config with :data:`RECORDED_BEFORE` filled in where it lacks them, so
    that an older run resumes and evaluates with the settings that made it."""
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()}
    for (section, field), value in RECORDED_BEFORE.items():
        sec = out.get(section)
        if sec is None:
            out[section] = {field: value}
        elif isinstance(sec, dict) and field not in sec:
            sec[field] = value
    return out


def load(path: str | os.PathLike, overrides: Sequence[str] = (), *, recorded: bool = False) -> ExperimentConfig:
    """Read a YAML config (at most :data:`CONFIG_LIMIT` bytes), apply ``key=value``
    overrides, validate it strictly (``recorded``: a run's own saved config, read with
    :func:`as_recorded`)."""
    path = os.fspath(path)
    return loads(_read_text(path), path, overrides, recorded=recorded)


def loads(text: str, path: str, overrides: Sequence[str] = (), *, recorded: bool = False) -> ExperimentConfig:
    """:func:`load` of a config's text (``path``: where it came from, for messages)."""
    if len(text) > CONFIG_LIMIT:
        raise ConfigError(f"{strict.clip(path)}: holds {len(text)} characters, more than the {CONFIG_LIMIT} a "
                          "config may hold; refused unread")
    try:
        data = strict.parse_yaml(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"{strict.clip(path)}: not valid YAML: {strict.yaml_problem(e)}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"{strict.clip(path)}: a config must be a mapping of sections (name, env, ...), got a {type(data).__name__}"
        )
    return from_mapping(apply_overrides(as_recorded(data) if recorded else data, overrides))


# Fields that name places on this machine: the user's (command line, environment, their
# own config file), never a run directory's. A run's stored value is not obeyed on resume,
# --evaluate or --render (:func:`for_this_machine`).
MACHINE_FIELDS = (("run", "cache_dir"),)


def for_this_machine(saved: Mapping[str, Any], overrides: Sequence[str] = ()) -> tuple[dict, list[str]]:
    """A run's stored config with each of :data:`MACHINE_FIELDS` set to this process's
    choice: its override if one is given, else the field's default. A run directory may come
    from anyone, and a path in it (the compilation cache: native programs that the process
    loads and runs) must not choose what this process reads, writes or executes.

    Returns:
        (the config as a dict, one message per stored value not obeyed).
    """
    given = {key for key, _ in parse_overrides(overrides)}
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in saved.items()}
    notes = []
    for section, field in MACHINE_FIELDS:
        sec = out.setdefault(section, {})
        if not isinstance(sec, dict):
            continue
        default = getattr(RunConfig(), field) if section == "run" else None
        stored = sec.get(field, default)
        sec[field] = default
        if f"{section}.{field}" not in given and stored != default:
            notes.append(f"{section}.{field}={strict.short_repr(stored, 80)} of the run's config.yaml is not used: a "
                         f"run directory does not choose paths of this machine ({section}.{field}={default!r} is; "
                         f"give {section}.{field}=... to choose)")
    return out, notes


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
        warnings: ``warning: ...`` lines about settings that run but waste effort, e.g.
            shape noise on a dimension that amplitude scaling makes unlearnable
            (:func:`amplitude_warnings`); the trainer and ``--check`` print them.
        make_learner: a constructor ``LearnerConfig -> Learner`` to train with instead of
            the learner the settings name (None: :func:`pi2jax.learners.from_config`).
    """

    config: ExperimentConfig
    task: tasks.Task
    learner: LearnerConfig
    policy: Policy
    noise: Noise
    warnings: tuple[str, ...] = ()
    make_learner: Callable[[LearnerConfig], Any] | None = None


def _noise(exploration_cfg: ExplorationConfig, groups: Sequence[int], p: int) -> Noise:
    """The initial magnitudes [P, D] of the ``exploration:`` section (:meth:`Noise.per_group`)."""
    try:
        return Noise.per_group(
            exploration_cfg.shape_noise,
            exploration_cfg.goal_noise,
            groups=groups,
            n_primitives=p,
            names=("exploration.shape_noise", "exploration.goal_noise"),
        )
    except ValueError as e:
        raise ConfigError(str(e)) from None


def _resolved_env(task: tasks.Task, env: Mapping[str, Any]) -> dict[str, Any]:
    """The env section completed with the task's config fields (if it exposes them)."""
    task_cfg = tasks.capabilities(task).config  # checked: a dataclass instance, or None
    if task_cfg is not None:
        return {"name": env["name"], **strict.to_dict(task_cfg)}
    return dict(env)


_DMP_LIMIT = 2**28  # values of one policy's trajectories and kernels (1 GiB in float32)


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
        raise ConfigError(f"env.name: unknown task {strict.short_repr(name)}{hint} (known: {strict.name_list(known)})")
    try:
        task = tasks.make(name, env)
    except ConfigError as e:
        msg = str(e) if str(e).startswith("env") or "'env." in str(e) else f"env: {e}"
        raise ConfigError(strict.clip(msg, 2 * strict.REPR_LIMIT)) from None  # a task's text may quote values
    except (ValueError, TypeError) as e:
        raise ConfigError(f"env ({name}): {strict.clip(str(e), 2 * strict.REPR_LIMIT)}") from None

    p, groups = task.n_primitives, tuple(task.noise_groups)
    d, b, t = task.dmp.n_dims, task.dmp.n_basis, task.dmp.n_steps
    if p * t * (d + b) > _DMP_LIMIT:  # fitting the initial policy alone would exhaust memory
        raise ConfigError(
            f"env ({name}): the DMP is too large: P={p} x T={t} steps x (D={d} + B={b} kernels) values "
            f"exceed {_DMP_LIMIT:.3g}; check env.n_basis and the durations / time step"
        )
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
    noise = _noise(cfg.exploration, groups, p)
    if cfg.exploration.shape_scale == "dmp":
        if task.dmp.scaling == "amplitude":  # the scale does not depend on the start
            x0 = np.zeros(d)
        else:
            trajectory = tasks.capabilities(task).trajectory
            if trajectory is None:
                raise ConfigError(f"exploration.shape_scale: 'dmp' without amplitude scaling needs the start of the "
                                  f"motion, from the task's trajectory(policy), which task {name!r} does not offer")
            x0 = np.asarray(trajectory(policy).x, float).reshape(-1, d)[0]  # the first sample is the start
        own = exploration.dmp_noise(task.dmp, x0, policy.goal)
        noise = noise._replace(shape=np.asarray(noise.shape) * own)
    resolved = dataclasses.replace(cfg, env=_resolved_env(task, cfg.env))
    found = amplitude_warnings(task, policy, noise, resolved.env, given=cfg.env)
    return Experiment(config=resolved, task=task, learner=lcfg, policy=policy, noise=noise, warnings=found)


def amplitude_warnings(task: tasks.Task, policy: Policy, noise: Noise, env: Mapping[str, Any],
                       given: Mapping[str, Any] | None = None) -> tuple[str, ...]:
    """The zero-amplitude check of :func:`pi2jax.dmp.zero_amplitude_dims` for a built task,
    as one short line, or none.

    A task's starts are the first sample of its ``trajectory`` capability (each primitive's
    x0); a task without one is not checked. The fix is named by the task's own config key
    (``env.dmp_scaling``) where its config has one. A config that states that key
    (``given``: the env section as written, overrides included) has made the choice: it is
    not warned about (the paper's own setups keep Eq. 2's factor on purpose).
    """
    if task.dmp.scaling != "amplitude":
        return ()
    key = next((k for k in ("dmp_scaling", "scaling") if k in env), "dmp_scaling")
    if given is not None and key in given:
        return ()
    caps = tasks.capabilities(task)
    if caps.trajectory is None:
        return ()
    x = np.asarray(jax.jit(caps.trajectory)(policy).x)
    starts = x[:, 0] if x.ndim == 3 else x[0]  # [P, T, D] or [T, D] (one primitive)
    found = dmp.zero_amplitude_dims(task.dmp, starts, policy.goal, noise.shape)
    if not found:
        return ()
    names = None
    if caps.dim_groups:
        names = tuple(f"{g.name} {d}" for g in caps.dim_groups for d in g.dims)
        names = names if len(names) == task.dmp.n_dims else None
    names = names or tuple(f"d{d}" for d in range(task.dmp.n_dims))
    dims = list(dict.fromkeys(names[d] for _, d in found))  # each dimension once, whatever the primitive
    shown = ", ".join(dims[:4]) + (f" and {len(dims) - 4} more" if len(dims) > 4 else "")
    goal_noise = np.broadcast_to(np.asarray(noise.goal, float), np.shape(policy.goal))
    explored = any(goal_noise[p, d] > 0 for p, d in found)
    what = "shaped only through the goal noise" if explored else "unshapeable"
    return (f"warning: env.{key}: amplitude (the default, Eq. 2) leaves {shown} {what} (g - x0 ~ 0); "
            f"state none to shape them, or amplitude to keep Eq. 2",)
