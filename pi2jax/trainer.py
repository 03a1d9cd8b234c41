"""Training runs: resolve a config, start or resume its run directory, loop, finish.

:func:`train` is the outline; each step is a named function below. The computation is
:mod:`pi2jax.batch` (pure, jitted, sharded over S), the files are :mod:`pi2jax.run_dir`
(lock, atomic creation, metrics, final policy, ``meta.json``) and :mod:`pi2jax.checkpoint`
(orbax). Everything that can be checked is checked before anything is compiled or written;
SIGINT / SIGTERM are handled for the whole run (``handle_signals``). ``train(...,
in_memory=True)`` runs the same loop without a run directory (notebooks): nothing is
written, the history and final states are returned. :func:`train_group` trains experiments
that share their programs as one batch (sessions x experiments), each in its own run
directory. :func:`check_run` is ``--check``: what
a run would do, found without compiling or writing. ``train.py`` / ``pi2jax-train``
(:mod:`pi2jax.cli`) is a thin command line on these.

Axis letters: ``S`` sessions, ``K`` trials, ``C`` contexts, ``P`` primitives, ``T`` time
steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import shutil
import time
from typing import Any, Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax import batch, compile_cache, engines, plots, stats, tasks, resume as resume_lib
from pi2jax import config as config_lib
from pi2jax import loggers as loggers_lib
from pi2jax import run_dir as run_dir_lib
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
from pi2jax.errors import Diverged
from pi2jax.batch import LearnerState
from pi2jax.run_dir import CHECKPOINT_DIR as CHECKPOINT_DIR_NAME
from pi2jax.metrics import history_of_rows
from pi2jax.run_dir import MetricsShape, RunDir, RunDirError, load_history, remove_leftovers
from pi2jax.signals import Interrupted, Signals, printable
from pi2jax.tasks import TaskError

__all__ = [
    "Evaluation",
    "StepInfo",
    "Functions",
    "RunDirError",
    "Interrupted",
    "Diverged",
    "evaluate_policy",
    "session_update",
    "init_sessions",
    "batched",
    "load_history",
    "train",
    "train_group",
    "check_group",
    "validate",
    "check_run",
    "format_check",
]

@dataclasses.dataclass
class _Run:
    """What the loop needs: the experiment, its files, its functions, where it stands."""

    exp: Experiment
    rd: RunDir | None  # None: in memory (no files at all)
    ckpts: Checkpoints | None
    fns: Functions
    states: LearnerState
    start: int
    elapsed0: float
    # run.evaluation=fused: (states after the next update, their explore cost), computed in
    # the batch that evaluated ``states``
    ahead: tuple | None = None
    meta: dict | None = None  # meta.json; its last session is this one
    rows: list | None = None  # in memory: the metrics rows
    loggers: list | None = None  # run.loggers, made at the first row this session writes

    @property
    def fused(self) -> bool:
        return self.exp.config.run.evaluation == "fused"

    @property
    def trials_per_update(self) -> int:  # simulated trials per update (motions x contexts)
        return self.exp.learner.n_trials * int(self.exp.task.contexts.shape[0])

    def save(self, update: int) -> None:
        if self.ckpts is not None:
            self.rd.check_held(f"checkpoint {update}")  # the run directory itself, then checkpoints/ (ckpts)
            self.ckpts.save(update, self.states, config_lib.to_dict(self.exp.config))

    def emit(self, row: dict) -> None:
        """Keep one metrics row: appended to ``metrics.jsonl`` (once the run directory is
        found to be still the one held), or in memory."""
        if self.rd is None:
            self.rows.append(row)
        else:
            self.rd.check_held(run_dir_lib.METRICS_FILE)
            self.rd.append_metrics(row)
            if self.loggers is None:
                self.loggers = loggers_lib.make_loggers(self.exp.config.run.loggers, self.rd.path, row["update"],
                                                        config_lib.to_dict(self.exp.config))
            for logger in self.loggers:
                logger.log(row["update"], row)

    def close_loggers(self) -> None:
        loggers, self.loggers = self.loggers or [], []
        loggers_lib.close_all(loggers)

    def end_session(self, status: str) -> None:
        """Record in ``meta.json`` how this session of work ended."""
        if self.meta is not None and self.rd is not None:
            _end_session(self.rd, self.meta, status, int(np.asarray(self.states.update).max()))


def _end_session(rd: RunDir, meta: dict, status: str, last_update: int | None) -> None:
    meta["sessions"][-1].update(end=run_dir_lib.now(), status=status, last_update=last_update)
    rd.write_meta(meta)


def _status_of(e: BaseException) -> str:
    return "interrupted" if isinstance(e, (Interrupted, KeyboardInterrupt)) else "failed"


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


def _build(cfg: ExperimentConfig, run_dir: str | None, cache: bool = True, make_learner=None) -> Experiment:
    """Build the experiment and check all that can be checked before compiling (``cache``:
    turn the persistent compilation cache on first; ``make_learner``: a constructor ``cfg ->
    Learner`` to train with instead of the one the config names)."""
    _maybe_distributed(cfg)
    if cache:
        compile_cache.enable(cfg.run.cache_dir)  # before anything compiles (the task's own set-up too)
    exp = config_lib.build(cfg)
    loggers_lib.check_available(cfg.run.loggers)  # a missing package: the extra to install
    backend = batch.resolve_backend(exp.task, cfg.run.backend)  # recorded as resolved: what ran
    run = dataclasses.replace(exp.config.run, out_dir=run_dir, backend=backend)
    exp = exp._replace(config=dataclasses.replace(exp.config, run=run), make_learner=make_learner)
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


def _session(exp: Experiment, first_update: int) -> dict:
    """The ``meta.json`` record of a session of work starting at ``first_update``."""
    rc = exp.config.run
    devices = jax.devices()
    used = devices if rc.devices == 0 else devices[: max(rc.devices, 1)]
    env = config_lib.to_dict(exp.config)["env"]
    impl = tasks.capabilities(exp.task).mjx_impl
    if impl is not None and "impl" in env:
        env["impl"] = impl  # env.impl=auto as resolved on this machine
    engine = {"name": engines.select(exp.task, rc.backend).name,
              **run_dir_lib.engine_record(rc.backend, env, jax.default_backend())}
    return run_dir_lib.session_record(first_update, rc.backend, [str(d) for d in used], jax.default_backend(), engine)


def _start(exp: Experiment, rd: RunDir, sig: Signals, create: bool, overwrite: bool, say, progress_fn,
           meta: dict | None = None) -> _Run:
    """Create the run directory (atomically, locked, with ``meta.json``), evaluate update 0,
    save checkpoint 0. ``meta``: the run's earlier sessions (``create`` False)."""
    sig.stop_if_signalled(None, created=not create)
    for line in exp.warnings:
        say(line)
    meta = meta if meta is not None else {"sessions": []}
    meta["sessions"].append(_session(exp, 0))
    if create:
        rd.create(exp.config, overwrite=overwrite, meta=meta)
    else:
        rd.write_config(exp.config)
        rd.write_meta(meta)
    ckpts = Checkpoints(rd.checkpoint_dir, keep=exp.config.run.keep_checkpoints, fd=rd.checkpoints_fd())
    try:
        run = _first_update(exp, rd, ckpts, sig, say, progress_fn)
        run.meta = meta
    except BaseException as e:
        ckpts.close()
        if create and isinstance(e, TaskError):  # found when the rollout was traced: the
            rd.close()  # directory this call created holds no result yet
            shutil.rmtree(rd.path, ignore_errors=True)
            raise
        try:  # stopped before checkpoint 0: the session ends without an update
            _end_session(rd, meta, _status_of(e), None)
        except (OSError, RunDirError):
            pass
        raise
    return run


