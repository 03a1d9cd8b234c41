"""PI² / PI²SEQ learner: state pytree and pure ``init / ask / tell``.

One learning session optimises the shape ``theta`` and goal ``g`` of every primitive of a
sequence. ``ask`` draws K exploratory parameter sets, the caller simulates them (in C
contexts, averaged with :func:`expected_costs`), and ``tell`` applies the PI² shape update
(Eq. 7-11) and the goal / subgoal update (Eq. 14-16, 17-22) for the configured strategy.
All functions are jit-able and vmap-able over a leading session axis ``S``::

    state = jax.vmap(lambda k: init(k, policy, noise, cfg))(keys)        # [S, ...]
    samples, state = jax.vmap(lambda s: ask(s, cfg))(state)              # samples [S, K, ...]
    state = jax.vmap(lambda s, x, c: tell(s, x, c, cfg))(state, samples, costs)

or, with a function from the K simulated parameter sets to their costs, ``step(state,
cost_fn, cfg)``. The config is a pytree (:mod:`pi2jax.learner_types`): ``jax.jit(tell)(state,
samples, costs, cfg)`` needs no static argument, and the weighting hyperparameters may be
traced, e.g. ``jax.vmap(lambda h: tell(state, samples, costs, dataclasses.replace(cfg,
eliteness=h)))(hs)`` sweeps h in one program. :func:`tell_with_metrics` also returns what
the update saw (:class:`TellMetrics`: valid trials, best and mean cost, a skipped update). Beyond the paper (all off by default): ``cfg.weighting='pibb'`` weighs the
shape update by each trial's total cost (PI^BB), ``cfg.covariance='diagonal'|'full'``
adapts the exploration covariance every update (PI²-CMA, :func:`covariance_step`; ``csa``
also scales it by cumulative step-size adaptation, ``levels`` draws the trials at several
exploration levels: exploration that sets itself), and
``cfg.optimizer='cma_es'`` hands the whole update to CMA-ES (:mod:`pi2jax.baselines`). ``tell`` is an outline of named steps: :func:`check_costs`,
:func:`gather_trials` (by reuse mode), :func:`evaluate_costs` (costs-to-go),
:func:`shape_step`, :func:`goal_step` and :func:`refill_buffer`.

Axis letters: ``S`` sessions, ``K`` trials, ``C`` contexts, ``P`` primitives, ``T`` time
steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import numbers
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax import dmp, exploration, pi2
from pi2jax.exploration import Covariance, Noise, Schedule
from pi2jax.learner_types import (
    COVARIANCE_MODES,
    DECAY_OF,
    OPTIMIZERS,
    REUSE_MODES,
    TRACEABLE,
    Buffer,
    Costs,
    LearnerConfig,
    LearnerState,
    Samples,
    TellMetrics,
)
from pi2jax.types import Policy  # re-exported: pi2jax.learner.Policy

__all__ = [
    "Policy",
    "Samples",
    "Costs",
    "Buffer",
    "Trials",
    "CostsToGo",
    "LearnerState",
    "LearnerConfig",
    "REUSE_MODES",
    "COVARIANCE_MODES",
    "DECAY_OF",
    "OPTIMIZERS",
    "TRACEABLE",
    "Covariance",
    "Noise",
    "Schedule",
    "TellMetrics",
    "expected_costs",
    "broadcast_noise",
    "init",
    "ask",
    "tell",
    "tell_with_metrics",
    "step",
    "check_costs",
    "gather_trials",
    "evaluate_costs",
    "shape_step",
    "goal_step",
    "shape_probabilities",
    "goal_probabilities",
    "covariance_step",
    "refill_buffer",
    "policy_control_cost",
]

def expected_costs(costs: Costs, axis: int = 1) -> Costs:
    """Expected cost of each exploratory motion over contexts (Section IV-B1).

    Args:
        costs: Costs with a context axis, e.g. immediate [K, C, P, T], terminal [K, C, P].
        axis: the context axis.

    Returns:
        Costs without it (immediate [K, P, T], terminal [K, P]); a trial that is not finite
        in any context stays not finite, so it is invalid for the update.
    """
    return jax.tree.map(lambda x: jnp.mean(x, axis=axis), costs)


def _check_shapes(policy: Policy, cfg: LearnerConfig) -> None:
    p, d, b = cfg.n_primitives, cfg.dmp.n_dims, cfg.dmp.n_basis
    for name, (got, want) in {"policy.theta": (policy.theta.shape, (p, d, b)), "policy.goal": (policy.goal.shape, (p, d))}.items():
        if tuple(got) != want:
            raise ValueError(f"{name} has shape {tuple(got)}, expected (P, D[, B]) = {want}")


def broadcast_noise(noise: Noise, cfg: LearnerConfig, dtype: Any = None) -> Noise:
    """Noise magnitudes with both fields [P, D]: a scalar, one value per dimension [D], one
    per primitive [P, 1] or [P, D] (NumPy broadcasting).

    Raises:
        ValueError: a field that does not broadcast to [P, D] (the message names it).
    """
    want = (cfg.n_primitives, cfg.dmp.n_dims)
    out = {}
    for name in Noise._fields:
        x = jnp.asarray(getattr(noise, name), dtype)
        try:
            ok = np.broadcast_shapes(x.shape, want) == want
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(
                f"noise.{name} has shape {tuple(x.shape)}, which does not broadcast to (P, D) = {want} "
                "(give a scalar, [D], [P, 1] or [P, D])"
            )
        out[name] = jnp.broadcast_to(x, want)
    return Noise(**out)


def init(key: jax.Array, policy: Policy, noise: Noise, cfg: LearnerConfig) -> LearnerState:
    """Initial learner state.

    Args:
        key: PRNG key of this session.
        policy: initial parameters (e.g. from ``dmp.fit`` on a demonstration).
        noise: initial exploration magnitudes Sigma_init, each field broadcast to [P, D]
            (:func:`broadcast_noise`: ``Noise(20.0, 0.0)`` explores every shape weight
            with std 20 and no goal).
        cfg: learner settings.

    The state has no zero-size leaf (a plain ``orbax.checkpoint.StandardCheckpointer``
    saves it): without reuse the buffer's trial fields are None, and with ``covariance``
    ``decay`` so is ``covar``.
    """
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
    covar = None
    if cfg.adapts_covariance:
        covar = exploration.initial_covariance(noise, cfg.dmp.n_basis, True, path=cfg.covariance == "csa")
    state = LearnerState(
        policy=policy,
        noise=noise,
        noise_init=noise,
        update=jnp.zeros((), jnp.int32),
        key=key,
        buffer=buffer,
        covar=covar,
    )
    if cfg.optimizer != "pi2":
        from pi2jax import baselines

        state = baselines.init(state, cfg)
    return state


def ask(state: LearnerState, cfg: LearnerConfig) -> tuple[Samples, LearnerState]:
    """Draw K exploratory parameter sets (Eq. 6, 12-13).

    Returns:
        (samples with a leading K axis, state with its key advanced).
    """
    if cfg.optimizer != "pi2":
        from pi2jax import baselines

        return baselines.ask(state, cfg)
    key, k_noise = jax.random.split(state.key)
    if cfg.adapts_covariance:
        eps_theta, eps_goal = exploration.sample_covariance(k_noise, state.covar, cfg.n_trials)
        if cfg.covariance == "levels":  # --- self-setting exploration: K trials at several levels
            m = jnp.asarray(exploration.level_multipliers(cfg.n_trials), eps_theta.dtype)
            eps_theta, eps_goal = eps_theta * m[:, None, None, None], eps_goal * m[:, None, None]
    else:
        eps_theta, eps_goal = exploration.sample_noise(k_noise, state.noise, cfg.n_trials, cfg.dmp.n_basis)
    if not cfg.explores_shape:
        eps_theta = jnp.zeros_like(eps_theta)
    if not cfg.explores_goal:
        eps_goal = jnp.zeros_like(eps_goal)
    eps = Policy(theta=eps_theta, goal=eps_goal)
    explored = jax.tree.map(lambda m, e: m[None] + e, state.policy, eps)
    return Samples(policy=explored, eps=eps), state._replace(key=key)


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


def check_costs(samples: Samples, costs: Costs, cfg: LearnerConfig) -> None:
    """Raise a ValueError naming the expected shape if ``costs`` do not fit ``samples``.

    Expected: immediate [K, P, T], terminal [K, P], with K the samples' trials.
    """
    k, p, t = samples.policy.goal.shape[0], cfg.n_primitives, cfg.dmp.n_steps
    for name, want in (("immediate", (k, p, t)), ("terminal", (k, p))):
        got = tuple(jnp.shape(getattr(costs, name)))
        if got == want:
            continue
        axes = "[K, P, T]" if name == "immediate" else "[K, P]"
        hint = ""
        if len(got) == len(want) - 1 and got == want[:1] + want[2:]:
            hint = f"; the primitive axis P is missing (for one primitive use costs.{name}[:, None])"
        elif len(got) == len(want) + 1:
            hint = "; a context axis C? average it first with learner.expected_costs"
        raise ValueError(f"costs.{name} has shape {got}, expected {axes} = {want}{hint}")


def _flat(policy: Policy) -> jax.Array:
    """[M, P*D*B + P*D] parameters of M trials side by side."""
    k = policy.theta.shape[0]
    return jnp.concatenate([policy.theta.reshape(k, -1), policy.goal.reshape(k, -1)], axis=1)


def _flat_mean(policy: Policy) -> jax.Array:
    """[P*D*B + P*D] one parameter set, flattened as by :func:`_flat`."""
    return _flat(jax.tree.map(lambda x: x[None], policy))[0]


def _flat_std(noise: Noise, n_basis: int) -> jax.Array:
    shape_std = jnp.broadcast_to(noise.shape[..., None], noise.shape.shape + (n_basis,))
    return jnp.concatenate([shape_std.reshape(-1), noise.goal.reshape(-1)])


def _concat(a, b):
    return jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)


def _hyper(value: Any, dtype: Any) -> Any:
    """A hyperparameter of the config as the update uses it: a Python number (or None) as is,
    so that it branches and folds at trace time as a constant; a traced value (a config
    passed to ``jit`` or swept with ``vmap``) or an array as an array of ``dtype``."""
    if value is None or (isinstance(value, numbers.Real) and not isinstance(value, bool)):
        return value
    return jnp.asarray(value, dtype)


def gather_trials(key: jax.Array, state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig) -> Trials:
    """The trials of this update, by ``cfg.reuse``.

    ``none``: the K samples. ``best``: the K samples and the ``n_reuse`` kept ones
    (Section IV-B1). ``importance``: K trials chosen from buffer and samples by importance
    mixing (Section IV-D), kept ones first.

    Args:
        key: PRNG key of the importance mixing (unused otherwise).
        state: learner state (current mean and noise, the buffer).
        samples: the K samples of this update. costs: their costs [K, ...].
        cfg: learner settings.
    """
    new = Trials(samples.policy, costs, pi2.valid_trials(costs.immediate, costs.terminal))
    buf = state.buffer
    kept = Trials(buf.policy, buf.costs, buf.valid)
    if cfg.reuse == "best":
        return _concat(new, kept)
    if cfg.reuse == "importance":
        keep_old, take_new = exploration.importance_mixing(
            key,
            _flat(buf.policy),
            buf.valid,
            _flat_mean(buf.mean),
            _flat_std(buf.noise, cfg.dmp.n_basis),
            _flat(samples.policy),
            _flat_mean(state.policy),
            _flat_std(state.noise, cfg.dmp.n_basis),
            _hyper(cfg.min_refresh, state.policy.theta.dtype),
        )
        chosen = jnp.concatenate([keep_old, take_new])
        idx = jnp.argsort(~chosen, stable=True)[: cfg.n_trials]
        return jax.tree.map(lambda x: x[idx], _concat(kept, new))
    return new


def evaluate_costs(policy: Policy, trials: Policy, costs: Costs, cfg: LearnerConfig) -> CostsToGo:
    """Costs-to-go of a set of trials around ``policy`` (Eq. 7, 17, 19).

    Args:
        policy: current mean (theta [P, D, B], goal [P, D]).
        trials: simulated parameters [M, ...].
        costs: their costs [M, ...].
        cfg: learner settings.
    """
    eps = jax.tree.map(lambda x, m: x - m[None], trials, policy)
    dtype = policy.theta.dtype
    w = dmp.kernels(cfg.dmp, dmp.phase(cfg.dmp)).astype(dtype)  # [T, B]
    r = _hyper(cfg.control_cost, dtype)
    eye = jnp.eye(cfg.dmp.n_basis, dtype=dtype)
    R = r * eye
    if isinstance(r, numbers.Real):  # known now: no control cost term at all for r = 0
        R_proj, with_control = (eye if r == 0 else R), r > 0
    else:  # traced: both cases in one program (R = 0 adds exact zeros)
        R_proj, with_control = jnp.where(r == 0, eye, R), True
    valid = pi2.valid_trials(costs.immediate, costs.terminal)
    immediate = jnp.where(valid[:, None, None], costs.immediate, 0.0)
    terminal = jnp.where(valid[:, None], costs.terminal, 0.0)

    u = pi2.projection_vectors(w, R_proj)  # [T, B]

    def per_primitive(theta_p, eps_p, imm_p, term_p):
        coeff = pi2.noise_coefficients(w, eps_p)  # [M, T, D]
        ctrl = pi2.control_cost(theta_p, u, coeff, R) if with_control else None
        return coeff, pi2.cost_to_go(imm_p, term_p, ctrl)

    coeff, per_step = jax.vmap(per_primitive, in_axes=(0, 1, 1, 1))(
        policy.theta, eps.theta, immediate, terminal
    )  # [P, M, T, D], [P, M, T]
    per_step = jnp.where(valid[None, :, None], per_step, jnp.inf)
    sequence = pi2.sequence_cost_to_go(per_step[:, :, 0].T)  # [M, P]
    return CostsToGo(eps=eps, coeff=coeff, u=u, kernel_w=w, per_step=per_step, sequence=sequence, valid=valid)


def shape_probabilities(ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig) -> jax.Array:
    """Probabilities of the trials for the shape of each primitive.

    ``weighting='pi2'``: per time step from the cost-to-go of each primitive (Eq. 8),
    [P, M, T]. ``pibb``: from each primitive's total cost (its cost-to-go at t = 0), [P, M, 1].
    """
    per_step = ctg.per_step if cfg.weighting == "pi2" else ctg.per_step[:, :, :1]
    h, lam = _hyper(cfg.eliteness, per_step.dtype), _hyper(cfg.temperature, per_step.dtype)
    return jax.vmap(lambda c: pi2.probabilities(c, valid, h, lam))(per_step)


def goal_probabilities(ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig) -> jax.Array:
    """[M, P] probabilities of the trials for the goal of each primitive (Eq. 14 / 20):
    ``greedy`` from each primitive's own total cost, else from the rest of the sequence."""
    goal_ctg = ctg.per_step[:, :, 0].T if cfg.strategy == "greedy" else ctg.sequence  # [M, P]
    h, lam = _hyper(cfg.eliteness, goal_ctg.dtype), _hyper(cfg.temperature, goal_ctg.dtype)
    return pi2.probabilities(goal_ctg, valid, h, lam)


