"""The learner of a config, called with the config: ``init / ask / tell`` over
``LearnerConfig``.

Each function here looks up the learner the config names (:func:`pi2jax.learners.from_config`:
PI² / PI²SEQ by default, PI^BB with ``weighting='pibb'``, PI²-CMA with ``covariance=
'diagonal' | 'full'``, exploration that sets itself with ``covariance='csa'`` (the diagonal
covariance also scaled by cumulative step-size adaptation) or ``'levels'`` (the trials
drawn at several exploration levels), an evosax strategy with ``optimizer='cma_es'``, ...) and calls it
with the config's own hyperparameters, so that code written against the config keeps
working; the learners themselves, as values, are :mod:`pi2jax.learners`. All functions are
jit-able and vmap-able over a leading session axis ``S``::

    state = jax.vmap(lambda k: init(k, policy, noise, cfg))(keys)        # [S, ...]
    samples, state = jax.vmap(lambda s: ask(s, cfg))(state)              # samples [S, K, ...]
    state = jax.vmap(lambda s, x, c: tell(s, x, c, cfg))(state, samples, costs)

or, with a function from the K simulated parameter sets to their costs, ``step(state,
cost_fn, cfg)``. The config is a pytree (:mod:`pi2jax.learner_types`): ``jax.jit(tell)(state,
samples, costs, cfg)`` needs no static argument, and the weighting hyperparameters may be
traced, e.g. ``jax.vmap(lambda h: tell(state, samples, costs, dataclasses.replace(cfg,
eliteness=h)))(hs)`` sweeps h in one program. :func:`tell_with_metrics` also returns what
the update saw (:class:`TellMetrics`). The named steps of the PI² update
(:func:`gather_trials`, :func:`evaluate_costs`, :func:`shape_step`, :func:`goal_step`,
:func:`covariance_step`, :func:`csa_step`, :func:`refill_buffer`) are those of
:mod:`pi2jax.learners.path_integral`, re-exported.

Axis letters: ``S`` sessions, ``K`` trials, ``C`` contexts, ``P`` primitives, ``T`` time
steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

from typing import Any, Callable

from pi2jax import learners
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
from pi2jax.learners.base import broadcast_noise, check_costs, expected_costs, policy_control_cost
from pi2jax.learners.path_integral import (
    CostsToGo,
    Trials,
    covariance_step,
    csa_step,
    evaluate_costs,
    gather_trials,
    goal_probabilities,
    goal_step,
    refill_buffer,
    shape_probabilities,
    shape_step,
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
    "csa_step",
    "refill_buffer",
    "policy_control_cost",
]


def init(key, policy: Policy, noise: Noise, cfg: LearnerConfig) -> Any:
    """Initial state of the learner ``cfg`` names (:func:`pi2jax.learners.from_config`).

    Args:
        key: PRNG key of this session.
        policy: initial parameters (e.g. from ``dmp.fit`` on a demonstration).
        noise: initial exploration magnitudes Sigma_init, each field broadcast to [P, D]
            (:func:`broadcast_noise`: ``Noise(20.0, 0.0)`` explores every shape weight
            with std 20 and no goal).
        cfg: learner settings.

    Returns:
        A :class:`LearnerState` for the PI² family, an
        :class:`~pi2jax.learners.EvosaxState` for the evosax optimizers. Neither has a
        zero-size leaf (a plain ``orbax.checkpoint.StandardCheckpointer`` saves it).
    """
    lrn = learners.from_config(cfg)
    return lrn.init(key, policy, noise, lrn.default_params)


def ask(state, cfg: LearnerConfig) -> tuple[Samples, Any]:
    """Draw K exploratory parameter sets (Eq. 6, 12-13 for the PI² family).

    Returns:
        (samples with a leading K axis, state with its key advanced).
    """
    lrn = learners.from_config(cfg)
    return lrn.ask(state, lrn.default_params)


def tell(state, samples: Samples, costs: Costs, cfg: LearnerConfig) -> Any:
    """One update from the costs of the samples given by :func:`ask`.

    For the PI² family: shapes with Eq. 7-11 from each primitive's own per-step cost-to-go
    (``weighting='pibb'``: from each trial's total cost), goals with Eq. 14-16 (``greedy``)
    or Eq. 17-22 (``goal``, ``sequence``); with ``covariance`` ``diagonal`` / ``full`` /
    ``levels`` / ``csa`` the exploration covariance is re-estimated instead of decayed
    (``csa``: and scaled by cumulative step-size adaptation). With ``optimizer`` other
    than ``pi2``, the evosax strategy's update. Reused trials keep their costs and are
    re-expressed relative to the current parameters.

    Args:
        state: learner state (the one returned by ``ask``).
        samples: the K samples of this update.
        costs: their costs (immediate [K, P, T], terminal [K, P]), contexts averaged.
        cfg: learner settings.

    Trials with costs that are not finite are left out. If none is valid (e.g. all costs
    NaN), shapes, goals and the covariance (an evosax strategy's search distribution) stay
    as they are, while the update count advances and the exploration decays;
    :func:`tell_with_metrics` reports it (``skipped``).

    Raises:
        ValueError: if the costs do not have the shapes above.
    """
    return tell_with_metrics(state, samples, costs, cfg)[0]


def tell_with_metrics(state, samples: Samples, costs: Costs, cfg: LearnerConfig) -> tuple[Any, TellMetrics]:
    """:func:`tell`, and what the update saw: how many of its trials were valid, their best
    and mean total cost, and whether it was skipped for want of a valid trial.

    Returns:
        (the state :func:`tell` returns, :class:`TellMetrics` of scalars).
    """
    lrn = learners.from_config(cfg)
    return lrn.tell(state, samples, costs, lrn.default_params)


def step(state, cost_fn: Callable[[Policy], Costs], cfg: LearnerConfig) -> Any:
    """One whole update: :func:`ask`, ``cost_fn`` on the K samples, :func:`tell`.

    Args:
        state: learner state.
        cost_fn: simulated parameters (Policy [K, ...]) -> their Costs (immediate [K, P, T],
            terminal [K, P]), e.g. a vmapped rollout averaged over contexts.
        cfg: learner settings.
    """
    samples, state = ask(state, cfg)
    return tell(state, samples, cost_fn(samples.policy), cfg)