def _first_update(exp: Experiment, rd: RunDir | None, ckpts, sig: Signals, say, progress_fn) -> _Run:
    """Initial states and the evaluation of the initial policy (update 0): recorded, passed
    to ``progress_fn``, logged, checkpointed."""
    t0 = time.perf_counter()
    fns = batch.functions(exp)
    states = fns.init(exp.config.run.seed)
    run = _Run(exp, rd, ckpts, fns, states, start=0, elapsed0=0.0, rows=[] if rd is None else None)
    row = _record(run, 0, _evaluate_current(run), None, None, time.perf_counter() - t0)
    sig.stop_if_signalled(None, created=rd is not None)
    try:
        run.emit(row)
        _report(run, 0, row, say, progress_fn, checkpoint=False)
        run.save(0)
    except BaseException:
        _close_quietly(run)
        raise
    run.elapsed0 = row["elapsed"]
    return run


def _report(run: _Run, u: int, row: dict, say, progress_fn, checkpoint: bool, bar=None) -> None:
    """Pass update ``u``'s row to ``progress_fn`` and log it (every ``log_every`` updates,
    the first and the last, when there is no progress bar)."""
    rc = run.exp.config.run
    if progress_fn is not None:
        progress_fn(u, row)
    if bar is not None and not bar.disable:
        return
    if u == 0 or u % rc.log_every == 0 or u == rc.n_updates:
        dt = row["update_time"]
        speed = f"  ({dt:.3g} s/update)" if dt is not None else f"  (initial policy, {row['elapsed']:.3g} s)"
        say(f"update {u}/{rc.n_updates}  cost {row['cost_mean']:.5g} ± {row['cost_std']:.3g}{speed}"
            + ("  [checkpoint]" if checkpoint else ""))


