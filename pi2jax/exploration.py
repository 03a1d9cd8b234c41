"""Exploration: noise per group of DMP dimensions, its decay, reuse of the best trials and
importance mixing (paper Sections IV-B1 and IV-D), and, beyond the paper, an exploration
covariance adapted on-line (PI²-CMA, Stulp & Sigaud 2012; the remedy the paper's Sec. IV-D
names for the choice of gamma).

Noise magnitudes are standard deviations of a zero-mean Gaussian, constant over a trial
(one draw per trial, as in the reference PI² implementations). They decay with the update
count ``u`` by a schedule ``u -> f(u)``: ``gamma^u`` for a number gamma, a named
:class:`Schedule` (``exponential``, ``cosine``, ``linear``; comparable and hashable, so equal
schedules share compiled programs), or any function (e.g. an optax schedule). What ``f``
scales is the ``decay_of`` setting (:data:`DECAY_OF`): the standard deviation
(``sigma_u = f(u) sigma_init``, the default) or the variance (``sigma_u^2 = f(u)
sigma_init^2``, the paper's ``Sigma = gamma^u Sigma_init`` read with Sigma a variance).
Axis letters: ``K`` trials, ``P`` primitives, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

__all__ = [
    "Noise",
    "group_noise",
    "group_matrix",
    "SCHEDULES",
    "DECAY_OF",
    "Schedule",
    "decay_schedule",
    "decay_factor",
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
    "LEVELS",
    "level_multipliers",
    "dmp_gain",
    "dmp_noise",
    "csa_constants",
    "csa_factor",
    "bounded_covariance",
]

COVARIANCE_MODES = ("decay", "diagonal", "full", "levels", "csa")
"""How the exploration magnitude evolves: ``decay`` (the paper, ``gamma^u Sigma_init``),
``diagonal`` or ``full`` (re-estimated from the weighted trials every update, PI²-CMA),
``levels`` (diagonal, re-estimated from trials drawn at several exploration levels at once:
:func:`level_multipliers`), ``csa`` (diagonal, re-estimated and scaled by cumulative
step-size adaptation: :func:`csa_factor`)."""


class Noise(NamedTuple):
    """Exploration magnitudes (standard deviations).

    ``learner.init`` broadcasts each field to [P, D] (NumPy rules): a scalar, one value per
    dimension [D], one per primitive [P, 1], or [P, D]. :meth:`per_group` builds them from one
    value per noise group of dimensions.

    Attributes:
        shape: [P, D] std of the shape noise, shared by the B weights of a dimension.
        goal: [P, D] std of the goal noise.
    """

    shape: jax.Array
    goal: jax.Array

    @classmethod
    def per_group(
        cls,
        shape: Sequence[float] | Sequence[Sequence[float]],
        goal: Sequence[float] | Sequence[Sequence[float]] | None = None,
        *,
        groups: Sequence[int],
        n_primitives: int = 1,
        names: tuple[str, str] = ("noise.shape", "noise.goal"),
    ) -> "Noise":
        """Magnitudes [P, D] from one value per group of dimensions (:func:`group_matrix`),
        e.g. ``Noise.per_group([3., 15., 30.], [0.03, 0.07, 0.03], groups=(3, 4, 4))`` for the
        position / quaternion / finger dimensions of a grasp.

        Args:
            shape: G values shared by every primitive, or [P][G] nested, one row per primitive.
            goal: same layout for the goals; None: zeros.
            groups: the G group sizes (``D = sum(groups)``).
            n_primitives: P.
            names: how errors name the two fields.

        Raises:
            ValueError: wrong number of rows or group values, or a magnitude that is not
                finite and >= 0 (the message names the field).
        """
        return cls(
            shape=group_matrix(shape, groups, n_primitives, names[0]),
            goal=group_matrix(goal, groups, n_primitives, names[1]),
        )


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


def _is_row(v: Any) -> bool:
    return isinstance(v, (list, tuple, np.ndarray))


def group_matrix(values: Any, groups: Sequence[int], n_primitives: int, name: str = "noise") -> np.ndarray:
    """[P, D] magnitudes from per-group values: G values shared by all P primitives, or
    [P][G] nested (one row per primitive); None gives zeros.

    Args:
        values: the group values (see above), or None.
        groups: the G group sizes (``D = sum(groups)``).
        n_primitives: P.
        name: how errors name the field (e.g. ``exploration.shape_noise``).

    Raises:
        ValueError: rows and numbers mixed, ``len(rows) != P``, ``len(row) != G``, or a
            magnitude that is not finite and >= 0.
    """
    groups, p = tuple(int(g) for g in groups), int(n_primitives)
    if values is None:
        return np.zeros((p, sum(groups)))
    values = list(values)
    nested = len(values) > 0 and _is_row(values[0])
    if nested and not all(_is_row(v) for v in values):
        raise ValueError(f"{name}: mix of numbers and lists in {_short(values)}")
    rows = values if nested else [values] * p
    if len(rows) != p:
        raise ValueError(f"{name}: {len(rows)} rows given but the task has P = {p} primitives")
    out = []
    for i, row in enumerate(rows):
        row = list(row)
        if len(row) != len(groups):
            where = name + (f"[{i}]" if nested else "")
            raise ValueError(
                f"{where}: {len(row)} values given but the task has {len(groups)} noise groups of sizes {groups}"
            )
        for v in row:
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v) or v < 0:
                raise ValueError(f"{name}: noise magnitudes must be finite and >= 0, got {_short(v)}")
        out.append(group_noise(row, groups))
    return np.stack(out)


def _short(value: Any, limit: int = 200) -> str:
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


SCHEDULES = ("exponential", "cosine", "linear")
"""Named decay schedules (:class:`Schedule`)."""

DECAY_OF = ("std", "variance")
"""What the decay multiplier ``f(u)`` scales: ``std`` (``sigma_u = f(u) sigma_init``) or
``variance`` (``sigma_u^2 = f(u) sigma_init^2``, so ``sigma_u = sqrt(f(u)) sigma_init``)."""

_SCHEDULE_FIELDS = {"exponential": ("rate",), "cosine": ("steps", "end"), "linear": ("steps", "end")}


@dataclasses.dataclass(frozen=True)
class Schedule:
    """A named decay schedule ``u -> f(u)``, the multiplier of Sigma_init after u updates
    (``f(0) = 1``). A value: two equal schedules compare equal and hash alike, so configs
    that hold them share compiled programs (an optax schedule is a new function each time).
    In YAML: ``learner.decay: {schedule: exponential, rate: 0.85}``.

    Attributes:
        schedule: ``exponential`` (``rate^u``: the paper's ``gamma^u``), ``cosine`` (optax's
            cosine decay from 1 to ``end`` over ``steps`` updates, then ``end``) or
            ``linear`` (linearly from 1 to ``end`` over ``steps`` updates, then ``end``).
        rate: gamma in (0, 1] (``exponential`` only).
        steps: updates to reach ``end``, >= 1 (``cosine`` and ``linear``).
        end: the final multiplier in [0, 1] (``cosine`` and ``linear``; default 0).
    """

    schedule: str = "exponential"
    rate: float | None = None
    steps: int | None = None
    end: float | None = None

    def __post_init__(self):
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {_short(self.schedule)}")
        takes = _SCHEDULE_FIELDS[self.schedule]
        for name in ("rate", "steps", "end"):
            if name not in takes and getattr(self, name) is not None:
                raise ValueError(
                    f"schedule {self.schedule!r} takes {' and '.join(takes)}, not {name} "
                    f"(got {name}={_short(getattr(self, name))})"
                )
        if self.schedule == "exponential":
            rate = self.rate
            if isinstance(rate, bool) or not isinstance(rate, numbers.Real) or not 0 < rate <= 1:
                raise ValueError(f"schedule 'exponential' needs rate (gamma) in (0, 1], got rate={_short(rate)}")
            return
        steps, end = self.steps, self.end
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 1:
            raise ValueError(f"schedule {self.schedule!r} needs steps, an int >= 1, got steps={_short(steps)}")
        if end is not None and (isinstance(end, bool) or not isinstance(end, numbers.Real) or not 0 <= end <= 1):
            raise ValueError(f"schedule {self.schedule!r} needs end in [0, 1], got end={_short(end)}")
        object.__setattr__(self, "steps", int(steps))

    @classmethod
    def exponential(cls, rate: float) -> "Schedule":
        """``u -> rate^u``."""
        return cls("exponential", rate=rate)

    @classmethod
    def cosine(cls, steps: int, end: float = 0.0) -> "Schedule":
        """Cosine decay from 1 to ``end`` over ``steps`` updates."""
        return cls("cosine", steps=steps, end=end)

    @classmethod
    def linear(cls, steps: int, end: float = 0.0) -> "Schedule":
        """Linear decay from 1 to ``end`` over ``steps`` updates."""
        return cls("linear", steps=steps, end=end)

    def __call__(self, count: jax.Array) -> jax.Array:
        """[] the multiplier after ``count`` updates."""
        if self.schedule == "exponential":
            return _power(self.rate, count)
        end = 0.0 if self.end is None else self.end
        if self.schedule == "cosine":
            return optax.cosine_decay_schedule(1.0, decay_steps=self.steps, alpha=end)(count)
        return optax.linear_schedule(1.0, end, transition_steps=self.steps)(count)


def _power(gamma: Any, count: jax.Array) -> jax.Array:
    """``gamma^u``, computed as ``optax.exponential_decay(1.0, 1, gamma)`` does (the same
    numbers), but also for a traced gamma (optax tests ``gamma == 0`` in Python)."""
    count = jnp.asarray(count)
    return jnp.where(count <= 0, 1.0, 1.0 * jnp.power(gamma, count / 1))


def decay_schedule(gamma: float) -> Schedule:
    """``u -> gamma^u`` (Section IV-D: ``Sigma = gamma^u Sigma_init``), as a named
    :class:`Schedule` (equal for equal gamma)."""
    return Schedule.exponential(gamma)


def decay_factor(decay: Any, update: jax.Array, decay_of: str = "variance") -> jax.Array:
    """[] the multiplier of the standard deviations after ``update`` updates.

    Args:
        decay: gamma (a number, also a traced one: ``f(u) = gamma^u``), a :class:`Schedule`
            or any function ``u -> f(u)``.
        update: [] the update count u.
        decay_of: ``std`` (the multiplier is ``f(u)``) or ``variance`` (``sqrt(f(u))``:
            ``f`` scales the variance), see :data:`DECAY_OF`.
    """
    if decay_of not in DECAY_OF:
        raise ValueError(f"decay_of must be one of {DECAY_OF}, got {_short(decay_of)}")
    f = jnp.asarray(decay(update) if callable(decay) else _power(decay, update))
    return f if decay_of == "std" else jnp.sqrt(f)


def decayed(
    noise_init: Noise, decay: float | Schedule | Callable[[jax.Array], jax.Array], update: jax.Array, decay_of: str = "variance"
) -> Noise:
    """Noise magnitudes after ``update`` updates.

    Args:
        noise_init: initial magnitudes Sigma_init (fields [P, D]).
        decay: gamma (``f(u) = gamma^u``), a :class:`Schedule`, or any schedule ``u -> f(u)``.
        update: [] the update count u.
        decay_of: ``std``: ``sigma_u = f(u) sigma_init``; ``variance``: ``sigma_u^2 = f(u)
            sigma_init^2`` (:data:`DECAY_OF`).
    """
    f = decay_factor(decay, update, decay_of)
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

    Without adaptation (``covariance='decay'``) the learner state holds None instead: it
    has no covariance to store or checkpoint (:func:`initial_covariance` with ``adapt``
    False still gives empty fields, B = 0 and D = 0 in the shapes below).

    Attributes:
        shape: [P, D, B, B] covariance of the shape noise of each dimension (diagonal in
            ``diagonal`` mode).
        goal: [P, D] variance of the goal noise.
        path_shape: [P, D, B] evolution path of the shape weights (``covariance='csa'``,
            :func:`csa_factor`), else None.
        path_goal: [P, D] evolution path of the goals (``csa``), else None.
    """

    shape: jax.Array
    goal: jax.Array
    path_shape: jax.Array | None = None
    path_goal: jax.Array | None = None