def shape_step(theta: jax.Array, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig) -> jax.Array:
    """Shapes after one update, each primitive from its own cost-to-go: Eq. 8-11
    (``weighting='pi2'``), or ``theta + sum_k P_k eps_k`` with ``P`` from each trial's total
    cost (``pibb``, :func:`pi2.episode_update`).

    Args:
        theta: [P, D, B] current shapes. ctg: costs-to-go of the trials.
        valid: [M] bool, the trials to learn from. cfg: learner settings.

    Returns:
        [P, D, B] ``theta + delta theta``.
    """
    probs = shape_probabilities(ctg, valid, cfg)  # [P, M, T] or [P, M, 1]
    if cfg.weighting == "pibb":
        d_theta = jax.vmap(pi2.episode_update, in_axes=(0, 1))(probs[:, :, 0], ctg.eps.theta)
        return theta + d_theta
    d_theta = jax.vmap(pi2.shape_update, in_axes=(0, None, 0, None))(probs, ctg.u, ctg.coeff, ctg.kernel_w)
    return theta + d_theta  # Eq. 11


def covariance_step(state: LearnerState, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig) -> Covariance:
    """The exploration covariance after one update (PI²-CMA, Stulp & Sigaud 2012).

    Each block is re-estimated from the trials around the mean they were drawn from, with
    the probabilities of the update (:func:`pi2.covariance_estimate`: per time step and
    averaged over time for ``weighting='pi2'``, per trial for ``pibb``; goals from the
    goal probabilities), then filtered and bounded (:func:`exploration.adapted_covariance`).
    A dimension that is not explored (Sigma_init = 0, or its strategy does not learn it)
    keeps its covariance; with no valid trial the covariance is unchanged.

    Args:
        state: learner state before the update. ctg: costs-to-go of the trials.
        valid: [M] bool. cfg: learner settings.
    """
    cov = state.covar
    probs = shape_probabilities(ctg, valid, cfg)  # [P, M, T']
    shape_est = jax.vmap(pi2.covariance_estimate, in_axes=(0, 1))(probs, ctg.eps.theta)  # [P, D, B, B]
    goal_probs = goal_probabilities(ctg, valid, cfg)  # [M, P]
    goal_est = jnp.einsum("mp,mpd->pd", goal_probs, ctg.eps.goal**2)
    covar_init = exploration.initial_covariance(state.noise_init, cfg.dmp.n_basis, True)
    new = exploration.adapted_covariance(
        cov,
        Covariance(shape=shape_est, goal=goal_est),
        covar_init,
        _hyper(cfg.covariance_rate, cov.shape.dtype),
        cfg.covariance in ("diagonal", "levels", "csa"),
        _hyper(cfg.covariance_min, cov.shape.dtype),
        _hyper(cfg.covariance_max, cov.shape.dtype),
    )
    new = Covariance(
        shape=new.shape if cfg.explores_shape else cov.shape,
        goal=new.goal if cfg.explores_goal else cov.goal,
    )
    if cfg.covariance == "csa":  # --- self-setting exploration: cumulative step-size adaptation
        new = _csa_step(state, new, probs, ctg, valid, cfg)
    return jax.tree.map(lambda n, o: jnp.where(jnp.any(valid), n, o), new, cov)


