"""Evaluate a finished run anywhere: the noise-free final policy of every session (and the
initial policy, for comparison) in the contexts of the run's config or of overrides.

    python3 -m pi2jax.evaluate RUN_DIR [dotted.key=value ...]
    python3 -m pi2jax.evaluate runs/grasp_x env.offsets=[-0.05,-0.03,0.03,0.05]

The run's ``config.yaml`` is loaded, the overrides applied and the experiment built through
the normal config path (:func:`pi2jax.config.apply_overrides` / ``from_mapping`` / ``build``),
so any env field works (``env.axis=y``, ``env.offsets=[...]``, ``env.bottle_mass=1.0``, ...)
with the same strict checks as training. Overrides that change the shape of the policy
(``P``, ``D`` or ``B``, or another task) are refused, naming the fields.

Every policy is rolled out once per context with :func:`per_context_evaluation`, the same
cost as the trainer's learning curves (:func:`pi2jax.trainer.evaluate_policy`, which is its
mean over ``C``), but keeping the ``C`` axis. The S learned policies and the initial policy
go through one jitted program that runs all S x C trials in one ``vmap``
(:func:`pi2jax.batch.flat_rollouts`), the shape of the trainer's evaluation, so the report
reproduces the run's learning curve. :func:`per_policy` scores each policy on its own instead
(``lax.map(vmap_8(vmap_C(task.rollout)))``, chunks of a fixed size): its numbers are those of
the policy alone, whatever the size of the batch. (A vectorised batch, too, gives the same
policy the same score wherever it stands in it, but its sums may round the last bit otherwise
in a batch of another size.)

Output: a table per context (cost, success and every ``Rollout.metrics`` entry: mean ± std
and [min, max] over sessions, and how many sessions reach ``success >= 0.9``) printed, and
written as JSON and CSV to ``RUN_DIR/eval/<name>.{json,csv}``, ``<name>`` derived from the
overrides (:func:`eval_name`). Nothing else in the run directory is written. The table, the
files and their names are :mod:`pi2jax.eval_report` (re-exported here).

Axis letters: ``S`` sessions, ``C`` contexts, ``P`` primitives, ``D`` DMP dims, ``B`` kernels.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax import config as config_lib
from pi2jax import batch, compile_cache, stats, tasks
from pi2jax.config import ConfigError, Experiment
from pi2jax.errors import EvaluateError
from pi2jax.eval_report import EVAL_DIR, eval_name, format_report, report_paths, write_report
from pi2jax.signals import Signals, Unhandled, command, printable
from pi2jax.learner import LearnerConfig, Policy
from pi2jax import safe_io
from pi2jax.run_dir import CONFIG_FILE, FINAL_POLICY_FILE, RunDir, RunDirError  # the run directory's own names
from pi2jax.run_cli import finite_number, parse_run_args, run_parser

__all__ = [
    "ContextEvaluation",
    "LoadedRun",
    "per_context_evaluation",
    "batched_per_context",
    "per_policy",
    "initial_policies",
    "evaluate_policies",
    "context_label",
    "load_run",
    "eval_name",
    "evaluate_run",
    "format_report",
    "main",
    "EvaluateError",
    "EVAL_DIR",  # re-exported from pi2jax.eval_report, like eval_name and format_report
]

SUCCESS_THRESHOLD = 0.9


class ContextEvaluation(NamedTuple):
    """Noise-free evaluation of one policy, per context.

    Attributes:
        cost: [C] sum of immediate + terminal costs of the context plus the control cost of
            the policy summed over P (the same in every context).
        metrics: every ``Rollout.metrics`` entry, [C] each, and ``control_cost`` [C].
    """

    cost: jax.Array
    metrics: dict


def per_context_evaluation(task: tasks.Task, cfg: LearnerConfig, policy: Policy) -> ContextEvaluation:
    """Roll out one noise-free policy in every context of ``task``, keeping the C axis.

    Its mean over C is :func:`pi2jax.trainer.evaluate_policy` (the learning-curve cost).

    Args:
        task: the task (``rollout(policy, context)``, ``contexts`` [C, ...]).
        cfg: learner settings (control cost r and T).
        policy: theta [P, D, B], goal [P, D].
    """
    return _context_evaluation(*batch.context_rollouts(task, cfg, policy))


def _context_evaluation(per_context: jax.Array, control: jax.Array, metrics: dict) -> ContextEvaluation:
    """From the per-context costs [C], the control cost [] and the metrics {name: [C]}."""
    metrics = {**metrics, "control_cost": jnp.broadcast_to(control, per_context.shape)}
    return ContextEvaluation(cost=per_context + control, metrics=metrics)


def batched_per_context(task: tasks.Task, cfg: LearnerConfig) -> Callable[[Policy], ContextEvaluation]:
    """Jitted ``policies [S, ...] -> ContextEvaluation`` with ``cost [S, C]``, metrics [S, C].

    For a task run in C MuJoCo in stages (``batch.backend_task(task, "native")`` of a task
    with :class:`pi2jax.types.HasNativeStages`), two jitted programs with the host's batch
    between them, as the trainer's (cacheable: no host callback inside)."""
    one = lambda p, rs: _context_evaluation(*batch.context_costs(cfg, p, rs))  # noqa: E731  rollouts [C]
    contexts = jnp.asarray(task.contexts)
    stages = batch.native_stages(task)
    if stages is None:  # every S x C trial in one vmap, as the trainer's programs run them
        return jax.jit(lambda pols: jax.vmap(one)(pols, batch.flat_rollouts(task, pols, contexts)))
    prep, fin = batch.staged_trials(task, stages)
    prepare = jax.jit(lambda pols: prep(pols, contexts))
    finish = jax.jit(lambda pols, a, b: jax.vmap(one)(pols, fin(pols, contexts, a, b)))

    def run(policies: Policy) -> ContextEvaluation:
        a = prepare(policies)
        return finish(policies, a, stages.host(jax.device_get(a)))

    return run