def initial_covariance(noise: Noise, n_basis: int, adapt: bool, path: bool = False) -> Covariance:
    """``Sigma_init``: ``diag(sigma^2)`` per block from the magnitudes ``noise`` ([P, D]), or
    empty fields (``adapt`` False); ``path``: with zero evolution paths (``csa``)."""
    p, d = noise.shape.shape
    dtype = noise.shape.dtype
    if not adapt:
        return Covariance(shape=jnp.zeros((p, d, 0, 0), dtype), goal=jnp.zeros((p, 0), dtype))
    eye = jnp.eye(n_basis, dtype=dtype)
    covar = Covariance(shape=noise.shape[..., None, None] ** 2 * eye, goal=noise.goal**2)
    if path:
        covar = covar._replace(path_shape=jnp.zeros((p, d, n_basis), dtype), path_goal=jnp.zeros((p, d), dtype))
    return covar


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


def bounded_covariance(covar: Covariance, covar_init: Covariance, low: float = 0.0, high: float | None = None) -> Covariance:
    """``covar`` with the diagonal of every block kept in ``[low^2, high^2] Sigma_init``
    (:func:`_bounded`; e.g. after the step-size factor of ``covariance='csa'``)."""
    var_init = jnp.diagonal(covar_init.shape, axis1=-2, axis2=-1)
    shape = _bounded(covar.shape, var_init, low, high)
    goal = _bounded(covar.goal[..., None, None], covar_init.goal[..., None], low, high)[..., 0, 0]
    return covar._replace(shape=shape, goal=goal)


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


