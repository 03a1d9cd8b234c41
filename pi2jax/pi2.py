"""PI² update rules for one primitive and for sequences of primitives (PI²SEQ).

Every function here is one equation (or a small group) of the paper, written for one
learning session and batched by the caller with ``vmap``. Axis letters: ``K`` trials,
``P`` primitives, ``T`` time steps, ``D`` DMP dimensions, ``B`` basis functions.
The paper's cost-to-go S and probabilities P are named ``ctg`` and ``probs`` in code, as
``S`` (sessions) and ``P`` (primitives) are axis letters.

Trials whose costs are not finite (NaN/Inf, e.g. a physics blow-up) are invalid: they
get probability 0 at every time step, so an update never becomes NaN, and if every
trial is invalid the update is zero (parameters unchanged).
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp

__all__ = [
    "STRATEGIES",
    "Strategy",
    "valid_trials",
    "projection_vectors",
    "noise_coefficients",
    "projected_noise",
    "control_cost",
    "cost_to_go",
    "probabilities",
    "shape_update",
    "shape_update_matrices",
    "shape_update_covariance",
    "goal_update",
    "sequence_cost_to_go",
    "WEIGHTINGS",
    "episode_update",
    "covariance_estimate",
]

WEIGHTINGS: tuple[str, ...] = ("pi2", "pibb")
"""How the shape update weighs the trials:

* ``pi2``: per time step, from the cost-to-go of each step, projected and averaged over
  time (Eq. 7-11, the paper);
* ``pibb``: per trial, from its total cost (the cost-to-go at t = 0): PI^BB, Stulp & Sigaud
  2013, "Robot skill learning: from reinforcement learning to evolution strategies",
  ``delta theta = sum_k P_k eps_k`` with ``P`` of Eq. 8 on the total costs.
Goal updates use total costs in both (Eq. 14-16, 17-22 are already episode-based).
"""

Strategy = Literal["shape", "goal", "greedy", "sequence"]
STRATEGIES: tuple[str, ...] = ("shape", "goal", "greedy", "sequence")
"""Learning strategies of Section V-C2:

* ``shape``: only shape parameters, each primitive w.r.t. its own cost-to-go (Eq. 7-11).
* ``goal``: only (sub)goals, w.r.t. the cost of the rest of the sequence (Eq. 17-22).
* ``greedy``: shape and goal of each primitive w.r.t. that primitive's own cost (Eq. 14-16).
* ``sequence``: PI²SEQ, shape w.r.t. each primitive's cost, subgoals w.r.t. the rest of
  the sequence (Eq. 17-22).