def per_policy(task: tasks.Task, cfg: LearnerConfig) -> Callable[[Policy], ContextEvaluation]:
    """Jitted ``policies [S, ...] -> ContextEvaluation`` (``cost [S, C]``, metrics [S, C])
    in which every policy's numbers depend on that policy alone.

    Here the S policies go through one compiled program, a ``vmap`` over a fixed number of
    policies (:data:`POLICY_CHUNK`) x the C contexts, applied to the chunks of the batch one
    after another with :func:`jax.lax.map` (the last chunk padded), so the same policy gets
    the same score wherever it stands in the batch and however many there are. A task run in
    C MuJoCo in stages simulates all S x C trials of the batch in one host call (float64,
    each trial on its own ``MjData``, so independent of its neighbours).

    :func:`batched_per_context` (the trainer's learning curves, ``--evaluate``) vectorises
    over the S policies: it too gives the same policy the same score wherever it stands in
    the batch (the DMP's forcing term rounds every session's trajectory alike,
    :mod:`pi2jax.dmp`), but it is another program, whose sums (the acceleration and control
    costs) may differ from these in the last float32 bit.
    """
    return _over_policies(task, cfg, lambda f: _in_chunks(f, POLICY_CHUNK))


POLICY_CHUNK = 8
"""Policies per step of :func:`per_policy`: a fixed size, so that every policy goes through the
same program (a ``vmap`` of this many) however many are evaluated; the steps run one after
another (:func:`jax.lax.map`). On a GPU, where a step of a few trials is latency-bound, this
takes the evaluation of 200 policies from 200 steps to 25."""