# ----------------------------------------------------------------------------- self-setting exploration

LEVELS = (0.5, 1.0, 2.0)
"""Relative exploration levels of ``covariance='levels'``: trial k of an update explores at
``LEVELS[k % 3]`` times the current covariance's standard deviations (before normalising)."""


def level_multipliers(n_trials: int, levels: Sequence[float] = LEVELS) -> np.ndarray:
    """[K] standard-deviation multiplier of each trial of an update (``covariance='levels'``).

    Trial k explores at ``levels[k % L]``, scaled so that the mean of the squared multipliers
    over the K trials is 1: with weights that do not depend on the costs the weighted
    covariance estimate ``sum_k P_k eps_k eps_k^T`` is then unbiased, and the exploration only
    grows or shrinks when the costs favour the trials of larger or smaller levels. So one
    session carries several exploration levels at once and its covariance moves towards the
    level whose trials win, at the K rollouts of an update.

    Args:
        n_trials: K. levels: the relative levels (> 0).
    """
    m = np.asarray([levels[k % len(levels)] for k in range(int(n_trials))], float)
    return m / np.sqrt(np.mean(m**2))


def dmp_gain(dmp_cfg: Any) -> float:
    """The largest position response of a DMP to its shape weights: ``max_t |J_t|`` with
    ``J_t = d x_t / d theta`` [B] of one dimension, for a unit forcing-term amplitude
    (``g - x0 = 1`` under amplitude scaling). A trial whose B weights are perturbed by
    i.i.d. noise of std sigma moves the path by at most about ``sigma * dmp_gain`` (one std)
    per unit of amplitude. The DMP is linear in theta, so J is one integration of a B-dimensional
    DMP with ``theta = I``, start and goal 0 and no amplitude scaling."""
    from pi2jax import dmp as dmp_lib

    cfg = dataclasses.replace(dmp_cfg, n_dims=dmp_cfg.n_basis, scaling="none")
    b = dmp_cfg.n_basis
    traj = dmp_lib.integrate(cfg, jnp.zeros((b,)), jnp.zeros((b,)), jnp.eye(b))
    jac = np.asarray(traj.x, float)  # [T, B]: column b is the response to weight b
    return float(np.max(np.linalg.norm(jac, axis=-1)))