def _csa_step(state: LearnerState, new: Covariance, probs: jax.Array, ctg: CostsToGo, valid: jax.Array,
              cfg: LearnerConfig) -> Covariance:
    """``covariance='csa'``: the re-estimated covariance ``new`` scaled by the step-size
    factor of :func:`exploration.csa_factor`, from this update's change of the mean in units
    of the standard deviations the trials were drawn with (``state.covar``)."""
    cov, policy = state.covar, state.policy
    std_shape = jnp.sqrt(jnp.maximum(jnp.diagonal(cov.shape, axis1=-2, axis2=-1), 0.0))  # [P, D, B]
    std_goal = jnp.sqrt(jnp.maximum(cov.goal, 0.0))  # [P, D]
    d_shape = shape_step(policy.theta, ctg, valid, cfg) - policy.theta if cfg.explores_shape else 0.0 * std_shape
    d_goal = goal_step(policy.goal, ctg, valid, cfg) - policy.goal if cfg.explores_goal else 0.0 * std_goal
    std = jnp.concatenate([std_shape.reshape(-1), std_goal.reshape(-1)])
    explored = jnp.concatenate([jnp.broadcast_to(cfg.explores_shape, (std_shape.size,)),
                                jnp.broadcast_to(cfg.explores_goal, (std_goal.size,))]) & (std > 0)
    step = jnp.concatenate([jnp.reshape(d_shape, -1), jnp.reshape(d_goal, -1)]) / jnp.where(std > 0, std, 1.0)
    w = jnp.mean(probs, axis=(0, 2))  # [M] the trials' probabilities, averaged over P (and T)
    mu_eff = 1.0 / jnp.maximum(jnp.sum(w**2), 1e-30)
    path = jnp.concatenate([cov.path_shape.reshape(-1), cov.path_goal.reshape(-1)])
    path, factor = exploration.csa_factor(path, step, explored, mu_eff)
    n = std_shape.size
    covar_init = exploration.initial_covariance(state.noise_init, cfg.dmp.n_basis, True)
    scaled = exploration.bounded_covariance(
        Covariance(shape=new.shape * factor**2, goal=new.goal * factor**2),
        covar_init,
        _hyper(cfg.covariance_min, cov.shape.dtype),
        _hyper(cfg.covariance_max, cov.shape.dtype),
    )
    return scaled._replace(path_shape=path[:n].reshape(std_shape.shape), path_goal=path[n:].reshape(std_goal.shape))