def _in_chunks(f: Callable, n: int) -> Callable:
    """``f`` of one policy's arguments mapped over their leading axis ``S``: ``vmap`` over
    chunks of ``n`` (the last one padded with copies of the first policy, whose results are
    dropped), the chunks one after another with :func:`jax.lax.map`."""

    def over(*xs):
        s = jax.tree.leaves(xs)[0].shape[0]
        k = -(-s // n)

        def chunks(a):
            if k * n > s:
                a = jnp.concatenate([a, jnp.broadcast_to(a[:1], (k * n - s,) + a.shape[1:])])
            return a.reshape((k, n) + a.shape[1:])

        out = jax.lax.map(lambda args: jax.vmap(f)(*args), jax.tree.map(chunks, xs))
        return jax.tree.map(lambda a: a.reshape((k * n,) + a.shape[2:])[:s], out)

    return over


def _over_policies(task: tasks.Task, cfg: LearnerConfig, over: Callable) -> Callable[[Policy], ContextEvaluation]:
    """:func:`per_context_evaluation` of S policies, ``over`` the policies' axis
    (``over(f)``: ``f`` of one policy's arguments mapped over S, as :func:`jax.vmap` does);
    for a staged C MuJoCo task the stages of :func:`pi2jax.batch.staged_contexts` with the
    host's batch between its two programs."""
    stages = batch.native_stages(task)
    if stages is None:
        return jax.jit(over(lambda p: per_context_evaluation(task, cfg, p)))
    contexts = jnp.asarray(task.contexts)
    prep_c, fin_c = batch.staged_contexts(task, stages)

    def finish(p, a, b):
        return _context_evaluation(*batch.context_costs(cfg, p, fin_c(p, contexts, a, b)))

    prepare = jax.jit(over(lambda p: prep_c(p, contexts)))
    finish_all = jax.jit(over(finish))

    def run(policies: Policy) -> ContextEvaluation:
        a = prepare(policies)
        return finish_all(policies, a, stages.host(jax.device_get(a)))

    return run


# ---------------------------------------------------------------------------- run directory


class LoadedRun(NamedTuple):
    """A finished run, rebuilt with overrides.

    Attributes:
        run_dir: absolute path.
        experiment: the experiment of the run's config with the overrides applied.
        learned: the final policies of the S sessions (theta [S, P, D, B], goal [S, P, D]).
        updates: [S] update count of each final policy.
        overrides: the overrides as given.
        notes: what the user should know (a stored value not obeyed), one line each.
    """

    run_dir: str
    experiment: Experiment
    learned: Policy
    updates: np.ndarray
    overrides: tuple[str, ...]
    notes: tuple[str, ...] = ()


def _changed_keys(base: dict, overrides: Sequence[str]) -> list[str]:
    """``key=value`` of the fields the overrides change in the run's config
    (:func:`pi2jax.resume.diff`, the one comparison of two configs)."""
    from pi2jax import resume as resume_lib

    changed = resume_lib.diff(base, config_lib.apply_overrides(base, overrides))
    return [f"{key}={new!r}" for key, (_old, new) in changed.items()]


def load_run(run_dir: str | os.PathLike, overrides: Sequence[str] = ()) -> LoadedRun:
    """Read a run's ``config.yaml`` and ``final_policy.npz`` (read-only) and rebuild its
    experiment with ``overrides``.

    The run directory may come from anyone: what names places on this machine
    (``run.cache_dir``) is taken from ``overrides`` or the defaults, never from the run's
    config (:func:`pi2jax.config.for_this_machine`), and ``config.yaml`` must be the config
    the run was trained with (that of its latest checkpoint): one edited by hand (another
    task, other contexts) is refused; change the evaluation with overrides instead.

    Raises:
        EvaluateError: no such run, it has no final policy (not finished), its files are
            links or damaged, or its config.yaml is not the one it was trained with.
        ConfigError: a bad override (named by the config layer), another task, or a change of
            the policy shape (P, D, B), naming the overrides responsible.
    """
    run_dir = os.path.abspath(os.fspath(run_dir))
    rd = RunDir(run_dir)
    if not os.path.isdir(run_dir):
        raise EvaluateError(f"cannot evaluate {run_dir}: no such directory")
    try:
        has_config, has_policy = (safe_io.check_entry(p, "file") for p in (rd.config_path, rd.final_policy_path))
    except safe_io.UnsafePath as e:
        raise EvaluateError(f"cannot evaluate {run_dir}: {e.strerror}") from None
    if not has_config:
        raise EvaluateError(f"cannot evaluate {run_dir}: not a run directory (no {CONFIG_FILE})")
    if not has_policy:
        raise EvaluateError(
            f"cannot evaluate {run_dir}: no {FINAL_POLICY_FILE} (the run has not finished; "
            f"finish it with --resume {run_dir})"
        )
    overrides = tuple(overrides)
    try:
        saved, notes = rd.config_for_this_machine(overrides)
    except RunDirError as e:
        raise EvaluateError(f"cannot evaluate {run_dir}: {e}") from None
    _check_trained_config(rd, saved)
    data = config_lib.apply_overrides(saved, overrides)
    cfg = config_lib.from_mapping(data)
    compile_cache.enable(cfg.run.cache_dir)
    exp = config_lib.build(cfg)
    if exp.config.env["name"] != saved["env"]["name"]:
        raise ConfigError(
            f"env.name: the run trained task {saved['env']['name']!r}; evaluating it as "
            f"{exp.config.env['name']!r} is not supported"
        )
    want = tuple(np.shape(exp.policy.theta))
    theta, goal, updates = _read_final_policy(rd, exp.config.run.n_sessions * int(np.prod(want)))
    if theta.shape[1:] != want or goal.shape[1:] != want[:2]:
        changed = _changed_keys(saved, overrides)
        who = ", ".join(changed) if changed else "the current task code"
        raise ConfigError(
            f"{who}: changes the policy shape; {FINAL_POLICY_FILE} has theta [S, P, D, B] = "
            f"{theta.shape}, the task now needs (P, D, B) = {want} (DMP dims and kernels "
            f"cannot change for an evaluation)"
        )
    dtype = jnp.asarray(exp.policy.theta).dtype
    learned = Policy(theta=jnp.asarray(theta, dtype), goal=jnp.asarray(goal, dtype))
    notes = list(notes) + _outside_trained_contexts(saved, exp, overrides)
    return LoadedRun(run_dir=run_dir, experiment=exp, learned=learned, updates=updates, overrides=overrides,
                     notes=tuple(notes))


CONTEXT_TOL = 1e-6  # relative to the trained range per dimension (1 where it is a point)


def _outside_trained_contexts(saved: dict, exp: Experiment, overrides: Sequence[str]) -> list[str]:
    """One line where an evaluation context lies outside the trained contexts' range: per
    dimension of ``task.contexts`` (flattened), the trained [min, max] against the
    evaluated ones, with :data:`CONTEXT_TOL` of slack. Checked only where an ``env.``
    override may have moved them (the trained task is built again for it)."""
    env = [key for key, _ in config_lib.parse_overrides(overrides) if key.startswith("env.")]
    if not env:
        return []
    try:
        trained = config_lib.build(config_lib.from_mapping(saved)).task
    except ConfigError:
        return []
    old = np.asarray(trained.contexts, dtype=float).reshape(len(trained.contexts), -1)
    new = np.asarray(exp.task.contexts, dtype=float).reshape(len(exp.task.contexts), -1)
    if old.shape[1] != new.shape[1] or not (np.all(np.isfinite(old)) and np.all(np.isfinite(new))):
        return []
    lo, hi = old.min(axis=0), old.max(axis=0)
    slack = CONTEXT_TOL * np.where(hi > lo, hi - lo, 1.0)
    out = [d for d in range(old.shape[1]) if new[:, d].min() < lo[d] - slack[d] or new[:, d].max() > hi[d] + slack[d]]
    if not out:
        return []
    ranges = "; ".join(f"dimension {d}: [{new[:, d].min():.4g}, {new[:, d].max():.4g}] against the trained "
                       f"[{lo[d]:.4g}, {hi[d]:.4g}]" for d in out[:3]) + (" ..." if len(out) > 3 else "")
    given = printable(" ".join(o for o in overrides if o.partition("=")[0] in env), 200)
    return [f"the evaluation contexts lie outside the range the run was trained on ({ranges}; {given}): "
            "the learned policy is extrapolated there"]


def refuse_a_config_file(run_dir: str | os.PathLike, verb: str, error: type[Exception]) -> None:
    """Raise ``error`` where ``run_dir`` is a file (a config given instead of its run): the
    message says so and which commands train it, then evaluate the run."""
    given = os.fspath(run_dir)
    if os.path.isfile(given):
        raise error(f"cannot {verb} {printable(given)}: it is a config file, not a run directory; train it first "
                    f"(train.py {printable(given)}), then {verb} the run it writes (train.py --{verb} RUN_DIR)")


def _check_trained_config(rd: RunDir, saved: dict) -> None:
    """Refuse a ``config.yaml`` that differs from the config of the run's latest checkpoint
    (what trained the final policy) in a field that acts on the learning or the task
    (anything but :data:`pi2jax.resume.FREE`): evaluating the policy as another task or
    in edited contexts would report numbers of an experiment that never ran.

    A run without checkpoints (made by hand, or copied without them) is evaluated as its
    config.yaml says."""
    from pi2jax import resume as resume_lib
    from pi2jax.checkpoint import CheckpointError, Checkpoints

    if not safe_io.check_entry(rd.checkpoint_dir, "dir"):
        return
    try:
        with Checkpoints(rd.checkpoint_dir, create=False) as ckpts:
            step = ckpts.latest()
            if step is None:
                return
            trained = config_lib.as_recorded(ckpts.saved_config(step))
    except CheckpointError as e:
        raise EvaluateError(f"cannot evaluate {rd.path}: {e}") from None
    try:  # with the defaults of fields added since (config.yaml is read with them too)
        trained = config_lib.to_dict(config_lib.from_mapping(trained))
    except ConfigError:
        pass  # compared as saved: its fields that config.yaml lacks show as differences
    edited = {k: v for k, v in resume_lib.diff(trained, saved).items()
              if k not in resume_lib.FREE and k not in ("run.backend",)}
    if edited:
        raise EvaluateError(
            f"cannot evaluate {rd.path}: its {CONFIG_FILE} is not the config its checkpoint {step} was trained "
            f"with ({resume_lib.listed(dict(list(edited.items())[:3]))}{' ...' if len(edited) > 3 else ''}); "
            f"restore it, and evaluate other settings with overrides (key=value)"
        )


def _read_final_policy(rd: RunDir, n_theta: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta, goal and update of ``final_policy.npz`` (:meth:`RunDir.read_final_policy`;
    ``n_theta``: the values a run of this config holds in theta).

    Raises:
        EvaluateError: the file is a link, too large, or not a final policy (one line).
    """
    try:
        got = rd.read_final_policy(max(4 * n_theta, 1 << 16))
    except (OSError, RunDirError) as e:
        raise EvaluateError(f"cannot evaluate {rd.path}: {getattr(e, 'strerror', None) or e}") from None
    theta, goal = got["theta"], got["goal"]
    updates = got["update"] if "update" in got else np.full(theta.shape[0], -1)
    return theta, goal, updates


# ---------------------------------------------------------------------------- statistics


def _stats(values: np.ndarray) -> dict:
    v = np.asarray(values, dtype=float)
    return {
        "mean": float(np.mean(v)),
        "std": float(stats.sample_std(v)),
        "min": float(np.min(v)),
        "max": float(np.max(v)),
        "values": v.tolist(),
    }


def _summary(cost: np.ndarray, metrics: dict, threshold: float, success_all: np.ndarray | None) -> dict:
    """Statistics over sessions of one policy kind in one context (or over all contexts).

    Args:
        cost: [S]; metrics: {name: [S]}; success_all: [S] success per session used for the
            count (None when the task has no ``success`` metric).
    """
    out = {"cost": _stats(cost), "metrics": {k: _stats(v) for k, v in metrics.items()}}
    if success_all is not None:
        out["n_success"] = int(np.sum(success_all >= threshold))
        out["n_sessions"] = int(np.size(success_all))
    return out


def context_label(ctx: np.ndarray) -> str:
    """One context for a report or a frame: its values, signed, three decimals, e.g.
    ``[+0.050, -0.020]``."""
    flat = np.ravel(ctx)
    return "[" + ", ".join(f"{x:+.3f}" for x in flat) + "]"


def initial_policies(run: LoadedRun) -> Policy:
    """The run's initial policy repeated once per session (theta [S, P, D, B], goal [S, P, D])."""
    s = int(run.learned.theta.shape[0])
    return jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a), (s, *np.shape(a))), run.experiment.policy)


