"""Exploration: noise per group of DMP dimensions, its decay, reuse of the best trials and
importance mixing (paper Sections IV-B1 and IV-D).

Noise magnitudes are standard deviations of a zero-mean Gaussian, constant over a trial
(one draw per trial, as in the reference PI² implementations). They decay as
``sigma_u = gamma^u sigma_init`` with the update count ``u`` (an optax schedule), or by any
other schedule ``u -> multiplier``.
Axis letters: ``K`` trials, ``P`` primitives, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

__all__ = [
    "Noise",
    "group_noise",
    "decay_schedule",
    "decayed",
    "sample_noise",
    "best_indices",
    "log_density",
    "importance_mixing",
]


class Noise(NamedTuple):
    """Exploration magnitudes (standard deviations).

    Attributes:
        shape: [P, D] std of the shape noise, shared by the B weights of a dimension.
        goal: [P, D] std of the goal noise.
    """

    shape: jax.Array
    goal: jax.Array


def group_noise(values: Sequence[float], sizes: Sequence[int]) -> np.ndarray:
    """Per-dimension magnitudes from per-group values, e.g. ``([3., 15., 30.], [3, 4, 4])``
    for position / quaternion / finger dimensions.

    Returns:
        [D] with ``D = sum(sizes)``.
    """
    values, sizes = list(values), list(sizes)
    if len(values) != len(sizes):
        raise ValueError(f"noise has {len(values)} group values but {len(sizes)} group sizes")
    for v in values:
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"noise magnitude must be finite and >= 0, got {v!r}")
    return np.repeat(np.asarray(values, dtype=float), sizes)


def decay_schedule(gamma: float) -> optax.Schedule:
    """``u -> gamma^u`` (Section IV-D: ``Sigma = gamma^u Sigma_init``)."""
    return optax.exponential_decay(init_value=1.0, transition_steps=1, decay_rate=gamma)


def decayed(noise_init: Noise, decay: float | optax.Schedule, update: jax.Array) -> Noise:
    """Noise magnitudes after ``update`` updates.

    Args:
        noise_init: initial magnitudes Sigma_init (fields [P, D]).
        decay: gamma (``Sigma = gamma^u Sigma_init``), or a schedule ``u -> multiplier``.
        update: [] the update count u.
    """
    f = jnp.asarray((decay if callable(decay) else decay_schedule(decay))(update))
    return jax.tree.map(lambda x: x * f.astype(x.dtype), noise_init)


def sample_noise(key: jax.Array, noise: Noise, n: int, n_basis: int) -> tuple[jax.Array, jax.Array]:
    """Draw exploration for ``n`` trials.

    Args:
        key: PRNG key.
        noise: magnitudes, fields [P, D].
        n: number of trials K.
        n_basis: B.

    Returns:
        (eps_theta [K, P, D, B], eps_goal [K, P, D]).
    """
    k_theta, k_goal = jax.random.split(key)
    p, d = noise.shape.shape
    dtype = noise.shape.dtype
    eps_theta = jax.random.normal(k_theta, (n, p, d, n_basis), dtype) * noise.shape[None, :, :, None]
    eps_goal = jax.random.normal(k_goal, (n, p, d), dtype) * noise.goal[None]
    return eps_theta, eps_goal


def best_indices(total_cost: jax.Array, valid: jax.Array, n: int) -> jax.Array:
    """Indices of the ``n`` lowest-cost valid trials (invalid ones sort last).

    Args:
        total_cost: [K]. valid: [K] bool. n: how many to keep.

    Returns:
        [n] int indices.
    """
    key = jnp.where(valid & jnp.isfinite(total_cost), total_cost, jnp.inf)
    return jnp.argsort(key, stable=True)[:n]


def log_density(z: jax.Array, mean: jax.Array, std: jax.Array, dims: jax.Array) -> jax.Array:
    """Log density (up to a constant) of a diagonal Gaussian over the dims where ``dims``.

    Args:
        z: [K, N] samples. mean: [N]. std: [N]. dims: [N] bool, the explored dimensions.

    Returns:
        [K].
    """
    safe = jnp.where(dims, std, 1.0)
    q = jnp.where(dims, ((z - mean) / safe) ** 2 + 2 * jnp.log(safe), 0.0)
    return -0.5 * jnp.sum(q, axis=-1)


def importance_mixing(
    key: jax.Array,
    z_old: jax.Array,
    valid_old: jax.Array,
    mean_old: jax.Array,
    std_old: jax.Array,
    z_new: jax.Array,
    mean_new: jax.Array,
    std_new: jax.Array,
    min_refresh: float = 0.01,
) -> tuple[jax.Array, jax.Array]:
    """Importance mixing (Sun et al. 2009; recommended in the paper's Section IV-D).

    Old sample ``z`` is kept with probability ``min(1, (1 - a) p_new(z) / p_old(z))``; new
    candidates (drawn from ``p_new``) are taken in order, each accepted with probability
    ``max(a, 1 - p_old(z) / p_new(z))``, until the set again has K members; if too few
    candidates are accepted the remaining slots take the first rejected candidates. Every
    candidate is simulated anyway (fixed shapes under ``jit``), so what this buys is a
    sample set distributed as ``p_new`` that reuses old evaluations, not saved compute.

    Args:
        key: PRNG key.
        z_old: [K, N] previous samples (flattened parameters). valid_old: [K] bool.
        mean_old, std_old: [N] the distribution they were drawn from.
        z_new: [K, N] new candidates. mean_new, std_new: [N] their distribution.
        min_refresh: the minimal refresh rate ``a`` in (0, 1].

    Returns:
        (keep_old [K] bool, take_new [K] bool) with ``keep_old.sum() + take_new.sum() == K``.
    """
    k = z_new.shape[0]
    k_old, k_new = jax.random.split(key)
    dims = (std_old > 0) & (std_new > 0)
    lr_old = log_density(z_old, mean_new, std_new, dims) - log_density(z_old, mean_old, std_old, dims)
    p_keep = jnp.minimum(1.0, (1.0 - min_refresh) * jnp.exp(jnp.minimum(lr_old, 50.0)))
    keep_old = valid_old & (jax.random.uniform(k_old, (z_old.shape[0],)) < p_keep)
    keep_old = keep_old & (jnp.cumsum(keep_old) <= k)
    lr_new = log_density(z_new, mean_old, std_old, dims) - log_density(z_new, mean_new, std_new, dims)
    p_take = jnp.maximum(min_refresh, 1.0 - jnp.exp(jnp.minimum(lr_new, 50.0)))
    accepted = jax.random.uniform(k_new, (k,)) < p_take
    order = jnp.where(accepted, 0, k) + jnp.arange(k)  # accepted first, then the rest, in order
    rank = jnp.argsort(jnp.argsort(order))
    take_new = rank < (k - jnp.sum(keep_old))
    return keep_old, take_new