For a single primitive, ``greedy`` and ``sequence`` coincide (goal and shape learning).
"""


def valid_trials(immediate: jax.Array, terminal: jax.Array) -> jax.Array:
    """Which trials have only finite costs.

    Args:
        immediate: [K, ...] immediate costs. terminal: [K, ...] terminal costs.

    Returns:
        [K] bool.
    """
    k = immediate.shape[0]
    return jnp.all(jnp.isfinite(immediate.reshape(k, -1)), axis=1) & jnp.all(
        jnp.isfinite(terminal.reshape(k, -1)), axis=1
    )


def projection_vectors(basis: jax.Array, R: jax.Array) -> jax.Array:
    """Rank-one factor of the projection ``M_t = R^-1 g_t g_t^T / (g_t^T R^-1 g_t)`` (Eq. 7).

    ``M_t eps = u_t (g_t^T eps)`` with ``u_t = R^-1 g_t / (g_t^T R^-1 g_t)``. ``M_t`` is
    invariant to a scalar rescaling of ``g_t``, so the per-dimension amplitude
    ``(g - x0)`` and the phase ``s_t`` of Eq. 2 cancel and the kernel activations
    ``w_t`` can be passed as ``basis``.

    Args:
        basis: [T, B] basis vectors g_t (or kernel activations w_t).
        R: [B, B] control-cost matrix (positive definite).

    Returns:
        [T, B] vectors u_t.
    """
    r_inv_g = jnp.linalg.solve(R, basis.T).T  # [T, B]
    denom = jnp.sum(basis * r_inv_g, axis=-1, keepdims=True)
    return r_inv_g / jnp.where(denom > 0, denom, 1.0)


def noise_coefficients(basis: jax.Array, eps: jax.Array) -> jax.Array:
    """Scalar projections ``c_{k,t,d} = g_t^T eps_{k,d}``, so that ``M_t eps = u_t c`` (Eq. 7).

    Args:
        basis: [T, B] g_t (or w_t). eps: [K, D, B] shape noise (constant in time).

    Returns:
        [K, T, D].
    """
    return jnp.einsum("tb,kdb->ktd", basis, eps)


def projected_noise(basis: jax.Array, R: jax.Array, eps: jax.Array) -> jax.Array:
    """``M_t eps`` for every trial, time step and dimension (Eq. 7), materialised.

    The learner never builds this [K, T, D, B] tensor (it uses the factored form
    ``u_t c_{k,t,d}``); it is kept for inspection and tests.

    Args:
        basis: [T, B] g_t (or w_t). R: [B, B]. eps: [K, D, B] shape noise.

    Returns:
        [K, T, D, B].
    """
    u = projection_vectors(basis, R)
    return noise_coefficients(basis, eps)[..., None] * u[None, :, None, :]


def control_cost(theta: jax.Array, u: jax.Array, coeff: jax.Array, R: jax.Array) -> jax.Array:
    """Immediate control cost ``1/2 Theta_t^T R Theta_t``, ``Theta_t = theta + M_t eps`` (Eq. 7),
    summed over dimensions.

    With ``M_t eps = u_t c`` this is ``1/2 (theta^T R theta + 2 c theta^T R u_t + c^2 u_t^T R u_t)``,
    evaluated without forming ``Theta_t`` for every trial and step.

    Args:
        theta: [D, B] current shape parameters.
        u: [T, B] projection vectors from :func:`projection_vectors`.
        coeff: [K, T, D] noise coefficients from :func:`noise_coefficients`.
        R: [B, B].

    Returns:
        [K, T].
    """
    ru = u @ R.T  # [T, B], R u_t
    th_r_th = jnp.einsum("db,bc,dc->", theta, R, theta)
    th_r_u = jnp.einsum("db,tb->td", theta, ru)  # theta_d^T R u_t
    u_r_u = jnp.sum(u * ru, axis=-1)  # [T]
    return 0.5 * (th_r_th + jnp.einsum("ktd,td->kt", 2.0 * coeff, th_r_u) + jnp.sum(coeff**2, -1) * u_r_u)


def cost_to_go(immediate: jax.Array, terminal: jax.Array, control: jax.Array | None = None) -> jax.Array:
    """Cost-to-go ``S(tau_i) = phi_tN + sum_{j>=i} (r_tj + 1/2 Theta_tj^T R Theta_tj)`` (Eq. 7).

    Args:
        immediate: [K, T] immediate costs r_t. terminal: [K] terminal costs phi_tN.
        control: [K, T] control costs from :func:`control_cost`, or None.

    Returns:
        [K, T] cost-to-go S(tau_i); ``[:, 0]`` is the total cost of each trial.
    """
    r = immediate if control is None else immediate + control
    return terminal[:, None] + jnp.flip(jnp.cumsum(jnp.flip(r, -1), -1), -1)


def probabilities(
    ctg: jax.Array,
    valid: jax.Array | None = None,
    eliteness: float = 10.0,
    temperature: float | None = None,
) -> jax.Array:
    """Trial probabilities ``P = exp(-S/lambda) / sum_l exp(-S_l/lambda)`` (Eq. 8, 14, 20).

    Computed independently for every column (time step, or primitive). By default the
    exponent is normalised per column as in the reference PI² implementations,
    ``exp(-h (S - min_k S) / (max_k S - min_k S))`` with eliteness ``h``; with an
    explicit ``temperature`` lambda it is ``exp(-(S - min_k S) / lambda)`` (the shift
    cancels in the normalisation). Equal costs give uniform probabilities. Invalid
    trials get probability 0; a column with no valid trial is all zeros.

    Args:
        ctg: [K, ...] costs-to-go S (Eq. 7, 17, 19).
        valid: [K] bool, or None (valid where every entry of the trial is finite).
        eliteness: h > 0, used when ``temperature`` is None.
        temperature: lambda > 0, or None.

    Returns:
        [K, ...] probabilities summing to 1 over K (or 0 where nothing is valid).
    """
    if valid is None:
        valid = jnp.all(jnp.isfinite(ctg.reshape(ctg.shape[0], -1)), axis=1)
    mask = jnp.reshape(valid, (-1,) + (1,) * (ctg.ndim - 1)) & jnp.isfinite(ctg)
    big = jnp.finfo(ctg.dtype).max
    s_min = jnp.min(jnp.where(mask, ctg, big), axis=0)
    s_max = jnp.max(jnp.where(mask, ctg, -big), axis=0)
    shifted = jnp.where(mask, ctg - s_min, 0.0)
    if temperature is None:
        span = s_max - s_min
        ok = jnp.isfinite(span) & (span > 0)
        expo = -eliteness * shifted / jnp.where(ok, span, 1.0)
        expo = jnp.where(ok, expo, 0.0)
    else:
        expo = -shifted / temperature
    e = jnp.where(mask, jnp.exp(expo), 0.0)
    total = jnp.sum(e, axis=0)
    return e / jnp.where(total > 0, total, 1.0)


def shape_update(probs: jax.Array, u: jax.Array, coeff: jax.Array, kernel_w: jax.Array) -> jax.Array:
    """Shape update ``delta theta`` (Eq. 9-10); Eq. 11 is ``theta + delta theta``.

    Eq. 9: ``delta theta_ti = sum_k P_k,ti M_ti eps_k = u_ti sum_k P_k,ti c_k,ti``.
    Eq. 10: average over time with weights ``(N - i) w_{j,ti}``, separately for every basis
    function j.

    Args:
        probs: [K, T] trial probabilities P(tau_i) per time step (Eq. 8).
        u: [T, B] projection vectors (:func:`projection_vectors`).
        coeff: [K, T, D] noise coefficients (:func:`noise_coefficients`).
        kernel_w: [T, B] kernel activations w_{j,t} (Eq. 3).

    Returns:
        [D, B] delta theta.
    """
    n = probs.shape[1]
    a = jnp.einsum("kt,ktd->td", probs, coeff)  # Eq. 9: delta theta_t = u_t a_t
    time_w = (n - jnp.arange(n))[:, None] * kernel_w  # [T, B]
    return jnp.einsum("tb,tb,td->db", time_w, u, a) / jnp.sum(time_w, axis=0)  # Eq. 10


def shape_update_matrices(probs: jax.Array, u: jax.Array, kernel_w: jax.Array, basis: jax.Array | None = None) -> jax.Array:
    """Eq. 9-10 as a linear map of the noise, for fixed probabilities:
    ``delta theta_d = sum_k A_k eps_{k,d}`` with

    ``A_k[j, b] = sum_i (N - i) w_{j,ti} u_{ti,j} P_k,ti g_{ti,b} / sum_l (N - l) w_{j,tl}``

    (``M_ti eps = u_ti (g_ti^T eps)``, Eq. 7). :func:`shape_update` applied to noise ``eps``
    equals ``einsum("kjb,kdb->dj", A, eps)``.

    Args:
        probs: [K, T] trial probabilities per time step (Eq. 8).
        u: [T, B] projection vectors (:func:`projection_vectors`).
        kernel_w: [T, B] kernel activations w_{j,t} (Eq. 3).
        basis: [T, B] the g_t the coefficients were taken with (default: ``kernel_w``, as
            the learner does; :func:`projection_vectors` explains why that is the same).

    Returns:
        [K, B, B] A_k.
    """
    basis = kernel_w if basis is None else basis
    n = probs.shape[1]
    time_w = (n - jnp.arange(n))[:, None] * kernel_w  # [T, B]
    c = time_w * u / jnp.sum(time_w, axis=0)  # [T, B]
    return jnp.einsum("tj,kt,tb->kjb", c, probs, basis)


def shape_update_covariance(probs: jax.Array, u: jax.Array, kernel_w: jax.Array, var: jax.Array,
                            basis: jax.Array | None = None) -> jax.Array:
    """Covariance of Eq. 10's ``delta theta`` when the probabilities do not depend on the
    noise and ``eps_{k,d} ~ N(0, diag(var_d))`` independently: ``sum_k A_k diag(var_d) A_k^T``
    (:func:`shape_update_matrices`). For PI^BB's ``sum_k P_k eps_k`` this is
    ``sum_k P_k^2 diag(var_d)``; PI²'s projection and averaging over time make it another
    matrix, which cumulative step-size adaptation needs to whiten PI²'s step.

    Args:
        probs: [K, T]. u: [T, B]. kernel_w: [T, B]. var: [D, B] noise variances.
        basis: as :func:`shape_update_matrices`.

    Returns:
        [D, B, B] one covariance per DMP dimension.
    """
    a = shape_update_matrices(probs, u, kernel_w, basis)
    return jnp.einsum("kjb,db,klb->djl", a, var, a)


def goal_update(probs0: jax.Array, eps_g: jax.Array) -> jax.Array:
    """Goal update ``delta g = sum_k P(tau_0)_k eps^g_k`` (Eq. 15, 21); Eq. 16/22 add it to g.

    Args:
        probs0: [K] probabilities P(tau_0) from the cost-to-go at t = 0 (Eq. 14) or from the
            sequence cost-to-go (Eq. 20).
        eps_g: [K, D] goal exploration.

    Returns:
        [D] delta g.
    """
    return jnp.einsum("k,kd->d", probs0, eps_g)


def sequence_cost_to_go(total_costs: jax.Array) -> jax.Array:
    """Cost-to-go over a sequence, ``S(Pi_d) = sum_{j>=d} S(tau^j_t0)`` (Eq. 17, 19).

    Args:
        total_costs: [K, P] total cost of each primitive of each trial (cost-to-go at t = 0).

    Returns:
        [K, P].
    """
    return jnp.flip(jnp.cumsum(jnp.flip(total_costs, -1), -1), -1)


def episode_update(probs0: jax.Array, eps: jax.Array) -> jax.Array:
    """PI^BB parameter update ``delta theta = sum_k P_k eps_k`` (Stulp & Sigaud 2013), with
    ``P`` from the total cost of each trial (Eq. 8 on the cost-to-go at t = 0).

    Args:
        probs0: [K] probabilities of the trials. eps: [K, ...] their exploration, e.g.
            [K, D, B] shape noise of one primitive.

    Returns:
        [...] delta theta (no projection, no averaging over time).
    """
    return jnp.tensordot(probs0, eps, axes=1)


def covariance_estimate(probs: jax.Array, eps: jax.Array) -> jax.Array:
    """Reward-weighted exploration covariance of the trials (PI²-CMA, Stulp & Sigaud 2012):

    ``Sigma_ti = sum_k P_k,ti eps_k eps_k^T`` per time step, then averaged over time with
    weights ``(N - i)``: ``Sigma = sum_i (N - i) Sigma_ti / sum_l (N - l)``. With a single
    column (``T = 1``, the probabilities of total costs) this is the PI^BB / CMA-ES rank-mu
    estimate ``sum_k P_k eps_k eps_k^T``. ``eps`` is taken around the mean the trials were
    drawn from (not the updated one), as in CMA-ES.

    Args:
        probs: [K, T] probabilities per time step (Eq. 8), or [K, 1] per trial.
        eps: [K, D, B] exploration of each trial, constant over time.

    Returns:
        [D, B, B] one covariance block per DMP dimension.
    """
    n = probs.shape[1]
    time_w = (n - jnp.arange(n)).astype(probs.dtype)
    omega = probs @ time_w / jnp.sum(time_w)  # [K], the time-averaged weight of each trial
    return jnp.einsum("k,kdb,kdc->dbc", omega, eps, eps)
