"""The grasp scene without MJX: what the MJX task (``env.py``) and the C MuJoCo engine
(``native.py``) both build on, defined once.

:class:`GraspScene` holds the C MuJoCo model (``grasp.xml`` with the config's time step,
solver, bottle mass and friction), the addresses of hand and bottle, the arm, the DMP
settings, the initial state, the demonstration, the lift profile and the tests that turn a
trial's physics into costs: the blow-up test (:meth:`GraspScene.healthy`), the lift score
of Eq. 24 (:func:`lift_success`) and the costs of Eq. 23-24 from an :class:`Outcome`
(:meth:`GraspScene.costs_from_outcome`). The scene and the physics of either engine meet in
:class:`Outcome`: what one trial's physics yields.

Axis letters: ``T`` DMP steps, ``L`` lift steps, ``D`` = 11 dims.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import hand
from .config import DURATION, GraspConfig, quat_pitch
from pi2jax import dmp
from pi2jax.types import Rollout

__all__ = ["XML_PATH", "WAM_BASE", "POS", "QUAT", "HAND", "DIM_GROUPS", "COST_TERMS", "METRIC_UNITS", "Outcome", "GraspScene",
           "load_model", "lift_success", "tilt_cos"]

XML_PATH = os.path.join(os.path.dirname(__file__), "grasp.xml")

# The WAM's base (env.arm=wam), (pos, quat): on the table 0.85 m behind the perceived bottle,
# facing it (base x along +x). Its shoulder (0.346 m up) is then 0.68 m from the wrist centre
# of the demonstrated grasp (palm at (-0.10, 0, 0.08), its normal along +x, the wrist centre
# 0.12 m behind it), 80 % of the wrist's 0.855 m reach (0.62 .. 0.74 m over the +-6 cm bottle
# offsets), and 0.45 m from that of the initial pose (palm at (-0.30, 0, 0.25), pitched 120
# deg), clear of the folded arm's shortest reach (0.26 m); at 0.75 m behind the bottle the
# initial pose has no posture within the joint ranges (solve_ik fails by 1.8 cm).
WAM_BASE = (np.array([-0.85, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))

# DMP dimensions (D = 11).
POS = slice(0, 3)
QUAT = slice(3, 7)
HAND = slice(7, 11)  # spread, finger 1 flex, finger 2 flex, thumb flex

# Names and units of the grasp DMP's 11 dimensions, by noise group (``task.dim_groups``):
# (name, unit, dims), the fields of ``pi2jax.plots.DimGroup``.
DIM_GROUPS = (
    ("palm position", "m", ("x", "y", "z")),
    ("palm quaternion", "", ("w", "x", "y", "z")),
    ("hand joints", "rad", ("spread", "finger 1", "finger 2", "thumb")),
)
# the metrics that are additive terms of the cost (``task.cost_terms``): Eq. 23's
# acceleration cost and Eq. 24's terminal cost
COST_TERMS = ("acc_cost", "terminal")
# the unit of every metric of :meth:`GraspScene.costs_from_outcome` (``task.metric_units``,
# the axes of the metrics plot)
METRIC_UNITS = {
    "success": "score 0-1, Eq. 24",
    "terminal": "no unit, 1 - success",
    "acc_cost": "no unit",
    "contact_f1": "fraction of lift steps",
    "contact_f2": "fraction of lift steps",
    "contact_thumb": "fraction of lift steps",
    "bottle_lift": "m",
    "lifted": "1 = lifted upright, else 0",
    "blowup": "1 = physics blew up, else 0",
    "lowest_hand_z": "m above the table",
}

tilt_cos = hand.tilt_cos


class Outcome(NamedTuple):
    """What the physics of one grasp trial yields (either engine; [N] leading when batched).

    Attributes:
        ok: [] bool, False once the physics blew up (:meth:`GraspScene.healthy`; in C MuJoCo
            also its own instability warning), or the bottle ended farther than
            ``blowup_dist`` from its start.
        per_finger: [3] fraction of the evaluated lift steps each finger held the bottle.
        lift: [] bottle centre, end minus start height (m).
        upright_cos: [] cosine of the bottle's tilt at the end.
        lowest_z: [] lowest point of the hand's capsules over the trial (m).
    """

    ok: np.ndarray
    per_finger: np.ndarray
    lift: np.ndarray
    upright_cos: np.ndarray
    lowest_z: np.ndarray


def load_model(config: GraspConfig) -> mujoco.MjModel:
    """The C MuJoCo model with the config's time step, solver, bottle mass and friction."""
    bottle = {"mass": config.bottle_mass, "friction": config.bottle_friction}
    return hand.load_model(XML_PATH, config.timestep, config.solver_iterations, config.ls_iterations,
                           geoms={"bottle": bottle}, arm=config.arm, base=WAM_BASE if config.arm == "wam" else None)