def evaluate_policies(run: LoadedRun, policies: dict[str, Policy], *, as_trained: bool = False
                      ) -> dict[str, ContextEvaluation]:
    """Batches of policies of a :class:`LoadedRun` (e.g. the learned ones, the initial one,
    ablations mixing both) through one compiled program on the run's backend, in the run's
    contexts; each result on the host, ``cost [S, C]``.

    Args:
        as_trained: False (the default): :func:`per_policy`, each policy's score its own;
            True: :func:`batched_per_context`, the trainer's vectorised shape, which reproduces
            the run's learning curve bit for bit (its sums rounded as the trainer's batch
            rounds them).
    """
    exp = run.experiment
    if as_trained:
        fn = batched_per_context(batch.backend_task(exp.task, exp.config.run.backend), exp.learner)
        return {name: jax.device_get(fn(p)) for name, p in policies.items()}
    # per policy, all the batches in one call: the chunks of the concatenation, one after another
    fn = per_policy(batch.backend_task(exp.task, exp.config.run.backend), exp.learner)
    sizes = [int(jax.tree.leaves(p)[0].shape[0]) for p in policies.values()]
    ev = jax.device_get(fn(jax.tree.map(lambda *xs: jnp.concatenate(xs), *policies.values())))
    ends = np.cumsum(sizes)
    return {name: jax.tree.map(lambda a, e=e, n=n: a[e - n:e], ev)
            for name, e, n in zip(policies, ends, sizes)}