def goal_step(goal: jax.Array, ctg: CostsToGo, valid: jax.Array, cfg: LearnerConfig) -> jax.Array:
    """(Sub)goals after one update: Eq. 14-16 for ``greedy`` (each primitive's own total
    cost), Eq. 17-22 for ``goal`` and ``sequence`` (cost of the rest of the sequence).

    Args:
        goal: [P, D] current goals. ctg: costs-to-go of the trials.
        valid: [M] bool, the trials to learn from. cfg: learner settings.

    Returns:
        [P, D] ``g + delta g``.
    """
    probs = goal_probabilities(ctg, valid, cfg)  # [M, P], Eq. 14 / 20
    d_goal = jax.vmap(pi2.goal_update, in_axes=(1, 1))(probs, ctg.eps.goal)  # [P, D], Eq. 15 / 21
    return goal + d_goal  # Eq. 16 / 22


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


def tell(state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig) -> LearnerState:
    """One PI² update from the costs of the samples given by :func:`ask`.

    Shapes are updated with Eq. 7-11 from each primitive's own per-step cost-to-go; goals
    with Eq. 14-16 (``greedy``: each primitive's own total cost) or Eq. 17-22 (``goal``,
    ``sequence``: cost of the rest of the sequence). Reused trials keep their costs and are
    re-expressed relative to the current parameters, ``eps' = theta_old + eps - theta``.

    Args:
        state: learner state (the one returned by ``ask``).
        samples: the K samples of this update.
        costs: their costs (immediate [K, P, T], terminal [K, P]), contexts averaged.
        cfg: learner settings.

    With ``cfg.weighting='pibb'`` the shapes are updated from each trial's total cost
    instead (:func:`shape_step`); with ``cfg.covariance`` ``diagonal`` / ``full`` the
    exploration covariance is re-estimated (:func:`covariance_step`) instead of decayed;
    with ``cfg.optimizer`` other than ``pi2`` the update is the baseline's
    (:func:`pi2jax.baselines.tell`).

    Trials with costs that are not finite are left out. If none is valid (e.g. all costs
    NaN), shapes, goals and the covariance stay as they are, while the update count
    advances and the exploration decays; :func:`tell_with_metrics` reports it (``skipped``).

    Returns:
        The next state (update count + 1, noise decayed or covariance adapted, buffer refilled).

    Raises:
        ValueError: if the costs do not have the shapes above.
    """
    return tell_with_metrics(state, samples, costs, cfg)[0]


