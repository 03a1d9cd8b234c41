"""The learner's data: the pytrees of one session (``Samples``, ``Costs``, ``Buffer``,
``LearnerState``) and its static settings (``LearnerConfig``).

The functions that use them (``init / ask / tell``) are in :mod:`pi2jax.learner`, which
re-exports everything here. Axis letters: ``K`` trials, ``M`` kept trials, ``P``
primitives, ``T`` time steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Callable, NamedTuple

import jax

from pi2jax import dmp, pi2
from pi2jax.exploration import COVARIANCE_MODES, Covariance, Noise
from pi2jax.types import Policy

__all__ = ["REUSE_MODES", "COVARIANCE_MODES", "OPTIMIZERS", "Samples", "Costs", "Buffer", "LearnerState", "LearnerConfig"]

REUSE_MODES = ("none", "best", "importance")
OPTIMIZERS = ("pi2", "cma_es", "sep_cma_es", "simple_es")
"""``pi2``: the PI² family of this module; ``cma_es`` / ``sep_cma_es`` / ``simple_es``: evosax
(the ``baselines``
extra) CMA_ES / Sep_CMA_ES / SimpleES over the same parameters, as baselines (:mod:`pi2jax.baselines`)."""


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
    """State of one learning session.

    Attributes:
        policy: current parameters (theta [P, D, B], goal [P, D]).
        noise: current exploration magnitudes (fields [P, D]).
        noise_init: initial magnitudes (``cfg.decay`` scales these).
        update: [] int32, number of updates so far (u).
        key: PRNG key.
        buffer: trials kept for the next update.
        covar: the adapted exploration covariance (``cfg.covariance`` ``diagonal`` or
            ``full``; ``noise`` then holds its magnitudes, for logs); empty fields with
            ``decay``. None only in states built by hand.
        baseline: the state of a baseline optimiser (``cfg.optimizer`` other than ``pi2``),
            else None.
    """

    policy: Policy
    noise: Noise
    noise_init: Noise
    update: jax.Array
    key: jax.Array
    buffer: Buffer
    covar: Covariance | None = None
    baseline: Any = None


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Static settings of the learner (hashable).

    Attributes:
        dmp: DMP settings shared by all primitives (gives T, B and the kernels).
        n_primitives: P.
        n_trials: K, new exploratory parameter sets per update.
        strategy: one of ``pi2.STRATEGIES``.
        reuse: ``none``, ``best`` (keep the ``n_reuse`` best trials of the previous
            update, Section IV-B1) or ``importance`` (importance mixing, Section IV-D).
        n_reuse: trials kept by ``best``.
        eliteness: h of the normalised exponent (Eq. 8), used when ``temperature`` is None.
        temperature: explicit lambda of Eq. 8, or None.
        decay: gamma in (0, 1], exploration decays as ``gamma^u`` (Section IV-D); or any
            schedule ``update count -> multiplier of Sigma_init`` (e.g. an optax schedule),
            as optax takes a number or a schedule for a learning rate.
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
    strategy: str = "sequence"
    reuse: str = "none"
    n_reuse: int = 0
    eliteness: float = 10.0
    temperature: float | None = None
    decay: float | Callable[[jax.Array], jax.Array] = 0.9
    control_cost: float = 0.0
    min_refresh: float = 0.01
    weighting: str = "pi2"
    covariance: str = "decay"
    covariance_rate: float = 1.0
    covariance_min: float = 0.0
    covariance_max: float | None = None
    optimizer: str = "pi2"

    def __post_init__(self):
        if self.strategy not in pi2.STRATEGIES:
            raise ValueError(f"strategy must be one of {pi2.STRATEGIES}, got {self.strategy!r}")
        if self.reuse not in REUSE_MODES:
            raise ValueError(f"reuse must be one of {REUSE_MODES}, got {self.reuse!r}")
        for name, low in (("n_trials", 2), ("n_primitives", 1), ("n_reuse", 0)):
            self._require_int(name, low)
        if self.reuse == "best" and self.n_reuse < 1:
            raise ValueError(f"reuse='best' needs n_reuse >= 1, got {self.n_reuse!r}")
        if not self.eliteness > 0:
            raise ValueError(f"eliteness (h) must be > 0, got {self.eliteness!r}")
        if self.temperature is not None and not self.temperature > 0:
            raise ValueError(f"temperature (lambda) must be > 0, got {self.temperature!r}")
        gamma = isinstance(self.decay, numbers.Real) and not isinstance(self.decay, bool)  # True is a Real: gamma = 1
        if not callable(self.decay) and not (gamma and 0 < self.decay <= 1):
            raise ValueError(f"decay must be gamma in (0, 1] or a schedule (update -> multiplier), got {self.decay!r}")
        if not self.control_cost >= 0:
            raise ValueError(f"control_cost must be >= 0, got {self.control_cost!r}")
        if not 0 < self.min_refresh <= 1:
            raise ValueError(f"min_refresh must be in (0, 1], got {self.min_refresh!r}")
        if self.weighting not in pi2.WEIGHTINGS:
            raise ValueError(f"weighting must be one of {pi2.WEIGHTINGS}, got {self.weighting!r}")
        if self.covariance not in COVARIANCE_MODES:
            raise ValueError(f"covariance must be one of {COVARIANCE_MODES}, got {self.covariance!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if not 0 < self.covariance_rate <= 1:
            raise ValueError(f"covariance_rate must be in (0, 1], got {self.covariance_rate!r}")
        if not self.covariance_min >= 0:
            raise ValueError(f"covariance_min must be >= 0, got {self.covariance_min!r}")
        if self.covariance_max is not None and not self.covariance_max >= max(self.covariance_min, 1e-300):
            raise ValueError(f"covariance_max must be > 0 and >= covariance_min, got {self.covariance_max!r}")
        if self.adapts_covariance and self.reuse == "importance":
            raise ValueError("reuse='importance' needs covariance='decay' (its densities are diagonal Gaussians)")
        if self.optimizer != "pi2" and (self.reuse != "none" or self.adapts_covariance or self.weighting != "pi2"):
            raise ValueError(
                f"optimizer={self.optimizer!r} adapts its own search distribution: it needs reuse='none', "
                "covariance='decay' and weighting='pi2' (the defaults)"
            )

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