def evaluate_loaded(run: LoadedRun, threshold: float = SUCCESS_THRESHOLD) -> dict:
    """Evaluate a :class:`LoadedRun`; returns the report (see :func:`evaluate_run`)."""
    exp = run.experiment
    task = exp.task
    # The learned policies are one batch of S in the trainer's shape (batched_per_context), so
    # that the report reproduces the run's learning curve; the initial policy goes through the
    # same program, repeated S times, and its first row is reported. A score that depends on
    # the policy alone, wherever it stands in the batch: per_policy (scripts/paper analyses
    # with it).
    ev = evaluate_policies(run, {"learned": run.learned, "initial": initial_policies(run)}, as_trained=True)
    learned, init = ev["learned"], ev["initial"]  # cost [S, C]
    cost = np.concatenate([np.asarray(init.cost, float)[:1], np.asarray(learned.cost, float)])  # [1 + S, C]
    metrics = {k: np.concatenate([np.asarray(init.metrics[k], float)[:1], np.asarray(v, float)])
               for k, v in learned.metrics.items()}
    success = tasks.capabilities(task).success_name(metrics)  # declared, else a metric named success
    names = [success] * (success is not None) + [k for k in metrics if k != success]
    metrics = {k: metrics[k] for k in names}
    contexts = np.asarray(task.contexts)

    def kind(rows: slice, c: int | None) -> dict:
        pick = (lambda a: a[rows].mean(axis=1)) if c is None else (lambda a: a[rows, c])
        succ = None
        if success is not None:
            s = metrics[success][rows]
            succ = s.min(axis=1) if c is None else s[:, c]  # all contexts: the worst one counts
        return _summary(pick(cost), {k: pick(v) for k, v in metrics.items()}, threshold, succ)

    init_rows, learned_rows = slice(0, 1), slice(1, None)
    report = {
        "run_dir": run.run_dir,
        "overrides": list(run.overrides),
        "name": exp.config.name,
        "task": task.name,
        "backend": batch.resolve_backend(task, exp.config.run.backend),
        "env": exp.config.env,
        "n_sessions": int(cost.shape[0] - 1),
        "final_updates": np.asarray(run.updates).tolist(),
        "success_threshold": threshold,
        "success_metric": success,
        "quantities": ["cost", *names],
        "contexts": [
            {
                "index": c,
                "context": contexts[c].tolist(),
                "label": context_label(contexts[c]),
                "initial": kind(init_rows, c),
                "learned": kind(learned_rows, c),
            }
            for c in range(cost.shape[1])
        ],
        "all_contexts": {"initial": kind(init_rows, None), "learned": kind(learned_rows, None)},
        "notes": list(run.notes),
    }
    return report


