"""Black-box baselines over the learner's policy parameters: evosax evolution strategies
behind the learner's own ``init / ask / tell`` (``LearnerConfig.optimizer``).

``optimizer='cma_es'`` (or ``sep_cma_es``, ``simple_es``) hands every update to that evosax
strategy (the ``baselines`` extra: ``pip install -e ".[baselines]"``). It searches the
parameters the strategy explores (``shape``: the P*D*B shape weights, ``goal``: the P*D
goals, both for ``greedy`` / ``sequence``) in coordinates scaled by Sigma_init, ``x = x_0 +
sigma_init * z``, with ``std_init = 1``: the initial search distribution is the learner's
own ``N(x_0, diag(sigma_init^2))``, and noise groups with other units keep their ratio.
Each trial's fitness is its total cost (every primitive, control cost included). A
parameter with ``sigma_init = 0`` never moves.

Everything else of the learner stays: the state is a :class:`~pi2jax.learner.LearnerState`
(``policy`` is the strategy's mean, ``noise`` its magnitudes for the logs, ``baseline`` the
evosax state), so the trainer, batching over sessions, checkpoints and resume work
unchanged, from any config (``learner.optimizer: cma_es``). Axis letters: ``K`` trials,
``P`` primitives, ``D`` DMP dimensions, ``B`` basis functions, ``N`` searched parameters.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from pi2jax.learner_types import Costs, LearnerConfig, LearnerState, Samples, TellMetrics
from pi2jax.types import Policy

__all__ = ["EVOSAX_NAMES", "strategy", "flatten", "unflatten", "init", "ask", "tell", "tell_with_metrics", "total_costs"]

EVOSAX_NAMES = {"cma_es": "CMA_ES", "sep_cma_es": "Sep_CMA_ES", "simple_es": "SimpleES"}
"""``LearnerConfig.optimizer`` -> the evosax class it runs."""


@functools.lru_cache(maxsize=None)
def strategy(name: str, n_trials: int, n_params: int):
    """The evosax strategy ``name`` (a key of :data:`EVOSAX_NAMES`) for K trials over N
    parameters (cached: evosax jits its methods per instance)."""
    try:
        import evosax.algorithms as algorithms
    except ImportError as e:
        raise ImportError(
            f"optimizer={name!r} needs evosax: pip install -e \".[baselines]\" -c constraints.txt (or pip install evosax)"
        ) from e
    cls = getattr(algorithms, EVOSAX_NAMES[name])
    with jax.ensure_compile_time_eval():  # its constructor makes arrays: concrete, even when first built under jit
        return cls(population_size=n_trials, solution=jnp.zeros((n_params,)))


def _parts(cfg: LearnerConfig) -> tuple[bool, bool]:
    return cfg.explores_shape, cfg.explores_goal


def flatten(policy: Policy, cfg: LearnerConfig) -> jax.Array:
    """[..., N] the searched parameters of ``policy`` (theta [..., P, D, B], goal [..., P, D]):
    the vector the evosax strategies search over (theta and / or goal, as ``cfg`` explores
    them), any leading axes kept."""
    shape, goal = _parts(cfg)
    lead = policy.goal.shape[:-2]
    out = []
    if shape:
        out.append(policy.theta.reshape(lead + (-1,)))
    if goal:
        out.append(policy.goal.reshape(lead + (-1,)))
    return jnp.concatenate(out, axis=-1)


def unflatten(x: jax.Array, like: Policy, cfg: LearnerConfig) -> Policy:
    """Inverse of :func:`flatten`, with the fields not searched taken from ``like`` (no K axis)."""
    shape, goal = _parts(cfg)
    lead = x.shape[:-1]
    n_theta = like.theta.size if shape else 0
    theta = x[..., :n_theta].reshape(lead + like.theta.shape) if shape else jnp.broadcast_to(like.theta, lead + like.theta.shape)
    goal_ = x[..., n_theta:].reshape(lead + like.goal.shape) if goal else jnp.broadcast_to(like.goal, lead + like.goal.shape)
    return Policy(theta=theta, goal=goal_)


def _scale(state: LearnerState, cfg: LearnerConfig) -> jax.Array:
    """[N] sigma_init of every searched parameter."""
    b = cfg.dmp.n_basis
    theta_std = jnp.broadcast_to(state.noise_init.shape[..., None], state.noise_init.shape.shape + (b,))
    return flatten(Policy(theta=theta_std, goal=state.noise_init.goal), cfg)


def _origin(state: LearnerState) -> Policy:
    """x_0: the initial policy, kept in the buffer's ``mean`` (reuse ``none`` never changes it)."""
    return state.buffer.mean


