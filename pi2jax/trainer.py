"""Training runs: resolve a config, start or resume its run directory, loop, finish.

:func:`train` is the outline; each step is a named function below. The computation is
:mod:`pi2jax.batch` (pure, jitted, sharded over S), the files are :mod:`pi2jax.run_dir`
(lock, atomic creation, metrics, final policy) and :mod:`pi2jax.checkpoint` (orbax).
Everything that can be checked is checked before anything is compiled or written; SIGINT /
SIGTERM are handled for the whole run (``handle_signals``). ``train.py`` / ``pi2jax-train``
(:mod:`pi2jax.cli`) is a thin command line on :func:`train`.

Axis letters: ``S`` sessions, ``K`` trials, ``C`` contexts, ``P`` primitives, ``T`` time
steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any, Callable, Mapping, Sequence

import jax
import numpy as np

from pi2jax import batch, compile_cache, plots, stats, resume as resume_lib
from pi2jax import config as config_lib
from pi2jax.batch import (  # noqa: F401  (re-exported: bench/ and scripts/ use them from here)
    Evaluation,
    Functions,
    StepInfo,
    batched,
    evaluate_policy,
    init_sessions,
    session_sharding,
    session_update,
)
from pi2jax.checkpoint import CheckpointError, Checkpoints, set_aside_incomplete
from pi2jax.config import ConfigError, Experiment, ExperimentConfig
from pi2jax.learner import LearnerState
from pi2jax.run_dir import CHECKPOINT_DIR as CHECKPOINT_DIR_NAME
from pi2jax.run_dir import MetricsShape, RunDir, RunDirError, load_history, remove_leftovers
from pi2jax.signals import Interrupted, Signals

__all__ = [
    "Evaluation",
    "StepInfo",
    "Functions",
    "RunDirError",
    "Interrupted",
    "evaluate_policy",
    "session_update",
    "init_sessions",
    "batched",
    "load_history",
    "train",
    "validate",
]

@dataclasses.dataclass
class _Run:
    """What the loop needs: the experiment, its files, its functions, where it stands."""

    exp: Experiment
    rd: RunDir
    ckpts: Checkpoints
    fns: Functions
    states: LearnerState
    start: int
    elapsed0: float
    # run.evaluation=fused: (states after the next update, their explore cost), computed in
    # the batch that evaluated ``states``
    ahead: tuple | None = None

    @property
    def fused(self) -> bool:
        return self.exp.config.run.evaluation == "fused"

    @property
    def trials_per_update(self) -> int:  # simulated trials per update (motions x contexts)
        return self.exp.learner.n_trials * int(self.exp.task.contexts.shape[0])

    def save(self, update: int) -> None:
        self.ckpts.save(update, self.states, config_lib.to_dict(self.exp.config))


# ---------------------------------------------------------------------------- resolve


def _as_config(config: ExperimentConfig | Mapping | str | os.PathLike, overrides: Sequence[str]) -> ExperimentConfig:
    if isinstance(config, ExperimentConfig):
        return config_lib.from_mapping(config_lib.apply_overrides(config_lib.to_dict(config), overrides))
    if isinstance(config, Mapping):
        return config_lib.from_mapping(config_lib.apply_overrides(config, overrides))
    return config_lib.load(config, overrides)


def _maybe_distributed(cfg: ExperimentConfig) -> None:
    """``jax.distributed.initialize()`` once, before any computation, for multi-host runs."""
    global _DISTRIBUTED
    if cfg.run.distributed and not _DISTRIBUTED:
        try:
            jax.distributed.initialize()
        except (ValueError, RuntimeError) as e:
            raise ConfigError(
                f"run.distributed=true but jax.distributed.initialize() failed: {str(e).splitlines()[0]} "
                "(set the coordinator, e.g. JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID, or run under SLURM)"
            ) from None
        _DISTRIBUTED = True


_DISTRIBUTED = False


def _build(cfg: ExperimentConfig, run_dir: str) -> Experiment:
    """Build the experiment and check all that can be checked before compiling."""
    _maybe_distributed(cfg)
    compile_cache.enable(cfg.run.cache_dir)  # before anything compiles (the task's own set-up too)
    exp = config_lib.build(cfg)
    backend = batch.resolve_backend(exp.task, cfg.run.backend)  # recorded as resolved: what ran
    run = dataclasses.replace(exp.config.run, out_dir=run_dir, backend=backend)
    exp = exp._replace(config=dataclasses.replace(exp.config, run=run))
    batch.session_sharding(cfg.run.devices, cfg.run.n_sessions)
    batch.check_memory(exp)
    return exp


def _run_dir_of(config, overrides: Sequence[str], out_dir, resume: bool) -> tuple[ExperimentConfig | None, RunDir]:
    if config is None and not resume:
        raise ConfigError("a config is needed to start a run")
    cfg = None if config is None else _as_config(config, overrides)
    if out_dir is None:
        if cfg is None:
            raise RunDirError("resume needs the run directory")
        if cfg.run.out_dir is None:
            raise ConfigError("run.out_dir is not set and no out_dir was given")
        out_dir = cfg.run.out_dir
    return cfg, RunDir(out_dir)


def validate(config, out_dir=None, *, overrides: Sequence[str] = (), overwrite: bool = False) -> Experiment:
    """Everything :func:`train` checks before it compiles or writes a new run, and nothing more.

    Raises:
        ConfigError, RunDirError: as :func:`train` would.
    """
    cfg, rd = _run_dir_of(config, overrides, out_dir, resume=False)
    exp = _build(cfg, rd.path)
    rd.check_new(overwrite)
    return exp


# ---------------------------------------------------------------------------- start


def _start(exp: Experiment, rd: RunDir, sig: Signals, create: bool, overwrite: bool) -> _Run:
    """Create the run directory (atomically, locked), evaluate update 0, save checkpoint 0."""
    sig.stop_if_signalled(None, created=not create)
    if create:
        rd.create(exp.config, overwrite=overwrite)
    else:
        rd.write_config(exp.config)
    ckpts = Checkpoints(rd.checkpoint_dir, keep=exp.config.run.keep_checkpoints)
    try:
        t0 = time.perf_counter()
        fns = batch.functions(exp)
        states = fns.init(exp.config.run.seed)
        run = _Run(exp, rd, ckpts, fns, states, start=0, elapsed0=0.0)
        row = _record(run, 0, _evaluate_current(run), None, None, time.perf_counter() - t0)
        sig.stop_if_signalled(None)
        rd.append_metrics(row)
        run.save(0)
    except BaseException:
        ckpts.close()
        raise
    run.elapsed0 = row["elapsed"]
    return run


# ---------------------------------------------------------------------------- resume


def _resume(config, overrides: Sequence[str], rd: RunDir, sig: Signals, say) -> _Run:
    """Check the resumed config, then lock the run directory and restore its latest
    readable checkpoint (a damaged newest one is set aside and the previous one used)."""
    rd.check_existing()
    yaml_cfg = rd.read_config()
    cfg = _as_config(yaml_cfg if config is None else config, overrides)
    exp = _build(cfg, rd.path)  # the config is accepted before the lock is taken
    rd.lock()
    if rd.read_config() != yaml_cfg:
        raise RunDirError(f"{rd.path}: its config.yaml changed while the resume was being checked; try again")
    rd.check_entries()
    rd.check_writable()
    for name in remove_leftovers(rd.path):
        say(f"removed {name} (left by a writer that was stopped)")
    for msg in set_aside_incomplete(rd.checkpoint_dir):
        say(msg)
    ckpts = Checkpoints(rd.checkpoint_dir, keep=cfg.run.keep_checkpoints, create=False)
    try:
        if ckpts.latest() is None:
            ckpts.close()
            return _resume_without_checkpoint(exp, rd, sig, say)
        return _restore(exp, rd, ckpts, yaml_cfg if config is None else None, overrides, say)
    except BaseException:
        ckpts.close()
        raise


def _metrics_shape(exp: Experiment, *n_updates: int) -> MetricsShape:
    return MetricsShape(exp.config.run.n_sessions, exp.task.n_primitives, exp.task.dmp.n_dims,
                        max((exp.config.run.n_updates, *n_updates)))


def _resume_without_checkpoint(exp: Experiment, rd: RunDir, sig: Signals, say) -> _Run:
    """A run stopped before its first checkpoint: start it again, unless it has metrics of
    updates after 0 (update 0 itself is recomputed the same)."""
    if any(r["update"] > 0 for r in rd.metrics(_metrics_shape(exp)).rows):
        raise RunDirError(f"cannot resume {rd.path}: it has metrics but no complete checkpoint "
                          "(start it afresh with --overwrite)")
    rd.keep_metrics_until(-1)
    say(f"{rd.path} has no checkpoint yet: starting it at update 0")
    return _start(exp, rd, sig, create=False, overwrite=False)


def _check_against(exp, rd, step, ckpt_cfg, yaml_cfg, overrides) -> dict:
    """Refuse a config that cannot continue checkpoint ``step``; return the changes it makes."""
    changes = resume_lib.check_resume_config(rd.path, step, ckpt_cfg, yaml_cfg, exp, overrides)
    shaping = resume_lib.state_shaping_changes(resume_lib.saved_experiment(ckpt_cfg, step), exp)
    if shaping:
        raise ConfigError(f"cannot resume {rd.path}: the config changes the shape of the learner state: "
                          + "; ".join(shaping))
    if step > exp.config.run.n_updates:
        raise ConfigError(f"run.n_updates={exp.config.run.n_updates} is below the update of the latest checkpoint ({step})")
    return changes


def _restore_readable(exp, rd, ckpts, yaml_cfg, overrides, say):
    """The newest checkpoint that reads, checked against the config: a damaged step is
    renamed ``<step>.damaged`` and the previous one tried (said through ``say``).

    Returns:
        (step, states, changes, config saved with the step, the fresh state used as template).
    """
    template = None
    for step in reversed(ckpts.steps()):
        try:
            ckpt_cfg = ckpts.saved_config(step)
            changes = _check_against(exp, rd, step, ckpt_cfg, yaml_cfg, overrides)
            if template is None:
                template = batch.functions(exp).init(exp.config.run.seed)  # concrete: keys are rewrapped with its impl
            states, _ = ckpts.restore(step, template)
        except CheckpointError as e:
            if not e.damaged:
                raise
            aside = ckpts.set_aside(step)
            earlier = ckpts.steps()
            say(f"warning: {e}; moved it to {aside}"
                + (f" and resume from step {earlier[-1]}" if earlier else ""))
            continue
        return step, states, changes, ckpt_cfg, template
    raise CheckpointError(f"{rd.path} has no readable checkpoint left (the damaged ones are kept as "
                          f"{CHECKPOINT_DIR_NAME}/<step>.damaged); start the run again with --overwrite")


def _restore(exp, rd, ckpts, yaml_cfg, overrides, say) -> _Run:
    """Check the config against the latest readable checkpoint and restore it (metrics cut back to it)."""
    step, states, changes, ckpt_cfg, template = _restore_readable(exp, rd, ckpts, yaml_cfg, overrides, say)
    fns = batch.functions(exp)
    counts = np.unique(np.asarray(states.update))
    if counts.tolist() != [step]:
        raise CheckpointError(f"checkpoint step {step} in {ckpts.directory} holds update counts {counts.tolist()}, "
                              f"not {step}; delete it to resume from an earlier step")
    states = jax.device_put(states, jax.tree.map(lambda x: x.sharding, template))  # same layout as a fresh run
    shape = _metrics_shape(exp, int(ckpt_cfg.get("run", {}).get("n_updates", 0)), step)
    rows, notes = rd.keep_metrics_until(step, shape, np.asarray(states.policy.goal))
    for msg in notes:
        say(f"warning: {msg}")
    if [r["update"] for r in rows] != list(range(step + 1)):
        say(f"warning: {os.path.basename(rd.metrics_path)} lacks some updates <= {step}; the history will have gaps")
    if changes:
        say("resuming with changed settings: " + resume_lib.listed(changes))
    rd.write_config(exp.config)
    say(f"resumed {rd.path} at update {step}")
    elapsed0 = float(rows[-1].get("elapsed") or 0.0) if rows else 0.0
    return _Run(exp, rd, ckpts, fns, states, start=step, elapsed0=elapsed0)


# ---------------------------------------------------------------------------- loop and finish


def _record(run: _Run, update: int, ev, explore, update_time, elapsed) -> dict:
    """One metrics row: per-session costs, components, noise, goals, timing."""
    ev = jax.device_get(ev)
    cost = np.asarray(ev.cost, dtype=float)
    states = run.states
    as_list = lambda x: np.asarray(x, dtype=float).tolist()  # noqa: E731
    return {
        "update": update,
        "trials": update * run.trials_per_update,
        "cost": cost.tolist(),
        "cost_mean": float(np.mean(cost)),
        "cost_std": float(stats.sample_std(cost)),
        "components": {name: as_list(v) for name, v in ev.components.items()},
        "explore_cost": None if explore is None else as_list(explore),
        "noise_shape": as_list(states.noise.shape[0]),  # same in every session
        "noise_goal": as_list(states.noise.goal[0]),
        "goal": as_list(states.policy.goal),
        "update_time": update_time,
        "elapsed": elapsed,
    }


def _evaluate_current(run: _Run):
    """Evaluation of ``run.states``; fused, the next update is computed in the same batch and
    kept in ``run.ahead``."""
    if not run.fused:
        return run.fns.evaluate(run.states)
    states, explore, ev = run.fns.update_evaluating(run.states)
    run.ahead = (states, explore)
    return ev


def _step(run: _Run) -> StepInfo:
    """One update of every session and the evaluation of the updated policies
    (``run.states`` advances by one update)."""
    if not run.fused:
        run.states, info = run.fns.step(run.states)
        return info
    if run.ahead is None:  # resumed: recompute the update the checkpoint's batch held
        _evaluate_current(run)
    run.states, explore = run.ahead
    return StepInfo(evaluation=_evaluate_current(run), explore_cost=explore)


def _loop(run: _Run, sig: Signals, progress: bool, say, progress_fn) -> None:
    """Update until ``run.n_updates`` or a signal (then save and raise :class:`Interrupted`);
    save every ``checkpoint_every``."""
    rc = run.exp.config.run
    with _progress_bar(progress, rc.n_updates, min(run.start, rc.n_updates)) as bar:
        u = _updates(run, sig, bar, say, progress_fn)
    sig.stop_if_signalled(u)


def _updates(run: _Run, sig: Signals, bar, say, progress_fn) -> int:
    rc = run.exp.config.run
    u = saved = run.start
    t_start = time.perf_counter()
    while u < rc.n_updates and sig.signum is None:
        t0 = time.perf_counter()
        info = jax.device_get(_step(run))
        dt = time.perf_counter() - t0
        u += 1
        row = _record(run, u, info.evaluation, info.explore_cost, dt, run.elapsed0 + time.perf_counter() - t_start)
        run.rd.append_metrics(row)
        if progress_fn is not None:
            progress_fn(u, row)
        bar.update(1)
        bar.set_postfix(cost=f"{row['cost_mean']:.4g}", s_per_update=f"{dt:.3g}")
        if u % rc.checkpoint_every == 0 or u == rc.n_updates:
            run.save(u)
            saved = u
        if bar.disable and (u % rc.log_every == 0 or u == rc.n_updates):
            say(f"update {u}/{rc.n_updates}  cost {row['cost_mean']:.5g} ± {row['cost_std']:.3g}  ({dt:.3g} s/update)"
                + ("  [checkpoint]" if saved == u else ""))
    if saved != u:
        run.save(u)
    return u


def _finish(run: _Run, sig: Signals, say) -> dict[str, Any]:
    """Final policy, history, ``metrics.csv``, plots (skipped if a signal came meanwhile)."""
    run.rd.save_final_policy(run.states)
    history = load_history(run.rd.path)
    run.rd.write_metrics_csv()
    update = int(np.asarray(run.states.update).max())
    if run.exp.config.run.plots:
        sig.stop_if_signalled(update)
        for msg in plots.write_all(run.rd.path, history, run.exp.task, title=run.exp.config.name):
            say(msg)
    sig.stop_if_signalled(update, complete=True)
    say(f"done: {run.rd.path} (update {update}, cost {history['cost'][-1].mean():.5g})")
    return history


def _progress_bar(enabled: bool, total: int, initial: int):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit="update", dynamic_ncols=True, leave=True)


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
    progress_fn: Callable[[int, dict], None] | None = None,
) -> tuple[LearnerState, dict[str, Any]]:
    """Run (or continue) an experiment.

    Everything is validated before anything is compiled or written: a bad config raises
    :class:`ConfigError`, an unusable run directory :class:`RunDirError`. The run directory
    is locked for the whole run (a second writer gets :class:`RunDirError` naming the PID).

    Args:
        config: an ExperimentConfig, its plain dict, or a YAML path; with ``resume`` it may
            be None (the run's own ``config.yaml`` is used).
        out_dir: run directory; defaults to ``run.out_dir`` of the config.
        resume: continue the run in ``out_dir`` from its latest complete checkpoint; the
            config may change only fields that act on the rest of the run (``run.n_updates``
            to extend it, learner and env settings); changes that shape the learner state or
            that the checkpoint would undo (``run.seed``, ``exploration.*``) are refused.
        overrides: ``dotted.key=value`` strings applied to the config.
        overwrite: replace an existing run directory (only one that holds a run).
        progress: show a tqdm progress bar.
        log: where to send one-line progress messages (None: silent).
        handle_signals: on SIGINT / SIGTERM (at any moment of the run) stop at the next
            step, save a checkpoint if the loop had begun, and raise :class:`Interrupted`,
            which says what exists on disk (main thread only; inside the command line's
            regime, :mod:`pi2jax.signals`, it joins that one).
        progress_fn: called as ``progress_fn(update, row)`` after each update with its
            metrics row.

    Returns:
        (final batched LearnerState [S, ...], history as from :func:`load_history`).

    Raises:
        ConfigError, RunDirError, CheckpointError (a save failed or a checkpoint is
        damaged; names the step), Interrupted.
    """
    if resume and overwrite:
        raise RunDirError("resume and overwrite exclude each other: resume continues a run, overwrite replaces it")
    say = log or (lambda msg: None)
    with Signals(handle_signals) as sig:
        cfg, rd = _run_dir_of(config, overrides, out_dir, resume)
        sig.runs_in(rd.path, resume)  # what a stop names
        with rd:
            if resume:
                run = _resume(config, overrides, rd, sig, say)
            else:
                run = _start(_build(cfg, rd.path), rd, sig, create=True, overwrite=overwrite)
            with run.ckpts:
                _loop(run, sig, progress, say, progress_fn)
            history = _finish(run, sig, say)
    return run.states, history