def evaluate_run(
    run_dir: str | os.PathLike,
    overrides: Sequence[str] = (),
    *,
    threshold: float = SUCCESS_THRESHOLD,
    write: bool = True,
    signals: Signals | None = None,
) -> dict:
    """Evaluate the initial and the S final policies of a run in every context.

    The run is read under its shared lock (:meth:`RunDir.lock_shared`: refused while a run
    writes it), and with ``write`` its ``eval/`` is checked before anything is compiled: a
    link, an entry of another kind or a directory that cannot be written is refused, naming
    it.

    Args:
        run_dir: a finished run (``config.yaml``, ``final_policy.npz``).
        overrides: ``dotted.key=value`` strings applied to the run's config.
        threshold: success level counted per context (``success >= threshold``).
        write: write ``RUN_DIR/eval/<name>.json`` and ``.csv`` (both or neither).
        signals: the command line's regime (:mod:`pi2jax.signals`): it is told at each step
            what a stop would leave, and a signal that came raises
            :class:`~pi2jax.signals.Interrupted` at the next safe point (None: not handled).

    Returns:
        The report: ``contexts`` (per context: ``context``, ``label``, ``initial`` /
        ``learned`` with ``cost`` and ``metrics[name]`` statistics ``mean, std, min, max,
        values [S]``, and ``n_success``), ``all_contexts`` (the same for the mean over C;
        ``n_success`` counts sessions above the threshold at every context), ``quantities``,
        ``env`` (resolved), ``overrides``, ``final_updates`` [S]; plus ``json`` / ``csv``
        paths when written.

    Raises:
        EvaluateError: not a finished run, in use by a run, or a file of ``eval/`` that is
            unsafe or cannot be written (one line naming it); ConfigError: a bad override.
    """
    if not (isinstance(threshold, (int, float)) and math.isfinite(threshold)):
        raise EvaluateError(f"--threshold must be a finite number, got {threshold!r}")
    sig = signals if signals is not None else Unhandled()
    path = os.path.abspath(os.fspath(run_dir))
    shown = printable(path)
    sig.note(f"while evaluating {shown} (nothing written); run the same command again")
    refuse_a_config_file(run_dir, "evaluate", EvaluateError)
    json_path, csv_path = report_paths(path, overrides)
    try:
        with RunDir(run_dir) as rd:
            rd.lock_shared()  # no run writes it while it is read (nor starts to)
            with sig.at_once():  # reads only: a signal, even in a blocked open, ends it at once
                run = load_run(run_dir, overrides)
            if write:  # before anything is compiled
                safe_io.check_outputs(os.path.dirname(json_path), [os.path.basename(json_path),
                                                                    os.path.basename(csv_path)])
            report = evaluate_loaded(run, threshold)
            sig.check()
            if write:
                sig.note(f"while writing {printable(json_path)} and {printable(csv_path)} (each is its previous "
                         "version or the new one, whole); run the same command again")
                report["json"], report["csv"] = write_report(report)
                sig.note(f"after the evaluation of {shown} was written ({printable(json_path)}, "
                         f"{printable(csv_path)}); nothing is left to do")
            sig.check()
    except (RunDirError, safe_io.UnsafePath) as e:
        raise EvaluateError(f"cannot evaluate {path}: {getattr(e, 'strerror', None) or e}") from None
    except OSError as e:
        raise EvaluateError(f"cannot evaluate {path}: {safe_io.failure(e)}") from None
    return report



