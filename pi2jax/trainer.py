"""Batched training runs: S learning sessions updated together by one jitted function.

One update of one session (:func:`session_update`) is ``ask`` -> a rollout of every
exploratory motion in every context ``vmap_K(vmap_C(task.rollout))`` -> ``expected_costs``
over C -> ``tell``. :func:`session_step` adds the noise-free evaluation of the updated
policy (:func:`evaluate_policy`, the paper's learning curves). :func:`batched` vmaps both
over the session axis S, which leads every array of the batched state, and jits them; the
step is a pure function of the state, so the S axis can later be sharded over devices.

:func:`train` runs a config: run directory, ``metrics.jsonl``, orbax checkpoints with exact
resume, ``final_policy.npz``, plots and a progress bar. ``train.py`` is a thin CLI on it.

Axis letters: ``S`` sessions, ``K`` trials, ``C`` contexts, ``P`` primitives, ``T`` time
steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import threading
import time
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax import config as config_lib
from pi2jax import learner, plots
from pi2jax.checkpoint import CheckpointError, Checkpoints  # noqa: F401  (CheckpointError: raised through)
from pi2jax.config import ConfigError, Experiment, ExperimentConfig
from pi2jax.learner import Costs, LearnerConfig, LearnerState, Policy

__all__ = [
    "Evaluation",
    "StepInfo",
    "Functions",
    "RunDirError",
    "Interrupted",
    "evaluate_policy",
    "session_update",
    "session_step",
    "init_sessions",
    "batched",
    "load_history",
    "train",
]

CONFIG_FILE = "config.yaml"
METRICS_FILE = "metrics.jsonl"
CHECKPOINT_DIR = "checkpoints"
FINAL_POLICY_FILE = "final_policy.npz"


class Evaluation(NamedTuple):
    """Noise-free evaluation of one policy over all contexts.

    Attributes:
        cost: [] mean over contexts of (sum of immediate + sum of terminal costs) plus the
            control cost of the policy summed over P.
        components: each ``Rollout.metrics`` entry averaged over contexts, and
            ``control_cost``; each [].
    """

    cost: jax.Array
    components: dict


class StepInfo(NamedTuple):
    """What one update reports (per session; [S] leading when batched).

    Attributes:
        evaluation: evaluation of the updated policy.
        explore_cost: [] mean total cost of the K exploratory motions (contexts averaged,
            control cost excluded; trials that are not finite are left out).
    """

    evaluation: Evaluation
    explore_cost: jax.Array


class RunDirError(RuntimeError):
    """The run directory cannot be used as asked (missing, not a run, not empty)."""


class Interrupted(Exception):
    """Training stopped by a signal after saving a checkpoint.

    Attributes:
        signum: the signal.
        update: the update count of the checkpoint saved.
    """

    def __init__(self, signum: int, update: int):
        super().__init__(f"stopped by {signal.Signals(signum).name} at update {update} (checkpoint saved)")
        self.signum = signum
        self.update = update


# ---------------------------------------------------------------------------- pure functions


def evaluate_policy(task, cfg: LearnerConfig, policy: Policy) -> Evaluation:
    """Noise-free rollout of one policy in every context.

    Args:
        task: the task (``rollout(policy, context)``, ``contexts`` [C, ...]).
        cfg: learner settings (control cost r and T).
        policy: theta [P, D, B], goal [P, D].
    """
    r = jax.vmap(task.rollout, in_axes=(None, 0))(policy, task.contexts)  # immediate [C, P, T]
    per_context = jnp.sum(r.immediate, axis=(1, 2)) + jnp.sum(r.terminal, axis=1)  # [C]
    control = jnp.sum(learner.policy_control_cost(policy, cfg))
    components = {k: jnp.mean(v) for k, v in r.metrics.items()}
    components["control_cost"] = control
    return Evaluation(cost=jnp.mean(per_context) + control, components=components)


def session_update(task, cfg: LearnerConfig, state: LearnerState) -> tuple[LearnerState, jax.Array]:
    """One PI² update of one session: ask, K x C rollouts, expected costs over C, tell.

    Returns:
        (next state, [] mean total cost of the exploratory motions).
    """
    samples, state = learner.ask(state, cfg)
    per_trial = jax.vmap(task.rollout, in_axes=(None, 0))  # over contexts C
    r = jax.vmap(per_trial, in_axes=(0, None))(samples.policy, task.contexts)  # immediate [K, C, P, T]
    costs = learner.expected_costs(Costs(immediate=r.immediate, terminal=r.terminal), axis=1)
    state = learner.tell(state, samples, costs, cfg)
    total = jnp.sum(costs.immediate, axis=(1, 2)) + jnp.sum(costs.terminal, axis=1)  # [K]
    explore = jnp.nanmean(jnp.where(jnp.isfinite(total), total, jnp.nan))
    return state, explore


def session_step(task, cfg: LearnerConfig, state: LearnerState) -> tuple[LearnerState, StepInfo]:
    """:func:`session_update` followed by the evaluation of the updated policy."""
    state, explore = session_update(task, cfg, state)
    return state, StepInfo(evaluation=evaluate_policy(task, cfg, state.policy), explore_cost=explore)


def init_sessions(key: jax.Array, policy: Policy, noise, cfg: LearnerConfig, n_sessions: int) -> LearnerState:
    """Initial states of S sessions from the same policy and noise.

    Args:
        key: root PRNG key; session s gets ``fold_in(key, s)``.
        policy: initial policy (theta [P, D, B], goal [P, D]).
        noise: initial noise magnitudes (fields [P, D]).
        cfg: learner settings.
        n_sessions: S.

    Returns:
        LearnerState with a leading S axis on every leaf.
    """
    keys = jax.vmap(lambda s: jax.random.fold_in(key, s))(jnp.arange(n_sessions))
    return jax.vmap(lambda k: learner.init(k, policy, noise, cfg))(keys)


class Functions(NamedTuple):
    """Jitted batched functions of one experiment.

    Attributes:
        init: ``seed -> states`` [S, ...] (S from the config).
        evaluate: ``states -> Evaluation`` [S].
        update: ``states -> (states, explore_cost [S])``, every leaf [S, ...].
    """

    init: Callable[[int], LearnerState]
    evaluate: Callable[[LearnerState], Evaluation]
    update: Callable[[LearnerState], tuple[LearnerState, jax.Array]]

    def step(self, states: LearnerState) -> tuple[LearnerState, StepInfo]:
        """One update of every session, then the evaluation of the updated policies.

        Two jitted calls rather than one program: the evaluation follows the update
        anyway, and this way the rollout of the noise-free policy is compiled once (for
        ``evaluate``) instead of twice.
        """
        states, explore = self.update(states)
        return states, StepInfo(evaluation=self.evaluate(states), explore_cost=explore)


def session_sharding(n_devices: int = 1, n_sessions: int | None = None):
    """Sharding of the leading session axis S over devices, or None for one device.

    Sessions are independent, so sharding S needs no communication between devices: each
    device simulates and updates its own block of sessions.

    Args:
        n_devices: how many devices (``jax.devices()``, all hosts) to use; 0 = all, 1 = none.
        n_sessions: S, checked to be a multiple of the device count.

    Returns:
        A ``NamedSharding`` over a 1-D mesh with axis ``"sessions"`` (partition spec
        ``P("sessions")``, which every leaf with a leading S axis accepts), or None.
    """
    devices = jax.devices()
    n = len(devices) if n_devices == 0 else n_devices
    if n > len(devices):
        raise ConfigError(f"run.devices={n_devices} but only {len(devices)} devices are visible: {devices}")
    if n <= 1:
        return None
    if n_sessions is not None and n_sessions % n:
        raise ConfigError(f"run.n_sessions={n_sessions} must be a multiple of the {n} devices used (run.devices)")
    mesh = jax.sharding.Mesh(np.asarray(devices[:n]), ("sessions",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("sessions"))


def batched(task, cfg: LearnerConfig, policy: Policy, noise, n_sessions: int, sharding=None) -> Functions:
    """vmap over the session axis S and jit :func:`init_sessions`, evaluation and step.

    Args:
        task, cfg, policy, noise, n_sessions: the experiment.
        sharding: from :func:`session_sharding`; None keeps everything on one device.
    """
    shard = {} if sharding is None else dict(out_shardings=sharding)
    shard_io = {} if sharding is None else dict(in_shardings=sharding, out_shardings=sharding)
    init = jax.jit(lambda seed: init_sessions(jax.random.key(seed), policy, noise, cfg, n_sessions), **shard)
    evaluate = jax.jit(jax.vmap(lambda s: evaluate_policy(task, cfg, s.policy)), **shard_io)
    update = jax.jit(jax.vmap(lambda s: session_update(task, cfg, s)), **shard_io)
    return Functions(init=init, evaluate=evaluate, update=update)


_FUNCTIONS: dict[Any, tuple[Any, Functions]] = {}


def _functions(exp: Experiment) -> Functions:
    """Compiled functions, shared by runs of the same experiment in one process."""
    key = (
        json.dumps(config_lib.to_dict(exp.config)["env"], sort_keys=True, default=str),
        exp.learner,
        exp.config.run.n_sessions,
        tuple(np.asarray(exp.noise.shape).ravel()),
        tuple(np.asarray(exp.noise.goal).ravel()),
        exp.config.run.devices,
    )
    if key not in _FUNCTIONS:
        rc = exp.config.run
        sharding = session_sharding(rc.devices, rc.n_sessions)
        _FUNCTIONS[key] = (exp.task, batched(exp.task, exp.learner, exp.policy, exp.noise, rc.n_sessions, sharding))
    return _FUNCTIONS[key][1]


# ---------------------------------------------------------------------------- run directory


def _tolist(x) -> Any:
    a = np.asarray(x, dtype=float)
    return a.tolist()


def _record(update: int, k: int, ev, explore, states: LearnerState, update_time, elapsed) -> dict:
    ev = jax.device_get(ev)
    cost = np.asarray(ev.cost, dtype=float)
    return {
        "update": update,
        "trials": update * k,
        "cost": cost.tolist(),
        "cost_mean": float(np.mean(cost)),
        "cost_std": float(np.std(cost)),
        "components": {name: _tolist(v) for name, v in ev.components.items()},
        "explore_cost": None if explore is None else _tolist(explore),
        "noise_shape": _tolist(states.noise.shape[0]),  # same in every session
        "noise_goal": _tolist(states.noise.goal[0]),
        "goal": _tolist(states.policy.goal),
        "update_time": update_time,
        "elapsed": elapsed,
    }


def _read_metrics(path: str) -> list[dict]:
    """Complete lines of a metrics file (a line cut by a kill is dropped)."""
    if not os.path.exists(path):
        return []
    rows = []
    with open(path) as f:
        for line in f:
            if not line.endswith("\n"):
                break
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return rows


def _write_atomic(path: str, text: str | bytes) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "wb" if isinstance(text, bytes) else "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_history(run_dir: str) -> dict[str, Any]:
    """The learning history of a run, from its ``metrics.jsonl``.

    Returns:
        dict with ``update`` [U], ``trials`` [U], ``cost`` [U, S], ``components``
        {name: [U, S]}, ``explore_cost`` [U, S] (NaN at update 0), ``goal`` [U, S, P, D],
        ``noise_shape`` / ``noise_goal`` [U, P, D], ``update_time`` [U], ``elapsed`` [U].
    """
    rows = _read_metrics(os.path.join(run_dir, METRICS_FILE))
    if not rows:
        raise RunDirError(f"{run_dir} has no metrics")
    s = len(rows[0]["cost"])
    stack = lambda key: np.asarray([r[key] for r in rows], dtype=float)  # noqa: E731
    return {
        "update": np.asarray([r["update"] for r in rows]),
        "trials": np.asarray([r["trials"] for r in rows]),
        "cost": stack("cost"),
        "components": {k: np.asarray([r["components"][k] for r in rows], float) for k in rows[0]["components"]},
        "explore_cost": np.asarray(
            [r["explore_cost"] if r["explore_cost"] is not None else [np.nan] * s for r in rows], float
        ),
        "goal": stack("goal"),
        "noise_shape": stack("noise_shape"),
        "noise_goal": stack("noise_goal"),
        "update_time": np.asarray([r["update_time"] or 0.0 for r in rows], float),
        "elapsed": np.asarray([r["elapsed"] or 0.0 for r in rows], float),
    }


def _is_run_dir(path: str) -> bool:
    return os.path.isfile(os.path.join(path, CONFIG_FILE)) and os.path.isdir(os.path.join(path, CHECKPOINT_DIR))


def _as_config(config: ExperimentConfig | Mapping | str | os.PathLike, overrides: Sequence[str]) -> ExperimentConfig:
    if isinstance(config, ExperimentConfig):
        return config_lib.from_mapping(config_lib.apply_overrides(config_lib.to_dict(config), overrides))
    if isinstance(config, Mapping):
        return config_lib.from_mapping(config_lib.apply_overrides(config, overrides))
    return config_lib.load(config, overrides)


def _flat(d: Mapping, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _save_final_policy(run_dir: str, states: LearnerState) -> None:
    import io

    buf = io.BytesIO()
    np.savez(
        buf,
        theta=np.asarray(states.policy.theta),
        goal=np.asarray(states.policy.goal),
        noise_shape=np.asarray(states.noise.shape),
        noise_goal=np.asarray(states.noise.goal),
        update=np.asarray(states.update),
    )
    _write_atomic(os.path.join(run_dir, FINAL_POLICY_FILE), buf.getvalue())


class _Signals:
    """SIGINT / SIGTERM set a flag (the loop saves and stops); a second one acts at once."""

    def __init__(self, enabled: bool):
        self.signum: int | None = None
        self._old: dict[int, Any] = {}
        self._enabled = enabled and threading.current_thread() is threading.main_thread()

    def _handle(self, signum, frame):
        self.signum = signum
        signal.signal(signum, self._old.get(signum, signal.SIG_DFL))

    def __enter__(self):
        if self._enabled:
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


def _progress_bar(enabled: bool, total: int, initial: int):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit="update", dynamic_ncols=True, leave=True)


def _maybe_distributed(cfg: ExperimentConfig) -> None:
    """``jax.distributed.initialize()`` once, before any computation, for multi-host runs."""
    global _DISTRIBUTED
    if cfg.run.distributed and not _DISTRIBUTED:
        jax.distributed.initialize()
        _DISTRIBUTED = True


_DISTRIBUTED = False


def train(
    config: ExperimentConfig | Mapping | str | os.PathLike | None,
    out_dir: str | os.PathLike | None = None,
    resume: bool = False,
    *,
    overrides: Sequence[str] = (),
    overwrite: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    handle_signals: bool = False,
) -> tuple[LearnerState, dict[str, Any]]:
    """Run (or continue) an experiment.

    Everything is validated before anything is written: a bad config raises
    :class:`ConfigError`, an unusable run directory :class:`RunDirError`.

    Args:
        config: an ExperimentConfig, its plain dict, or a YAML path; with ``resume`` it may
            be None (the run's own ``config.yaml`` is used).
        out_dir: run directory; defaults to ``run.out_dir`` of the config.
        resume: continue the run in ``out_dir`` from its latest complete checkpoint; the
            config may change only fields that do not shape the learner state (e.g.
            ``run.n_updates`` to extend it).
        overrides: ``dotted.key=value`` strings applied to the config.
        overwrite: replace an existing run directory (only one that holds a run).
        progress: show a tqdm progress bar.
        log: where to send one-line progress messages (None: silent).
        handle_signals: on SIGINT / SIGTERM save a checkpoint and raise
            :class:`Interrupted` (main thread only).

    Returns:
        (final batched LearnerState [S, ...], history as from :func:`load_history`).

    Raises:
        ConfigError, RunDirError, CheckpointError (a save failed or a checkpoint is
        damaged; names the step), Interrupted.
    """
    say = log or (lambda msg: None)
    # ---- resolve and validate everything before touching the disk
    if resume:
        if out_dir is None:
            if config is None:
                raise RunDirError("resume needs the run directory")
            out_dir = _as_config(config, overrides).run.out_dir
        run_dir = os.path.abspath(os.fspath(out_dir))
        if not os.path.isdir(run_dir):
            raise RunDirError(f"cannot resume {run_dir}: no such directory")
        if not _is_run_dir(run_dir):
            raise RunDirError(f"cannot resume {run_dir}: not a run directory (no {CONFIG_FILE} and {CHECKPOINT_DIR}/)")
        saved = config_lib.load(os.path.join(run_dir, CONFIG_FILE))
        cfg = _as_config(saved if config is None else config, overrides)
        _maybe_distributed(cfg)
        old = config_lib.build(saved)
        exp = config_lib.build(cfg)
        changes = config_lib.state_shaping_changes(old, exp)
        if changes:
            raise ConfigError(
                f"cannot resume {run_dir}: the config changes the shape of the learner state: " + "; ".join(changes)
            )
    else:
        cfg = _as_config(config, overrides)
        _maybe_distributed(cfg)
        exp = config_lib.build(cfg)
        if out_dir is None and cfg.run.out_dir is None:
            raise ConfigError("run.out_dir is not set and no out_dir was given")
        run_dir = os.path.abspath(os.fspath(out_dir if out_dir is not None else cfg.run.out_dir))
        if os.path.exists(run_dir) and (not os.path.isdir(run_dir) or os.listdir(run_dir)):
            if not overwrite:
                raise RunDirError(
                    f"{run_dir} exists and is not empty; pass --resume to continue it or --overwrite to replace it"
                )
            if not _is_run_dir(run_dir):
                raise RunDirError(f"refusing to overwrite {run_dir}: it does not hold a pi2jax run")

    exp = exp._replace(config=dataclasses.replace(exp.config, run=dataclasses.replace(exp.config.run, out_dir=run_dir)))
    rc = exp.config.run
    k = exp.learner.n_trials * int(exp.task.contexts.shape[0])  # simulated trials per update (motions x contexts)
    fns = _functions(exp)
    template = fns.init(rc.seed)  # concrete: restoring rewraps keys with its key implementation
    metrics_path = os.path.join(run_dir, METRICS_FILE)
    cfg_dict = config_lib.to_dict(exp.config)

    if resume:
        ckpts = Checkpoints(os.path.join(run_dir, CHECKPOINT_DIR), keep=rc.keep_checkpoints, create=False)
        step = ckpts.latest()
        if step is None:
            ckpts.close()
            raise RunDirError(f"cannot resume {run_dir}: it has no complete checkpoint (start it afresh with --overwrite)")
        if step > rc.n_updates:
            ckpts.close()
            raise ConfigError(f"run.n_updates={rc.n_updates} is below the update of the latest checkpoint ({step})")
        states, _ = ckpts.restore(step, template)
        states = jax.device_put(states, jax.tree.map(lambda x: x.sharding, template))  # same layout as a fresh run
        rows = [r for r in _read_metrics(metrics_path) if r["update"] <= step]
        if [r["update"] for r in rows] != list(range(step + 1)):
            say(f"warning: {METRICS_FILE} lacks some updates <= {step}; the history will have gaps")
        _write_atomic(metrics_path, "".join(json.dumps(r) + "\n" for r in rows))
        changed = {
            key: (a, b)
            for key, a in _flat(config_lib.to_dict(saved)).items()
            if (b := _flat(cfg_dict).get(key)) != a and key != "run.out_dir"
        }
        if changed:
            say("resuming with changed settings: " + ", ".join(f"{k_}: {a!r} -> {b!r}" for k_, (a, b) in changed.items()))
        _write_atomic(os.path.join(run_dir, CONFIG_FILE), config_lib.dump(exp.config))
        start = step
        elapsed0 = float(rows[-1].get("elapsed") or 0.0) if rows else 0.0
        say(f"resumed {run_dir} at update {step}")
    else:
        if os.path.exists(run_dir):
            shutil.rmtree(run_dir)
        os.makedirs(run_dir)
        _write_atomic(os.path.join(run_dir, CONFIG_FILE), config_lib.dump(exp.config))
        ckpts = Checkpoints(os.path.join(run_dir, CHECKPOINT_DIR), keep=rc.keep_checkpoints)
        t0 = time.perf_counter()
        states = template
        ev = fns.evaluate(states)
        row = _record(0, k, ev, None, states, None, time.perf_counter() - t0)
        _write_atomic(metrics_path, json.dumps(row) + "\n")
        ckpts.save(0, states, cfg_dict)
        start, elapsed0 = 0, row["elapsed"]

    t_start = time.perf_counter()
    bar = _progress_bar(progress, rc.n_updates, min(start, rc.n_updates))
    try:
        with _Signals(handle_signals) as sig, open(metrics_path, "a") as mfile:
            u = start
            saved_at = start
            while u < rc.n_updates and sig.signum is None:
                t0 = time.perf_counter()
                states, info = fns.step(states)
                info = jax.device_get(info)
                dt = time.perf_counter() - t0
                u += 1
                elapsed = elapsed0 + time.perf_counter() - t_start
                row = _record(u, k, info.evaluation, info.explore_cost, states, dt, elapsed)
                mfile.write(json.dumps(row) + "\n")
                mfile.flush()
                bar.update(1)
                bar.set_postfix(cost=f"{row['cost_mean']:.4g}", s_per_update=f"{dt:.3g}")
                if u % rc.checkpoint_every == 0 or u == rc.n_updates:
                    ckpts.save(u, states, cfg_dict)
                    saved_at = u
                    if not progress:
                        cost = f"{row['cost_mean']:.5g} ± {row['cost_std']:.3g}"
                        say(f"update {u}/{rc.n_updates}  cost {cost}  ({dt:.3g} s/update)")
            if sig.signum is not None:
                if saved_at != u:
                    ckpts.save(u, states, cfg_dict)
                raise Interrupted(sig.signum, u)
    finally:
        bar.close()
        ckpts.close()

    _save_final_policy(run_dir, states)
    history = load_history(run_dir)
    if rc.plots:
        for msg in plots.write_all(run_dir, history, exp.task, title=exp.config.name):
            say(msg)
    say(f"done: {run_dir} (update {int(np.asarray(states.update).max())}, cost {history['cost'][-1].mean():.5g})")
    return states, history