# ---------------------------------------------------------------------------- resume


def _resume(config, overrides: Sequence[str], rd: RunDir, sig: Signals, say, progress_fn, make_learner=None) -> _Run:
    """Check the resumed config, then lock the run directory and restore its latest
    readable checkpoint (a damaged newest one is set aside and the previous one used)."""
    rd.check_existing()
    yaml_cfg = rd.read_config()
    if config is None:  # the run's own config: the paths of this machine are not its to choose
        stored, notes = rd.config_for_this_machine(overrides)
        for note in notes:
            say(f"warning: {note}")
        cfg = _as_config(stored, overrides)
    else:
        cfg = _as_config(config, overrides)
        resume_lib.check_same_task(rd.path, yaml_cfg, cfg, config)  # before anything more specific
    exp = _build(cfg, rd.path, make_learner=make_learner)  # the config is accepted before the lock is taken
    rd.lock()
    if rd.read_config() != yaml_cfg:
        raise RunDirError(f"{rd.path}: its config.yaml changed while the resume was being checked; try again")
    rd.check_entries()
    rd.check_writable()
    for note in rd.unshare():
        say(note)
    for name in remove_leftovers(rd.path):
        say(f"removed {name} (left by a writer that was stopped)")
    for msg in set_aside_incomplete(rd.checkpoint_dir):
        say(msg)
    meta, note = rd.read_meta()
    if note:
        say(note)
    ckpts = Checkpoints(rd.checkpoint_dir, keep=cfg.run.keep_checkpoints, create=False, fd=rd.checkpoints_fd())
    try:
        if ckpts.latest() is None:
            ckpts.close()
            return _resume_without_checkpoint(exp, rd, sig, say, progress_fn, meta)
        run = _restore(exp, rd, ckpts, yaml_cfg if config is None else None, overrides, say)
    except BaseException:
        ckpts.close()
        raise
    meta["sessions"].append(_session(exp, run.start))
    rd.write_meta(meta)
    run.meta = meta
    return run


def _metrics_shape(exp: Experiment, *n_updates: int) -> MetricsShape:
    return MetricsShape(exp.config.run.n_sessions, exp.task.n_primitives, exp.task.dmp.n_dims,
                        max((exp.config.run.n_updates, *n_updates)))


def _resume_without_checkpoint(exp: Experiment, rd: RunDir, sig: Signals, say, progress_fn, meta: dict) -> _Run:
    """A run stopped before its first checkpoint: start it again, unless it has metrics of
    updates after 0 (update 0 itself is recomputed the same)."""
    if any(r["update"] > 0 for r in rd.metrics(_metrics_shape(exp)).rows):
        raise RunDirError(f"cannot resume {rd.path}: it has metrics but no complete checkpoint "
                          "(start it afresh with --overwrite)")
    rd.keep_metrics_until(-1)
    say(f"{rd.path} has no checkpoint yet: starting it at update 0")
    return _start(exp, rd, sig, create=False, overwrite=False, say=say, progress_fn=progress_fn, meta=meta)


def _check_against(exp, rd, step, ckpt_cfg, yaml_cfg, overrides) -> dict:
    """Refuse a config that cannot continue checkpoint ``step``; return the changes it makes."""
    shaping = resume_lib.state_shaping_changes(resume_lib.saved_experiment(ckpt_cfg, step), exp)
    if shaping:  # first: another experiment altogether, whatever else differs
        raise ConfigError(f"cannot resume {rd.path}: the config changes the shape of the learner state: "
                          + "; ".join(shaping))
    changes = resume_lib.check_resume_config(rd.path, step, ckpt_cfg, yaml_cfg, exp, overrides)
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
    n = exp.config.run.n_updates
    if step >= n:
        say(f"{rd.path} is finished: it holds all run.n_updates={n} updates; to continue it, resume with more, "
            f"e.g. --resume {rd.path} run.n_updates={n + max(n, 1)}")
    elapsed0 = float(rows[-1].get("elapsed") or 0.0) if rows else 0.0
    return _Run(exp, rd, ckpts, fns, states, start=step, elapsed0=elapsed0)


