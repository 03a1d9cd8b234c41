"""evosax evolution strategies as learners over the policy parameters: :func:`cma`
(CMA_ES), :func:`sep_cma` (Sep_CMA_ES), :func:`simple_es` (SimpleES), or any evosax
algorithm by name with :func:`evosax_learner` (the ``baselines`` extra: ``pip install -e
".[baselines]"``).

The strategy searches the parameters the PI²SEQ strategy explores (``shape``: the P*D*B
shape weights, ``goal``: the P*D goals, both for ``greedy`` / ``sequence``) in coordinates
scaled by Sigma_init, ``x = x_0 + sigma_init * z``, with ``std_init = 1``: the initial
search distribution is the learner's own ``N(x_0, diag(sigma_init^2))``, and noise groups
with other units keep their ratio. Each trial's fitness is its total cost (every
primitive, control cost included, :func:`~pi2jax.learners.base.total_costs`). A parameter
with ``sigma_init = 0`` never moves. The params are the strategy's own (its
``default_params``).

Axis letters: ``K`` trials, ``P`` primitives, ``D`` DMP dimensions, ``B`` basis functions,
``N`` searched parameters.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from pi2jax.exploration import Noise
from pi2jax.learner_types import Costs, LearnerConfig, Samples, TellMetrics
from pi2jax.learners.base import Learner, broadcast_noise, check_costs, total_costs
from pi2jax.types import Policy

__all__ = ["EVOSAX_NAMES", "EvosaxState", "strategy", "flatten", "unflatten", "evosax_learner", "cma", "sep_cma",
           "simple_es"]

EVOSAX_NAMES = {"cma_es": "CMA_ES", "sep_cma_es": "Sep_CMA_ES", "simple_es": "SimpleES"}
"""``LearnerConfig.optimizer`` -> the evosax class it runs."""


class EvosaxState(NamedTuple):
    """State of one session of an evosax learner.

    Attributes:
        policy: the strategy's mean as parameters (theta [P, D, B], goal [P, D]).
        noise: magnitudes [P, D] of its search distribution (for the logs).
        noise_init: Sigma_init (fields [P, D]), the scale of the search coordinates.
        origin: x_0, the initial policy (the search coordinates' origin).
        update: [] int32, updates so far.
        key: PRNG key.
        es: the evosax strategy's own state (its ``State`` dataclass: mean [N], std, ...).
    """

    policy: Policy
    noise: Noise
    noise_init: Noise
    origin: Policy
    update: jax.Array
    key: jax.Array
    es: Any


@functools.lru_cache(maxsize=None)
def strategy(name: str, n_trials: int, n_params: int):
    """The evosax strategy ``name`` (a key of :data:`EVOSAX_NAMES`, or an evosax class name)
    for K trials over N parameters (cached: evosax jits its methods per instance)."""
    try:
        import evosax.algorithms as algorithms
    except ImportError as e:
        raise ImportError(
            f"optimizer={name!r} needs evosax: pip install -e \".[baselines]\" -c constraints.txt (or pip install evosax)"
        ) from e
    cls_name = EVOSAX_NAMES.get(name, name)
    if not hasattr(algorithms, cls_name):
        raise ValueError(f"evosax has no algorithm {cls_name!r} (known here: {sorted(EVOSAX_NAMES)})")
    cls = getattr(algorithms, cls_name)
    with jax.ensure_compile_time_eval():  # its constructor makes arrays: concrete, even when first built under jit
        return cls(population_size=n_trials, solution=jnp.zeros((n_params,)))


def flatten(policy: Policy, cfg: LearnerConfig) -> jax.Array:
    """[..., N] the searched parameters of ``policy`` (theta [..., P, D, B], goal [..., P, D]):
    the vector the evosax strategies search over (theta and / or goal, as ``cfg`` explores
    them), any leading axes kept."""
    lead = policy.goal.shape[:-2]
    out = []
    if cfg.explores_shape:
        out.append(policy.theta.reshape(lead + (-1,)))
    if cfg.explores_goal:
        out.append(policy.goal.reshape(lead + (-1,)))
    return jnp.concatenate(out, axis=-1)


def unflatten(x: jax.Array, like: Policy, cfg: LearnerConfig) -> Policy:
    """Inverse of :func:`flatten`, with the fields not searched taken from ``like`` (no K axis)."""
    shape, goal = cfg.explores_shape, cfg.explores_goal
    lead = x.shape[:-1]
    n_theta = like.theta.size if shape else 0
    theta = x[..., :n_theta].reshape(lead + like.theta.shape) if shape else jnp.broadcast_to(like.theta, lead + like.theta.shape)
    goal_ = x[..., n_theta:].reshape(lead + like.goal.shape) if goal else jnp.broadcast_to(like.goal, lead + like.goal.shape)
    return Policy(theta=theta, goal=goal_)


def _scale(noise_init: Noise, cfg: LearnerConfig) -> jax.Array:
    """[N] sigma_init of every searched parameter."""
    b = cfg.dmp.n_basis
    theta_std = jnp.broadcast_to(noise_init.shape[..., None], noise_init.shape.shape + (b,))
    return flatten(Policy(theta=theta_std, goal=noise_init.goal), cfg)


def _mean_policy(es_state, state: EvosaxState, cfg: LearnerConfig) -> Policy:
    x0 = state.origin
    return unflatten(flatten(x0, cfg) + _scale(state.noise_init, cfg) * es_state.mean, x0, cfg)


def _noise(es_state, state: EvosaxState, cfg: LearnerConfig) -> Noise:
    """Magnitudes [P, D] of the search distribution (for logs): per dimension, the root of
    the mean variance of its parameters."""
    std = jnp.broadcast_to(es_state.std, es_state.mean.shape)
    C = getattr(es_state, "C", None)  # CMA_ES: [N, N]; Sep_CMA_ES: [N] variances; SimpleES: none
    if C is not None:
        std = std * jnp.sqrt(jnp.diagonal(C) if C.ndim == 2 else C)
    std = std * _scale(state.noise_init, cfg)
    flat_std = unflatten(std, Policy(theta=jnp.zeros_like(state.policy.theta), goal=jnp.zeros_like(state.policy.goal)), cfg)
    return state.noise._replace(
        shape=jnp.sqrt(jnp.mean(flat_std.theta**2, axis=-1)) if cfg.explores_shape else state.noise.shape,
        goal=flat_std.goal if cfg.explores_goal else state.noise.goal,
    )


def evosax_learner(cfg: LearnerConfig, name: str) -> Learner[EvosaxState, Any]:
    """The evosax algorithm ``name`` (``cma_es``, ``sep_cma_es``, ``simple_es`` or an evosax
    class name) as a learner over the parameters ``cfg`` explores.

    Raises:
        ValueError: ``cfg`` reuses trials or adapts a covariance (the strategy adapts its own
            search distribution), or evosax has no such algorithm.
        ImportError: evosax is not installed (names the extra).
    """
    if cfg.reuse != "none" or cfg.adapts_covariance or cfg.weighting != "pi2":
        raise ValueError(
            f"optimizer={name!r} adapts its own search distribution: it needs reuse='none', "
            "covariance='decay' and weighting='pi2' (the defaults)"
        )
    n = int(cfg.explores_shape) * cfg.n_primitives * cfg.dmp.n_dims * cfg.dmp.n_basis \
        + int(cfg.explores_goal) * cfg.n_primitives * cfg.dmp.n_dims
    es = strategy(name, cfg.n_trials, n)

    def init(key, policy, noise, params) -> EvosaxState:
        policy = jax.tree.map(jnp.asarray, policy)
        noise = broadcast_noise(noise, cfg, policy.theta.dtype)
        key, k_init = jax.random.split(key)
        es_state = es.init(k_init, jnp.zeros((n,), policy.theta.dtype), params)
        return EvosaxState(policy=policy, noise=noise, noise_init=noise, origin=policy,
                           update=jnp.zeros((), jnp.int32), key=key, es=es_state)

    def ask(state: EvosaxState, params) -> tuple[Samples, EvosaxState]:
        key, k_ask = jax.random.split(state.key)
        z, es_state = es.ask(k_ask, state.es, params)  # [K, N]
        x0 = state.origin
        explored = unflatten(flatten(x0, cfg)[None] + _scale(state.noise_init, cfg) * z, x0, cfg)
        eps = jax.tree.map(lambda x, m: x - m[None], explored, state.policy)
        return Samples(policy=explored, eps=eps), state._replace(key=key, es=es_state)

    def tell(state: EvosaxState, samples: Samples, costs: Costs, params) -> tuple[EvosaxState, TellMetrics]:
        """The strategy's ``tell`` with each trial's total cost; the mean becomes ``policy``.
        With no finite cost the search distribution (mean, magnitudes, strategy state) is
        kept and only the update count and key advance."""
        check_costs(samples, costs, cfg)
        scale = _scale(state.noise_init, cfg)
        key, k_tell = jax.random.split(state.key)
        x0 = flatten(state.origin, cfg)
        safe = jnp.where(scale > 0, scale, 1.0)
        z = jnp.where(scale > 0, (flatten(samples.policy, cfg) - x0) / safe, state.es.mean)  # [K, N]
        fitness = total_costs(samples, costs, cfg)
        valid = jnp.isfinite(fitness)
        es_state, _ = es.tell(k_tell, z, fitness, state.es, params)
        es_state = jax.tree.map(lambda a, b: jnp.where(jnp.any(valid), a, b), es_state, state.es)
        new = state._replace(key=key, es=es_state, update=state.update + 1)
        new = new._replace(policy=_mean_policy(es_state, new, cfg), noise=_noise(es_state, new, cfg))
        return new, TellMetrics.of(fitness, valid, valid)

    return Learner(init=init, ask=ask, tell=tell, default_params=es.default_params)


def cma(cfg: LearnerConfig) -> Learner[EvosaxState, Any]:
    """CMA-ES (evosax ``CMA_ES``) over the explored parameters."""
    return evosax_learner(cfg, "cma_es")


def sep_cma(cfg: LearnerConfig) -> Learner[EvosaxState, Any]:
    """Separable CMA-ES (evosax ``Sep_CMA_ES``, a diagonal covariance)."""
    return evosax_learner(cfg, "sep_cma_es")


def simple_es(cfg: LearnerConfig) -> Learner[EvosaxState, Any]:
    """evosax ``SimpleES`` (an isotropic Gaussian, weighted recombination)."""
    return evosax_learner(cfg, "simple_es")
