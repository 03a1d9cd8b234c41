"""Settings of the pick-and-place task (paper Sec. V): :class:`PickPlaceConfig`."""

from __future__ import annotations

import dataclasses
from typing import Literal

from ..scene_config import SceneConfig
from pi2jax import strict

__all__ = ["PickPlaceConfig"]


@dataclasses.dataclass(frozen=True)
class PickPlaceConfig(SceneConfig):
    """Settings of the pick-and-place task (strict: unknown keys are errors); the physics,
    DMP, arm and blow-up fields are :class:`envs.scene_config.SceneConfig`'s, with two
    defaults of this task: ``dmp_scaling = none`` and ``blowup_dist = 10.0`` m (a tube knocked
    off the shelves lands on the floor and can roll a few metres: 3.3 m in one trial of a
    WAM run; exploding physics goes much farther).

    Attributes:
        direction: ``up`` (to shelf4) or ``down`` (to shelf2).
        duration: seconds per primitive (both DMPs share one DmpConfig).
        rest_pos: [3] hand position at rest (start of DMP 1).
        grasp_height: demonstrated grasp height of the palm centre above the tube's bottom.
        palm_gap: demonstrated gap between palm face and tube surface (m).
        pull_out: how far (m, along -y) the demonstrated transport pulls the tube out.
        lift_off: how high the demonstrated transport first lifts the tube off its shelf.
        clearance: demonstrated height of the tube's bottom above the target shelf top while
            it is moved in over that shelf.
        reach_end: fraction of DMP 1 at which the demonstrated reach ends (closing starts).
        close_end: fraction of DMP 1 at which the hand is closed.
        via_times: fractions of DMP 2 at which the demonstrated transport reaches its via
            points: pulled out, at the target height, moved in, placed.
        release_start: fraction of DMP 2 at which the release starts (terminal cost time).
        release_end: fraction of DMP 2 at which the hand is open.
        preshape_flex: finger flex during the reach (rad, < 0 opens).
        closed_flex: flex target when closed (rad; the tube stops the fingers before).
        open_flex: flex target after the release (rad).
        reach_limit: saturate the commanded hand height to [reach_min_z, reach_max_z] (an
            assumed vertical reach, not in the paper); false (default, as the paper): the arm
            reaches any height.
        reach_min_z: lowest hand height the arm reaches (m).
        reach_max_z: highest hand height the arm reaches (m).
        reach_softness: width (m) of the smooth saturation at the reach limits.
        amplitude_factor: true is ``dmp_scaling = amplitude`` (Eq. 2's (g - x0) factor);
            the two fields always agree after construction (either one switches the factor
            on). Default: unscaled, so that a dimension that starts and ends at the same value
            (DMP 2's y and x) can still be shaped.
        avoid_range: no avoidance beyond this tube-shelf distance (0.15 m in the paper).
        avoid_gain: F = avoid_gain (avoid_range - |p|) (30 in the paper).
        avoid_z_scale: the field's z component is multiplied by this (1/3, footnote 4).
        top_tolerance: tube points less than this below a board's top (contact penetration)
            still count as standing on it (not repelled).
        grasp_weight: weight of G(t) (4 in Eq. 26).
        acc_divisor: |xdd| is divided by this (250 in Eq. 26).
        acc_cap: cap on |xdd| (m/s^2) in the cost (also the value of a non-finite one).
        terminal_cap: cap on the terminal cost (m); a blown-up trial gets it.
    """

    direction: Literal["up", "down"] = "up"
    duration: float = 2.5
    rest_pos: tuple[float, float, float] = (0.0, -0.30, 1.70)
    grasp_height: float = 0.15
    palm_gap: float = 0.005
    pull_out: float = 0.30
    lift_off: float = 0.03
    clearance: float = 0.08
    reach_end: float = 0.6
    close_end: float = 0.85
    via_times: tuple[float, float, float, float] = (0.2, 0.4, 0.58, 0.7)
    release_start: float = 0.75
    release_end: float = 0.92
    preshape_flex: float = -0.6
    closed_flex: float = 1.2
    open_flex: float = -0.4
    reach_limit: bool = False
    reach_min_z: float = 1.01
    reach_max_z: float = 2.01
    reach_softness: float = 0.01
    amplitude_factor: bool = False
    dmp_scaling: Literal["amplitude", "none"] = "none"
    blowup_dist: float = 10.0
    avoid_range: float = 0.15
    avoid_gain: float = 30.0
    avoid_z_scale: float = 1.0 / 3.0
    top_tolerance: float = 0.005
    grasp_weight: float = 4.0
    acc_divisor: float = 250.0
    acc_cap: float = 100.0
    terminal_cap: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.amplitude_factor, bool):
            raise strict.ConfigError(f"env.amplitude_factor must be true or false, got {self.amplitude_factor!r}")
        if self.amplitude_factor or self.dmp_scaling == "amplitude":
            object.__setattr__(self, "amplitude_factor", True)
            object.__setattr__(self, "dmp_scaling", "amplitude")
        if self.direction not in ("up", "down"):
            raise strict.ConfigError(f"env.direction must be 'up' or 'down', got {self.direction!r}")
        for name in ("duration", "reach_softness", "avoid_range", "acc_divisor"):
            if not getattr(self, name) > 0:
                raise strict.ConfigError(f"env.{name} must be > 0, got {getattr(self, name)!r}")
        fr = (self.reach_end, self.close_end)
        if not 0 < fr[0] < fr[1] <= 1:
            raise strict.ConfigError("env: need 0 < reach_end < close_end <= 1")
        vt = tuple(self.via_times) + (self.release_start, self.release_end)
        if not (0 < vt[0] and all(a < b for a, b in zip(vt[:-1], vt[1:])) and vt[-1] <= 1):
            raise strict.ConfigError("env: need 0 < via_times < release_start < release_end <= 1")
        if not self.reach_min_z < self.reach_max_z:
            raise strict.ConfigError("env: need reach_min_z < reach_max_z")