def dmp_noise(dmp_cfg: Any, x0: Any, goal: Any, reach: float = 0.1) -> np.ndarray:
    """[P, D] shape-noise std in the DMP's own parameter scale: the std at which one
    exploratory trial moves each dimension's path by about ``reach`` times its own motion.

    * Under amplitude scaling (Eq. 2's factor ``a_pd = g_pd - x0_pd``) the forcing term is in
      units of each dimension's own motion, so one value serves every dimension:
      ``sigma_pd = reach / dmp_gain``. Dimensions of different units (metres, a
      quaternion, radians) each explore relative to their own motion; a dimension that
      does not move has no forcing term at all and gets the same value.
    * Without scaling (``scaling='none'``) the forcing term is absolute, in the dimension's
      own unit, and a dimension that barely moves may still have to deviate (around an
      obstacle): ``sigma_pd = reach |g_p - x0_p| / dmp_gain``, the extent of primitive p's
      motion taken as one unit for all its dimensions.

    Args:
        dmp_cfg: the DMP. x0: [D] start of the first primitive (the next ones start at the
            previous goal). goal: [P, D] the goals. reach: the fraction of the motion.
    """
    goal = np.asarray(goal, float)
    gain = dmp_gain(dmp_cfg)
    if dmp_cfg.scaling == "amplitude":
        return np.full(goal.shape, reach / gain)
    starts = np.concatenate([np.asarray(x0, float)[None], goal[:-1]], axis=0)  # [P, D]
    extent = np.linalg.norm(goal - starts, axis=-1, keepdims=True)  # [P, 1]
    extent = np.where(extent > 0, extent, 1.0)
    return np.broadcast_to(reach * extent / gain, goal.shape).copy()