def lift_success(xp, cfg: GraspConfig, contacts, bottle_rise, upright_cos, rise):
    """Eq. 24 on a real lift (``env.py``'s docstring), for MJX (``xp = jnp``) and C MuJoCo.

    Args:
        contacts: [..., L, 3] finger contacts per lift step. bottle_rise: [..., L] rise of
            the bottle centre since the lift began (m). upright_cos: [..., L] :func:`tilt_cos`
            of the bottle. rise: [L] commanded rise of the palm (m).

    Returns:
        per_finger [..., 3]: fraction of the evaluated lift steps with a counted contact.
    """
    held = (bottle_rise >= cfg.lift_ratio * rise - cfg.lift_tol) & (
        upright_cos >= np.cos(np.deg2rad(cfg.max_tilt)))
    counted = (rise >= cfg.lift_min).astype(contacts.dtype)
    w = counted * held.astype(contacts.dtype)
    return xp.sum(contacts * w[..., None], axis=-2) / xp.sum(counted)


class GraspScene:
    """The grasp scene of a config, without MJX (see the module docstring).

    Attributes:
        config: the settings. dmp: DMP settings (D = 11, T = 4 s / dmp_dt).
        mj_model: the C MuJoCo model. ids: addresses of hand and bottle (``envs/hand.Ids``).
        arm: the arm's gains and limits.
        x0: [D] initial DMP state. preshape: [D] the end of the demonstrated reach.
        grasp_goal: [D] the demonstrated grasp posture (the DMP goal).
        bottle_rest: [3] the perceived bottle position, at its resting height.
        contexts: [C, 3] bottle displacements (m). lift_rise, lift_rate: [L] commanded rise
            (m) and its rate (m/s) per lift step. All NumPy.
    """

    def __init__(self, config: GraspConfig):
        self.config = c = config
        self.dmp = c.dmp_config(11, DURATION)
        self.mj_model = load_model(c)
        self.x0 = np.r_[c.init_pos, quat_pitch(c.init_pitch), c.init_hand]
        self.ids = hand.Ids(self.mj_model, "bottle", home=(self.x0[POS], self.x0[QUAT]))
        self.arm = hand.arm_of(c, self.mj_model, self.ids)
        self.grasp_goal = np.r_[c.grasp_pos, quat_pitch(c.grasp_pitch), c.grasp_spread, [c.grasp_flex] * 3]
        self.preshape = np.r_[self.grasp_goal[:8], [c.preshape_flex] * 3]
        self.bottle_rest = np.asarray(self.ids.obj_rest, float)
        self.contexts = c.context_array()
        self.lift_rise, self.lift_rate = c.lift_profile()

    def demonstration(self) -> jax.Array:
        """The demonstrated movement [T, D]: minimum-jerk reach to the preshaped grasp pose
        (``reach_duration``), then minimum-jerk closing of the fingers (paper Sec. IV-A)."""
        n = self.dmp.n_steps
        n_reach = int(round(self.config.reach_duration / self.config.dmp_dt))
        reach = dmp.minimum_jerk(jnp.asarray(self.x0), jnp.asarray(self.preshape), n_reach)
        close = dmp.minimum_jerk(jnp.asarray(self.preshape), jnp.asarray(self.grasp_goal), n - n_reach)
        return jnp.concatenate([reach, close], axis=0)

    def healthy(self, xp, qpos, qvel):
        """[...] the physics has not blown up (:func:`hand.healthy` with the config's bounds)."""
        return hand.healthy(xp, qpos, qvel, self.config.max_qpos, self.config.max_speed)

    def moved_ok(self, xp, start, end):
        """[...] the bottle ended within ``blowup_dist`` of its start."""
        return hand.stayed(xp, start, end, self.config.blowup_dist)

    def lift_score(self, xp, contacts, bottle_rise, upright_cos, rise):
        """Eq. 24 per finger (:func:`lift_success` with this scene's config); both engines."""
        return lift_success(xp, self.config, contacts, bottle_rise, upright_cos, rise)

    def costs_from_outcome(self, traj: dmp.Trajectory, outcome: Outcome) -> Rollout:
        """Rollout from the trial's physics outcome (either engine): Eq. 23 immediate, Eq. 24
        terminal, metrics."""
        cfg = self.config
        ok, per_finger, upright_cos = outcome.ok, outcome.per_finger, outcome.upright_cos
        success = jnp.where(ok, jnp.mean(per_finger), 0.0)
        terminal = 1.0 - success
        acc = jnp.sum(traj.xdd**2, axis=-1) * (cfg.acc_weight * cfg.dmp_dt)  # [T]
        acc = jnp.minimum(jnp.nan_to_num(acc, nan=cfg.acc_cost_cap, posinf=cfg.acc_cost_cap),
                          cfg.acc_cost_cap)
        n = acc.shape[0]
        immediate = jnp.where(ok, acc, jnp.maximum(acc, cfg.blowup_cost / n))
        lift = jnp.nan_to_num(outcome.lift)
        lifted = ok & (lift >= cfg.lifted_height) & (upright_cos >= np.cos(np.deg2rad(cfg.max_tilt)))
        metrics = {
            "success": success,
            "terminal": terminal,
            "acc_cost": jnp.sum(immediate),
            "contact_f1": per_finger[0],
            "contact_f2": per_finger[1],
            "contact_thumb": per_finger[2],
            "bottle_lift": lift,
            "lifted": lifted.astype(terminal.dtype),
            "blowup": 1.0 - ok.astype(terminal.dtype),
            "lowest_hand_z": outcome.lowest_z,
        }
        return Rollout(immediate=immediate[None], terminal=terminal[None], metrics=metrics)

