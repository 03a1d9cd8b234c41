"""The PI² family as learners: PI² / PI²SEQ (the paper), PI^BB, PI²-CMA and PI^BB-CMA, and
their self-setting exploration (CSA, levels).

One session optimises the shape ``theta`` and goal ``g`` of every primitive of a
sequence. ``ask`` draws K exploratory parameter sets (Eq. 6, 12-13); ``tell`` applies the
shape update and the goal / subgoal update (Eq. 14-16, 17-22). The members differ by two
parts chosen when the learner is built, not by a mode read inside the update:

* the **shape weighting**: per time step from each primitive's cost-to-go (Eq. 7-11,
  :data:`PER_STEP`, PI²) or from each trial's total cost (:data:`EPISODE`, PI^BB, Stulp &
  Sigaud 2013);
* the **exploration rule**: ``gamma^u Sigma_init`` (:data:`DECAY`, Section IV-D), the
  covariance re-estimated from the weighted trials (:func:`adapted`, PI²-CMA, Stulp &
  Sigaud 2012, ``diagonal`` or ``full``), or exploration that sets itself: :data:`CSA`
  (the diagonal covariance re-estimated, then scaled by cumulative step-size adaptation,
  :func:`pi2jax.exploration.csa_factor`) or :data:`LEVELS` (the diagonal covariance
  re-estimated from trials that ``ask`` draws at several exploration levels at once,
  :func:`pi2jax.exploration.level_multipliers`).

The hyperparameters are :class:`Pi2Params`, and so is the PI²SEQ strategy
(:class:`StrategyMask`: which of shapes and goals are explored and learned, and whether a
goal learns from its own primitive's cost or from the rest of the sequence). A Python
value there is a constant of the program (it branches and folds at trace time, so the
paper's programs are those of a mode string); a traced one makes one program serve every
value: experiments that differ only in their strategy or hyperparameters share it.

``tell`` is an outline of named steps, each public: :func:`gather_trials` (by reuse mode),
:func:`evaluate_costs` (costs-to-go), :func:`shape_step`, :func:`goal_step`,
:func:`covariance_step` and :func:`refill_buffer`; each takes the settings and, optionally,
the params (default: those of the settings).

Axis letters: ``K`` trials, ``M`` trials an update learns from, ``P`` primitives, ``T``
time steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax import dmp, exploration
from pi2jax import pi2 as eq  # the equations (this module's pi2 is the learner)
from pi2jax.exploration import Covariance, Noise
from pi2jax.learner_types import TRACEABLE, Buffer, Costs, LearnerConfig, LearnerState, Samples, TellMetrics
from pi2jax.learners.base import Learner, broadcast_noise, check_costs
from pi2jax.types import Policy

__all__ = [
    "StrategyMask",
    "Pi2Params",
    "Weighting",
    "ExplorationRule",
    "PER_STEP",
    "EPISODE",
    "DECAY",
    "adapted",
    "CSA",
    "LEVELS",
    "RULES",
    "rule_of",
    "Trials",
    "CostsToGo",
    "params_of",
    "path_integral",
    "pi2",
    "pibb",
    "pi2_cma",
    "pibb_cma",
    "pi2_csa",
    "pibb_csa",
    "pi2_levels",
    "pibb_levels",
    "broadcast_noise",
    "init",
    "ask",
    "tell",
    "gather_trials",
    "evaluate_costs",
    "shape_probabilities",
    "goal_probabilities",
    "shape_step",
    "goal_step",
    "covariance_step",
    "csa_step",
    "refill_buffer",
]


class StrategyMask(NamedTuple):
    """The PI²SEQ strategy as data (Section IV-B).

    Each field is a Python bool (a constant of the program: the update has only the
    branches it needs) or a [] bool array (traced: one program for every strategy).

    Attributes:
        shape: shapes are explored and learned (``shape``, ``greedy``, ``sequence``).
        goal: goals are explored and learned (``goal``, ``greedy``, ``sequence``).
        greedy: a goal learns from its own primitive's total cost (Eq. 14-16) rather than
            from the cost of the rest of the sequence (Eq. 17-22).
    """

    shape: Any
    goal: Any
    greedy: Any

    @classmethod
    def of(cls, strategy: str) -> "StrategyMask":
        """The mask of a strategy name of ``eq.STRATEGIES``, as Python bools.

        Raises:
            ValueError: an unknown name (the message lists the known ones).
        """
        if strategy not in eq.STRATEGIES:
            raise ValueError(f"strategy must be one of {eq.STRATEGIES}, got {strategy!r}")
        return cls(shape=strategy in ("shape", "greedy", "sequence"), goal=strategy in ("goal", "greedy", "sequence"),
                   greedy=strategy == "greedy")

    def traced(self) -> "StrategyMask":
        """The same mask as [] bool arrays (a program taking it serves every strategy)."""
        return StrategyMask(*(jnp.asarray(v, bool) for v in self))


class Pi2Params(NamedTuple):
    """The traceable hyperparameters of the PI² family (the ``TRACEABLE`` fields of
    :class:`~pi2jax.learner_types.LearnerConfig`, a numeric ``decay`` and the strategy).

    ``None`` (``temperature``, ``covariance_max``, ``decay`` beside a schedule) is structure,
    not a value: params with a temperature and params without one are two programs.

    Attributes:
        eliteness: h of Eq. 8 (used when ``temperature`` is None).
        temperature: lambda of Eq. 8, or None.
        control_cost: r, ``R = r I`` (Eq. 7).
        min_refresh: minimal refresh rate of importance mixing.
        covariance_rate, covariance_min, covariance_max: the covariance adaptation's rate
            and bounds (relative to Sigma_init; max may be None).
        decay: gamma of ``gamma^u``, or None when the settings hold a schedule (which is
            then a static part of the learner).
        strategy: :class:`StrategyMask`.
    """

    eliteness: Any
    temperature: Any
    control_cost: Any
    min_refresh: Any
    covariance_rate: Any
    covariance_min: Any
    covariance_max: Any
    decay: Any
    strategy: StrategyMask


def params_of(cfg: LearnerConfig) -> Pi2Params:
    """The params of a config: its leaves as they are (Python floats from Python, tracers
    from a traced config) and its strategy as Python bools."""
    fields = {name: getattr(cfg, name) for name in TRACEABLE}
    return Pi2Params(**fields, decay=None if callable(cfg.decay) else cfg.decay, strategy=StrategyMask.of(cfg.strategy))


def _hyper(value: Any, dtype: Any) -> Any:
    """A hyperparameter as the update uses it: a Python number (or None) as is, so that it
    branches and folds at trace time as a constant; a traced value or an array as an array
    of ``dtype``."""
    if value is None or (isinstance(value, numbers.Real) and not isinstance(value, bool)):
        return value
    return jnp.asarray(value, dtype)


def _select(flag: Any, on: Callable[[], Any], off: Any) -> Any:
    """``on()`` where ``flag``, else ``off``: a Python bool picks one branch at trace time
    (``on`` is not even traced when False), a traced [] bool both, element by element."""
    if isinstance(flag, (bool, np.bool_)):
        return on() if flag else off
    return jax.tree.map(lambda a, b: jnp.where(flag, a, b), on(), off)


# ---------------------------------------------------------------------------- state and sampling


def _check_shapes(policy: Policy, cfg: LearnerConfig) -> None:
    p, d, b = cfg.n_primitives, cfg.dmp.n_dims, cfg.dmp.n_basis
    for name, (got, want) in {"policy.theta": (policy.theta.shape, (p, d, b)), "policy.goal": (policy.goal.shape, (p, d))}.items():
        if tuple(got) != want:
            raise ValueError(f"{name} has shape {tuple(got)}, expected (P, D[, B]) = {want}")


def init(key: jax.Array, policy: Policy, noise: Noise, cfg: LearnerConfig, params: Pi2Params | None = None,
         rule: ExplorationRule | None = None) -> LearnerState:
    """Initial state of one session.

    Args:
        key: PRNG key of this session.
        policy: initial parameters (e.g. from ``dmp.fit`` on a demonstration).
        noise: initial exploration magnitudes Sigma_init, each field broadcast to [P, D]
            (:func:`broadcast_noise`: ``Noise(20.0, 0.0)`` explores every shape weight
            with std 20 and no goal).
        cfg: learner settings. params: unused (the state does not depend on them).
        rule: the exploration rule (default: ``cfg``'s, :func:`rule_of`); its ``initial``
            gives the state's covariance.

    The state has no zero-size leaf (a plain ``orbax.checkpoint.StandardCheckpointer``
    saves it): without reuse the buffer's trial fields are None, with the decay rule so is
    ``covar``, and the covariance's evolution paths are None but with :data:`CSA`.
    """
    del params
    rule = rule or rule_of(cfg)
    policy = jax.tree.map(jnp.asarray, policy)
    _check_shapes(policy, cfg)
    noise = broadcast_noise(noise, cfg, policy.theta.dtype)
    m, t = cfg.buffer_size, cfg.dmp.n_steps
    dtype = policy.theta.dtype
    if m:
        buffer = Buffer(
            policy=jax.tree.map(lambda x: jnp.broadcast_to(x, (m,) + x.shape), policy),
            costs=Costs(
                immediate=jnp.full((m, cfg.n_primitives, t), jnp.inf, dtype),
                terminal=jnp.full((m, cfg.n_primitives), jnp.inf, dtype),
            ),
            valid=jnp.zeros((m,), bool),
            mean=policy,
            noise=noise,
        )
    else:
        buffer = Buffer(policy=None, costs=None, valid=None, mean=policy, noise=noise)
    covar = None if rule.initial is None else rule.initial(noise, cfg.dmp.n_basis)
    return LearnerState(
        policy=policy,
        noise=noise,
        noise_init=noise,
        update=jnp.zeros((), jnp.int32),
        key=key,
        buffer=buffer,
        covar=covar,
    )


def ask(state: LearnerState, cfg: LearnerConfig, params: Pi2Params | None = None,
        rule: ExplorationRule | None = None) -> tuple[Samples, LearnerState]:
    """Draw K exploratory parameter sets (Eq. 6, 12-13): from the magnitudes ``noise``, or
    from the adapted covariance when the state has one; trial k's deviation times the
    rule's ``trial_scale(K)[k]`` where it has one (:data:`LEVELS`); a part the strategy
    does not explore gets zero exploration.

    Args:
        state: learner state. cfg: learner settings. params: its hyperparameters (default:
            ``cfg``'s). rule: the exploration rule (default: ``cfg``'s, :func:`rule_of`).

    Returns:
        (samples with a leading K axis, state with its key advanced).
    """
    mask = (params_of(cfg) if params is None else params).strategy
    rule = rule or rule_of(cfg)
    key, k_noise = jax.random.split(state.key)
    if state.covar is not None:
        eps_theta, eps_goal = exploration.sample_covariance(k_noise, state.covar, cfg.n_trials)
    else:
        eps_theta, eps_goal = exploration.sample_noise(k_noise, state.noise, cfg.n_trials, cfg.dmp.n_basis)
    if rule.trial_scale is not None:  # [K] standard-deviation multiplier of each trial
        m = jnp.asarray(rule.trial_scale(cfg.n_trials), eps_theta.dtype)
        eps_theta, eps_goal = eps_theta * m[:, None, None, None], eps_goal * m[:, None, None]
    eps_theta = _select(mask.shape, lambda: eps_theta, jnp.zeros_like(eps_theta))
    eps_goal = _select(mask.goal, lambda: eps_goal, jnp.zeros_like(eps_goal))
    eps = Policy(theta=eps_theta, goal=eps_goal)
    explored = jax.tree.map(lambda m, e: m[None] + e, state.policy, eps)
    return Samples(policy=explored, eps=eps), state._replace(key=key)


# ---------------------------------------------------------------------------- the steps of tell


class Trials(NamedTuple):
    """The trials one update learns from: new samples and, by reuse mode, kept ones.

    Attributes:
        policy: Policy [M, ...], the simulated (absolute) parameters.
        costs: Costs [M, ...] (contexts averaged).
        valid: [M] bool, trials with finite costs that are not empty buffer slots.
    """

    policy: Policy
    costs: Costs
    valid: jax.Array


class CostsToGo(NamedTuple):
    """What the update needs from the costs of the trials, relative to the current mean.

    Attributes:
        eps: Policy [M, ...], trials minus mean.
        coeff: [P, M, T, D] noise coefficients, ``M_t eps = u_t coeff`` (Eq. 7).
        u: [T, B] projection vectors.
        kernel_w: [T, B] kernel activations.
        per_step: [P, M, T] cost-to-go of each primitive (Eq. 7), inf for invalid trials.
        sequence: [M, P] cost-to-go over the rest of the sequence (Eq. 17, 19).
        valid: [M] bool, trials with finite costs.
    """

    eps: Policy
    coeff: jax.Array
    u: jax.Array
    kernel_w: jax.Array
    per_step: jax.Array
    sequence: jax.Array
    valid: jax.Array


def flat(policy: Policy) -> jax.Array:
    """[M, P*D*B + P*D] parameters of M trials side by side."""
    k = policy.theta.shape[0]
    return jnp.concatenate([policy.theta.reshape(k, -1), policy.goal.reshape(k, -1)], axis=1)


def _flat_mean(policy: Policy) -> jax.Array:
    """[P*D*B + P*D] one parameter set, flattened as by :func:`flat`."""
    return flat(jax.tree.map(lambda x: x[None], policy))[0]


def _flat_std(noise: Noise, n_basis: int) -> jax.Array:
    shape_std = jnp.broadcast_to(noise.shape[..., None], noise.shape.shape + (n_basis,))
    return jnp.concatenate([shape_std.reshape(-1), noise.goal.reshape(-1)])


def _concat(a, b):
    return jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)


def gather_trials(key: jax.Array, state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig,
                  params: Pi2Params | None = None) -> Trials:
    """The trials of this update, by ``cfg.reuse``.

    ``none``: the K samples. ``best``: the K samples and the ``n_reuse`` kept ones
    (Section IV-B1). ``importance``: K trials chosen from buffer and samples by importance
    mixing (Section IV-D), kept ones first.

    Args:
        key: PRNG key of the importance mixing (unused otherwise).
        state: learner state (current mean and noise, the buffer).
        samples: the K samples of this update. costs: their costs [K, ...].
        cfg: learner settings. params: its hyperparameters (default: ``cfg``'s).
    """
    params = params_of(cfg) if params is None else params
    new = Trials(samples.policy, costs, eq.valid_trials(costs.immediate, costs.terminal))
    buf = state.buffer
    kept = Trials(buf.policy, buf.costs, buf.valid)
    if cfg.reuse == "best":
        return _concat(new, kept)
    if cfg.reuse == "importance":
        keep_old, take_new = exploration.importance_mixing(
            key,
            flat(buf.policy),
            buf.valid,
            _flat_mean(buf.mean),
            _flat_std(buf.noise, cfg.dmp.n_basis),
            flat(samples.policy),
            _flat_mean(state.policy),
            _flat_std(state.noise, cfg.dmp.n_basis),
            _hyper(params.min_refresh, state.policy.theta.dtype),
        )
        chosen = jnp.concatenate([keep_old, take_new])
        idx = jnp.argsort(~chosen, stable=True)[: cfg.n_trials]
        return jax.tree.map(lambda x: x[idx], _concat(kept, new))
    return new


def evaluate_costs(policy: Policy, trials: Policy, costs: Costs, cfg: LearnerConfig,
                   params: Pi2Params | None = None) -> CostsToGo:
    """Costs-to-go of a set of trials around ``policy`` (Eq. 7, 17, 19).

    Args:
        policy: current mean (theta [P, D, B], goal [P, D]).
        trials: simulated parameters [M, ...].
        costs: their costs [M, ...].
        cfg: learner settings. params: its hyperparameters (default: ``cfg``'s).
    """
    params = params_of(cfg) if params is None else params
    eps = jax.tree.map(lambda x, m: x - m[None], trials, policy)
    dtype = policy.theta.dtype
    w = dmp.kernels(cfg.dmp, dmp.phase(cfg.dmp)).astype(dtype)  # [T, B]
    r = _hyper(params.control_cost, dtype)
    eye = jnp.eye(cfg.dmp.n_basis, dtype=dtype)
    R = r * eye
    if isinstance(r, numbers.Real):  # known now: no control cost term at all for r = 0
        R_proj, with_control = (eye if r == 0 else R), r > 0
    else:  # traced: both cases in one program (r = 0 adds exact zeros, also where theta + M eps overflows)
        R_proj, with_control = jnp.where(r == 0, eye, R), True
    valid = eq.valid_trials(costs.immediate, costs.terminal)
    immediate = jnp.where(valid[:, None, None], costs.immediate, 0.0)
    terminal = jnp.where(valid[:, None], costs.terminal, 0.0)

    u = eq.projection_vectors(w, R_proj)  # [T, B]

    def per_primitive(theta_p, eps_p, imm_p, term_p):
        coeff = eq.noise_coefficients(w, eps_p)  # [M, T, D]
        ctrl = eq.control_cost(theta_p, u, coeff, R) if with_control else None
        if with_control and not isinstance(r, numbers.Real):
            ctrl = jnp.where(r == 0, 0.0, ctrl)  # 0 * inf of an overflowing trial would be NaN
        return coeff, eq.cost_to_go(imm_p, term_p, ctrl)

    coeff, per_step = jax.vmap(per_primitive, in_axes=(0, 1, 1, 1))(
        policy.theta, eps.theta, immediate, terminal
    )  # [P, M, T, D], [P, M, T]
    per_step = jnp.where(valid[None, :, None], per_step, jnp.inf)
    sequence = eq.sequence_cost_to_go(per_step[:, :, 0].T)  # [M, P]
    return CostsToGo(eps=eps, coeff=coeff, u=u, kernel_w=w, per_step=per_step, sequence=sequence, valid=valid)


class Weighting(NamedTuple):
    """How the shape update weighs the trials (a part of the learner, chosen when built).

    Attributes:
        name: its ``LearnerConfig.weighting`` name.
        costs: ``per_step [P, M, T] -> [P, M, T']`` the costs the probabilities come from.
        update: ``(probs [P, M, T'], ctg) -> [P, D, B]`` delta theta.
        csa_units: ``(probs, ctg, std [P, D, B], delta [P, D, B], mu_eff) -> [P, D, B]`` the
            shape step in the units of cumulative step-size adaptation: distributed as
            ``N(0, I / mu_eff)`` when the probabilities do not depend on the noise
            (:func:`csa_step`); None: ``delta / std``, exact for ``sum_k P_k eps_k``.
    """

    name: str
    costs: Callable[[jax.Array], jax.Array]
    update: Callable[[jax.Array, CostsToGo], jax.Array]
    csa_units: Callable[..., jax.Array] | None = None


def _per_step_csa_units(probs: jax.Array, ctg: CostsToGo, std: jax.Array, delta: jax.Array, mu_eff: jax.Array) -> jax.Array:
    """PI²'s shape step whitened by its covariance for noise-independent probabilities
    (:func:`pi2jax.pi2.shape_update_covariance`, one Cholesky factor per primitive and
    dimension), over ``sqrt(mu_eff)``; a dimension with no exploration gives 0."""
    cov = jax.vmap(eq.shape_update_covariance, in_axes=(0, None, None, 0))(probs, ctg.u, ctg.kernel_w, std**2)
    eye = jnp.eye(cov.shape[-1], dtype=cov.dtype)
    scale = jnp.trace(cov, axis1=-2, axis2=-1)[..., None, None] / cov.shape[-1]  # [P, D, 1, 1]
    explored = scale > 0
    chol = jnp.linalg.cholesky(jnp.where(explored, cov + _CSA_JITTER * scale * eye, eye))
    y = jax.scipy.linalg.solve_triangular(chol, delta[..., None], lower=True)[..., 0]
    return jnp.where(explored[..., 0], y, 0.0) / jnp.sqrt(mu_eff)


_CSA_JITTER = 1e-6
"""Relative ridge on PI²'s step covariance before its Cholesky factor (float32-safe)."""

PER_STEP = Weighting(
    "pi2",
    lambda per_step: per_step,
    lambda probs, ctg: jax.vmap(eq.shape_update, in_axes=(0, None, 0, None))(probs, ctg.u, ctg.coeff, ctg.kernel_w),
    _per_step_csa_units,
)
"""PI²'s shape update: per time step from each primitive's cost-to-go (Eq. 8-11)."""

EPISODE = Weighting(
    "pibb",
    lambda per_step: per_step[:, :, :1],
    lambda probs, ctg: jax.vmap(eq.episode_update, in_axes=(0, 1))(probs[:, :, 0], ctg.eps.theta),
)
"""PI^BB's: ``sum_k P_k eps_k`` with P from each trial's total cost (its cost-to-go at t = 0)."""

WEIGHTINGS = {w.name: w for w in (PER_STEP, EPISODE)}


def _weighting(cfg: LearnerConfig) -> Weighting:
    return WEIGHTINGS[cfg.weighting]


def shape_probabilities(ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig, params: Pi2Params | None = None,
                        weighting: Weighting | None = None) -> jax.Array:
    """Probabilities of the trials for the shape of each primitive: per time step from the
    cost-to-go of each primitive (Eq. 8, :data:`PER_STEP`), [P, M, T]; or from each
    primitive's total cost (:data:`EPISODE`), [P, M, 1]. ``weighting`` default: ``cfg``'s."""
    params = params_of(cfg) if params is None else params
    per_step = (weighting or _weighting(cfg)).costs(ctg.per_step)
    h, lam = _hyper(params.eliteness, per_step.dtype), _hyper(params.temperature, per_step.dtype)
    return jax.vmap(lambda c: eq.probabilities(c, valid, h, lam))(per_step)


def goal_probabilities(ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig, params: Pi2Params | None = None) -> jax.Array:
    """[M, P] probabilities of the trials for the goal of each primitive (Eq. 14 / 20):
    ``greedy`` from each primitive's own total cost, else from the rest of the sequence."""
    params = params_of(cfg) if params is None else params
    goal_ctg = _select(params.strategy.greedy, lambda: ctg.per_step[:, :, 0].T, ctg.sequence)  # [M, P]
    h, lam = _hyper(params.eliteness, goal_ctg.dtype), _hyper(params.temperature, goal_ctg.dtype)
    return eq.probabilities(goal_ctg, valid, h, lam)


def shape_step(theta: jax.Array, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig, params: Pi2Params | None = None,
               weighting: Weighting | None = None) -> jax.Array:
    """Shapes after one update, each primitive from its own cost-to-go: Eq. 8-11
    (:data:`PER_STEP`), or ``theta + sum_k P_k eps_k`` with ``P`` from each trial's total
    cost (:data:`EPISODE`, :func:`pi2jax.pi2.episode_update`).

    Args:
        theta: [P, D, B] current shapes. ctg: costs-to-go of the trials.
        valid: [M] bool, the trials to learn from. cfg: learner settings.
        params: its hyperparameters (default: ``cfg``'s). weighting: default ``cfg``'s.

    Returns:
        [P, D, B] ``theta + delta theta`` (Eq. 11).
    """
    weighting = weighting or _weighting(cfg)
    probs = shape_probabilities(ctg, valid, cfg, params, weighting)  # [P, M, T] or [P, M, 1]
    return theta + weighting.update(probs, ctg)


def goal_step(goal: jax.Array, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig,
              params: Pi2Params | None = None) -> jax.Array:
    """(Sub)goals after one update: Eq. 14-16 for ``greedy`` (each primitive's own total
    cost), Eq. 17-22 for ``goal`` and ``sequence`` (cost of the rest of the sequence).

    Args:
        goal: [P, D] current goals. ctg: costs-to-go of the trials.
        valid: [M] bool, the trials to learn from. cfg: learner settings.
        params: its hyperparameters (default: ``cfg``'s).

    Returns:
        [P, D] ``g + delta g``.
    """
    probs = goal_probabilities(ctg, valid, cfg, params)  # [M, P], Eq. 14 / 20
    d_goal = jax.vmap(eq.goal_update, in_axes=(1, 1))(probs, ctg.eps.goal)  # [P, D], Eq. 15 / 21
    return goal + d_goal  # Eq. 16 / 22


def covariance_step(state: LearnerState, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig,
                    params: Pi2Params | None = None, weighting: Weighting | None = None,
                    diagonal: bool | None = None) -> Covariance:
    """The exploration covariance after one update (PI²-CMA, Stulp & Sigaud 2012).

    Each block is re-estimated from the trials around the mean they were drawn from, with
    the probabilities of the update (:func:`pi2jax.pi2.covariance_estimate`: per time step and
    averaged over time for :data:`PER_STEP`, per trial for :data:`EPISODE`; goals from the
    goal probabilities), then filtered and bounded (:func:`exploration.adapted_covariance`).
    A dimension that is not explored (Sigma_init = 0, or its strategy does not learn it)
    keeps its covariance; with no valid trial the covariance is unchanged. Evolution paths
    (:data:`CSA`) pass through unchanged (:func:`csa_step` moves them).

    Args:
        state: learner state before the update. ctg: costs-to-go of the trials.
        valid: [M] bool. cfg: learner settings. params: its hyperparameters (default:
            ``cfg``'s). weighting: default ``cfg``'s.
        diagonal: the blocks are diagonal (default: ``cfg.covariance`` is not ``full``;
            the rules :func:`adapted`, :data:`CSA` and :data:`LEVELS` fix it when built).
    """
    params = params_of(cfg) if params is None else params
    diagonal = cfg.covariance != "full" if diagonal is None else diagonal
    cov = state.covar
    probs = shape_probabilities(ctg, valid, cfg, params, weighting)  # [P, M, T']
    shape_est = jax.vmap(eq.covariance_estimate, in_axes=(0, 1))(probs, ctg.eps.theta)  # [P, D, B, B]
    goal_probs = goal_probabilities(ctg, valid, cfg, params)  # [M, P]
    goal_est = jnp.einsum("mp,mpd->pd", goal_probs, ctg.eps.goal**2)
    covar_init = exploration.initial_covariance(state.noise_init, cfg.dmp.n_basis, True)
    new = exploration.adapted_covariance(
        cov,
        Covariance(shape=shape_est, goal=goal_est),
        covar_init,
        _hyper(params.covariance_rate, cov.shape.dtype),
        diagonal,
        _hyper(params.covariance_min, cov.shape.dtype),
        _hyper(params.covariance_max, cov.shape.dtype),
    )
    new = cov._replace(
        shape=_select(params.strategy.shape, lambda: new.shape, cov.shape),
        goal=_select(params.strategy.goal, lambda: new.goal, cov.goal),
    )
    return jax.tree.map(lambda n, o: jnp.where(jnp.any(valid), n, o), new, cov)


def csa_step(state: LearnerState, new: Covariance, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig,
             params: Pi2Params | None = None, weighting: Weighting | None = None) -> Covariance:
    """The re-estimated covariance ``new`` (:func:`covariance_step`) scaled by the step-size
    factor of cumulative step-size adaptation (:func:`pi2jax.exploration.csa_factor`), from
    this update's change of the mean in units of the standard deviations the trials were
    drawn with (``state.covar``), then bounded again (:func:`exploration.bounded_covariance`);
    the evolution paths advance. The shape step enters the path in the weighting's units
    (:attr:`Weighting.csa_units`): PI^BB's ``sum_k P_k eps_k`` over the standard deviations;
    PI²'s projected, time-averaged step whitened by its own covariance, so that in both the
    path has CSA's length when the costs carry no information. Parameters the strategy does
    not learn, or with zero exploration, count not in the path; with no valid trial
    covariance and paths stay.

    Args:
        state: learner state before the update (its ``covar`` has evolution paths).
        new: the covariance :func:`covariance_step` re-estimated. ctg: costs-to-go of the
            trials. valid: [M] bool. cfg: learner settings. params: its hyperparameters
            (default: ``cfg``'s). weighting: default ``cfg``'s.
    """
    params = params_of(cfg) if params is None else params
    weighting = weighting or _weighting(cfg)
    mask = params.strategy
    cov, policy = state.covar, state.policy
    dtype = cov.shape.dtype
    std_shape = jnp.sqrt(jnp.maximum(jnp.diagonal(cov.shape, axis1=-2, axis2=-1), 0.0))  # [P, D, B]
    std_goal = jnp.sqrt(jnp.maximum(cov.goal, 0.0))  # [P, D]
    d_shape = _select(mask.shape, lambda: shape_step(policy.theta, ctg, valid, cfg, params, weighting) - policy.theta,
                      0.0 * std_shape)
    d_goal = _select(mask.goal, lambda: goal_step(policy.goal, ctg, valid, cfg, params) - policy.goal, 0.0 * std_goal)
    std = jnp.concatenate([std_shape.reshape(-1), std_goal.reshape(-1)])
    explored = jnp.concatenate([jnp.broadcast_to(jnp.asarray(mask.shape, bool), (std_shape.size,)),
                                jnp.broadcast_to(jnp.asarray(mask.goal, bool), (std_goal.size,))]) & (std > 0)
    probs = shape_probabilities(ctg, valid, cfg, params, weighting)  # [P, M, T']
    w = jnp.mean(probs, axis=(0, 2))  # [M] the trials' probabilities, averaged over P (and T)
    mu_eff = 1.0 / jnp.maximum(jnp.sum(w**2), 1e-30)
    step = jnp.concatenate([jnp.reshape(d_shape, -1), jnp.reshape(d_goal, -1)]) / jnp.where(std > 0, std, 1.0)
    if weighting.csa_units is not None:  # the shape step in CSA's units (PI²'s: whitened)
        units = weighting.csa_units(probs, ctg, std_shape, d_shape, mu_eff)
        step = jnp.concatenate([jnp.reshape(units, -1), step[std_shape.size:]])
    path = jnp.concatenate([cov.path_shape.reshape(-1), cov.path_goal.reshape(-1)])
    path, factor = exploration.csa_factor(path, step, explored, mu_eff)
    n = std_shape.size
    covar_init = exploration.initial_covariance(state.noise_init, cfg.dmp.n_basis, True)
    scaled = exploration.bounded_covariance(
        Covariance(shape=new.shape * factor**2, goal=new.goal * factor**2),
        covar_init,
        _hyper(params.covariance_min, dtype),
        _hyper(params.covariance_max, dtype),
    )
    scaled = scaled._replace(path_shape=path[:n].reshape(std_shape.shape), path_goal=path[n:].reshape(std_goal.shape))
    return jax.tree.map(lambda a, o: jnp.where(jnp.any(valid), a, o), scaled, cov)


def refill_buffer(state: LearnerState, trials: Trials, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig) -> Buffer:
    """The trials kept for the next update: the ``n_reuse`` best by total sequence cost
    (``best``), all of them (``importance``), none (``none``), with the mean and noise
    they were drawn around."""
    if cfg.reuse == "best":
        idx = exploration.best_indices(ctg.sequence[:, 0], valid, cfg.n_reuse)
        keep = jax.tree.map(lambda x: x[idx], trials._replace(valid=valid))
    elif cfg.reuse == "importance":
        keep = trials._replace(valid=valid)
    else:
        return state.buffer
    return Buffer(policy=keep.policy, costs=keep.costs, valid=keep.valid, mean=state.policy, noise=state.noise)


class ExplorationRule(NamedTuple):
    """How the exploration evolves (a part of the learner, chosen when built).

    Attributes:
        name: its ``LearnerConfig.covariance`` name.
        step: ``(state, ctg, valid, update, cfg, params, weighting) -> (covar or None,
            noise)``, from the state before the update and the new update count.
        initial: ``(noise [P, D], n_basis) -> Covariance``, the state's covariance at
            :func:`init`; None: the state has none (the magnitudes ``noise`` are sampled).
        trial_scale: ``K -> [K]`` standard-deviation multiplier of each trial in
            :func:`ask`, or None (all 1).
    """

    name: str
    step: Callable[..., tuple[Covariance | None, Noise]]
    initial: Callable[[Noise, int], Covariance] | None = None
    trial_scale: Callable[[int], np.ndarray] | None = None


def _decay_step(state, ctg, valid, update, cfg, params, weighting):
    decay = cfg.decay if callable(cfg.decay) else params.decay
    return state.covar, exploration.decayed(state.noise_init, decay, update, cfg.decay_of)


def _adapt_step(diagonal, state, ctg, valid, update, cfg, params, weighting):
    covar = covariance_step(state, ctg, valid, cfg, params, weighting, diagonal)
    return covar, exploration.covariance_noise(covar)


def _csa_rule_step(state, ctg, valid, update, cfg, params, weighting):
    covar = covariance_step(state, ctg, valid, cfg, params, weighting, True)
    covar = csa_step(state, covar, ctg, valid, cfg, params, weighting)
    return covar, exploration.covariance_noise(covar)


def _initial(path: bool) -> Callable[[Noise, int], Covariance]:
    return lambda noise, n_basis: exploration.initial_covariance(noise, n_basis, True, path=path)


DECAY = ExplorationRule("decay", _decay_step)
"""``gamma^u Sigma_init`` (or a schedule ``f(u)``), Section IV-D."""


def adapted(structure: str) -> ExplorationRule:
    """The covariance re-estimated every update (PI²-CMA), ``diagonal`` or ``full``."""
    if structure not in ("diagonal", "full"):
        raise ValueError(f"covariance structure must be 'diagonal' or 'full', got {structure!r}")
    return ExplorationRule(structure, functools.partial(_adapt_step, structure == "diagonal"), _initial(False))


CSA = ExplorationRule("csa", _csa_rule_step, _initial(True))
"""Self-setting exploration: the diagonal covariance re-estimated every update
(:func:`covariance_step`), then scaled by cumulative step-size adaptation (:func:`csa_step`):
it grows while successive updates keep their direction and shrinks while they cancel."""

LEVELS = ExplorationRule("levels", functools.partial(_adapt_step, True), _initial(False), exploration.level_multipliers)
"""Self-setting exploration: :func:`ask` draws the K trials at several exploration levels at
once (:func:`pi2jax.exploration.level_multipliers`), and the diagonal covariance
re-estimated from them moves towards the level whose trials win."""

RULES = {rule.name: rule for rule in (DECAY, adapted("diagonal"), adapted("full"), CSA, LEVELS)}
"""``LearnerConfig.covariance`` -> its exploration rule."""


def rule_of(cfg: LearnerConfig) -> ExplorationRule:
    """The exploration rule ``cfg.covariance`` names (:data:`RULES`)."""
    return RULES[cfg.covariance]


def tell(state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig, params: Pi2Params | None = None,
         weighting: Weighting | None = None, rule: ExplorationRule | None = None) -> tuple[LearnerState, TellMetrics]:
    """One update from the costs of the samples given by :func:`ask`, and what it saw.

    Shapes are updated by the weighting (Eq. 7-11 per time step, or from total costs),
    goals with Eq. 14-16 (``greedy``) or Eq. 17-22 (the rest of the sequence); reused
    trials keep their costs and are re-expressed relative to the current parameters,
    ``eps' = theta_old + eps - theta``. Trials with costs that are not finite are left out;
    with none valid, shapes, goals and the covariance stay, while the update count advances
    and the exploration decays (``TellMetrics.skipped``).

    Args:
        state: learner state (the one returned by ``ask``).
        samples: the K samples of this update.
        costs: their costs (immediate [K, P, T], terminal [K, P]), contexts averaged.
        cfg: learner settings. params: its hyperparameters (default: ``cfg``'s).
        weighting, rule: the learner's parts (default: ``cfg``'s).

    Raises:
        ValueError: if the costs do not have the shapes above.
    """
    check_costs(samples, costs, cfg)
    params = params_of(cfg) if params is None else params
    weighting = weighting or _weighting(cfg)
    rule = rule or rule_of(cfg)
    key, k_mix = jax.random.split(state.key)
    trials = gather_trials(k_mix, state, samples, costs, cfg, params)
    ctg = evaluate_costs(state.policy, trials.policy, trials.costs, cfg, params)
    valid = ctg.valid & trials.valid
    policy = state.policy
    mask = params.strategy
    policy = policy._replace(theta=_select(mask.shape, lambda: shape_step(policy.theta, ctg, valid, cfg, params, weighting),
                                           policy.theta))
    policy = policy._replace(goal=_select(mask.goal, lambda: goal_step(policy.goal, ctg, valid, cfg, params), policy.goal))
    update = state.update + 1
    covar, noise = rule.step(state, ctg, valid, update, cfg, params, weighting)
    new = LearnerState(
        policy=policy,
        noise=noise,
        noise_init=state.noise_init,
        update=update,
        key=key,
        buffer=refill_buffer(state, trials, ctg, valid, cfg),
        covar=covar,
    )
    new_valid = eq.valid_trials(costs.immediate, costs.terminal)
    return new, TellMetrics.of(ctg.sequence[:, 0], valid, new_valid)


# ---------------------------------------------------------------------------- constructors


def path_integral(cfg: LearnerConfig, weighting: Weighting, rule: ExplorationRule) -> Learner[LearnerState, Pi2Params]:
    """A learner of the PI² family from its two parts (the constructors below pick them).

    Args:
        cfg: the settings (sizes, reuse, the DMP, a decay schedule; its hyperparameters and
            strategy become ``default_params``). Its ``weighting`` is not read (``weighting``
            is), its ``covariance`` is set to ``rule``'s (the state holds a covariance or not).
        weighting: :data:`PER_STEP` or :data:`EPISODE` (or your own :class:`Weighting`).
        rule: :data:`DECAY`, :func:`adapted`, :data:`CSA` or :data:`LEVELS` (or your own
            :class:`ExplorationRule`).
    """
    if rule.name in exploration.COVARIANCE_MODES and rule.name != cfg.covariance:  # the settings name what it runs
        cfg = dataclasses.replace(cfg, covariance=rule.name)
    return Learner(
        init=lambda key, policy, noise, params: init(key, policy, noise, cfg, rule=rule),
        ask=lambda state, params: ask(state, cfg, params, rule),
        tell=lambda state, samples, costs, params: tell(state, samples, costs, cfg, params, weighting, rule),
        default_params=params_of(cfg),
    )


def pi2(cfg: LearnerConfig) -> Learner[LearnerState, Pi2Params]:
    """PI² / PI²SEQ as in the paper: per-step weighting, decaying exploration."""
    return path_integral(cfg, PER_STEP, DECAY)


def pibb(cfg: LearnerConfig) -> Learner[LearnerState, Pi2Params]:
    """PI^BB: shapes from each trial's total cost, decaying exploration."""
    return path_integral(cfg, EPISODE, DECAY)


def pi2_cma(cfg: LearnerConfig, structure: str | None = None) -> Learner[LearnerState, Pi2Params]:
    """PI²-CMA: per-step weighting, covariance adapted (``structure``: ``diagonal`` or
    ``full``; default ``cfg.covariance``, ``diagonal`` if that is ``decay``)."""
    return path_integral(cfg, PER_STEP, adapted(_structure(cfg, structure)))


def pibb_cma(cfg: LearnerConfig, structure: str | None = None) -> Learner[LearnerState, Pi2Params]:
    """PI^BB-CMA: total-cost weighting, covariance adapted (``structure`` as :func:`pi2_cma`)."""
    return path_integral(cfg, EPISODE, adapted(_structure(cfg, structure)))


def _structure(cfg: LearnerConfig, structure: str | None) -> str:
    s = structure or (cfg.covariance if cfg.covariance in ("diagonal", "full") else "diagonal")
    if s not in ("diagonal", "full"):
        raise ValueError(f"covariance structure must be 'diagonal' or 'full', got {s!r}")
    return s


def pi2_csa(cfg: LearnerConfig) -> Learner[LearnerState, Pi2Params]:
    """PI²-CSA: per-step weighting, exploration set by step-size adaptation (:data:`CSA`)."""
    return path_integral(cfg, PER_STEP, CSA)


def pibb_csa(cfg: LearnerConfig) -> Learner[LearnerState, Pi2Params]:
    """PI^BB-CSA: total-cost weighting, exploration set by step-size adaptation (:data:`CSA`)."""
    return path_integral(cfg, EPISODE, CSA)


def pi2_levels(cfg: LearnerConfig) -> Learner[LearnerState, Pi2Params]:
    """PI²-levels: per-step weighting, trials at several exploration levels (:data:`LEVELS`)."""
    return path_integral(cfg, PER_STEP, LEVELS)


def pibb_levels(cfg: LearnerConfig) -> Learner[LearnerState, Pi2Params]:
    """PI^BB-levels: total-cost weighting, trials at several exploration levels (:data:`LEVELS`)."""
    return path_integral(cfg, EPISODE, LEVELS)