def _mean_policy(es_state, state: LearnerState, cfg: LearnerConfig) -> Policy:
    x0 = _origin(state)
    return unflatten(flatten(x0, cfg) + _scale(state, cfg) * es_state.mean, x0, cfg)


def _noise(es_state, state: LearnerState, cfg: LearnerConfig):
    """Magnitudes [P, D] of the search distribution (for logs): per dimension, the root of
    the mean variance of its parameters."""
    std = jnp.broadcast_to(es_state.std, es_state.mean.shape)
    C = getattr(es_state, "C", None)  # CMA_ES: [N, N]; Sep_CMA_ES: [N] variances; SimpleES: none
    if C is not None:
        std = std * jnp.sqrt(jnp.diagonal(C) if C.ndim == 2 else C)
    std = std * _scale(state, cfg)
    flat_std = unflatten(std, Policy(theta=jnp.zeros_like(state.policy.theta), goal=jnp.zeros_like(state.policy.goal)), cfg)
    shape, goal = _parts(cfg)
    return state.noise._replace(
        shape=jnp.sqrt(jnp.mean(flat_std.theta**2, axis=-1)) if shape else state.noise.shape,
        goal=flat_std.goal if goal else state.noise.goal,
    )


def init(state: LearnerState, cfg: LearnerConfig) -> LearnerState:
    """Add the evosax state to a freshly initialised learner state (mean ``z = 0``, std 1)."""
    n = _scale(state, cfg).shape[0]
    es = strategy(cfg.optimizer, cfg.n_trials, n)
    key, k_init = jax.random.split(state.key)
    params = es.default_params
    es_state = es.init(k_init, jnp.zeros((n,), state.policy.theta.dtype), params)
    return state._replace(key=key, baseline=es_state)


def ask(state: LearnerState, cfg: LearnerConfig) -> tuple[Samples, LearnerState]:
    """K parameter sets drawn by the strategy (its ``ask``)."""
    n = _scale(state, cfg).shape[0]
    es = strategy(cfg.optimizer, cfg.n_trials, n)
    key, k_ask = jax.random.split(state.key)
    z, es_state = es.ask(k_ask, state.baseline, es.default_params)  # [K, N]
    x0 = _origin(state)
    explored = unflatten(flatten(x0, cfg)[None] + _scale(state, cfg) * z, x0, cfg)
    eps = jax.tree.map(lambda x, m: x - m[None], explored, state.policy)
    return Samples(policy=explored, eps=eps), state._replace(key=key, baseline=es_state)


def total_costs(samples: Samples, costs: Costs, cfg: LearnerConfig) -> jax.Array:
    """[K] fitness of each trial: its total cost over every primitive, plus the control
    cost ``T sum 1/2 r |theta|^2`` of its shapes; not finite -> +inf (ranked last)."""
    from pi2jax.learner import policy_control_cost

    total = jnp.sum(costs.immediate, axis=(1, 2)) + jnp.sum(costs.terminal, axis=1)
    total = total + jnp.sum(jax.vmap(lambda p: policy_control_cost(p, cfg))(samples.policy), axis=-1)
    return jnp.where(jnp.isfinite(total), total, jnp.inf)


def tell(state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig) -> LearnerState:
    """The strategy's ``tell`` with each trial's total cost; the mean becomes ``policy``.
    With no finite cost the search distribution (mean, magnitudes, strategy state) is kept
    and only the update count and key advance, as the PI² learner keeps its parameters."""
    return tell_with_metrics(state, samples, costs, cfg)[0]


def tell_with_metrics(
    state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig
) -> tuple[LearnerState, TellMetrics]:
    """:func:`tell` and its :class:`~pi2jax.learner_types.TellMetrics` (the K trials' fitness)."""
    scale = _scale(state, cfg)
    n = scale.shape[0]
    es = strategy(cfg.optimizer, cfg.n_trials, n)
    key, k_tell = jax.random.split(state.key)
    x0 = flatten(_origin(state), cfg)
    safe = jnp.where(scale > 0, scale, 1.0)
    z = jnp.where(scale > 0, (flatten(samples.policy, cfg) - x0) / safe, state.baseline.mean)  # [K, N]
    fitness = total_costs(samples, costs, cfg)
    valid = jnp.isfinite(fitness)
    es_state, _ = es.tell(k_tell, z, fitness, state.baseline, es.default_params)
    es_state = jax.tree.map(lambda a, b: jnp.where(jnp.any(valid), a, b), es_state, state.baseline)
    new = state._replace(key=key, baseline=es_state, update=state.update + 1)
    new = new._replace(policy=_mean_policy(es_state, new, cfg), noise=_noise(es_state, new, cfg))
    return new, TellMetrics.of(fitness, valid, valid)