# ---------------------------------------------------------------------------- loop and finish


def _record(run: _Run, update: int, ev, explore, update_time, elapsed) -> dict:
    """One metrics row: per-session costs, components, noise, goals, timing.

    Raises:
        Diverged: a session's noise-free cost is NaN or infinite (nothing is written: a
            metrics row must hold finite costs)."""
    ev = jax.device_get(ev)
    cost = np.asarray(ev.cost, dtype=float)
    bad = np.flatnonzero(~np.isfinite(cost))
    if bad.size:
        noise = np.asarray(run.states.noise.shape[0], dtype=float).max()
        raise Diverged(
            f"update {update}: the noise-free cost of session {int(bad[0])} is {cost[bad[0]]} "
            f"({bad.size} of {cost.size} sessions not finite): the policy diverged (largest shape noise now "
            f"{noise:.3g}); the run stops here, its checkpoints before this update are kept; start it anew with "
            "smaller exploration.shape_noise / goal_noise")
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
        run.emit(row)
        bar.update(1)
        bar.set_postfix(cost=f"{row['cost_mean']:.4g}", s_per_update=f"{dt:.3g}")
        if u % rc.checkpoint_every == 0 or u == rc.n_updates:
            run.save(u)
            saved = u
        _report(run, u, row, say, progress_fn, checkpoint=saved == u and run.ckpts is not None, bar=bar)
    if saved != u:
        run.save(u)
    return u


def _finish(run: _Run, sig: Signals, say) -> dict[str, Any]:
    """Final policy, history, ``metrics.csv``, plots (skipped if a signal came meanwhile)."""
    run.rd.save_final_policy(run.states)
    run.rd.check_held(run_dir_lib.METRICS_FILE)  # read back by its path
    history = load_history(run.rd.path)
    run.rd.write_metrics_csv()
    update = int(np.asarray(run.states.update).max())
    if run.exp.config.run.plots:
        sig.stop_if_signalled(update)
        run.rd.check_held("the plots")  # plots are written by their paths
        for msg in plots.write_all(run.rd.path, history, run.exp.task, title=run.exp.config.name):
            say(msg)
    run.end_session("done")
    from pi2jax import report  # after end_session: the page shows this session as done

    for msg in report.write_quietly(run.rd):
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
    in_memory: bool = False,
    learner: Callable[[Any], Any] | None = None,
) -> tuple[LearnerState, dict[str, Any]]:
    """Run (or continue) an experiment.

    Everything is validated before anything is compiled or written: a bad config raises
    :class:`ConfigError` (a task that breaks the contract of :mod:`pi2jax.types`: its
    subclass :class:`~pi2jax.tasks.TaskError`), an unusable run directory
    :class:`RunDirError`. The run directory is locked for the whole run (a second writer
    gets :class:`RunDirError` naming the PID); its ``meta.json`` gets one record per session
    of work (versions, git commit, command, devices, host, start and end).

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
        progress_fn: called as ``progress_fn(update, row)`` with each update's metrics row,
            update 0 (the initial policy's evaluation) included.
        in_memory: run without a run directory: nothing is written (no checkpoints,
            metrics, plots, nor the persistent compilation cache turned on; one the process
            already uses stays), ``out_dir`` / ``run.out_dir`` are ignored; the history is
            built from the rows in memory. Takes no ``resume``, ``overwrite`` or
            ``handle_signals`` (Ctrl-C raises KeyboardInterrupt as usual).
        learner: a constructor ``LearnerConfig -> Learner`` (:mod:`pi2jax.learners`, or
            one of your own) to train with instead of the learner the config names; its
            state needs ``policy``, ``noise`` and ``update`` (:class:`pi2jax.learners.HasPolicy`).
            A resumed run needs the same one (its checkpoints hold that learner's state).

    Returns:
        (final batched LearnerState [S, ...] (``states.policy``: the final policies),
        history as from :func:`load_history`).

    Raises:
        ConfigError, RunDirError, CheckpointError (a save failed or a checkpoint is
        damaged; names the step), Interrupted.
    """
    if resume and overwrite:
        raise RunDirError("resume and overwrite exclude each other: resume continues a run, overwrite replaces it")
    say = (lambda msg: log(printable(msg))) if log else (lambda msg: None)  # a path's newline escaped
    if in_memory:
        return _train_in_memory(config, overrides, resume, overwrite, handle_signals, progress, say, progress_fn,
                                learner)
    with Signals(handle_signals) as sig:
        cfg, rd = _run_dir_of(config, overrides, out_dir, resume)
        sig.runs_in(rd.path, resume)  # what a stop names
        with rd:
            if resume:
                run = _resume(config, overrides, rd, sig, say, progress_fn, learner)
            else:
                run = _start(_build(cfg, rd.path, make_learner=learner), rd, sig, create=True, overwrite=overwrite, say=say,
                             progress_fn=progress_fn)
            try:
                with run.ckpts:
                    _loop(run, sig, progress, say, progress_fn)
                history = _finish(run, sig, say)
            except BaseException as e:
                _end_quietly(run, _status_of(e))
                _close_quietly(run)
                raise
            run.close_loggers()
    return run.states, history


