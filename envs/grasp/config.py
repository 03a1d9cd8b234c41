"""Settings of the grasping task (paper Sec. IV): :class:`GraspConfig` and the ROBUST_GRASP preset."""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import numpy as np

from ..scene_config import SceneConfig
from pi2jax import dmp, strict

__all__ = ["GraspConfig", "ROBUST_GRASP", "DURATION", "quat_pitch"]

DURATION = 4.0  # s, the whole DMP (paper Fig. 8)


def quat_pitch(deg: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``deg`` degrees about the world y axis.

    The hand's palm normal (its local +z) then points along ``(sin deg, 0, cos deg)``:
    90 = horizontal along +x (the grasp), 120 = forward and 30 degrees down.
    """
    a = np.deg2rad(deg) / 2.0
    return np.array([np.cos(a), 0.0, np.sin(a), 0.0])


@dataclasses.dataclass(frozen=True)
class GraspConfig(SceneConfig):
    """Settings of the grasping task (strict: unknown keys are errors); the physics, DMP,
    arm and blow-up fields are :class:`envs.scene_config.SceneConfig`'s.

    Attributes:
        axis: ``x`` (along the approach direction) or ``y`` (lateral): the axis along which the
            bottle is displaced by each of ``offsets`` when they are numbers; ignored when
            ``offsets`` are [dx, dy] pairs.
        offsets: one context each (C = len(offsets)): displacements in metres along ``axis``,
            or [dx, dy] pairs (a 2-D grid of bottle positions).
        reach_duration: seconds of the demonstrated reach (minimum jerk, initial pose ->
            grasp pose with the preshaped hand); the closing takes the rest of the 4 s.
        lift_duration: seconds of the scripted lift after the DMP.
        lift_height: metres the arm is commanded to raise the palm during the lift.
        init_pos: [3] initial palm position (m).
        init_pitch: initial palm pitch (degrees about world y, see :func:`quat_pitch`).
        init_hand: [4] initial hand joints [spread, f1, f2, thumb] (rad).
        grasp_pos: [3] demonstrated grasp palm position, relative to the perceived bottle
            axis at table height (m): palm face 10 cm behind the bottle axis (5 cm from its
            surface), 8 cm above the table.
        grasp_pitch: demonstrated grasp pitch (degrees; 90 = palm normal along +x).
        grasp_spread: demonstrated spread angle (rad).
        preshape_flex: flex angle of all three fingers at the end of the reach (rad, < 0 opens).
        grasp_flex: flex target of all three fingers at the end of the closing (rad); the
            goal of the DMP is the grasp pose with these finger targets.
        bottle_mass: mass of the bottle (kg; 0.4 as in the scene), set in the model at build.
        bottle_friction: sliding friction of the bottle's geom (MuJoCo uses the larger of the
            two geoms' coefficients: hand 1.0, table 0.4).
        acc_weight: weight of the integral of the squared DMP acceleration (summed over the
            D dims): immediate cost ``acc_weight * |xdd_t|**2 * dmp_dt`` per step (Eq. 23).
            The paper's 1e-9 was chosen so that accelerations make at most 5% of the initial
            cost; the initial movement has sum_t |xdd_t|^2 dt = 213, so 7e-5 gives 0.015.
        acc_cost_cap: cap on one step's acceleration cost (also the value of a non-finite one).
        lift_min: Eq. 24 is evaluated over the lift steps in which the commanded rise is at
            least this (m): before that, lifting and not lifting the bottle look alike.
        lift_ratio, lift_tol: in such a step a finger's contact counts only while the bottle is
            held up: its centre has risen (since the lift began) by at least ``lift_ratio``
            times the commanded rise minus ``lift_tol`` (m), and it is upright.
        max_tilt: the bottle is upright while its axis is within this many degrees of vertical.
        lifted_height: the ``lifted`` metric is 1 when the bottle ends at least this much
            (m) above its start, upright.
        blowup_cost: minimum sum of the immediate costs of a blown-up trial.
    """

    axis: Literal["x", "y"] = "x"
    offsets: tuple[float, ...] | tuple[tuple[float, float], ...] = (-0.06, -0.04, 0.0, 0.04, 0.06)
    reach_duration: float = 3.0
    lift_duration: float = 1.0
    lift_height: float = 0.15
    init_pos: tuple[float, float, float] = (-0.30, 0.0, 0.25)
    init_pitch: float = 120.0
    init_hand: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    grasp_pos: tuple[float, float, float] = (-0.10, 0.0, 0.08)
    grasp_pitch: float = 90.0
    grasp_spread: float = 0.2
    preshape_flex: float = -0.6
    grasp_flex: float = 1.4
    bottle_mass: float = 0.4
    bottle_friction: float = 0.4
    acc_weight: float = 7e-5
    acc_cost_cap: float = 1.0
    lift_min: float = 0.01
    lift_ratio: float = 0.5
    lift_tol: float = 0.005
    max_tilt: float = 30.0
    lifted_height: float = 0.10
    blowup_cost: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        if self.axis not in ("x", "y"):
            raise strict.ConfigError(f"env.axis must be 'x' or 'y', got {self.axis!r}")
        if not self.offsets:
            raise strict.ConfigError("env.offsets must not be empty")
        pairs = [isinstance(o, tuple) for o in self.offsets]
        if any(pairs) and not all(pairs):
            raise strict.ConfigError(f"env.offsets: all numbers or all [dx, dy] pairs, got {self.offsets!r}")
        for name in ("lift_duration", "reach_duration", "bottle_mass", "bottle_friction", "lift_height"):
            if not getattr(self, name) > 0:
                raise strict.ConfigError(f"env.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.reach_duration < DURATION:
            raise strict.ConfigError(f"env.reach_duration must lie in (0, 4) s, got {self.reach_duration!r}")
        if not 0 <= self.lift_min < self.lift_height:
            raise strict.ConfigError(f"env.lift_min must lie in [0, lift_height), got {self.lift_min!r}")

    @property
    def n_lift(self) -> int:
        """Number of DMP-rate control steps of the lift."""
        return int(round(self.lift_duration / self.dmp_dt))

    def context_array(self) -> np.ndarray:
        """[C, 3] bottle displacements from the perceived position (m)."""
        ctx = np.zeros((len(self.offsets), 3))
        if isinstance(self.offsets[0], tuple):
            ctx[:, :2] = np.asarray(self.offsets, float)
        else:
            ctx[:, "xy".index(self.axis)] = self.offsets
        return ctx

    def lift_profile(self) -> tuple[np.ndarray, np.ndarray]:
        """Commanded rise [L] (m, minimum jerk to ``lift_height``) and its rate [L] (m/s,
        backward differences) at each lift step."""
        with jax.ensure_compile_time_eval():  # concrete even when called under jit
            rise = dmp.minimum_jerk(np.zeros(1), np.full(1, self.lift_height), self.n_lift + 1)
        rise = np.asarray(rise, float)[1:, 0]
        return rise, np.diff(rise, prepend=0.0) / self.dmp_dt


# A demonstrated grasp that lifts the bottle at all five offsets along x AND along y, found
# by a grid search over grasp goals and preshapes in C MuJoCo and confirmed in MJX. Its DMP
# differs from the initial one in goal (position, finger targets) and shape (wider preshape),
# so learning can reach it. Use: ``GraspTask(GraspConfig(**ROBUST_GRASP)).initial_policy()``.
ROBUST_GRASP = {"grasp_pos": (-0.06, 0.0, 0.06), "preshape_flex": -1.0, "grasp_flex": 1.0,
                "grasp_spread": 0.2}