def csa_constants(n: Any, mu_eff: Any) -> tuple[Any, Any, Any]:
    """CMA-ES's cumulative step-size adaptation constants (Hansen 2016, "The CMA Evolution
    Strategy: A Tutorial", Table 1) for ``n`` searched parameters and the variance-effective
    selection mass ``mu_eff = 1 / sum_k P_k^2``.

    Returns:
        (c_sigma, d_sigma, E|N(0, I_n)|).
    """
    c = (mu_eff + 2.0) / (n + mu_eff + 5.0)
    d = 1.0 + 2.0 * jnp.maximum(0.0, jnp.sqrt((mu_eff - 1.0) / (n + 1.0)) - 1.0) + c
    chi = jnp.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n**2))
    return c, d, chi


def csa_factor(path: jax.Array, step: jax.Array, explored: jax.Array, mu_eff: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One cumulative step-size adaptation (CSA) of the exploration: the evolution path and
    the factor that scales every standard deviation.

    ``y`` is the update of the mean in units of the current standard deviations, ``dtheta /
    sigma`` per parameter (with a diagonal covariance: its whitened coordinates). Under
    selection that ignores the costs ``sqrt(mu_eff) y ~ N(0, I)``. The path accumulates it,
    ``p = (1 - c) p + sqrt(c (2 - c) mu_eff) y``, and the standard deviations are multiplied
    by ``exp((c / d) (|p| / E|N(0, I)| - 1))``: they grow while successive updates point the
    same way (steps too short) and shrink while they cancel (steps too long).

    Args:
        path: [N] evolution path. step: [N] ``y``. explored: [N] bool, the searched
            parameters (the others keep a zero path and count not in ``n``).
        mu_eff: [] ``1 / sum_k P_k^2`` of the update's probabilities.

    Returns:
        (new path [N], [] factor of the standard deviations).
    """
    dtype = path.dtype
    n = jnp.maximum(jnp.sum(explored), 1).astype(dtype)
    c, d, chi = csa_constants(n, mu_eff.astype(dtype))
    y = jnp.where(explored, step, 0.0)
    path = (1.0 - c) * path + jnp.sqrt(c * (2.0 - c) * mu_eff) * y
    factor = jnp.exp((c / d) * (jnp.linalg.norm(path) / chi - 1.0))
    return path, factor
