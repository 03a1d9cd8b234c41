"""Exploration: noise per group of DMP dimensions, its decay, reuse of the best trials and
importance mixing (paper Sections IV-B1 and IV-D), and, beyond the paper, an exploration
covariance adapted on-line (PI²-CMA, Stulp & Sigaud 2012; the remedy the paper's Sec. IV-D
names for the choice of gamma).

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
    "COVARIANCE_MODES",
    "Covariance",
    "initial_covariance",
    "covariance_noise",
    "sample_covariance",
    "adapted_covariance",
]

COVARIANCE_MODES = ("decay", "diagonal", "full")
"""How the exploration magnitude evolves: ``decay`` (the paper, ``gamma^u Sigma_init``),
``diagonal`` or ``full`` (re-estimated from the weighted trials every update, PI²-CMA)."""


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


class Covariance(NamedTuple):
    """Adapted exploration covariance, block-diagonal: one block per primitive and DMP
    dimension (the B shape weights of that dimension, and its goal).

    Without adaptation (``covariance='decay'``) both fields are empty (B = 0, D = 0 in the
    shapes below): the state has no covariance to store or checkpoint.

    Attributes:
        shape: [P, D, B, B] covariance of the shape noise of each dimension (diagonal in
            ``diagonal`` mode).
        goal: [P, D] variance of the goal noise.
    """

    shape: jax.Array
    goal: jax.Array


def initial_covariance(noise: Noise, n_basis: int, adapt: bool) -> Covariance:
    """``Sigma_init``: ``diag(sigma^2)`` per block from the magnitudes ``noise`` ([P, D]), or
    empty fields (``adapt`` False)."""
    p, d = noise.shape.shape
    dtype = noise.shape.dtype
    if not adapt:
        return Covariance(shape=jnp.zeros((p, d, 0, 0), dtype), goal=jnp.zeros((p, 0), dtype))
    eye = jnp.eye(n_basis, dtype=dtype)
    return Covariance(shape=noise.shape[..., None, None] ** 2 * eye, goal=noise.goal**2)


def covariance_noise(covar: Covariance) -> Noise:
    """Magnitudes [P, D] of an adapted covariance (for logs): the root of the mean variance
    of the B shape weights of each dimension, and the goal's standard deviation."""
    diag = jnp.diagonal(covar.shape, axis1=-2, axis2=-1)  # [P, D, B]
    return Noise(shape=jnp.sqrt(jnp.mean(diag, axis=-1)), goal=jnp.sqrt(covar.goal))


def sample_covariance(key: jax.Array, covar: Covariance, n: int) -> tuple[jax.Array, jax.Array]:
    """Draw exploration for ``n`` trials from an adapted covariance.

    ``eps = C^(1/2) z`` with the symmetric root ``C^(1/2) = V sqrt(Lambda) V^T`` of each block:
    unlike a Cholesky factor it exists for a singular block (a dimension that is not
    explored samples zeros), and unlike ``V sqrt(Lambda)`` it does not depend on the signs
    or the basis the eigensolver picks, so jit, vmap and eager runs draw the same samples.

    Args:
        key: PRNG key. covar: shape [P, D, B, B], goal [P, D]. n: number of trials K.

    Returns:
        (eps_theta [K, P, D, B], eps_goal [K, P, D]).
    """
    k_theta, k_goal = jax.random.split(key)
    p, d, b, _ = covar.shape.shape
    dtype = covar.shape.dtype
    lam, vec = jnp.linalg.eigh(covar.shape)  # [P, D, B], [P, D, B, B]
    factor = jnp.einsum("...bi,...i,...ci->...bc", vec, jnp.sqrt(jnp.maximum(lam, 0.0)), vec)
    z = jax.random.normal(k_theta, (n, p, d, b), dtype)
    eps_theta = jnp.einsum("pdbc,kpdc->kpdb", factor, z)
    eps_goal = jax.random.normal(k_goal, (n, p, d), dtype) * jnp.sqrt(covar.goal)[None]
    return eps_theta, eps_goal


def _bounded(c: jax.Array, var_init: jax.Array, low: float, high: float | None) -> jax.Array:
    """Bound the diagonal of covariance blocks ``c`` [..., B, B] to ``[low^2, high^2] var_init``
    ([..., B]): below, the diagonal is raised (stays positive semi-definite); above, row and
    column are scaled down together (``S C S``, S diagonal: the correlations are kept)."""
    eye = jnp.eye(c.shape[-1], dtype=c.dtype)
    diag = jnp.diagonal(c, axis1=-2, axis2=-1)
    c = c + eye * jnp.maximum(low**2 * var_init - diag, 0.0)[..., None, :]
    if high is None:
        return c
    diag = jnp.diagonal(c, axis1=-2, axis2=-1)
    cap = high**2 * var_init
    scale = jnp.where(diag > cap, jnp.sqrt(cap / jnp.where(diag > 0, diag, 1.0)), 1.0)
    return c * scale[..., :, None] * scale[..., None, :]


def adapted_covariance(
    covar: Covariance,
    estimate: Covariance,
    covar_init: Covariance,
    rate: float = 1.0,
    diagonal: bool = False,
    low: float = 0.0,
    high: float | None = None,
) -> Covariance:
    """The covariance after one update, from the weighted estimate of this update's trials
    (dmpbbo's ``UpdaterCovarAdaptation``; PI²-CMA, Stulp & Sigaud 2012):

    * ``diagonal``: off-diagonal entries of the estimate are dropped;
    * low-pass filter ``C = (1 - rate) C_old + rate C_new``;
    * the diagonal is kept in ``[low^2, high^2] Sigma_init`` (see :func:`_bounded`), so that
      exploration neither vanishes before ``low Sigma_init`` nor grows past ``high Sigma_init``.

    Args:
        covar: current covariance. estimate: ``sum_k P_k eps_k eps_k^T`` of this update
            (:func:`pi2jax.pi2.covariance_estimate`). covar_init: ``Sigma_init``.
        rate: learning rate in (0, 1]. diagonal: drop the correlations.
        low: lower bound relative to the initial standard deviation (0: none).
        high: upper bound relative to it, or None.
    """
    shape = estimate.shape
    if diagonal:
        shape = shape * jnp.eye(shape.shape[-1], dtype=shape.dtype)
    shape = (1.0 - rate) * covar.shape + rate * shape
    goal = (1.0 - rate) * covar.goal + rate * estimate.goal
    var_init = jnp.diagonal(covar_init.shape, axis1=-2, axis2=-1)
    shape = _bounded(shape, var_init, low, high)
    goal = _bounded(goal[..., None, None], covar_init.goal[..., None], low, high)[..., 0, 0]
    return Covariance(shape=shape, goal=goal)