def _close_quietly(run: _Run) -> None:
    """Close the loggers without hiding the failure being raised."""
    try:
        run.close_loggers()
    except Exception:
        pass


def _end_quietly(run: _Run, status: str) -> None:
    """Record how the session ended, if ``meta.json`` can still be written (the failure
    being reported may be that nothing can)."""
    if run.meta is None or run.meta["sessions"][-1].get("end") is not None:
        return
    try:
        run.end_session(status)
    except (OSError, RunDirError):
        pass


def _train_in_memory(config, overrides, resume, overwrite, handle_signals, progress, say, progress_fn, learner=None):
    """:func:`train` with ``in_memory``: the same loop, its rows kept in memory."""
    if resume or overwrite or handle_signals:
        given = [n for n, v in (("resume", resume), ("overwrite", overwrite), ("handle_signals", handle_signals)) if v]
        raise ConfigError(f"in_memory=True writes nothing, so it takes no {', '.join(given)}")
    if config is None:
        raise ConfigError("a config is needed to start a run")
    cfg = _as_config(config, overrides)
    if cfg.run.loggers:
        raise ConfigError(f"run.loggers={list(cfg.run.loggers)} write into a run directory, and in_memory=True has "
                          "none: pass progress_fn to send the rows elsewhere")
    cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, out_dir=None))
    exp = _build(cfg, None, cache=False, make_learner=learner)
    for line in exp.warnings:
        say(line)
    with Signals(False) as sig:
        run = _first_update(exp, None, None, sig, say, progress_fn)
        _loop(run, sig, progress, say, progress_fn)
    say(f"done: in memory (update {run.exp.config.run.n_updates}, cost {run.rows[-1]['cost_mean']:.5g})")
    return run.states, history_of_rows(run.rows)


# ---------------------------------------------------------------------------- --check


def _checkpoint_steps(rd: RunDir) -> list[int]:
    """The checkpoint steps of an existing run, from the names in ``checkpoints/`` (links
    and damaged steps left out; nothing is opened)."""
    try:
        names = os.listdir(rd.checkpoint_dir)
    except OSError:
        return []
    return sorted(int(n) for n in names if n.isdigit() and not os.path.islink(os.path.join(rd.checkpoint_dir, n)))


def _run_dir_status(rd: RunDir | None, overwrite: bool) -> tuple[str, str | None]:
    """(what a new run would find at ``rd``, the refusal it would meet or None)."""
    if rd is None:
        return "not set (run.out_dir is null): give --out-dir DIR to run", None
    p = printable(rd.path)  # a path's newline escaped in the summary
    try:
        rd.check_new(overwrite)
    except RunDirError as e:
        if rd.is_run():
            steps = _checkpoint_steps(rd)
            held = f"{len(steps)} checkpoint{'s' * (len(steps) != 1)}" + (f", latest update {steps[-1]}" if steps else "")
            return f"{p}: an existing run ({held}); a new run would be refused: {printable(str(e))}", str(e)
        return f"{p}: a new run would be refused: {printable(str(e))}", str(e)
    if os.path.isdir(rd.path) and os.listdir(rd.path):
        steps = _checkpoint_steps(rd)
        return f"{p}: an existing run ({len(steps)} checkpoints); --overwrite replaces it", None
    return f"{p}: new" + (" (an empty directory)" if os.path.isdir(rd.path) else ""), None


