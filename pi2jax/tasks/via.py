"""A physics-free point in any number of dimensions moved by one DMP through several
via-points: ``via3d``, a 3-D motion from (0, 0, 0) to (1, 1, 1) through two via-points.

Immediate cost ``acc_weight |xdd|^2`` at every step, plus ``via_weight |x - via_i|^2`` at the
step of each via-point's time; no terminal cost. The initial policy is the minimum-jerk
straight line to the goal (it misses every via-point).

Axis letters: ``T`` time steps, ``D`` dimensions, ``B`` kernels.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, Mapping

import jax.numpy as jnp

from pi2jax import dmp, strict
from pi2jax.types import DimGroup, Policy, Rollout

__all__ = ["ViaConfig", "ViaTask", "make", "via3d"]

_AXES = ("x", "y", "z", "w")


@dataclasses.dataclass(frozen=True)
class ViaConfig:
    """Settings of a via-point task in D dimensions (D = ``len(start)``).

    Attributes:
        duration: seconds of the motion.
        dt: DMP time step (T = duration / dt).
        n_basis: B kernels per dimension.
        start: [D] start.
        goal: [D] goal (also the end of the minimum-jerk demonstration).
        acc_weight: weight of ``|xdd|^2`` per step.
        vias: the via-points, each [D].
        via_times: seconds at which each via-point is due, one per via-point, in [0, duration).
        via_weight: weight of ``|x - via|^2`` at each via time.
        dmp_scaling: the DMP's amplitude scaling, ``"amplitude"`` or ``"none"``.
    """

    duration: float = 1.0
    dt: float = 0.01
    n_basis: int = 10
    start: tuple[float, ...] = (0.0, 0.0, 0.0)
    goal: tuple[float, ...] = (1.0, 1.0, 1.0)
    acc_weight: float = 1e-6
    vias: tuple[tuple[float, ...], ...] = ((0.6, 0.1, 0.5), (0.3, 0.9, 0.8))
    via_times: tuple[float, ...] = (0.3, 0.7)
    via_weight: float = 1.0
    dmp_scaling: Literal["amplitude", "none"] = "amplitude"

    def __post_init__(self):
        d = len(self.start)
        if not 1 <= d <= len(_AXES):
            raise ValueError(f"start must have 1 to {len(_AXES)} coordinates, got {self.start!r}")
        if len(self.goal) != d:
            raise ValueError(f"goal must have D = {d} coordinates like start, got {self.goal!r}")
        if len(self.vias) != len(self.via_times):
            raise ValueError(f"via_times must give one time per via-point ({len(self.vias)}), got {self.via_times!r}")
        for v in self.vias:
            if len(v) != d:
                raise ValueError(f"vias: each via-point must have D = {d} coordinates, got {v!r}")
        for t in self.via_times:
            if not 0 <= t < self.duration:
                raise ValueError(f"via_times must be in [0, duration), got {t!r}")
        if self.dmp_scaling not in dmp.SCALINGS:
            raise ValueError(f"dmp_scaling must be one of {list(dmp.SCALINGS)}, got {self.dmp_scaling!r}")
        for name in ("acc_weight", "via_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")


class ViaTask:
    """A point moved by one DMP through via-points, costs without physics (see module doc)."""

    metric_units = {"acc": "no unit", "via": "no unit"}
    cost_terms = ("acc", "via")
    n_primitives = 1

    def __init__(self, config: ViaConfig, name: str = "via3d"):
        self.config = config
        self.name = name
        d = len(config.start)
        self.noise_groups = (d,)
        self.dim_groups = (DimGroup("point position", "", _AXES[:d]),)
        self.dmp = dmp.DmpConfig(n_dims=d, n_basis=config.n_basis, duration=config.duration, dt=config.dt,
                                 scaling=config.dmp_scaling)
        self.contexts = jnp.zeros((1, 1))  # a single context
        self.x0 = jnp.asarray(config.start, float)
        self._steps = tuple(int(round(t / config.dt)) for t in config.via_times)

    def initial_policy(self) -> Policy:
        """The minimum-jerk line from start to goal, fitted with ``dmp.fit``."""
        goal = jnp.asarray(self.config.goal, float)
        demo = dmp.minimum_jerk(self.x0, goal, self.dmp.n_steps)
        return Policy(theta=dmp.fit(self.dmp, demo)[None], goal=goal[None])

    def trajectory(self, policy: Policy) -> dmp.Trajectory:
        """The open-loop motion, every field [1, T, ...]."""
        return dmp.integrate_sequence(self.dmp, self.x0, policy.goal, policy.theta)

    def rollout(self, policy: Policy, context: Any) -> Rollout:
        """Costs of one trial: immediate [1, T], terminal [1]."""
        del context
        c = self.config
        traj = self.trajectory(policy)
        acc = c.acc_weight * jnp.sum(traj.xdd**2, axis=-1)  # [1, T]
        immediate, via_total = acc, jnp.zeros((), acc.dtype)
        for i, v in zip(self._steps, c.vias):
            cost = c.via_weight * jnp.sum((traj.x[0, i] - jnp.asarray(v, acc.dtype)) ** 2)
            immediate = immediate.at[0, i].add(cost)
            via_total = via_total + cost
        return Rollout(immediate=immediate, terminal=jnp.zeros((1,), acc.dtype),
                       metrics=dict(acc=jnp.sum(acc), via=via_total))


def make(overrides: Mapping[str, Any] | None = None, name: str = "via3d") -> ViaTask:
    """The via-point task with its config fields replaced by ``overrides``."""
    return ViaTask(strict.from_dict(ViaConfig, dict(overrides or {}), "env"), name)


# the factory named by the entry point in pyproject.toml (group "pi2jax.tasks")
def via3d(overrides: Mapping[str, Any]) -> ViaTask:
    return make(overrides, "via3d")
