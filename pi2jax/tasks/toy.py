"""Physics-free toy tasks with 2-D point DMPs, for tests, tutorials and the trainer.

One configurable task, :class:`PointTask`, covers three registered set-ups:

* ``viapoint`` - one primitive from (0, 0) to (1, 1) must pass through a via-point at a
  given time; immediate cost ``acc_weight |xdd|^2`` plus ``via_weight |x - via|^2`` at the
  via time. Initial shape: a minimum-jerk straight line (it misses the via-point).
* ``goal_target`` - one primitive whose end point should be ``target``: terminal cost
  ``target_weight |x_T - target|^2``; the optimal goal is ``target`` (the DMP converges to
  its goal), so goal learning must recover it.
* ``two_primitives`` - a sequence of two primitives (0,0) -> g1 -> g2 with acceleration
  costs on both and a terminal cost pulling the end of the second to ``target``. The first
  primitive's own cost pulls g1 towards the start; the second's cost pulls it towards the
  target, so ``greedy`` subgoal learning ends with a higher total cost than ``sequence``
  (PI²SEQ), as in the paper's Fig. 15.
* ``reach_obstacle`` - one primitive from (0, 0) to (1, 0) past a disc obstacle centred on
  the straight line: immediate cost ``acc_weight |xdd|^2`` plus ``obstacle_weight`` times the
  depth inside the disc; ``success`` = 1 when the path never enters it deeper than 1 % of
  the radius. The start equals the
  goal in y, so under ``dmp_scaling: amplitude`` (Eq. 2's ``(g - x0)`` factor) y cannot be
  shaped and the path cannot leave the line; under ``dmp_scaling: none`` it can.
* ``viapoint_moved`` - ``viapoint`` with the via-point at (0.3, 0.2), due at 0.7 s (behind
  the start, late in the motion).
* ``reach_disc`` - from (0, 0) to (1, 1) around a disc of radius 0.2 at (0.55, 0.45), just
  off the straight line: the cost of ``reach_obstacle`` (a hinge on the depth inside the
  disc), with both dimensions free to be shaped.

Every task's DMP takes ``dmp_scaling`` from its config (the name the MuJoCo tasks use too) (``"amplitude"``, Eq. 2, or ``"none"``).

Axis letters: ``P`` primitives, ``T`` time steps, ``D`` = 2 dimensions, ``B`` kernels.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, Mapping

import jax
import jax.numpy as jnp

from pi2jax import dmp, strict
from pi2jax.types import DimGroup, Policy, Rollout

__all__ = ["PointConfig", "PointTask", "PRESETS", "make", "viapoint", "goal_target", "two_primitives",
           "reach_obstacle", "viapoint_moved", "reach_disc"]


@dataclasses.dataclass(frozen=True)
class PointConfig:
    """Settings of a 2-D point task.

    Attributes:
        duration: seconds per primitive.
        dt: DMP time step (T = duration / dt).
        n_basis: B kernels per dimension.
        start: [2] start of the first primitive.
        goals: P initial (sub)goals, each [2]; also where the demonstrated minimum-jerk
            segments end.
        acc_weight: weight of ``|xdd|^2`` per step, for every primitive.
        via: [2] via-point, or None.
        via_time: seconds into primitive ``via_primitive`` at which ``via`` is due.
        via_primitive: which primitive the via-point belongs to.
        via_weight: weight of ``|x - via|^2`` at the via time.
        target: [2] where the last primitive should end, or None.
        target_weight: weight of ``|x_T - target|^2`` (terminal cost of the last primitive).
        obstacle: [2] centre of a disc obstacle, or None.
        obstacle_radius: its radius.
        obstacle_weight: weight per step of the depth inside the disc, ``max(0, r - |x - c|)``.
        dmp_scaling: the DMP's amplitude scaling, ``"amplitude"`` (Eq. 2's ``(g - x0)``) or
            ``"none"`` (see :class:`pi2jax.dmp.DmpConfig`).
    """

    duration: float = 1.0
    dt: float = 0.01
    n_basis: int = 10
    start: tuple[float, float] = (0.0, 0.0)
    goals: tuple[tuple[float, float], ...] = ((1.0, 1.0),)
    acc_weight: float = 1e-6
    via: tuple[float, float] | None = (0.5, 0.9)
    via_time: float = 0.5
    via_primitive: int = 0
    via_weight: float = 1.0
    target: tuple[float, float] | None = None
    target_weight: float = 1.0
    obstacle: tuple[float, float] | None = None
    obstacle_radius: float = 0.2
    obstacle_weight: float = 10.0
    dmp_scaling: Literal["amplitude", "none"] = "amplitude"

    def __post_init__(self):
        if self.dmp_scaling not in dmp.SCALINGS:
            raise ValueError(f"dmp_scaling must be one of {list(dmp.SCALINGS)}, got {self.dmp_scaling!r}")
        if not self.obstacle_radius > 0:
            raise ValueError(f"obstacle_radius must be > 0, got {self.obstacle_radius!r}")
        if len(self.goals) < 1:
            raise ValueError("goals must list at least one primitive goal")
        if self.via is not None and not 0 <= self.via_time < self.duration:
            raise ValueError(f"via_time must be in [0, duration), got {self.via_time!r}")
        if not 0 <= self.via_primitive < len(self.goals):
            raise ValueError(f"via_primitive must index goals, got {self.via_primitive!r}")
        for name in ("acc_weight", "via_weight", "target_weight", "obstacle_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")


PRESETS: dict[str, dict[str, Any]] = {
    "viapoint": {},
    "goal_target": dict(via=None, goals=((1.0, 1.0),), target=(0.7, 1.3), target_weight=10.0),
    "two_primitives": dict(
        via=None, goals=((1.0, 0.0), (2.0, 0.0)), target=(2.0, 0.0), target_weight=10.0, acc_weight=1e-3
    ),
    "reach_obstacle": dict(via=None, goals=((1.0, 0.0),), obstacle=(0.5, 0.0), obstacle_radius=0.2,
                           obstacle_weight=10.0, acc_weight=1e-4),
    "viapoint_moved": dict(via=(0.3, 0.2), via_time=0.7),
    "reach_disc": dict(via=None, goals=((1.0, 1.0),), obstacle=(0.55, 0.45), obstacle_radius=0.2,
                       obstacle_weight=10.0, acc_weight=1e-4),
}


class PointTask:
    """A 2-D point moved by a sequence of DMPs, costs without physics (see module doc)."""

    noise_groups = (2,)
    dim_groups = (DimGroup("point position", "", ("x", "y")),)  # a position: pi2jax.plots draws its paths
    metric_units = {"acc": "no unit", "via": "no unit", "target": "no unit", "obstacle": "no unit",
                    "success": "1 = never inside the disc, else 0"}

    def __init__(self, config: PointConfig, name: str = "viapoint"):
        self.config = config
        self.name = name
        self.n_primitives = len(config.goals)
        self.dmp = dmp.DmpConfig(n_dims=2, n_basis=config.n_basis, duration=config.duration, dt=config.dt,
                                 scaling=config.dmp_scaling)
        self.contexts = jnp.zeros((1, 1))  # a single context, no uncertainty
        self.x0 = jnp.asarray(config.start)  # [D] start of the first primitive
        terms = ("acc", "via", "target") + (("obstacle",) if config.obstacle is not None else ())
        self.cost_terms = terms

    def initial_policy(self) -> Policy:
        """Minimum-jerk segments between start and goals, fitted with ``dmp.fit``."""
        c = self.config
        starts = [c.start] + list(c.goals[:-1])
        thetas, goals = [], []
        for s, g in zip(starts, c.goals):
            demo = dmp.minimum_jerk(jnp.asarray(s), jnp.asarray(g), self.dmp.n_steps)
            thetas.append(dmp.fit(self.dmp, demo))
            goals.append(jnp.asarray(g))
        return Policy(theta=jnp.stack(thetas), goal=jnp.stack(goals))

    def trajectory(self, policy: Policy) -> dmp.Trajectory:
        """The open-loop DMP motion of the sequence, every field [P, T, ...]."""
        return dmp.integrate_sequence(self.dmp, self.x0, policy.goal, policy.theta)

    def rollout(self, policy: Policy, context: jax.Array) -> Rollout:
        """Costs of one trial: immediate [P, T], terminal [P]."""
        del context
        c = self.config
        traj = self.trajectory(policy)
        acc = c.acc_weight * jnp.sum(traj.xdd**2, axis=-1)  # [P, T]
        immediate = acc
        via_cost = jnp.zeros(())
        if c.via is not None:
            i = int(round(c.via_time / c.dt))
            via_cost = c.via_weight * jnp.sum((traj.x[c.via_primitive, i] - jnp.asarray(c.via)) ** 2)
            immediate = immediate.at[c.via_primitive, i].add(via_cost)
        terminal = jnp.zeros((self.n_primitives,), acc.dtype)
        target_cost = jnp.zeros(())
        if c.target is not None:
            target_cost = c.target_weight * jnp.sum((traj.x[-1, -1] - jnp.asarray(c.target)) ** 2)
            terminal = terminal.at[-1].set(target_cost)
        metrics = dict(acc=jnp.sum(acc), via=via_cost, target=target_cost)
        if c.obstacle is not None:
            dist = jnp.linalg.norm(traj.x - jnp.asarray(c.obstacle), axis=-1)  # [P, T]
            depth = jnp.maximum(c.obstacle_radius - dist, 0.0)
            immediate = immediate + c.obstacle_weight * depth
            metrics["obstacle"] = c.obstacle_weight * jnp.sum(depth)
            # grazing counts: the learned path runs along the rim (depth ~1e-7 in float32)
            metrics["success"] = (jnp.max(depth) <= 0.01 * c.obstacle_radius).astype(acc.dtype)
        return Rollout(immediate=immediate, terminal=terminal, metrics=metrics)


def make(name: str, overrides: Mapping[str, Any] | None = None) -> PointTask:
    """The preset ``name`` (a key of ``PRESETS``) with its config fields replaced by ``overrides``."""
    if name not in PRESETS:
        raise ValueError(f"unknown toy task {name!r} (known: {', '.join(PRESETS)})")
    cfg = strict.from_dict(PointConfig, {**PRESETS[name], **dict(overrides or {})}, "env")
    return PointTask(cfg, name)


# the factories named by the entry points in pyproject.toml (group "pi2jax.tasks")
def viapoint(overrides: Mapping[str, Any]) -> PointTask:
    return make("viapoint", overrides)


def goal_target(overrides: Mapping[str, Any]) -> PointTask:
    return make("goal_target", overrides)


def two_primitives(overrides: Mapping[str, Any]) -> PointTask:
    return make("two_primitives", overrides)


def reach_obstacle(overrides: Mapping[str, Any]) -> PointTask:
    return make("reach_obstacle", overrides)


def viapoint_moved(overrides: Mapping[str, Any]) -> PointTask:
    return make("viapoint_moved", overrides)


def reach_disc(overrides: Mapping[str, Any]) -> PointTask:
    return make("reach_disc", overrides)