def check_run(config, out_dir=None, *, overrides: Sequence[str] = (), overwrite: bool = False) -> dict[str, Any]:
    """What a new run of ``config`` would do, found without compiling or writing anything
    (``--check``): the experiment is built and checked as :func:`train` does, but neither
    the compilation cache nor ``jax.distributed`` is set up and ``out_dir`` is optional.

    Returns:
        dict with ``name``, ``task``, ``sizes`` {P, D, B, T, C}, ``batch`` {S, K, C,
        trials, evaluations, buffer}, ``memory`` {need, available} (bytes; available None if
        unknown), ``simulator``, ``jax_backend``, ``devices``, ``cache`` (directory or None),
        ``run_dir`` (a line saying what a run finds there), ``refusal`` (the run
        directory's refusal, or None), ``n_updates``.

    Raises:
        ConfigError (TaskError included): as :func:`train` would, before the summary.
    """
    cfg = _as_config(config, overrides)
    where = out_dir if out_dir is not None else cfg.run.out_dir
    rd = RunDir(where) if where is not None else None
    exp = config_lib.build(cfg)
    loggers_lib.check_available(cfg.run.loggers)
    rc = exp.config.run
    simulator = batch.resolve_backend(exp.task, rc.backend)
    if not rc.distributed:
        batch.session_sharding(rc.devices, rc.n_sessions)
    exp = exp._replace(config=dataclasses.replace(exp.config, run=dataclasses.replace(rc, backend=simulator)))
    batch.check_memory(exp)
    task, lc = exp.task, exp.learner
    c = int(np.shape(task.contexts)[0])
    devices = jax.devices()
    used = devices if rc.devices == 0 else devices[: max(rc.devices, 1)]
    cache = compile_cache.active_dir() or compile_cache.resolve(rc.cache_dir)
    status, refusal = _run_dir_status(rd, overwrite)
    return {
        "name": cfg.name,
        "task": f"{task.name} ({type(task).__module__}.{type(task).__qualname__})",
        "sizes": {"P": lc.n_primitives, "D": lc.dmp.n_dims, "B": lc.dmp.n_basis, "T": lc.dmp.n_steps, "C": c},
        "batch": {"S": rc.n_sessions, "K": lc.n_trials, "C": c, "trials": rc.n_sessions * lc.n_trials * c,
                  "evaluations": rc.n_sessions * c, "buffer": lc.buffer_size},
        "memory": {"need": batch.memory_estimate(exp), "available": batch.memory_available(rc.devices)},
        "simulator": simulator,
        "jax_backend": jax.default_backend(),
        "devices": [str(d) for d in used],
        "distributed": rc.distributed,
        "evaluation": rc.evaluation,
        "cache": cache,
        "run_dir": status,
        "refusal": refusal,
        "n_updates": rc.n_updates,
        "checkpoint_every": rc.checkpoint_every,
        "warnings": list(exp.warnings),
    }


def _bytes(n: int | None) -> str:
    if n is None:
        return "unknown"
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n} B"


def format_check(report: dict[str, Any]) -> str:
    """The ``--check`` summary of :func:`check_run`, one line per item."""
    z, b, m = report["sizes"], report["batch"], report["memory"]
    sim = {"native": "native (C MuJoCo on the host's cores)", "mjx": "mjx (the task's JAX rollout)"}
    reuse = f"; {b['buffer']} reused trials kept" if b["buffer"] else ""
    fused = " in the same batch" if report["evaluation"] == "fused" else ""
    devices = report["devices"]
    lines = [
        ("config", f"{report['name']}: {report['n_updates']} updates, a checkpoint every {report['checkpoint_every']}"),
        ("task", report["task"]),
        ("sizes", f"P={z['P']} primitives, D={z['D']} dims, B={z['B']} kernels, T={z['T']} steps, C={z['C']} contexts"),
        ("batch", f"S={b['S']} sessions x K={b['K']} trials x C={b['C']} contexts = {b['trials']} trials per update, "
                  f"+ {b['evaluations']} noise-free evaluations{fused}{reuse}"),
        ("memory", f"at least {_bytes(m['need'])} per update ({_bytes(m['available'])} available)"),
        ("backend", f"{sim.get(report['simulator'], report['simulator'])}; JAX on {report['jax_backend']}, "
                    f"{len(devices)} device{'s' * (len(devices) != 1)}"
                    + (" per host (jax.distributed)" if report["distributed"] else "")),
        ("compile cache", f"on: {report['cache']}" if report["cache"] else "off"),
        ("run directory", report["run_dir"]),
    ]
    w = max(len(k) for k, _ in lines)
    return "\n".join([f"{k:<{w}}  {v}" for k, v in lines] + list(report.get("warnings", ())))


