"""The pure, jitted, sharded functions of an experiment: S learning sessions updated together.

One update of one session (:func:`session_update`) is ``ask`` -> a rollout of every
exploratory motion in every context ``vmap_K(vmap_C(task.rollout))`` -> ``expected_costs``
over C -> ``tell``; :func:`evaluate_policy` is the noise-free evaluation of a policy (the
paper's learning curves). :func:`batched` computes the same for S sessions at once and jits
it: the learner's ``ask`` and ``tell`` vmapped over the session axis S, which leads every
array of the batched state, and the S x K x C rollouts between them in one ``vmap`` over a
flat trial axis (:func:`flat_rollouts`: a physics rollout's jaxpr is then batched once, not
once per nested ``vmap``, which halves the time to trace a program); sessions are
independent, so the S axis is sharded over devices without communication
(:func:`session_sharding`). Nothing here touches the disk: the run directory is
:mod:`pi2jax.run_dir`, the run itself :mod:`pi2jax.trainer`.

Axis letters: ``S`` sessions, ``K`` trials, ``C`` contexts, ``P`` primitives, ``T`` time
steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax import config as config_lib
from pi2jax import engines, learners, tasks
from pi2jax.config import ConfigError, Experiment
from pi2jax.learner_types import Costs, LearnerConfig
from pi2jax.learners.base import Learner, expected_costs, policy_control_cost
from pi2jax.types import Policy

LearnerState = Any  # a learner's state: any pytree with policy, noise and update (learners.HasPolicy)

__all__ = [
    "Evaluation",
    "StepInfo",
    "Functions",
    "context_rollouts",
    "flat_rollouts",
    "flat_map",
    "program_bodies",
    "staged_contexts",
    "staged_trials",
    "evaluate_policy",
    "session_update",
    "session_update_evaluating",
    "init_sessions",
    "session_sharding",
    "batched",
    "functions",
    "GroupFunctions",
    "group_mismatch",
    "group_functions",
    "learner_of",
    "resolve_backend",
    "backend_task",
    "native_view",
    "native_stages",
    "context_costs",
    "memory_estimate",
    "memory_available",
    "check_memory",
]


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


def context_rollouts(task: tasks.Task, cfg: LearnerConfig, policy: Policy, contexts=None) -> tuple[jax.Array, jax.Array, dict]:
    """Noise-free rollout of one policy in every context, keeping the C axis.

    Args:
        task: the task (``rollout(policy, context)``, ``contexts`` [C, ...]).
        cfg: learner settings (control cost r and T).
        policy: theta [P, D, B], goal [P, D].
        contexts: [C, ...] the contexts to use (default ``task.contexts``); passing them
            as an argument keeps them out of the compiled program, so experiments that
            differ only in their contexts share it.

    Returns:
        (cost [C] of each context without the control cost, control cost [] summed over P,
        metrics {name: [C]}).
    """
    contexts = task.contexts if contexts is None else contexts
    r = jax.vmap(tasks.checked_rollout(task), in_axes=(None, 0))(policy, contexts)  # immediate [C, P, T]
    return context_costs(cfg, policy, r)


def evaluate_policy(task: tasks.Task, cfg: LearnerConfig, policy: Policy, contexts=None) -> Evaluation:
    """Noise-free rollout of one policy in every context, averaged over the contexts (the
    paper's learning curves). Args as :func:`context_rollouts`."""
    return _evaluation(*context_rollouts(task, cfg, policy, contexts))


def _evaluation(per_context: jax.Array, control: jax.Array, metrics: dict) -> Evaluation:
    """Evaluation from the per-context costs [C], the control cost [] and metrics {name: [C]}."""
    components = {k: jnp.mean(v) for k, v in metrics.items()}
    components["control_cost"] = control
    return Evaluation(cost=jnp.mean(per_context) + control, components=components)


def _explore_cost(costs: Costs) -> jax.Array:
    """[] mean total cost of K trials, trials that are not finite left out."""
    total = jnp.sum(costs.immediate, axis=(1, 2)) + jnp.sum(costs.terminal, axis=1)  # [K]
    return jnp.nanmean(jnp.where(jnp.isfinite(total), total, jnp.nan))


def _learner(cfg: LearnerConfig, learner: Learner | None, params: Any) -> tuple[Learner, Any]:
    """The learner (default: the one ``cfg`` names) and its params (default: its own)."""
    lrn = learners.from_config(cfg) if learner is None else learner
    return lrn, (lrn.default_params if params is None else params)


def session_update(task: tasks.Task, cfg: LearnerConfig, state: LearnerState, contexts=None, *,
                   learner: Learner | None = None, params: Any = None) -> tuple[LearnerState, jax.Array]:
    """One update of one session: ask, K x C rollouts, expected costs over C, tell.

    ``contexts`` [C, ...]: as in :func:`context_rollouts` (default ``task.contexts``).
    ``learner``: any :class:`~pi2jax.learners.Learner` (default: the one ``cfg`` names,
    :func:`pi2jax.learners.from_config`); ``params``: its params (default: its own).

    Returns:
        (next state, [] mean total cost of the exploratory motions).
    """
    lrn, params = _learner(cfg, learner, params)
    samples, state = lrn.ask(state, params)
    contexts = task.contexts if contexts is None else contexts
    per_trial = jax.vmap(tasks.checked_rollout(task), in_axes=(None, 0))  # over contexts C
    r = jax.vmap(per_trial, in_axes=(0, None))(samples.policy, contexts)  # immediate [K, C, P, T]
    return _tell_rollouts(lrn, params, state, samples, r)


def _tell_rollouts(lrn: Learner, params, state: LearnerState, samples, r) -> tuple[LearnerState, jax.Array]:
    """``tell`` from the rollouts [K, C] of the K samples: expected costs over C, then tell."""
    costs = expected_costs(Costs(immediate=r.immediate, terminal=r.terminal), axis=1)
    return lrn.tell(state, samples, costs, params)[0], _explore_cost(costs)


def session_update_evaluating(task: tasks.Task, cfg: LearnerConfig, state: LearnerState,
                              contexts=None, *, learner: Learner | None = None,
                              params: Any = None) -> tuple[LearnerState, jax.Array, Evaluation]:
    """One update of one session with the noise-free evaluation of its *current* policy in
    the same batch: the K exploratory motions and the policy itself are simulated together,
    ``vmap_{K+1}(vmap_C(task.rollout))`` (one sequential physics scan instead of two).

    The evaluation is that of ``state.policy``, the policy *before* this update: the trainer
    (``run.evaluation=fused``) records it as the learning-curve point of the previous update,
    so each update still costs one batch of ``(K + 1) x C`` trials.

    ``learner``, ``params``: as in :func:`session_update`.

    Returns:
        (next state, [] mean total cost of the exploratory motions (as :func:`session_update`),
        Evaluation of ``state.policy`` (as :func:`evaluate_policy`)).
    """
    lrn, params = _learner(cfg, learner, params)
    samples, next_state = lrn.ask(state, params)
    contexts = task.contexts if contexts is None else contexts
    both = _with_current(samples, state)
    per_trial = jax.vmap(tasks.checked_rollout(task), in_axes=(None, 0))  # over contexts C
    r = jax.vmap(per_trial, in_axes=(0, None))(both, contexts)  # immediate [K + 1, C, P, T]
    return _tell_evaluating(cfg, lrn, params, state, next_state, samples, r)


def flat_rollouts(task: tasks.Task, policies: Policy, contexts, context_axes: int = 0) -> Any:
    """The rollouts of policies [*L] (any leading axes: sessions, trials) in every context
    [*M, C, ...], all L x C trials in one ``vmap`` over a flat trial axis: [*L, C] on every leaf.

    ``context_axes`` = len(M): the contexts' own leading axes, the first of L (a batch of
    experiments: contexts [E, C, ...] for policies [E, S, K]); 0: the same contexts for all.
    The same numbers as ``vmap``s nested over L and C (each trial is its own ``task.rollout``),
    but the rollout's jaxpr (MJX's step, its solver's loops) is batched once instead of once
    per level, which takes most of the time of tracing a physics task's program.
    """
    return flat_map(tasks.checked_rollout(task), policies, contexts, context_axes=context_axes)


def flat_map(f: Callable, policies: Policy, contexts, *per_trial, context_axes: int = 0) -> Any:
    """``f(policy, context, *args)`` of one trial for policies [*L] in every context [*M, C,
    ...] (as in :func:`flat_rollouts`), ``per_trial`` pytrees [*L, C, ...] given trial by
    trial, in one ``vmap`` over the flat L x C trials: every leaf of the result [*L, C, ...]."""
    lead = tuple(policies.theta.shape[:-3])  # theta [*L, P, D, B]
    c = int(jax.tree.leaves(contexts)[0].shape[context_axes])
    n = int(np.prod(lead, dtype=np.int64))
    pol = jax.tree.map(lambda x: jnp.repeat(jnp.reshape(x, (n,) + x.shape[len(lead):]), c, axis=0), policies)

    def spread(x):  # [*M, C, ...] -> [*L, C, ...] -> [L C, ...]
        m, rest = x.shape[:context_axes], x.shape[context_axes:]
        x = jnp.reshape(x, m + (1,) * (len(lead) - context_axes) + rest)
        return jnp.reshape(jnp.broadcast_to(x, lead + rest), (n * c,) + rest[1:])

    flat = lambda x: jnp.reshape(x, (n * c,) + x.shape[len(lead) + 1:])  # noqa: E731  [*L, C, ...] -> [L C, ...]
    r = jax.vmap(f)(pol, jax.tree.map(spread, contexts), *jax.tree.map(flat, per_trial))  # [L C, ...]
    return jax.tree.map(lambda x: jnp.reshape(x, lead + (c,) + x.shape[1:]), r)


def program_bodies(task: tasks.Task, cfg: LearnerConfig, lrn: Learner, experiments: bool = False) -> dict:
    """The functions behind :func:`batched`'s programs, not jitted: ``evaluate``, ``update``
    and ``update_evaluating`` of ``(states, contexts, params)``.

    The learner's ``ask`` and ``tell`` are vmapped over the sessions S (the params shared),
    and every trial of the batch runs in one ``vmap`` (:func:`flat_rollouts`): the numbers of
    :func:`session_update`, :func:`session_update_evaluating` and :func:`evaluate_policy`
    vmapped over S. ``experiments``: a leading experiment axis E too (states [E, S, ...],
    contexts [E, C, ...], params [E, ...]; :func:`group_functions`), its trials in the same
    flat ``vmap``.
    """
    e = int(experiments)

    def lift(f):  # f(params, *per-session args) over S (params shared), then over E
        g = lambda p, *xs: jax.vmap(lambda *a: f(p, *a))(*xs)  # noqa: E731
        return jax.vmap(g) if experiments else g

    def evaluate(states, c, p):
        r = flat_rollouts(task, states.policy, c, e)  # [E, S, C]
        return lift(lambda p, pol, rs: _evaluation(*context_costs(cfg, pol, rs)))(p, states.policy, r)

    def update(states, c, p):
        samples, nxt = lift(lambda p, s: lrn.ask(s, p))(p, states)
        r = flat_rollouts(task, samples.policy, c, e)  # [E, S, K, C]
        return lift(lambda p, n, smp, rs: _tell_rollouts(lrn, p, n, smp, rs))(p, nxt, samples, r)

    def update_evaluating(states, c, p):
        samples, nxt = lift(lambda p, s: lrn.ask(s, p))(p, states)
        both = lift(lambda p, smp, s: _with_current(smp, s))(p, samples, states)
        r = flat_rollouts(task, both, c, e)  # [E, S, K + 1, C]
        return lift(lambda p, s, n, smp, rs: _tell_evaluating(cfg, lrn, p, s, n, smp, rs))(p, states, nxt, samples, r)

    return {"evaluate": evaluate, "update": update, "update_evaluating": update_evaluating}


def _with_current(samples, state: LearnerState) -> Policy:
    """The K sampled policies and the session's current one: [K + 1]."""
    return jax.tree.map(lambda k, p: jnp.concatenate([k, p[None]]), samples.policy, state.policy)


def _tell_evaluating(cfg, lrn, params, state, next_state, samples, r) -> tuple[LearnerState, jax.Array, Evaluation]:
    """:func:`session_update_evaluating` after its rollouts r [K + 1, C]."""
    head = jax.tree.map(lambda a: a[:-1], r)
    next_state, explore = _tell_rollouts(lrn, params, next_state, samples, head)
    per_context = jnp.sum(r.immediate[-1], axis=(1, 2)) + jnp.sum(r.terminal[-1], axis=1)  # [C]
    control = jnp.sum(policy_control_cost(state.policy, cfg))
    evaluation = _evaluation(per_context, control, {k: v[-1] for k, v in r.metrics.items()})
    return next_state, explore, evaluation


def init_sessions(key: jax.Array, policy: Policy, noise, cfg: LearnerConfig, n_sessions: int, *,
                  learner: Learner | None = None, params: Any = None) -> LearnerState:
    """Initial states of S sessions from the same policy and noise.

    Args:
        key: root PRNG key; session s gets ``fold_in(key, s)``.
        policy: initial policy (theta [P, D, B], goal [P, D]).
        noise: initial noise magnitudes (fields [P, D]).
        cfg: learner settings.
        n_sessions: S.
        learner, params: as in :func:`session_update`.

    Returns:
        The learner's state with a leading S axis on every leaf.
    """
    lrn, params = _learner(cfg, learner, params)
    keys = jax.vmap(lambda s: jax.random.fold_in(key, s))(jnp.arange(n_sessions))
    return jax.vmap(lambda k: lrn.init(k, policy, noise, params))(keys)


class Functions(NamedTuple):
    """Jitted batched functions of one experiment.

    Attributes:
        init: ``seed -> states`` [S, ...] (S from the config).
        evaluate: ``states -> Evaluation`` [S].
        update: ``states -> (states, explore_cost [S])``, every leaf [S, ...].
        update_evaluating: ``states -> (next states, explore_cost [S], Evaluation [S] of the
            given states' policies)`` (:func:`session_update_evaluating`: one batch of
            (K + 1) x C trials per session; ``run.evaluation=fused``).

    jax.jit compiles on the first call, so only the functions a run calls are compiled.
    ``grouped`` makes the functions behind the programs with a leading experiment axis
    (:func:`program_bodies`), for :func:`group_functions`.
    ``programs`` holds the jitted functions of ``(states, contexts, params)`` behind
    ``evaluate``, ``update`` and ``update_evaluating`` (the contexts [C, ...] are
    ``contexts``, the learner's params ``params``: arguments, not constants, so experiments
    that differ only in them, e.g. in the PI²SEQ strategy, compile one program).
    """

    init: Callable[[int], LearnerState]
    evaluate: Callable[[LearnerState], Evaluation]
    update: Callable[[LearnerState], tuple[LearnerState, jax.Array]]
    update_evaluating: Callable[[LearnerState], tuple[LearnerState, jax.Array, Evaluation]]
    programs: dict | None = None  # the jitted (states, contexts, params) -> ... behind the three
    contexts: jax.Array | None = None
    params: Any = None
    grouped: Callable[[], dict] | None = None  # program_bodies(..., experiments=True): one batch of experiments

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


def batched(task: tasks.Task, cfg: LearnerConfig, policy: Policy, noise, n_sessions: int, sharding=None, *,
            learner: Learner | None = None, params: Any = None) -> Functions:
    """vmap over the session axis S and jit :func:`init_sessions`, evaluation and step.

    Args:
        task, cfg, policy, noise, n_sessions: the experiment.
        sharding: from :func:`session_sharding`; None keeps everything on one device.
        learner: any :class:`~pi2jax.learners.Learner` (default: the one ``cfg`` names).
        params: its params (default: its own), an argument of the programs.
    """
    lrn, params = _learner(cfg, learner, params)
    shard = {} if sharding is None else dict(out_shardings=sharding)
    # the contexts and the learner's params are arguments (replicated), not constants of the
    # program: experiments that differ only in them (grasp along x or y, the PI²SEQ
    # strategies) compile one program, which the persistent compilation cache then serves
    replicated = None if sharding is None else jax.sharding.NamedSharding(sharding.mesh, jax.sharding.PartitionSpec())
    shard_io = {} if sharding is None else dict(in_shardings=(sharding, replicated, replicated), out_shardings=sharding)
    contexts = jnp.asarray(task.contexts)
    init = jax.jit(lambda seed: init_sessions(jax.random.key(seed), policy, noise, cfg, n_sessions, learner=lrn,
                                              params=params), **shard)
    bodies = program_bodies(task, cfg, lrn)
    evaluate, update, update_evaluating = (jax.jit(bodies[k], **shard_io)
                                           for k in ("evaluate", "update", "update_evaluating"))
    return Functions(init=init, evaluate=lambda states: evaluate(states, contexts, params),
                     update=lambda states: update(states, contexts, params),
                     update_evaluating=lambda states: update_evaluating(states, contexts, params),
                     programs={"evaluate": evaluate, "update": update, "update_evaluating": update_evaluating},
                     contexts=contexts, params=params,
                     grouped=lambda: program_bodies(task, cfg, lrn, experiments=True))


def _staged_batched(task: tasks.Task, stages, cfg: LearnerConfig, policy: Policy, noise, n_sessions: int,
                    sharding=None, *, learner: Learner | None = None, params: Any = None) -> Functions:
    """:func:`batched` for a task whose C MuJoCo rollout comes in stages
    (``native_prepare`` -> ``native_host`` -> ``native_finish``, :class:`pi2jax.types.HasNativeStages`).

    Each of ``evaluate``, ``update`` and ``update_evaluating`` is two jitted programs with the
    host's C MuJoCo batch between them, rather than one program holding a host callback:
    JAX's persistent compilation cache never stores a program with a host callback, so this
    way a second run of the same config compiles nothing. The numbers are those of
    :func:`batched` over ``native_rollout`` (the same functions, the same order, every
    trial's stages in one ``vmap`` over the flat trial axis as there: :func:`flat_map`).
    """
    lrn, params = _learner(cfg, learner, params)
    shard = {} if sharding is None else dict(out_shardings=sharding)
    contexts = jnp.asarray(task.contexts)
    prep, fin = staged_trials(task, stages)  # every trial's stage in one flat vmap, as batched's programs
    over_s = lambda f: lambda p, *xs: jax.vmap(lambda *a: f(p, *a))(*xs)  # noqa: E731  params shared

    def ask(s, c, p):
        samples, nxt = over_s(lambda p, st: lrn.ask(st, p))(p, s)
        return samples, nxt, prep(samples.policy, c)

    def ask_evaluating(s, c, p):
        samples, nxt = over_s(lambda p, st: lrn.ask(st, p))(p, s)
        both = jax.vmap(_with_current)(samples, s)
        return samples, nxt, prep(both, c)

    jit = lambda f: jax.jit(f, **shard)  # noqa: E731
    ev_a = jit(lambda s, c, p: prep(s.policy, c))
    ev_b = jit(lambda s, a, b, c, p: jax.vmap(lambda pol, rs: _evaluation(*context_costs(cfg, pol, rs)))(
        s.policy, fin(s.policy, c, a, b)))
    up_a = jit(ask)
    up_b = jit(lambda nxt, smp, a, b, c, p: over_s(lambda p, n, sm, rs: _tell_rollouts(lrn, p, n, sm, rs))(
        p, nxt, smp, fin(smp.policy, c, a, b)))
    ue_a = jit(ask_evaluating)
    ue_b = jit(lambda s, nxt, smp, a, b, c, p: over_s(lambda p, st, n, sm, rs: _tell_evaluating(cfg, lrn, p, st, n, sm, rs))(
        p, s, nxt, smp, fin(jax.vmap(_with_current)(smp, s), c, a, b)))
    host = lambda a: stages.host(jax.device_get(a))  # noqa: E731

    def evaluate(states):
        a = ev_a(states, contexts, params)
        return ev_b(states, a, host(a), contexts, params)

    def update(states):
        samples, nxt, a = up_a(states, contexts, params)
        return up_b(nxt, samples, a, host(a), contexts, params)

    def update_evaluating(states):
        samples, nxt, a = ue_a(states, contexts, params)
        return ue_b(states, nxt, samples, a, host(a), contexts, params)

    init = jax.jit(lambda seed: init_sessions(jax.random.key(seed), policy, noise, cfg, n_sessions, learner=lrn,
                                              params=params), **shard)
    return Functions(init=init, evaluate=evaluate, update=update, update_evaluating=update_evaluating,
                     programs={"evaluate": (ev_a, ev_b), "update": (up_a, up_b),
                               "update_evaluating": (ue_a, ue_b)},
                     contexts=contexts, params=params)


def _checked_finish(task: tasks.Task, stages: "NativeStages") -> Callable:
    """One trial's last stage, its rollout checked against the task's contract."""
    caps = tasks.check(task)
    return lambda p, c, a, b: tasks.check_rollout(task, stages.finish(p, c, a, b), caps)


def staged_contexts(task: tasks.Task, stages: "NativeStages") -> tuple[Callable, Callable]:
    """The stages of one policy's C MuJoCo rollouts in every context: ``prepare(policy,
    contexts [C, ...])`` (the first stage vmapped over C) and ``finish(policy, contexts, a,
    b)`` (the last, vmapped over C, each rollout checked against the task's contract), ``b``
    the host's result for ``a``. ``pi2jax.evaluate.per_policy`` maps them over policies."""
    return (jax.vmap(stages.prepare, in_axes=(None, 0)),
            jax.vmap(_checked_finish(task, stages), in_axes=(None, 0, 0, 0)))


def staged_trials(task: tasks.Task, stages: "NativeStages") -> tuple[Callable, Callable]:
    """The stages of the C MuJoCo rollouts of policies [*L] in every context, all trials in
    one ``vmap`` over the flat trial axis (:func:`flat_map`, the layout of :func:`batched`'s
    programs): ``prepare(policies, contexts)`` -> a [*L, C, ...] and ``finish(policies,
    contexts, a, b)`` -> checked rollouts [*L, C], ``b`` the host's result for ``a``."""
    fin = _checked_finish(task, stages)
    return (lambda pols, c: flat_map(stages.prepare, pols, c),
            lambda pols, c, a, b: flat_map(fin, pols, c, a, b))


def context_costs(cfg, policy: Policy, r) -> tuple[jax.Array, jax.Array, dict]:
    """:func:`context_rollouts`' result from the rollouts r [C] of ``policy``."""
    per_context = jnp.sum(r.immediate, axis=(1, 2)) + jnp.sum(r.terminal, axis=1)  # [C]
    return per_context, jnp.sum(policy_control_cost(policy, cfg)), dict(r.metrics)


# the C MuJoCo view of a task lives with the engine table (re-exported here)
NativeStages = engines.NativeStages
native_stages = engines.native_stages
native_view = engines.native_view


def resolve_backend(task: tasks.Task, backend: str) -> str:
    """The ``run.backend`` value of the engine that runs ``task`` for ``backend``
    (:func:`pi2jax.engines.select`; ``auto``: C MuJoCo on a CPU where the task has a C
    MuJoCo rollout and its MJX implementation is not Warp, else MJX).

    Raises:
        ConfigError: ``native`` for a task without a C MuJoCo rollout, or with ``env.impl=warp``.
    """
    return engines.select(task, backend).setting


def backend_task(task: tasks.Task, backend: str):
    """The task as the engine of ``backend`` runs it (:func:`pi2jax.engines.select`): for
    C MuJoCo a :class:`pi2jax.engines.NativeView`; for MJX the task itself, whose device model, where it
    builds it on first use (``prepare_mjx``, :class:`pi2jax.types.HasPrepareMjx`), is built
    here, before any program is traced."""
    return engines.select(task, backend).view(task)


_COMPILED: dict[Any, Functions] = {}


def learner_of(exp: Experiment) -> Learner:
    """The learner an experiment trains with: ``exp.make_learner`` (a constructor ``cfg ->
    Learner``) applied to its settings, or the one they name (:func:`pi2jax.learners.from_config`)."""
    make = learners.from_config if exp.make_learner is None else exp.make_learner
    return make(exp.learner)


def functions(exp: Experiment) -> Functions:
    """Compiled functions of an experiment, shared by its runs in one process."""
    backend = resolve_backend(exp.task, exp.config.run.backend)
    key = (
        backend,
        json.dumps(config_lib.to_dict(exp.config)["env"], sort_keys=True, default=str),
        exp.learner,
        exp.make_learner,
        exp.config.run.n_sessions,
        tuple(np.asarray(exp.noise.shape).ravel()),
        tuple(np.asarray(exp.noise.goal).ravel()),
        exp.config.run.devices,
    )
    if key not in _COMPILED:
        rc = exp.config.run
        sharding = session_sharding(rc.devices, rc.n_sessions)
        task = backend_task(exp.task, backend)
        stages = native_stages(task)
        args = (exp.learner, exp.policy, exp.noise, rc.n_sessions, sharding)
        lrn = learner_of(exp)
        _COMPILED[key] = (batched(task, *args, learner=lrn) if stages is None
                          else _staged_batched(task, stages, *args, learner=lrn))
    return _COMPILED[key]


# the settings experiments of one batch may differ in: the learner's PI²SEQ strategy (a
# traced mask, :class:`pi2jax.learners.path_integral.StrategyMask`), where the run lives and
# what it is called, and its seed (the initial states are made per experiment)
GROUP_FREE = ("name", "learner.strategy", "run.seed", "run.out_dir")


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


def group_mismatch(exps: list[Experiment]) -> list[str]:
    """Why ``exps`` cannot train as one batch (:func:`group_functions`); empty if they can.

    They can when one program serves them all: their configs differ only in
    :data:`GROUP_FREE` and in the fields their task declares as choosing only its contexts
    (``context_fields``, :class:`pi2jax.types.HasContextFields`), with as many contexts each;
    their engine runs each rollout inside the program (MJX, or a task in JAX: not the C
    MuJoCo engine, whose host stage sits between two programs), on one device."""
    if len(exps) < 2:
        return []
    first = exps[0]
    caps = tasks.capabilities(first.task)
    free = set(GROUP_FREE) | {f"env.{f}" for f in (caps.context_fields or ())}
    base = _flat(config_lib.to_dict(first.config))
    out = []
    for e in exps[1:]:
        other = _flat(config_lib.to_dict(e.config))
        for key in sorted(set(base) | set(other)):
            if key not in free and base.get(key) != other.get(key):
                out.append(f"{e.config.name}: {key} is {other.get(key)!r}, {first.config.name}: {base.get(key)!r}")
        if np.shape(e.task.contexts) != np.shape(first.task.contexts):
            out.append(f"{e.config.name}: contexts {np.shape(e.task.contexts)}, {first.config.name}: "
                       f"{np.shape(first.task.contexts)}")
        if e.make_learner is not first.make_learner:
            out.append(f"{e.config.name}: another learner constructor")
    for e in exps:
        backend = resolve_backend(e.task, e.config.run.backend)
        if native_stages(backend_task(e.task, backend)) is not None:
            out.append(f"{e.config.name}: run.backend={backend} simulates in C MuJoCo between two programs; "
                       "one batch needs run.backend=mjx")
            break
    if first.config.run.devices != 1:
        out.append(f"run.devices={first.config.run.devices}: one batch of experiments runs on one device")
    return out


class GroupFunctions(NamedTuple):
    """The programs of E experiments that share them (:func:`group_mismatch` empty), run as
    one batch: every leaf of the states [E, S, ...], their contexts [E, C, ...] and learner
    params [E, ...] stacked along a leading experiment axis.

    Attributes:
        members: each experiment's own :class:`Functions` (its ``init``; its programs, vmapped
            over E, are the group's).
        evaluate: ``states [E, S] -> Evaluation [E, S]``.
        update: ``states -> (states, explore_cost [E, S])``.
        update_evaluating: ``states -> (next states, explore_cost, Evaluation)``.
    """

    members: list
    evaluate: Callable
    update: Callable
    update_evaluating: Callable


def group_functions(exps: list[Experiment]) -> GroupFunctions:
    """One batch of experiments (sessions x experiments): the first experiment's programs
    vmapped over the experiment axis, the others' contexts and params as data.

    Raises:
        ConfigError: the experiments cannot share one batch (:func:`group_mismatch`).
    """
    why = group_mismatch(exps)
    if why:
        raise ConfigError("these experiments cannot train in one batch: " + "; ".join(why))
    members = [functions(e) for e in exps]
    stack = lambda *xs: jnp.stack([jnp.asarray(x) for x in xs])  # noqa: E731
    contexts = jax.tree.map(stack, *[m.contexts for m in members])
    params = jax.tree.map(stack, *[m.params for m in members])
    # the first member's programs with an experiment axis, every trial of the batch in one
    # flat vmap, jitted as a whole (a vmap over a jitted program would batch its traced jaxpr:
    # Warp's trial would then not see the experiment axis when it sizes its Data for the
    # batch's worlds, envs.mjx_warp.world)
    if members[0].grouped is None:
        raise ConfigError(f"{exps[0].config.name}: its programs have no batch of experiments (a C MuJoCo backend)")
    progs = members[0].grouped()
    ev, up, ue = (jax.jit(progs[k]) for k in ("evaluate", "update", "update_evaluating"))
    return GroupFunctions(members=members, evaluate=lambda states: ev(states, contexts, params),
                          update=lambda states: up(states, contexts, params),
                          update_evaluating=lambda states: ue(states, contexts, params))


def memory_estimate(exp: Experiment) -> int:
    """A lower bound, in bytes, of the memory one batched update needs (float32).

    Counts what every update holds at once: the K exploratory parameter sets and their noise
    ([S, K, P, D, B] twice), the trial buffer, the DMP trajectories of all S x K x C trials
    (position, velocity, acceleration [S, K, C, P, T, D]), their costs [S, K, C, P, T] and
    the kernel activations [S, K, P, T, B]. A physics task needs more (its simulator state
    per trial), so this only catches batches that cannot fit in any case.

    Raises:
        TaskError: the task breaks the contract (e.g. it has no ``contexts``).
    """
    cfg, rc = exp.learner, exp.config.run
    s, k = rc.n_sessions, cfg.n_trials + cfg.buffer_size
    tasks.capabilities(exp.task)  # a task made without pi2jax.tasks.make is checked here (once)
    c = int(np.shape(exp.task.contexts)[0])
    p, t, d, b = cfg.n_primitives, cfg.dmp.n_steps, cfg.dmp.n_dims, cfg.dmp.n_basis
    floats = s * k * (2 * p * d * b + 2 * p * d) + s * k * c * p * t * (3 * d + 1) + s * k * p * t * b
    return 4 * floats


def memory_available(n_devices: int) -> int | None:
    """Bytes of memory the devices used offer (host RAM on CPU), or None if unknown.

    Args:
        n_devices: ``run.devices`` (0: all the devices JAX sees; n: the first n).
    """
    devices = jax.devices()
    used = devices if n_devices == 0 else devices[: max(n_devices, 1)]
    if used[0].platform == "cpu":
        try:
            return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):
            return None
    try:
        return sum(int(dev.memory_stats()["bytes_limit"]) for dev in used)
    except (KeyError, TypeError, AttributeError, RuntimeError):
        return None


def check_memory(exp: Experiment) -> None:
    """Refuse a batch that cannot fit in the devices' memory, before anything is compiled.

    Raises:
        ConfigError: with the estimate, the memory available and the sizes behind it.
    """
    need = memory_estimate(exp)
    have = memory_available(exp.config.run.devices)
    if have is not None and need > have:
        cfg, rc = exp.learner, exp.config.run
        gib = 2.0**30
        raise ConfigError(
            f"run.n_sessions x learner.n_trials: the batch needs at least {need / gib:.3g} GiB "
            f"(S={rc.n_sessions} sessions x K={cfg.n_trials} trials x C={int(np.shape(exp.task.contexts)[0])} "
            f"contexts, P={cfg.n_primitives}, T={cfg.dmp.n_steps}, D={cfg.dmp.n_dims}, B={cfg.dmp.n_basis}) "
            f"but only {have / gib:.3g} GiB are available; lower run.n_sessions or learner.n_trials"
        )