HELP = """\
Evaluate a finished run: the noise-free final policy of every session and the initial
policy, in every context of the run's config or of dotted overrides, e.g.
  python3 -m pi2jax.evaluate runs/grasp_x
  python3 -m pi2jax.evaluate runs/grasp_x env.offsets=[-0.05,-0.03,0.03,0.05]
  python3 -m pi2jax.evaluate runs/grasp_x env.axis=y
Prints a table per context (cost, success and every metric of the task: mean ± std and
[min, max] over sessions; sessions with success >= 0.9) and writes it as JSON and CSV into
RUN_DIR/eval/<name derived from the overrides>. The run's own files are never modified.
Overrides that change the policy shape (DMP dims or kernels, P, the task) are refused, and
so is a run that is being trained (it is read under its shared lock).
Exit status: 0 done; 2 bad overrides, not a finished run directory, a run being trained,
or a file of eval/ that is a link, of another kind or cannot be written (one line naming
it; nothing written); 130 / 143 stopped by Ctrl-C / SIGTERM (one line: what was written).
"""


def main(argv: Sequence[str] | None = None, prog: str = "pi2jax.evaluate", *, signals: Signals | None = None,
         until_exit: bool = False) -> int:
    """CLI: ``RUN_DIR [key=value ...] [--threshold X] [--no-write]``; returns the exit status.

    SIGINT / SIGTERM end it with 128 + signum and one line that says what was written, under
    ``signals`` (``train.py --evaluate``: the command line's regime) or a regime of its own
    (``until_exit``: the caller exits right after, as ``python -m pi2jax.evaluate``).
    """
    if signals is None:
        return command(prog, lambda sig: main(argv, prog, signals=sig), until_exit=until_exit)
    p = run_parser(prog, HELP)
    p.add_argument("--threshold", type=finite_number(), default=SUCCESS_THRESHOLD, help="success level counted (default 0.9)")
    p.add_argument("--no-write", action="store_true", help="print only; write nothing into RUN_DIR/eval/")
    a = parse_run_args(p, argv)
    try:
        report = evaluate_run(a.run_dir, a.overrides, threshold=a.threshold, write=not a.no_write, signals=signals)
    except (ConfigError, EvaluateError) as e:
        print(f"{prog}: error: {printable(str(e))}", file=sys.stderr)
        return 2
    for note in report.get("notes", ()):
        print(f"{prog}: warning: {note}", file=sys.stderr)
    print(format_report(report))
    if "json" in report:
        print(f"\nwritten: {printable(report['json'])}\n         {printable(report['csv'])}")
    return 0


if __name__ == "__main__":
    from pi2jax import xla_flags

    xla_flags.apply()  # the flags the command line uses; JAX has not started a backend yet
    sys.exit(main(until_exit=True))