# ---------------------------------------------------------------------------- experiments in one batch
#
# Several experiments trained in one batch, in one process: sessions x experiments.
#
# On a GPU the paper's experiments are latency-bound: one update of 50 sessions leaves most of
# the card idle, and seven processes taking turns on it each compile their own programs.
# Experiments whose programs are the same, up to data (the grasp along x and along y: other
# contexts; the four PI²SEQ strategies: another traced mask), train here as one batch: their
# states are stacked along a leading experiment axis E and every update is one call of the
# first experiment's program vmapped over E (:func:`pi2jax.batch.group_functions`), so the
# group compiles each program once and fills the device E times as much.
#
# Each experiment keeps its own run directory, exactly as :func:`pi2jax.train` writes it
# (``config.yaml``, ``meta.json``, ``metrics.jsonl``, checkpoints, the final policy, plots and
# report), and its numbers are those of training it alone up to float32 reduction order (in
# contact-rich MJX physics that reordering can tip a borderline trial either way, as two
# compilations of one config can; docs/gpu.md). A
# stopped group leaves every member's last checkpoint; each member then resumes on its own
# (``train.py --resume DIR``).
#
#     from pi2jax import train_group
#     train_group([("configs/pickplace_up.yaml", f"runs/{s}", [f"learner.strategy={s}"])
#                  for s in ("shape", "goal", "greedy", "sequence")], log=print)
#
# ``train.py CONFIG --batch-over learner.strategy=shape,goal,greedy,sequence`` is the same
# from the command line.


# Stacking and splitting the members' states run as one jitted program each, on the device
# (PRNG keys included): leaf by leaf, every eager stack or index is a program of its own, and
# compiling those took seconds per batch.
@jax.jit
def _stack_members(trees: list):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


@functools.partial(jax.jit, static_argnums=1)
def _unstack_members(tree, n: int) -> tuple:
    return tuple(jax.tree.map(lambda x: x[i], tree) for i in range(n))


def _take_host(tree, i: int):
    """Member ``i`` of a tree already on the host (NumPy indexing, no program)."""
    return jax.tree.map(lambda x: x[i], tree)


def train_group(runs: Sequence[tuple[Any, str | os.PathLike, Sequence[str]]], *, overwrite: bool = False,
                log: Callable[[str], None] | None = None, handle_signals: bool = False,
                progress_fn: Callable[[int, int, dict], None] | None = None) -> list[tuple[Any, dict]]:
    """Train experiments as one batch (see the comment that opens this section).

    Args:
        runs: ``(config, out_dir, overrides)`` per experiment, as :func:`pi2jax.train` takes
            them; the configs may differ only where one program serves them all
            (:func:`pi2jax.batch.group_mismatch`).
        overwrite: replace existing run directories (only ones that hold a run).
        log: one-line messages, each prefixed with the experiment's name.
        handle_signals: as in :func:`pi2jax.train`: SIGINT / SIGTERM stop at the next update,
            every member saves a checkpoint, and :class:`pi2jax.Interrupted` is raised.
        progress_fn: ``progress_fn(member, update, row)`` for every member's metrics row.

    Returns:
        Per experiment, in order: (final states [S, ...], history), as :func:`pi2jax.train`.

    Raises:
        ConfigError: a bad config, or experiments that cannot share a batch (all checked
            before anything is compiled or written); RunDirError, CheckpointError,
            Interrupted as :func:`pi2jax.train`.
    """
    if len(runs) < 1:
        raise ConfigError("train_group needs at least one experiment")
    with Signals(handle_signals) as sig, contextlib.ExitStack() as opened:
        cfgs, rds = [], []
        for config, out_dir, overrides in runs:
            cfg, rd = _run_dir_of(config, list(overrides), out_dir, resume=False)
            cfgs.append(cfg)
            rds.append(rd)
        paths = [os.path.realpath(rd.path) for rd in rds]
        if len(set(paths)) != len(paths):
            raise ConfigError(f"the experiments of one batch need distinct run directories, got {paths}")
        exps = [_build(cfg, rd.path) for cfg, rd in zip(cfgs, rds)]
        why = batch.group_mismatch(exps)
        if why:
            raise ConfigError("these experiments cannot train in one batch: " + "; ".join(why))
        for rd in rds:
            rd.check_new(overwrite)  # all of them before any is created
        sig.runs_in(rds[0].path)
        names = [e.config.name for e in exps]
        says = [(lambda msg, n=n: log(printable(f"{n}: {msg}"))) if log else (lambda msg: None) for n in names]
        group = batch.group_functions(exps)
        members: list[_Run] = []  # filled as each run directory is created
        try:
            with contextlib.ExitStack() as ck:
                _start_group(exps, rds, group, sig, overwrite, says, progress_fn, opened, members, ck)
                _group_loop(members, group, sig, says, progress_fn)
            return [(m.states, _finish(m, sig, say)) for m, say in zip(members, says)]
        except BaseException as e:
            for m in members:
                _end_quietly(m, _status_of(e))
                _close_quietly(m)
            raise
        finally:
            for m in members:
                m.close_loggers()


