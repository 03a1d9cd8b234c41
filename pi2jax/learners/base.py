"""The learner type: a value of pure functions, ``Learner(init, ask, tell, default_params)``.

A learner is built by a constructor from the learner settings (``pi2(cfg)``,
``pibb(cfg)``, ``cma(cfg)``, ..., or your own): the sizes (K, P, D, B, T) and the modes
that fix shapes or branches are closed over, the hyperparameters that may be traced are a
``params`` pytree passed to every call, as evosax passes its ``Params`` and optax's
``inject_hyperparams`` its state. With a PRNG key held in the state::

    lrn = pi2jax.learners.from_config(cfg)            # or pi2jax.learners.pibb(cfg), ...
    params = lrn.default_params
    state = lrn.init(key, policy, noise, params)
    samples, state = lrn.ask(state, params)            # samples.policy [K, ...]: simulate them
    state, metrics = lrn.tell(state, samples, costs, params)

Every function is jit-able and vmap-able (a session axis S over ``state``, a sweep over
``params``). What the trainer reads of a state is :class:`HasPolicy`: ``policy`` (what the
noise-free evaluation runs), ``noise`` (the exploration magnitudes it logs) and ``update``
(the update count it checkpoints by); the rest of a state is the learner's own, saved and
restored by the checkpoints as a pytree.

Axis letters: ``K`` trials, ``P`` primitives, ``T`` time steps, ``D`` DMP dimensions,
``B`` basis functions.
"""

from __future__ import annotations

from typing import Any, Callable, Generic, NamedTuple, Protocol, TypeVar

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax.exploration import Noise
from pi2jax.learner_types import Costs, LearnerConfig, Samples, TellMetrics
from pi2jax.types import Policy

__all__ = [
    "Learner",
    "HasPolicy",
    "Samples",
    "Costs",
    "TellMetrics",
    "broadcast_noise",
    "check_costs",
    "expected_costs",
    "policy_control_cost",
    "total_costs",
]

State = TypeVar("State")
Params = TypeVar("Params")


class HasPolicy(Protocol):
    """What the trainer reads of any learner's state (one session; [S, ...] batched).

    Attributes:
        policy: the current mean parameters (theta [P, D, B], goal [P, D]).
        noise: exploration magnitudes (fields [P, D]), for the logs.
        update: [] int32, updates so far.
    """

    policy: Policy
    noise: Noise
    update: jax.Array


class Learner(NamedTuple, Generic[State, Params]):
    """A learner as a value: four fields, the first three pure functions.

    Attributes:
        init: ``(key, policy, noise, params) -> state``; ``policy`` the initial parameters
            (theta [P, D, B], goal [P, D]), ``noise`` the initial magnitudes Sigma_init
            (fields broadcasting to [P, D]).
        ask: ``(state, params) -> (samples, state)``, the K parameter sets to simulate
            (:class:`Samples`, leading K axis), the state's key advanced.
        tell: ``(state, samples, costs, params) -> (state, TellMetrics)``, one update from
            the costs of those samples (:class:`Costs`: immediate [K, P, T], terminal
            [K, P], contexts averaged).
        default_params: the hyperparameters of the settings it was built from (a pytree:
            pass another with the same structure, traced or swept, to any call).
    """

    init: Callable[[jax.Array, Policy, Noise, Params], State]
    ask: Callable[[State, Params], tuple[Samples, State]]
    tell: Callable[[State, Samples, Costs, Params], tuple[State, TellMetrics]]
    default_params: Params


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


def policy_control_cost(policy: Policy, cfg: LearnerConfig, control_cost: Any = None) -> jax.Array:
    """Control cost of a noise-free trial, ``sum_t 1/2 theta^T R theta`` (Eq. 7 with eps = 0).

    Args:
        policy: theta [P, D, B], goal [P, D].
        cfg: learner settings (``control_cost`` r, ``R = r I``; T steps).
        control_cost: r to use instead of ``cfg.control_cost`` (e.g. a traced one).

    Returns:
        [P] control cost of each primitive over its T steps.
    """
    r = cfg.control_cost if control_cost is None else control_cost
    per_step = 0.5 * r * jnp.sum(policy.theta**2, axis=(-1, -2))
    return per_step * cfg.dmp.n_steps


def total_costs(samples: Samples, costs: Costs, cfg: LearnerConfig, control_cost: Any = None) -> jax.Array:
    """[K] total cost of each trial: every primitive's immediate and terminal costs plus
    the control cost ``T sum 1/2 r |theta|^2`` of its shapes; not finite -> +inf (ranked
    last). The fitness of the black-box learners."""
    total = jnp.sum(costs.immediate, axis=(1, 2)) + jnp.sum(costs.terminal, axis=1)
    total = total + jnp.sum(jax.vmap(lambda p: policy_control_cost(p, cfg, control_cost))(samples.policy), axis=-1)
    return jnp.where(jnp.isfinite(total), total, jnp.inf)
