"""Dynamic Movement Primitives (paper Eq. 1-4, 12-13, coupling term Eq. 25).

Formulation (one shared phase ``s`` for all ``D`` dimensions; each dimension has
its own start ``x0``, goal ``g`` and shape parameters ``theta``)::

    a_t   = (alpha * (beta * (g_t - x_t) - tau * v_t) + f(s_t)) / tau**2 + c_t   (Eq. 1 / 13 / 25)
    f(s)  = G_t^T theta,   [G_t]_j = w_j(s) s / sum_k w_k(s) * (g - x0)            (Eq. 2)
    w_j(s) = exp(-0.5 h_j (s - c_j)**2)                                          (Eq. 3)
    tau ds/dt = -alpha_s s                                                       (Eq. 4)
    tau dg_t/dt = alpha_g (g - g_t)        (Eq. 12; default alpha_g=None: g_t = g at once)

Here ``tau`` is the movement duration in seconds, so the paper's time-normalised
Eq. 1 (written with ``1/tau``) is the special case ``tau = 1``: velocities and
accelerations above are in real time units, and the spring-damper gains ``alpha``,
``beta`` keep their usual meaning. ``c_t`` is an acceleration coupling term
(Eq. 25), e.g. obstacle avoidance computed from a simulation in closed loop.

Integration is semi-implicit Euler at a fixed step ``dt``; the phase is integrated
exactly, ``s_{i+1} = s_i exp(-alpha_s dt / tau)``. Sample ``i`` of a trajectory is
the state at time ``t_i = i * dt``, ``i = 0 .. T-1``, with its acceleration.

Defaults: ``alpha = 25``, ``beta = alpha / 4`` (critically damped), ``alpha_s = 4``
(phase decays to ``e^-4 = 0.018`` at ``t = tau``), ``B = 20`` kernels with centres
spaced evenly in time over ``[0, tau]`` (``c_j = exp(-alpha_s j / (B-1))``) and widths
``h_j = 1 / (overlap * (c_{j+1} - c_j))**2`` with ``overlap = 0.5`` (neighbouring
kernels cross at ``exp(-1 / (8 overlap**2)) = exp(-0.5)``), the last width repeating
the previous one.

Amplitude scaling (``DmpConfig.scaling``): ``"amplitude"`` (the default) keeps Eq. 2's
factor ``(g - x0)``, so a shape learned for one reach stretches with the reach; ``"none"``
drops it (``[G_t]_j = w_j s / sum_k w_k``), as dmpbbo's DMP does by default. Under
``"amplitude"`` a dimension whose start equals its goal has no forcing term whatever theta
is: shape noise drawn there explores nothing. :func:`zero_amplitude_dims` finds such
dimensions and :func:`amplitude_warning` says so in one line.

Axis letters: ``T`` time steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Scaling",
    "SCALINGS",
    "AMPLITUDE_TOL",
    "DmpConfig",
    "DmpState",
    "StepOutput",
    "Trajectory",
    "centers_and_widths",
    "phase",
    "kernels",
    "basis_vector",
    "init_state",
    "step",
    "integrate",
    "fit",
    "minimum_jerk",
    "integrate_sequence",
    "zero_amplitude_dims",
    "amplitude_warning",
]

Scaling = Literal["amplitude", "none"]
SCALINGS: tuple[str, ...] = ("amplitude", "none")


@dataclasses.dataclass(frozen=True)
class DmpConfig:
    """Static settings of a DMP (hashable: pass as a static argument).

    Attributes:
        n_dims: D, number of transformation systems sharing one phase.
        n_basis: B, number of Gaussian kernels per dimension.
        duration: tau, movement duration in seconds.
        dt: integration time step in seconds; ``n_steps = round(duration / dt)``.
        alpha: spring-damper gain alpha of Eq. 1.
        beta: spring gain beta of Eq. 1; ``None`` gives ``alpha / 4`` (critical damping).
        alpha_s: decay of the canonical system, Eq. 4.
        alpha_g: gain of the goal system, Eq. 12; ``None`` means the goal state is the
            (explored) goal at once, the paper's assumption.
        overlap: kernel width as a fraction of the spacing between centres.
        scaling: ``"amplitude"`` multiplies the forcing term by ``(g - x0)`` as in Eq. 2
            (the paper); ``"none"`` leaves it out (dmpbbo's default), so a dimension whose
            start equals its goal can still be shaped.
        scale_by_amplitude: deprecated alias of ``scaling``, a constructor keyword (True:
            ``"amplitude"``, False: ``"none"``) and a read-only property; not a field.
    """

    n_dims: int
    n_basis: int = 20
    duration: float = 1.0
    dt: float = 0.01
    alpha: float = 25.0
    beta: float | None = None
    alpha_s: float = 4.0
    alpha_g: float | None = None
    overlap: float = 0.5
    scaling: Scaling = "amplitude"

    def __post_init__(self):
        if self.scaling not in SCALINGS:
            raise ValueError(f"DmpConfig.scaling must be one of {list(SCALINGS)}, got {self.scaling!r}")
        for name in ("n_dims", "n_basis"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"DmpConfig.{name} must be a positive int, got {v!r}")
        for name in ("duration", "dt", "alpha", "alpha_s", "overlap"):
            v = getattr(self, name)
            if not v > 0:
                raise ValueError(f"DmpConfig.{name} must be > 0, got {v!r}")
        if self.beta is not None and not self.beta > 0:
            raise ValueError(f"DmpConfig.beta must be > 0 or None, got {self.beta!r}")
        if self.alpha_g is not None and not self.alpha_g > 0:
            raise ValueError(f"DmpConfig.alpha_g must be > 0 or None, got {self.alpha_g!r}")
        if self.dt > self.duration:
            raise ValueError(f"DmpConfig.dt={self.dt} is longer than duration={self.duration}")

    @property
    def n_steps(self) -> int:
        """T, the number of samples of one movement."""
        return int(round(self.duration / self.dt))

    @property
    def beta_(self) -> float:
        return self.alpha / 4.0 if self.beta is None else self.beta

    @property
    def scale_by_amplitude(self) -> bool:
        """Deprecated alias: ``scaling == "amplitude"``."""
        return self.scaling == "amplitude"


_dataclass_init = DmpConfig.__init__
_SCALING_POSITION = [f.name for f in dataclasses.fields(DmpConfig)].index("scaling")


@functools.wraps(_dataclass_init)
def _init_with_alias(self, *args, scale_by_amplitude: bool | None = None, **kwargs):
    # The deprecated keyword is translated before the dataclass sees it: it is no field, so
    # equality, hashing and dataclasses.replace know ``scaling`` alone.
    if scale_by_amplitude is not None:
        if not isinstance(scale_by_amplitude, (bool, np.bool_)):
            raise ValueError(f"DmpConfig.scale_by_amplitude must be true or false, got {scale_by_amplitude!r}")
        implied = "amplitude" if scale_by_amplitude else "none"
        given = kwargs.get("scaling", args[_SCALING_POSITION] if len(args) > _SCALING_POSITION else None)
        if given is not None and given != implied:
            raise ValueError(f"DmpConfig.scale_by_amplitude={scale_by_amplitude!r} contradicts "
                             f"scaling={given!r}; give scaling alone")
        warnings.warn("DmpConfig(scale_by_amplitude=...) is deprecated: use scaling='amplitude' or 'none'",
                      DeprecationWarning, stacklevel=2)
        if len(args) <= _SCALING_POSITION:
            kwargs["scaling"] = implied
    _dataclass_init(self, *args, **kwargs)


DmpConfig.__init__ = _init_with_alias


class DmpState(NamedTuple):
    """Integrator state of one multi-dimensional DMP.

    Attributes:
        x: [D] position.
        v: [D] velocity.
        s: [] phase.
        g: [D] goal-system state g_t (Eq. 12).
    """

    x: jax.Array
    v: jax.Array
    s: jax.Array
    g: jax.Array


class StepOutput(NamedTuple):
    """What one step emits, for the sample at the *start* of the step.

    Attributes:
        x: [D] position. v: [D] velocity. a: [D] acceleration (coupling included).
        s: [] phase. w: [B] kernel activations (Eq. 3). forcing: [D] f(s).
    """

    x: jax.Array
    v: jax.Array
    a: jax.Array
    s: jax.Array
    w: jax.Array
    forcing: jax.Array


class Trajectory(NamedTuple):
    """A whole movement.

    Attributes:
        x: [T, D] positions. xd: [T, D] velocities. xdd: [T, D] accelerations.
        s: [T] phase. w: [T, B] kernel activations. forcing: [T, D].
    """

    x: jax.Array
    xd: jax.Array
    xdd: jax.Array
    s: jax.Array
    w: jax.Array
    forcing: jax.Array


def centers_and_widths(cfg: DmpConfig) -> tuple[jax.Array, jax.Array]:
    """Kernel centres c [B] and widths h [B] in phase space (Eq. 3)."""
    t = jnp.linspace(0.0, 1.0, cfg.n_basis)
    c = jnp.exp(-cfg.alpha_s * t)
    if cfg.n_basis == 1:
        return c, jnp.ones(1)
    d = jnp.abs(jnp.diff(c))
    d = jnp.concatenate([d, d[-1:]])
    h = 1.0 / (cfg.overlap * d) ** 2
    return c, h


def phase(cfg: DmpConfig) -> jax.Array:
    """Phase s [T] of the canonical system (Eq. 4) at the sample times."""
    t = jnp.arange(cfg.n_steps) * cfg.dt
    return jnp.exp(-cfg.alpha_s * t / cfg.duration)


def kernels(cfg: DmpConfig, s: jax.Array) -> jax.Array:
    """Gaussian kernel activations w_j(s) (Eq. 3).

    Args:
        cfg: DMP settings.
        s: [...] phase values.

    Returns:
        [..., B] activations.
    """
    c, h = centers_and_widths(cfg)
    s = jnp.asarray(s)[..., None]
    return jnp.exp(-0.5 * h * (s - c) ** 2)


def _amplitude(cfg: DmpConfig, x0: jax.Array, goal: jax.Array) -> jax.Array:
    """[D] factor of the forcing term: ``g - x0`` (Eq. 2) or ones (``scaling="none"``)."""
    return (goal - x0) if cfg.scaling == "amplitude" else jnp.ones_like(goal - x0)


def _normalized_basis(cfg: DmpConfig, s: jax.Array) -> tuple[jax.Array, jax.Array]:
    w = kernels(cfg, s)
    return w, w * s[..., None] / jnp.sum(w, axis=-1, keepdims=True)


_ROW_TILE = 8  # rows of XLA's CPU matrix-vector tile


def _rows_dot(theta: jax.Array, phi: jax.Array) -> jax.Array:
    """``theta @ phi`` ([..., D, B] @ [B] -> [..., D]) with each row rounded alike wherever it
    stands in a batch.

    Under ``vmap`` over sessions (or trials) the phase is shared, so XLA multiplies one
    [rows, B] matrix, ``rows = (batch) x D``, by ``phi``. XLA's CPU matrix-vector code sums
    the rows in tiles of 8 rows; each full tile adds the 8 lanes of its rows' partial sums
    in one order (an AVX-style horizontal add), the rows of the last, partial tile in
    another. The last ``rows mod 8`` rows of a batch, the last session's last dimensions,
    would come out one float32 ulp away from the same row of every other session. Padding
    D with zero rows to a multiple of 8 puts every row of every batch in a full tile; the
    zero rows are sliced off, and every row is the sum the full tiles give (the same in a
    batch of one)."""
    d = theta.shape[-2]
    pad = -d % _ROW_TILE
    if pad:
        theta = jnp.pad(theta, [(0, 0)] * (theta.ndim - 2) + [(0, pad), (0, 0)])
    return (theta @ phi)[..., :d]


def basis_vector(cfg: DmpConfig, s: jax.Array, x0: jax.Array, goal: jax.Array) -> jax.Array:
    """Basis vector g_t of Eq. 2 for every dimension.

    Args:
        cfg: DMP settings.
        s: [] or [T] phase.
        x0: [D] start. goal: [D] goal.

    Returns:
        [D, B] (or [T, D, B]) with ``[g_t]_{d,j} = w_j s / sum_k w_k * (g_d - x0_d)``
        (without the last factor under ``scaling="none"``).
    """
    _, phi = _normalized_basis(cfg, jnp.asarray(s))
    amp = _amplitude(cfg, x0, goal)
    return phi[..., None, :] * amp[:, None]


def init_state(cfg: DmpConfig, x0: jax.Array, goal: jax.Array) -> DmpState:
    """State at t = 0: at rest at ``x0``, phase 1; goal system at ``goal`` (or ``x0``
    when a finite ``alpha_g`` is set, so it converges to ``goal`` as in Eq. 12)."""
    x0 = jnp.asarray(x0)
    g0 = jnp.asarray(goal) if cfg.alpha_g is None else x0
    return DmpState(x=x0, v=jnp.zeros_like(x0), s=jnp.ones((), x0.dtype), g=jnp.broadcast_to(g0, x0.shape))


def step(
    cfg: DmpConfig,
    x0: jax.Array,
    goal: jax.Array,
    theta: jax.Array,
    state: DmpState,
    coupling: jax.Array | None = None,
) -> tuple[DmpState, StepOutput]:
    """Advance one DMP by one time step (Eq. 1-4, 12-13, 25), for closed-loop use.

    Args:
        cfg: DMP settings.
        x0: [D] start (it scales the forcing term, Eq. 2).
        goal: [D] goal, exploration already added (``g + eps_g``).
        theta: [D, B] shape parameters, exploration already added (``theta + eps``).
        state: current integrator state.
        coupling: [D] acceleration added to the transformation system (Eq. 25), or None.

    Returns:
        (next state, output for the sample at the current time).
    """
    tau = cfg.duration
    w, phi = _normalized_basis(cfg, state.s)
    amp = _amplitude(cfg, x0, goal)
    forcing = amp * _rows_dot(theta, phi)
    a = (cfg.alpha * (cfg.beta_ * (state.g - state.x) - tau * state.v) + forcing) / tau**2
    if coupling is not None:
        a = a + coupling
    v = state.v + cfg.dt * a
    x = state.x + cfg.dt * v
    s = state.s * jnp.exp(-cfg.alpha_s * cfg.dt / tau)
    if cfg.alpha_g is None:
        g = jnp.broadcast_to(goal, state.g.shape)
    else:
        g = state.g + cfg.dt * cfg.alpha_g * (goal - state.g) / tau
    out = StepOutput(x=state.x, v=state.v, a=a, s=state.s, w=w, forcing=forcing)
    return DmpState(x=x, v=v, s=s, g=g), out


def integrate(
    cfg: DmpConfig,
    x0: jax.Array,
    goal: jax.Array,
    theta: jax.Array,
    coupling: jax.Array | None = None,
    n_steps: int | None = None,
) -> Trajectory:
    """Open-loop integration of one DMP, a ``lax.scan`` of :func:`step`.

    Args:
        cfg: DMP settings.
        x0: [D] start. goal: [D] goal. theta: [D, B] shape parameters.
        coupling: [T, D] coupling accelerations (Eq. 25), or None.
        n_steps: number of samples (default ``cfg.n_steps``); longer runs keep
            integrating past ``duration`` (the phase keeps decaying).

    Returns:
        The trajectory, every field with a leading T axis.
    """
    n = cfg.n_steps if n_steps is None else n_steps
    theta = jnp.asarray(theta)
    xs = None if coupling is None else jnp.asarray(coupling)

    def body(state, c):
        state, out = step(cfg, x0, goal, theta, state, c)
        return state, out

    _, out = jax.lax.scan(body, init_state(cfg, x0, goal), xs, length=n)
    return Trajectory(x=out.x, xd=out.v, xdd=out.a, s=out.s, w=out.w, forcing=out.forcing)


@functools.partial(jax.jit, static_argnums=0, static_argnames=("ridge",))
def fit(
    cfg: DmpConfig,
    x_demo: jax.Array,
    xd_demo: jax.Array | None = None,
    xdd_demo: jax.Array | None = None,
    ridge: float = 1e-8,
) -> jax.Array:
    """Supervised learning of theta from a demonstration (paper ref. [10]); jitted (one
    program per DMP config, kept by the compilation cache, instead of dozens of eager ops).

    The target forcing term ``f* = tau^2 xdd - alpha (beta (g - x) - tau xd)`` is
    regressed on the basis of Eq. 2 by ridge-regularised least squares, per dimension.
    Start and goal are the first and last demonstrated positions. Dimensions whose
    amplitude ``|g - x0|`` is below 1e-9 cannot be shaped (Eq. 2) and get theta = 0 (under
    ``scaling="none"`` every dimension is fitted).

    Args:
        cfg: DMP settings; the demonstration must have ``cfg.n_steps`` samples at ``cfg.dt``.
        x_demo: [T, D] demonstrated positions.
        xd_demo: [T, D] velocities (default: central differences of x_demo).
        xdd_demo: [T, D] accelerations (default: central differences of xd_demo).
        ridge: Tikhonov regularisation, relative to the mean diagonal of the normal equations.

    Returns:
        theta: [D, B].
    """
    x_demo = jnp.asarray(x_demo)
    if x_demo.shape != (cfg.n_steps, cfg.n_dims):
        raise ValueError(f"x_demo has shape {x_demo.shape}, expected (T, D) = {(cfg.n_steps, cfg.n_dims)}")
    if xd_demo is None:
        xd_demo = jnp.gradient(x_demo, cfg.dt, axis=0)
    if xdd_demo is None:
        xdd_demo = jnp.gradient(xd_demo, cfg.dt, axis=0)
    tau = cfg.duration
    x0, g = x_demo[0], x_demo[-1]
    f_target = tau**2 * xdd_demo - cfg.alpha * (cfg.beta_ * (g - x_demo) - tau * xd_demo)  # [T, D]
    _, phi = _normalized_basis(cfg, phase(cfg))  # [T, B]
    amp = _amplitude(cfg, x0, g)
    ok = jnp.abs(amp) > 1e-9
    safe_amp = jnp.where(ok, amp, 1.0)
    y = f_target / safe_amp  # [T, D]
    A = phi.T @ phi
    A = A + ridge * jnp.trace(A) / cfg.n_basis * jnp.eye(cfg.n_basis)
    theta = jnp.linalg.solve(A, phi.T @ y).T  # [D, B]
    return jnp.where(ok[:, None], theta, 0.0)


@functools.partial(jax.jit, static_argnums=2)
def minimum_jerk(x_start: jax.Array, x_end: jax.Array, n_steps: int) -> jax.Array:
    """Minimum-jerk trajectory ``x_start + (x_end - x_start)(10 u^3 - 15 u^4 + 6 u^5)``.

    Args:
        x_start: [D] start. x_end: [D] end.
        n_steps: number of samples, the first at ``x_start`` and the last at ``x_end``.

    Returns:
        [n_steps, D] positions.
    """
    u = jnp.linspace(0.0, 1.0, n_steps)[:, None]
    x_start, x_end = jnp.asarray(x_start), jnp.asarray(x_end)
    return x_start + (x_end - x_start) * (10 * u**3 - 15 * u**4 + 6 * u**5)


def integrate_sequence(cfg: DmpConfig, x0: jax.Array, goals: jax.Array, thetas: jax.Array) -> Trajectory:
    """Open-loop integration of a sequence of P primitives; the goal of primitive d is
    the start of primitive d+1 (Section III-D), each starting at rest.

    Args:
        cfg: DMP settings shared by the primitives.
        x0: [D] start of the first primitive.
        goals: [P, D] (sub)goals. thetas: [P, D, B] shape parameters.

    Returns:
        Trajectory with every field [P, T, ...].
    """
    starts = jnp.concatenate([jnp.asarray(x0)[None], goals[:-1]], axis=0)
    return jax.vmap(lambda s, g, th: integrate(cfg, s, g, th))(starts, goals, thetas)


AMPLITUDE_TOL = 1e-3  # |g - x0| at most this fraction of the dimension's scale counts as zero


def _starts_goals_noise(x0, goal, shape_noise) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    goal = np.atleast_2d(np.asarray(goal, dtype=float))  # [P, D]
    x0 = np.asarray(x0, dtype=float)
    if x0.shape not in (goal.shape[1:], goal.shape):
        raise ValueError(f"x0 has shape {x0.shape}, expected (D,) = {goal.shape[1:]} or (P, D) = {goal.shape}")
    if x0.ndim == 1:  # the start of the first primitive; the others start at the previous goal
        x0 = np.concatenate([x0[None], goal[:-1]], axis=0)
    noise = np.asarray(shape_noise, dtype=float)
    if noise.shape not in ((), goal.shape[1:], goal.shape):
        raise ValueError(f"shape_noise has shape {noise.shape}, expected (), (D,) or (P, D) = {goal.shape}")
    return x0, goal, np.broadcast_to(noise, goal.shape)


def zero_amplitude_dims(
    cfg: DmpConfig, x0, goal, shape_noise, tol: float = AMPLITUDE_TOL
) -> list[tuple[int, int]]:
    """The (primitive, dimension) pairs whose shape noise explores nothing (Eq. 2).

    Under ``scaling="amplitude"`` the forcing term of dimension d is ``(g_d - x0_d) theta_d^T
    phi``: where the start equals the goal, theta has no effect and shape noise drawn there is
    wasted, silently. A pair is listed when its shape noise is > 0 and
    ``|g - x0| <= tol * scale_d``, where ``scale_d`` is the dimension's own size, the largest
    ``|x0|``, ``|g|`` of dimension d over the primitives; for a dimension that is 0 throughout,
    the largest ``|g - x0|`` of the whole sequence (or 1 if nothing moves). Under
    ``scaling="none"`` nothing is listed.

    Args:
        cfg: DMP settings (its ``scaling``).
        x0: [D] start of the first primitive (the others start at the previous goal, as in
            :func:`integrate_sequence`), or [P, D] the start of each primitive.
        goal: [P, D] (or [D]) goals.
        shape_noise: [P, D] (or [D], or a scalar) std of the shape noise.
        tol: relative tolerance (default :data:`AMPLITUDE_TOL` = 1e-3).

    Returns:
        Sorted list of ``(primitive, dimension)`` indices, 0-based.
    """
    if not tol >= 0:
        raise ValueError(f"tol must be >= 0, got {tol!r}")
    if cfg.scaling != "amplitude":
        return []
    starts, goals, noise = _starts_goals_noise(x0, goal, shape_noise)
    amp = np.abs(goals - starts)  # [P, D]
    scale = np.max(np.maximum(np.abs(starts), np.abs(goals)), axis=0)  # [D]
    whole = float(amp.max()) if amp.size and amp.max() > 0 else 1.0
    scale = np.where(scale > 0, scale, whole)
    flat = (amp <= tol * scale[None]) & (noise > 0)
    return [(int(p), int(d)) for p, d in zip(*np.nonzero(flat))]


def amplitude_warning(
    cfg: DmpConfig,
    x0,
    goal,
    shape_noise,
    tol: float = AMPLITUDE_TOL,
    dim_names: tuple[str, ...] | None = None,
    field: str = "scaling",
    goal_noise=None,
) -> str | None:
    """One ``warning: ...`` line about :func:`zero_amplitude_dims`, or None if there are none.

    The line names every such dimension with its start, goal and shape noise, and the fix:
    ``scaling: none`` (or no shape noise on those dimensions). Where that goal is explored
    too (``goal_noise`` > 0) the line says that only the goal's exploration gives the
    dimension an amplitude, so its shape is explored only as far as the goal moves.

    Args:
        cfg, x0, goal, shape_noise, tol: as for :func:`zero_amplitude_dims`.
        dim_names: D names for the dimensions (default ``d0, d1, ...``).
        field: the config key that sets the scaling, e.g. ``"env.scaling"``.
        goal_noise: [P, D] (or [D], a scalar, None) std of the goal noise.
    """
    found = zero_amplitude_dims(cfg, x0, goal, shape_noise, tol)
    if not found:
        return None
    starts, goals, noise = _starts_goals_noise(x0, goal, shape_noise)
    gnoise = _starts_goals_noise(x0, goal, 0.0 if goal_noise is None else goal_noise)[2]
    names = tuple(dim_names) if dim_names is not None else tuple(f"d{d}" for d in range(goals.shape[1]))
    if len(names) != goals.shape[1]:
        raise ValueError(f"dim_names has {len(names)} names for D = {goals.shape[1]} dimensions")
    several = goals.shape[0] > 1
    parts = []
    for p, d in found:
        where = f"primitive {p} {names[d]}" if several else names[d]
        explored = f", goal noise {gnoise[p, d]:.3g}: only the goal's exploration scales it" if gnoise[p, d] > 0 else ""
        parts.append(f"{where} (x0 = {starts[p, d]:.6g}, g = {goals[p, d]:.6g}, shape noise {noise[p, d]:.3g}"
                     f"{explored})")
    shown = "; ".join(parts[:8]) + (f"; and {len(parts) - 8} more" if len(parts) > 8 else "")
    return (f"warning: the DMP forcing term is scaled by (g - x0) (scaling 'amplitude', Eq. 2), which is "
            f"~0 for {shown}: shape noise there explores nothing while g stays at x0, so those "
            f"dimensions cannot be shaped; set {field}: none to drop the factor, or give them no shape noise")
