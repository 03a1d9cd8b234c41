"""The learner's data: the pytrees of one session (``Samples``, ``Costs``, ``Buffer``,
``LearnerState``) and its static settings (``LearnerConfig``).

The functions that use them (``init / ask / tell``) are in :mod:`pi2jax.learner`, which
re-exports everything here. Axis letters: ``K`` trials, ``M`` kept trials, ``P``
primitives, ``T`` time steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Callable, NamedTuple

import jax

from pi2jax import dmp, pi2
from pi2jax.exploration import Noise
from pi2jax.types import Policy

__all__ = ["REUSE_MODES", "Samples", "Costs", "Buffer", "LearnerState", "LearnerConfig"]

REUSE_MODES = ("none", "best", "importance")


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
    """

    policy: Policy
    noise: Noise
    noise_init: Noise
    update: jax.Array
    key: jax.Array
    buffer: Buffer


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
    def buffer_size(self) -> int:
        return {"none": 0, "best": self.n_reuse, "importance": self.n_trials}[self.reuse]