def _start_group(exps, rds, group: batch.GroupFunctions, sig: Signals, overwrite: bool, says, progress_fn, opened,
                 members: list, ckpts_stack: contextlib.ExitStack) -> None:
    """Create every run directory (locked, with ``meta.json``) and append its run to
    ``members`` (its checkpoints closed by ``ckpts_stack``), make each experiment's initial
    states, evaluate them in one batch (update 0) and save checkpoint 0 of each."""
    sig.stop_if_signalled(None, created=False)
    t0 = time.perf_counter()
    for exp, rd, fns, say in zip(exps, rds, group.members, says):
        for line in exp.warnings:
            say(line)
        opened.enter_context(rd)
        meta = {"sessions": [_session(exp, 0)]}
        meta["sessions"][-1]["batch"] = [e.config.name for e in exps]  # trained with these, in one batch
        rd.create(exp.config, overwrite=overwrite, meta=meta)
        ckpts = ckpts_stack.enter_context(
            Checkpoints(rd.checkpoint_dir, keep=exp.config.run.keep_checkpoints, fd=rd.checkpoints_fd()))
        run = _Run(exp, rd, ckpts, fns, fns.init(exp.config.run.seed), start=0, elapsed0=0.0)
        run.meta = meta
        members.append(run)
    ev = _group_evaluate(members, group)
    elapsed = time.perf_counter() - t0
    ev = jax.device_get(ev)
    for i, (m, say) in enumerate(zip(members, says)):
        row = _record(m, 0, _take_host(ev, i), None, None, elapsed)
        m.emit(row)
        _report(m, 0, row, say, None if progress_fn is None else _member_fn(progress_fn, i), checkpoint=False)
        m.save(0)
        m.elapsed0 = elapsed
    sig.stop_if_signalled(0)


def _member_fn(progress_fn, i: int):
    return lambda u, row: progress_fn(i, u, row)


def _group_evaluate(members, group: batch.GroupFunctions):
    """Evaluation of every member's states [E, S]; fused, the next update of each is
    computed in the same batch and kept in its ``ahead``."""
    states = _stack_members([m.states for m in members])
    if not members[0].fused:
        return group.evaluate(states)
    nxt, explore, ev = group.update_evaluating(states)
    for m, ahead in zip(members, _unstack_members((nxt, explore), len(members))):
        m.ahead = ahead
    return ev


def _group_loop(members, group: batch.GroupFunctions, sig: Signals, says, progress_fn) -> None:
    """Update all members in lockstep until ``run.n_updates`` or a signal (then each saves
    and :class:`pi2jax.Interrupted` is raised); each saves every ``checkpoint_every``."""
    rc = members[0].exp.config.run
    u = saved = 0
    t_start = time.perf_counter()
    while u < rc.n_updates and sig.signum is None:
        t0 = time.perf_counter()
        if members[0].fused:
            for m in members:
                m.states, _ = m.ahead
            explore = _stack_members([m.ahead[1] for m in members])
            ev = _group_evaluate(members, group)
        else:
            states, explore = group.update(_stack_members([m.states for m in members]))
            for m, st in zip(members, _unstack_members(states, len(members))):
                m.states = st
            ev = _group_evaluate(members, group)
        ev, explore = jax.device_get((ev, explore))
        dt = time.perf_counter() - t0
        u += 1
        checkpoint = u % rc.checkpoint_every == 0 or u == rc.n_updates
        for i, (m, say) in enumerate(zip(members, says)):
            row = _record(m, u, _take_host(ev, i), np.asarray(explore[i]), dt,
                                  m.elapsed0 + time.perf_counter() - t_start)
            m.emit(row)
            if checkpoint:
                m.save(u)
            _report(m, u, row, say, None if progress_fn is None else _member_fn(progress_fn, i),
                            checkpoint=checkpoint)
        saved = u if checkpoint else saved
    if saved != u:
        for m in members:
            m.save(u)
    sig.stop_if_signalled(u)


def check_group(runs: Sequence[tuple[Any, str | os.PathLike, Sequence[str]]]) -> list[str]:
    """Why these experiments cannot train in one batch (empty: they can), without writing
    or compiling anything."""
    exps = []
    for config, out_dir, overrides in runs:
        cfg, rd = _run_dir_of(config, list(overrides), out_dir, resume=False)
        exps.append(_build(cfg, rd.path, cache=False))
    return batch.group_mismatch(exps)

