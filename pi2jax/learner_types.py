"""The learner's data: the pytrees of one session (``Samples``, ``Costs``, ``Buffer``,
``LearnerState``, ``TellMetrics``) and its settings (``LearnerConfig``).

``LearnerConfig`` is a pytree: the settings that fix shapes or branches (sizes, modes, the
DMP, a named or Python schedule) are its static structure, the weighting and exploration
hyperparameters (:data:`TRACEABLE`, and ``decay`` when it is a number) are its leaves. So a
config passes to ``jax.jit`` as a plain argument, equal configs share one compiled program,
and ``jax.vmap`` over ``dataclasses.replace(cfg, eliteness=h)`` sweeps h in one program.

The learners that use them are in :mod:`pi2jax.learners` (:mod:`pi2jax.learner` keeps the
config-taking ``init / ask / tell`` and re-exports everything here). Axis letters: ``K`` trials, ``M`` kept trials, ``P``
primitives, ``T`` time steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Callable, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pi2jax import dmp, pi2
from pi2jax.exploration import COVARIANCE_MODES, DECAY_OF, Covariance, Noise, Schedule
from pi2jax.types import Policy

__all__ = [
    "REUSE_MODES",
    "COVARIANCE_MODES",
    "DECAY_OF",
    "OPTIMIZERS",
    "TRACEABLE",
    "Samples",
    "Costs",
    "Buffer",
    "LearnerState",
    "TellMetrics",
    "LearnerConfig",
]

REUSE_MODES = ("none", "best", "importance")
OPTIMIZERS = ("pi2", "cma_es", "sep_cma_es", "simple_es")
"""``pi2``: the PI² family; ``cma_es`` / ``sep_cma_es`` / ``simple_es``: evosax (the ``baselines``
extra) CMA_ES / Sep_CMA_ES / SimpleES over the same parameters (:mod:`pi2jax.learners.evosax_adapter`)."""


class Samples(NamedTuple):
    """K exploratory parameter sets.

    Attributes:
        policy: Policy with a leading K axis, ``theta + eps`` and ``g + eps_g``: what to simulate.
        eps: Policy with a leading K axis, the exploration that was added.
    """

    policy: Policy
    eps: Policy


class Costs(NamedTuple):
    """Costs of K trials (contexts already averaged).

    Attributes:
        immediate: [K, P, T] immediate costs r_t (control cost excluded: ``tell`` adds it).
        terminal: [K, P] terminal costs phi_tN of each primitive.
    """

    immediate: jax.Array
    terminal: jax.Array


class Buffer(NamedTuple):
    """Trials kept from the previous update (reuse or importance mixing).

    With ``reuse='none'`` (M = 0) ``policy``, ``costs`` and ``valid`` are None rather than
    empty arrays, so that the state has no zero-size leaf (orbax cannot store one).

    Attributes:
        policy: Policy [M, ...], the simulated (absolute) parameters.
        costs: Costs [M, ...].
        valid: [M] bool; empty slots are False.
        mean: Policy, the mean they were drawn around (for importance mixing).
        noise: Noise, the magnitudes they were drawn with.
    """

    policy: Policy
    costs: Costs
    valid: jax.Array
    mean: Policy
    noise: Noise


class LearnerState(NamedTuple):
    """State of one learning session of the PI² family (:mod:`pi2jax.learners.path_integral`;
    the evosax learners have their own, :class:`pi2jax.learners.EvosaxState`).

    Attributes:
        policy: current parameters (theta [P, D, B], goal [P, D]).
        noise: current exploration magnitudes (fields [P, D]).
        noise_init: initial magnitudes (``cfg.decay`` scales these).
        update: [] int32, number of updates so far (u).
        key: PRNG key.
        buffer: trials kept for the next update.
        covar: the adapted exploration covariance (``cfg.covariance`` ``diagonal`` or
            ``full``; ``noise`` then holds its magnitudes, for logs); None with ``decay``.
    """

    policy: Policy
    noise: Noise
    noise_init: Noise
    update: jax.Array
    key: jax.Array
    buffer: Buffer
    covar: Covariance | None = None


class TellMetrics(NamedTuple):
    """What one update saw (from ``learner.tell_with_metrics``).

    Costs are total costs of the trials the update learned from: every primitive, the
    control cost of Eq. 7 included (the baselines: their fitness).

    Attributes:
        n_trials: [] int32, M: the trials the update learned from (the K new ones and, by
            reuse mode, kept ones).
        n_valid: [] int32, those with finite costs (kept ones: also not an empty slot).
        n_valid_new: [] int32, valid trials among the K new samples.
        best_cost: [] lowest total cost of a valid trial (inf if none).
        mean_cost: [] mean total cost of the valid trials (nan if none).
        skipped: [] bool, no trial was valid: shapes, goals, covariance (and a baseline's
            search distribution) are unchanged; the update count still advances and the
            exploration decays with it.
    """

    n_trials: jax.Array
    n_valid: jax.Array
    n_valid_new: jax.Array
    best_cost: jax.Array
    mean_cost: jax.Array
    skipped: jax.Array

    @classmethod
    def of(cls, total: jax.Array, valid: jax.Array, valid_new: jax.Array) -> "TellMetrics":
        """From the total costs [M] of the trials, their validity [M] and that of the K new ones [K]."""
        n = jnp.sum(valid).astype(jnp.int32)
        safe = jnp.where(valid, total, 0.0)
        return cls(
            n_trials=jnp.asarray(total.shape[0], jnp.int32),
            n_valid=n,
            n_valid_new=jnp.sum(valid_new).astype(jnp.int32),
            best_cost=jnp.min(jnp.where(valid, total, jnp.inf)),
            mean_cost=jnp.where(n > 0, jnp.sum(safe) / jnp.maximum(n, 1), jnp.nan),
            skipped=n == 0,
        )


TRACEABLE = (
    "eliteness",
    "temperature",
    "control_cost",
    "min_refresh",
    "covariance_rate",
    "covariance_min",
    "covariance_max",
)
"""``LearnerConfig`` fields that are pytree leaves (with ``decay`` when it is a number): they
change no shape and no branch, so they may be traced (``jit`` arguments, ``vmap`` sweeps).
``None`` (``temperature``, ``covariance_max``) is part of the structure: a config with a
temperature and one without are two programs."""


def _is_tracer(value: Any) -> bool:
    return isinstance(value, jax.core.Tracer)


def _values(name: str, value: Any) -> np.ndarray | None:
    """``value`` as a float array to check now, or None for a traced value (checked by nobody:
    it comes from a program, e.g. a vmap over configs)."""
    if _is_tracer(value):
        return None
    if isinstance(value, bool) or isinstance(value, (str, bytes)) or callable(value):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if a.dtype == object:
        raise ValueError(f"{name} must be a number, got {value!r}")
    return a


_ELITENESS_DEFAULT = 10.0


def _canonical(value: Any) -> Any:
    """A concrete scalar (Python int or float, NumPy or JAX scalar, 0-d array) as a Python
    float; anything else (None, a tracer, an array of a sweep) as it is."""
    if value is None or _is_tracer(value) or isinstance(value, bool) or np.ndim(value) != 0:
        return value
    if isinstance(value, (numbers.Real, np.generic, np.ndarray, jax.Array)):
        return float(value)
    return value


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Settings of the learner: a pytree (see the module docstring) and, with concrete
    values, hashable (so it may also be a static argument).

    Scalar leaves given from Python (an int, a NumPy or JAX scalar, a 0-d array) are stored
    as Python floats, so equal values make equal configs and share one compiled program
    (``jnp.float32(5.0)`` would otherwise be a strongly typed argument, ``5.0`` a weakly
    typed one: two programs). The other fields are static: tracing one (``vmap`` over
    ``n_trials``) is refused with a message that says so.

    Attributes:
        dmp: DMP settings shared by all primitives (gives T, B and the kernels).
        n_primitives: P.
        n_trials: K, new exploratory parameter sets per update.
        strategy: one of ``pi2.STRATEGIES``.
        reuse: ``none``, ``best`` (keep the ``n_reuse`` best trials of the previous
            update, Section IV-B1) or ``importance`` (importance mixing, Section IV-D).
        n_reuse: trials kept by ``best``.
        eliteness: h of the normalised exponent (Eq. 8), used when ``temperature`` is None.
        temperature: explicit lambda of Eq. 8, or None. Eq. 8 takes one of the two: a
            temperature beside an eliteness other than its default (10) is refused rather
            than the eliteness silently ignored (so is a traced eliteness under a given
            temperature: a sweep of h that would return identical rows).
        decay: gamma in (0, 1], exploration decays as ``gamma^u`` (Section IV-D); a named
            :class:`~pi2jax.exploration.Schedule` (``exponential``, ``cosine``, ``linear``;
            in YAML a mapping, e.g. ``{schedule: cosine, steps: 20, end: 0.1}``); or any
            schedule ``update count -> multiplier`` (e.g. an optax schedule), as optax takes
            a number or a schedule for a learning rate. A number is a traceable leaf; a
            schedule is static (named ones compare by value, functions by identity).
        decay_of: what the decay multiplies (``exploration.DECAY_OF``), by default
            ``variance`` as the paper's text reads; ``std`` (the
            standard deviations, ``sigma_u = f(u) sigma_init``) or ``variance``
            (``sigma_u^2 = f(u) sigma_init^2``: the paper's ``Sigma = gamma^u Sigma_init``
            with Sigma the variance of Sec. III-A; ``gamma^(u/2)`` on the standard
            deviations). Not used by the covariance modes, which apply no decay.
        control_cost: r with ``R = r I`` (Eq. 7).
        min_refresh: minimal refresh rate of importance mixing.
        weighting: how the shape update weighs the trials (``pi2.WEIGHTINGS``): ``pi2``
            per time step (Eq. 7-11, the paper) or ``pibb`` from each trial's total cost
            (PI^BB, Stulp & Sigaud 2013). Goals use total costs either way.
        covariance: how exploration evolves (``exploration.COVARIANCE_MODES``): ``decay``
            (``gamma^u Sigma_init``, the paper) or ``diagonal`` / ``full``: re-estimated
            every update from the weighted trials (PI²-CMA, Stulp & Sigaud 2012), one
            block per primitive and DMP dimension (``full``: over its B shape weights;
            goals have one variance per dimension). ``decay`` is not applied then.
            Self-setting exploration (diagonal, beyond PI²-CMA): ``csa`` also scales the
            covariance every update by cumulative step-size adaptation (CMA-ES's CSA,
            :func:`pi2jax.exploration.csa_factor`), so it grows while updates keep their
            direction and shrinks while they cancel; ``levels`` draws the K trials at
            several exploration levels at once (:func:`pi2jax.exploration.level_multipliers`),
            so the estimate moves towards the level whose trials win.
        covariance_rate: learning rate of the covariance, in (0, 1]: ``C = (1 - rate) C +
            rate C_new`` (dmpbbo's ``learning_rate``).
        covariance_min: lower bound of the adapted standard deviations, relative to
            Sigma_init (0: none).
        covariance_max: upper bound relative to Sigma_init, or None.
        optimizer: ``pi2`` (this learner) or ``cma_es`` (evosax CMA-ES over the explored
            parameters, scaled by Sigma_init; needs ``pip install pi2jax[baselines]``).
    """

    dmp: dmp.DmpConfig
    n_primitives: int = 1
    n_trials: int = 10
    strategy: Literal["shape", "goal", "greedy", "sequence"] = "sequence"
    reuse: Literal["none", "best", "importance"] = "none"
    n_reuse: int = 0
    eliteness: float = _ELITENESS_DEFAULT
    temperature: float | None = None
    decay: float | Schedule | Callable[[jax.Array], jax.Array] = 0.9
    decay_of: Literal["std", "variance"] = "variance"
    control_cost: float = 0.0
    min_refresh: float = 0.01
    weighting: Literal["pi2", "pibb"] = "pi2"
    covariance: Literal["decay", "diagonal", "full", "levels", "csa"] = "decay"
    covariance_rate: float = 1.0
    covariance_min: float = 0.0
    covariance_max: float | None = None
    optimizer: Literal["pi2", "cma_es", "sep_cma_es", "simple_es"] = "pi2"

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name not in TRACEABLE + ("decay",) and _is_tracer(getattr(self, f.name)):
                raise ValueError(
                    f"{f.name} is a static field of LearnerConfig (it fixes shapes or branches): it cannot be traced "
                    f"(jit argument, vmap); build one config per value in Python (a loop, or a static argument "
                    f"of jit); the traceable fields are {', '.join(TRACEABLE)} and a numeric decay"
                )
        if self.strategy not in pi2.STRATEGIES:
            raise ValueError(f"strategy must be one of {pi2.STRATEGIES}, got {self.strategy!r}")
        if self.reuse not in REUSE_MODES:
            raise ValueError(f"reuse must be one of {REUSE_MODES}, got {self.reuse!r}")
        for name, low in (("n_trials", 2), ("n_primitives", 1), ("n_reuse", 0)):
            self._require_int(name, low)
        if self.reuse == "best" and self.n_reuse < 1:
            raise ValueError(f"reuse='best' needs n_reuse >= 1, got {self.n_reuse!r}")
        self._check("eliteness (h)", self.eliteness, lambda a: a > 0, "> 0")
        if self.temperature is not None:
            self._check("temperature (lambda)", self.temperature, lambda a: a > 0, "> 0")
        if not callable(self.decay):  # gamma: a number (or array of a sweep), unless traced
            try:
                gamma = _values("decay", self.decay)
            except ValueError:
                gamma = np.nan
            if gamma is not None and not np.all((gamma > 0) & (gamma <= 1)):
                raise ValueError(f"decay must be gamma in (0, 1] or a schedule (update -> multiplier), got {self.decay!r}")
        if self.decay_of not in DECAY_OF:
            raise ValueError(f"decay_of must be one of {DECAY_OF}, got {self.decay_of!r}")
        self._check("control_cost", self.control_cost, lambda a: a >= 0, ">= 0")
        self._check("min_refresh", self.min_refresh, lambda a: (a > 0) & (a <= 1), "in (0, 1]")
        if self.weighting not in pi2.WEIGHTINGS:
            raise ValueError(f"weighting must be one of {pi2.WEIGHTINGS}, got {self.weighting!r}")
        if self.covariance not in COVARIANCE_MODES:
            raise ValueError(f"covariance must be one of {COVARIANCE_MODES}, got {self.covariance!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        self._check("covariance_rate", self.covariance_rate, lambda a: (a > 0) & (a <= 1), "in (0, 1]")
        low = self._check("covariance_min", self.covariance_min, lambda a: a >= 0, ">= 0")
        if self.covariance_max is not None:
            floor = 1e-300 if low is None else np.maximum(low, 1e-300)
            self._check("covariance_max", self.covariance_max, lambda a: a >= floor, "> 0 and >= covariance_min")
        if self.adapts_covariance and self.reuse == "importance":
            raise ValueError("reuse='importance' needs covariance='decay' (its densities are diagonal Gaussians)")
        if self.optimizer != "pi2" and (self.reuse != "none" or self.adapts_covariance or self.weighting != "pi2"):
            raise ValueError(
                f"optimizer={self.optimizer!r} adapts its own search distribution: it needs reuse='none', "
                "covariance='decay' and weighting='pi2' (the defaults)"
            )
        self._refuse_ignored_eliteness()
        for name in TRACEABLE + (() if callable(self.decay) else ("decay",)):
            object.__setattr__(self, name, _canonical(getattr(self, name)))

    def _refuse_ignored_eliteness(self) -> None:
        """Eq. 8 takes lambda from ``temperature`` when one is given, else from ``eliteness``:
        both given (an eliteness other than its default, or a traced one under a concrete
        temperature, i.e. a sweep of h) is refused, not one silently ignored."""
        if self.temperature is None:
            return
        h = self.eliteness
        if _is_tracer(h):
            conflict = not _is_tracer(self.temperature)
        else:
            conflict = not np.all(np.asarray(h, dtype=float) == _ELITENESS_DEFAULT)
        if conflict:
            shown = "<traced>" if _is_tracer(h) else repr(_canonical(h))
            raise ValueError(
                f"eliteness={shown} is ignored beside temperature={_canonical(self.temperature)!r}: Eq. 8 takes lambda "
                f"from the temperature when one is given; give one of them (temperature=None to use the eliteness)"
            )

    def _check(self, name: str, value: Any, ok: Callable[[np.ndarray], Any], want: str) -> np.ndarray | None:
        """A number (or array, e.g. of a sweep) with ``ok`` everywhere; a traced value is not
        checked. Returns the checked values (None if traced)."""
        a = _values(name, value)
        if a is not None and not np.all(ok(a)):
            raise ValueError(f"{name} must be {want}, got {value!r}")
        return a

    def _require_int(self, name: str, low: int) -> None:
        """An integer >= ``low`` (NumPy integers too, stored as ``int`` to stay static)."""
        value = getattr(self, name)
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
            axis = {"n_trials": " (K)", "n_primitives": " (P)"}.get(name, "")
            raise ValueError(f"{name}{axis} must be an int >= {low}, got {value!r}")
        object.__setattr__(self, name, int(value))

    @property
    def explores_shape(self) -> bool:
        return self.strategy in ("shape", "greedy", "sequence")

    @property
    def explores_goal(self) -> bool:
        return self.strategy in ("goal", "greedy", "sequence")

    @property
    def adapts_covariance(self) -> bool:
        return self.covariance != "decay"

    @property
    def buffer_size(self) -> int:
        return {"none": 0, "best": self.n_reuse, "importance": self.n_trials}[self.reuse]


_STATIC = tuple(f.name for f in dataclasses.fields(LearnerConfig) if f.name not in TRACEABLE + ("decay",))


def _flatten(cfg: LearnerConfig):
    leaf_decay = not callable(cfg.decay)
    children = [(jax.tree_util.GetAttrKey(n), getattr(cfg, n)) for n in TRACEABLE]
    children.append((jax.tree_util.GetAttrKey("decay"), cfg.decay if leaf_decay else None))
    aux = (tuple(getattr(cfg, n) for n in _STATIC), None if leaf_decay else cfg.decay)
    return children, aux


def _unflatten(aux, children) -> LearnerConfig:
    # not through __init__: JAX rebuilds configs with tracers, axis specs and placeholders
    static, decay = aux
    cfg = object.__new__(LearnerConfig)
    for name, value in zip(_STATIC, static):
        object.__setattr__(cfg, name, value)
    for name, value in zip(TRACEABLE, children):
        object.__setattr__(cfg, name, value)
    object.__setattr__(cfg, "decay", children[-1] if decay is None else decay)
    return cfg


jax.tree_util.register_pytree_with_keys(LearnerConfig, _flatten, _unflatten)