def tell_with_metrics(
    state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig
) -> tuple[LearnerState, TellMetrics]:
    """:func:`tell`, and what the update saw: how many of its trials were valid, their best
    and mean total cost, and whether it was skipped for want of a valid trial.

    Returns:
        (the state :func:`tell` returns, :class:`TellMetrics` of scalars).
    """
    check_costs(samples, costs, cfg)
    if cfg.optimizer != "pi2":
        from pi2jax import baselines

        return baselines.tell_with_metrics(state, samples, costs, cfg)
    key, k_mix = jax.random.split(state.key)
    trials = gather_trials(k_mix, state, samples, costs, cfg)
    ctg = evaluate_costs(state.policy, trials.policy, trials.costs, cfg)
    valid = ctg.valid & trials.valid
    policy = state.policy
    if cfg.explores_shape:
        policy = policy._replace(theta=shape_step(policy.theta, ctg, valid, cfg))
    if cfg.explores_goal:
        policy = policy._replace(goal=goal_step(policy.goal, ctg, valid, cfg))
    update = state.update + 1
    covar, noise = state.covar, None
    if cfg.adapts_covariance:
        covar = covariance_step(state, ctg, valid, cfg)
        noise = exploration.covariance_noise(covar)
    else:
        noise = exploration.decayed(state.noise_init, cfg.decay, update, cfg.decay_of)
    new = LearnerState(
        policy=policy,
        noise=noise,
        noise_init=state.noise_init,
        update=update,
        key=key,
        buffer=refill_buffer(state, trials, ctg, valid, cfg),
        covar=covar,
        baseline=state.baseline,
    )
    new_valid = pi2.valid_trials(costs.immediate, costs.terminal)
    return new, TellMetrics.of(ctg.sequence[:, 0], valid, new_valid)


def step(state: LearnerState, cost_fn: Callable[[Policy], Costs], cfg: LearnerConfig) -> LearnerState:
    """One whole update: :func:`ask`, ``cost_fn`` on the K samples, :func:`tell`.

    Args:
        state: learner state.
        cost_fn: simulated parameters (Policy [K, ...]) -> their Costs (immediate [K, P, T],
            terminal [K, P]), e.g. a vmapped rollout averaged over contexts.
        cfg: learner settings.
    """
    samples, state = ask(state, cfg)
    return tell(state, samples, cost_fn(samples.policy), cfg)


def policy_control_cost(policy: Policy, cfg: LearnerConfig) -> jax.Array:
    """Control cost of a noise-free trial, ``sum_t 1/2 theta^T R theta`` (Eq. 7 with eps = 0).

    Args:
        policy: theta [P, D, B], goal [P, D].
        cfg: learner settings (``control_cost`` r, ``R = r I``; T steps).

    Returns:
        [P] control cost of each primitive over its T steps.
    """
    per_step = 0.5 * cfg.control_cost * jnp.sum(policy.theta**2, axis=(-1, -2))
    return per_step * cfg.dmp.n_steps
