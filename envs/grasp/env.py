"""Grasping under object position uncertainty (paper Sec. IV, Eq. 23-24) in MuJoCo MJX.

Scene (``grasp.xml``): the 4-DOF three-fingered hand of ``envs/assets/hand.xml`` (BH280-like:
palm, fingers 1 and 2 spreading symmetrically through one coupled spread joint, a thumb; one
flex joint per finger, distal links rigid) and a bottle (cylinder r = 5 cm, h = 22 cm,
0.4 kg) standing on a table (the plane z = 0). The hand approaches along +x from behind and
above; the perceived bottle position is the origin.

Control: the 11-D DMP (paper Sec. IV-A) gives, every DMP step (``dmp_dt`` = 0.01 s),
    x[0:3]  palm position   -> mocap position; the hand body tracks the mocap body
                               through a weld equality constraint ("hand_weld"),
    x[3:7]  palm quaternion -> normalised, mocap orientation (same weld),
    x[7:11] [spread, finger 1 flex, finger 2 flex, thumb flex] -> targets of the four
            position actuators (kp = 5 N m/rad, |torque| <= 1.5 N m: the fingers track
            freely and squeeze the bottle with up to ~15 N each once they touch it).
Physics: ``substeps`` MJX steps per DMP step (timestep = dmp_dt / substeps = 5 ms by
default), implicitfast integrator, Newton solver with 4 iterations and 8 line-search
iterations, pyramidal friction cones; only hand <-> bottle and bottle <-> table collide
(17 contact slots in MJX).

Trial (Fig. 8): 4 s DMP (3 s reach + 1 s closing in the demonstration), then a scripted
1 s lift: the mocap rises ``lift_height`` (15 cm, minimum jerk), the finger targets hold
their last DMP value. Eq. 24: success = mean over the 3 fingers of the fraction of lift
steps in which the finger (either of its links) touches the bottle (contact distance
< ``contact_dist``) while the bottle is upright or lifted (centre no lower than
``fallen_drop`` below its resting height, so a knocked-over bottle that a finger still
brushes counts as a failure, as in the paper). Terminal cost = 1 - success.
Immediate cost (Eq. 23, without the control cost, which the learner adds):
``acc_weight * sum_d xdd_t[d]**2 * dmp_dt`` per DMP step.

Physics blow-ups (non-finite or huge qpos/qvel, or the bottle more than ``blowup_dist`` from
where it started) give the worst finite cost: terminal 1 and immediate costs raised so that they
sum to at least ``blowup_cost``; non-finite DMP accelerations are replaced by a capped value.

Axis letters: ``C`` contexts, ``P`` primitives (1), ``T`` DMP steps, ``D`` = 11 dims,
``B`` kernels.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs import common
from envs.common import FINGER_GEOMS  # noqa: F401  (re-exported for the native twins)
from pi2jax import dmp, strict
from pi2jax.learner import Policy
from pi2jax.tasks.base import Rollout

__all__ = ["GraspConfig", "GraspTask", "make", "ROBUST_GRASP", "XML_PATH", "quat_pitch"]

XML_PATH = os.path.join(os.path.dirname(__file__), "grasp.xml")

# DMP dimensions (D = 11).
POS = slice(0, 3)
QUAT = slice(3, 7)
HAND = slice(7, 11)  # spread, finger 1 flex, finger 2 flex, thumb flex


def quat_pitch(deg: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``deg`` degrees about the world y axis.

    The hand's palm normal (its local +z) then points along ``(sin deg, 0, cos deg)``:
    90 = horizontal along +x (the grasp), 120 = forward and 30 degrees down.
    """
    a = np.deg2rad(deg) / 2.0
    return np.array([np.cos(a), 0.0, np.sin(a), 0.0])


@dataclasses.dataclass(frozen=True)
class GraspConfig:
    """Settings of the grasping task (strict: unknown keys are errors).

    Attributes:
        axis: 'x' (along the approach direction) or 'y' (lateral): the axis along which the
            bottle is displaced from its perceived position.
        offsets: displacements in metres, one context each (C = len(offsets)).
        dmp_dt: DMP time step in seconds (T = 4 s / dmp_dt); one control update per step.
        n_basis: B, kernels per DMP dimension.
        substeps: physics steps per DMP step (physics timestep = dmp_dt / substeps).
        solver_iterations: Newton iterations of the constraint solver.
        ls_iterations: line-search iterations of the constraint solver.
        reach_duration: seconds of the demonstrated reach (minimum jerk, initial pose ->
            grasp pose with the preshaped hand); the closing takes the rest of the 4 s.
        lift_duration: seconds of the scripted lift after the DMP.
        lift_height: metres the mocap rises during the lift.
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
        acc_weight: weight of the integral of the squared DMP acceleration (summed over the
            D dims) over the movement: immediate cost ``acc_weight * |xdd_t|**2 * dmp_dt``
            per step (Eq. 23; the time step makes it independent of ``dmp_dt``). The paper's
            1e-9 was chosen so that accelerations make at most 5% of the initial cost; here
            the initial movement has sum_t |xdd_t|^2 dt = 213 (mostly the fingers' closing),
            so 7e-5 gives an acceleration cost of 0.015, 4.5% (x) and 3.6% (y) of the
            initial expected costs 0.33 and 0.41 (MJX).
        acc_cost_cap: cap on one step's acceleration cost (also the value of a non-finite one).
        contact_dist: a finger touches the bottle when a contact distance is below this (m).
        fallen_drop: contacts count only while the bottle centre is at most this far below
            its resting height (m); a knocked-over bottle (centre 6 cm lower) does not count.
        blowup_dist: the trial blew up if the bottle ends up further than this from where it
            started (m), or any qpos is non-finite or above 1e3.
        max_speed: ... or any |qvel| exceeds this (m/s, rad/s); normal trials stay below ~20.
        blowup_cost: minimum sum of the immediate costs of a blown-up trial.
    """

    axis: str = "x"
    offsets: tuple[float, ...] = (-0.06, -0.04, 0.0, 0.04, 0.06)
    dmp_dt: float = 0.01
    n_basis: int = 20
    substeps: int = 2
    solver_iterations: int = 4
    ls_iterations: int = 8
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
    acc_weight: float = 7e-5
    acc_cost_cap: float = 1.0
    contact_dist: float = 1e-3
    fallen_drop: float = 0.03
    blowup_dist: float = 1.0
    max_speed: float = 100.0
    blowup_cost: float = 1.0

    def __post_init__(self):
        if self.axis not in ("x", "y"):
            raise strict.ConfigError(f"GraspConfig.axis must be 'x' or 'y', got {self.axis!r}")
        if not self.offsets:
            raise strict.ConfigError("GraspConfig.offsets must not be empty")
        for name in ("dmp_dt", "lift_duration", "reach_duration"):
            if not getattr(self, name) > 0:
                raise strict.ConfigError(f"GraspConfig.{name} must be > 0")
        if not 0 < self.reach_duration < 4.0:
            raise strict.ConfigError("GraspConfig.reach_duration must lie in (0, 4) s")
        for name in ("substeps", "n_basis", "solver_iterations", "ls_iterations"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise strict.ConfigError(f"GraspConfig.{name} must be a positive int")

    @property
    def timestep(self) -> float:
        """Physics time step in seconds."""
        return self.dmp_dt / self.substeps

    @property
    def n_lift(self) -> int:
        """Number of DMP-rate control steps of the lift."""
        return int(round(self.lift_duration / self.dmp_dt))


DURATION = 4.0  # s, the whole DMP (paper Fig. 8)

# A demonstrated grasp that lifts the bottle at all five offsets along x AND along y, found
# by a grid search over grasp goals and preshapes in C MuJoCo (palm face 6 cm behind the
# bottle axis, 6 cm high, fingers opened to -1.0 rad during the reach) and confirmed in MJX:
# expected cost 0.015 (acceleration only) for both axes. Its DMP differs from the initial
# one in goal (position, finger targets) and shape (wider preshape), so learning can reach it.
# Use: ``GraspTask(GraspConfig(**ROBUST_GRASP)).initial_policy()``.
ROBUST_GRASP = {"grasp_pos": (-0.06, 0.0, 0.06), "preshape_flex": -1.0, "grasp_flex": 1.0,
                "grasp_spread": 0.2}


def load_model(config: GraspConfig) -> mujoco.MjModel:
    """The C MuJoCo model with the config's time step and solver iterations."""
    m = mujoco.MjModel.from_xml_path(XML_PATH)
    m.opt.timestep = config.timestep
    m.opt.iterations = config.solver_iterations
    m.opt.ls_iterations = config.ls_iterations
    return m


class GraspTask:
    """The grasping task: one trial in one context per :meth:`rollout` call.

    Attributes:
        name: "grasp".
        config: the settings.
        dmp: DMP settings (D = 11, T = 4 s / dmp_dt).
        n_primitives: P = 1.
        noise_groups: (3, 4, 4): position, quaternion, hand joints.
        x0: [D] initial state of the DMP.
        contexts: [C, 3] bottle displacement from its perceived position (m).
        mj_model: the C MuJoCo model; mjx_model: the same on device.
    """

    name = "grasp"
    n_primitives = 1
    noise_groups = (3, 4, 4)

    def __init__(self, config: GraspConfig):
        self.config = config
        self.dmp = dmp.DmpConfig(n_dims=11, n_basis=config.n_basis, duration=DURATION,
                                 dt=config.dmp_dt)
        self.mj_model = load_model(config)
        self.mjx_model = mjx.put_model(self.mj_model)
        m = self.mj_model
        ax = {"x": 0, "y": 1}[config.axis]
        ctx = np.zeros((len(config.offsets), 3))
        ctx[:, ax] = config.offsets
        self.contexts = jnp.asarray(ctx)

        self.x0 = jnp.asarray(np.r_[config.init_pos, quat_pitch(config.init_pitch),
                                    config.init_hand])
        grasp = np.r_[config.grasp_pos, quat_pitch(config.grasp_pitch), config.grasp_spread,
                      [config.grasp_flex] * 3]
        self.preshape = jnp.asarray(np.r_[grasp[:8], [config.preshape_flex] * 3])
        self.grasp_goal = jnp.asarray(grasp)

        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        self._hand_qadr = int(m.jnt_qposadr[jid("hand_free")])
        self._bottle_qadr = int(m.jnt_qposadr[jid("bottle_free")])
        self._finger_qadr = np.array([m.jnt_qposadr[jid(n)] for n in
                                      ("spread1", "spread2", "f1_flex", "f2_flex", "th_flex")])
        self.bottle_geom = gid("bottle")
        finger_of_geom = common.finger_of_geom(m)
        self._finger_of_geom = jnp.asarray(finger_of_geom)
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "bottle")
        self.bottle_rest = jnp.asarray(m.body_pos[body])  # perceived position, resting height
        self._data0 = mjx.make_data(self.mjx_model)

    # ------------------------------------------------------------------ policy
    def demonstration(self) -> jax.Array:
        """The demonstrated movement [T, D]: minimum-jerk reach to the preshaped grasp pose
        (``reach_duration``), then minimum-jerk closing of the fingers (paper Sec. IV-A)."""
        n = self.dmp.n_steps
        n_reach = int(round(self.config.reach_duration / self.config.dmp_dt))
        reach = dmp.minimum_jerk(self.x0, self.preshape, n_reach)
        close = dmp.minimum_jerk(self.preshape, self.grasp_goal, n - n_reach)
        return jnp.concatenate([reach, close], axis=0)

    def initial_policy(self) -> Policy:
        """theta [1, D, B] fitted to :meth:`demonstration`; goal [1, D] = the grasp posture."""
        theta = dmp.fit(self.dmp, self.demonstration())
        return Policy(theta=theta[None], goal=self.grasp_goal[None])

    def trajectory(self, policy: Policy) -> dmp.Trajectory:
        """Open-loop DMP trajectory of the (single) primitive, every field [T, ...]."""
        return dmp.integrate(self.dmp, self.x0, policy.goal[0], policy.theta[0])

    # ------------------------------------------------------------------ physics
    def reset(self, context: jax.Array) -> mjx.Data:
        """Initial physics state: hand at the DMP start, bottle at perceived + ``context``.

        Args:
            context: [3] bottle displacement (m).
        """
        x0 = self.x0
        q = self._data0.qpos
        quat = _normalize_quat(x0[QUAT])
        q = q.at[self._hand_qadr:self._hand_qadr + 3].set(x0[POS])
        q = q.at[self._hand_qadr + 3:self._hand_qadr + 7].set(quat)
        q = q.at[self._finger_qadr].set(x0[jnp.array([7, 7, 8, 9, 10])])
        q = q.at[self._bottle_qadr:self._bottle_qadr + 3].set(self.bottle_rest + context)
        q = q.at[self._bottle_qadr + 3:self._bottle_qadr + 7].set(jnp.array([1.0, 0, 0, 0]))
        d = self._data0.replace(qpos=q, mocap_pos=x0[POS][None], mocap_quat=quat[None],
                                ctrl=x0[HAND])
        return mjx.forward(self.mjx_model, d)

    def command(self, d: mjx.Data, x: jax.Array) -> mjx.Data:
        """Apply one DMP sample ``x`` [D]: mocap pose and finger targets."""
        return d.replace(mocap_pos=x[POS][None], mocap_quat=_normalize_quat(x[QUAT])[None],
                         ctrl=x[HAND])

    def physics_step(self, d: mjx.Data) -> mjx.Data:
        """``substeps`` MJX steps (one DMP step of time)."""
        return common.substeps(self.mjx_model, d, self.config.substeps)

    def finger_contacts(self, d: mjx.Data) -> jax.Array:
        """[3] 1.0 where finger 1, finger 2, the thumb touch the bottle, else 0.0."""
        return common.finger_contacts(d, self.bottle_geom, self._finger_of_geom, self.config.contact_dist)

    def bottle_pos(self, d: mjx.Data) -> jax.Array:
        """[3] bottle centre."""
        return d.qpos[self._bottle_qadr:self._bottle_qadr + 3]

    def rollout(self, policy: Policy, context: jax.Array) -> Rollout:
        """Simulate one trial (DMP, then the scripted lift) in one context.

        Args:
            policy: theta [1, D, B], goal [1, D] (exploration already added).
            context: [3] bottle displacement from its perceived position (m).

        Returns:
            Rollout with immediate [1, T] (acceleration cost, Eq. 23), terminal [1]
            (1 - success of lifting, Eq. 24) and scalar metrics.
        """
        cfg = self.config
        traj = self.trajectory(policy)
        d = self.reset(context)
        start = self.bottle_pos(d)

        def finite(dd):  # False once the physics blew up
            return (jnp.all(jnp.isfinite(dd.qpos)) & jnp.all(jnp.abs(dd.qpos) < 1e3)
                    & jnp.all(jnp.abs(dd.qvel) < cfg.max_speed))

        def dmp_step(carry, x):
            dd, ok = carry
            dd = self.physics_step(self.command(dd, x))
            return (dd, ok & finite(dd)), None

        (d, ok), _ = jax.lax.scan(dmp_step, (d, jnp.bool_(True)), traj.x)

        last = traj.x[-1]
        u = jnp.linspace(0.0, 1.0, cfg.n_lift + 1)[1:]
        rise = cfg.lift_height * (10 * u**3 - 15 * u**4 + 6 * u**5)  # [L] minimum jerk

        def lift_step(carry, dz):
            dd, ok, touch = carry
            x = last.at[2].add(dz)
            dd = self.physics_step(self.command(dd, x))
            upright = self.bottle_pos(dd)[2] > self.bottle_rest[2] - cfg.fallen_drop
            touch = touch + self.finger_contacts(dd) * upright
            return (dd, ok & finite(dd), touch), None

        (d, ok, touch), _ = jax.lax.scan(lift_step, (d, ok, jnp.zeros(3)), rise)
        end = self.bottle_pos(d)
        ok = ok & (jnp.linalg.norm(jnp.nan_to_num(end - start, nan=1e6)) < cfg.blowup_dist)

        per_finger = touch / cfg.n_lift  # [3]
        success = jnp.where(ok, jnp.mean(per_finger), 0.0)
        terminal = 1.0 - success

        acc = jnp.sum(traj.xdd**2, axis=-1) * (cfg.acc_weight * cfg.dmp_dt)  # [T]
        acc = jnp.minimum(jnp.nan_to_num(acc, nan=cfg.acc_cost_cap, posinf=cfg.acc_cost_cap),
                          cfg.acc_cost_cap)
        n = acc.shape[0]
        immediate = jnp.where(ok, acc, jnp.maximum(acc, cfg.blowup_cost / n))
        metrics = {
            "success": success,
            "terminal": terminal,
            "acc_cost": jnp.sum(immediate),
            "contact_f1": per_finger[0],
            "contact_f2": per_finger[1],
            "contact_thumb": per_finger[2],
            "bottle_lift": jnp.nan_to_num(end[2] - start[2]),
            "blowup": 1.0 - ok.astype(terminal.dtype),
        }
        return Rollout(immediate=immediate[None], terminal=terminal[None], metrics=metrics)

    def plot(self, run_dir: str, history: dict) -> list[str]:
        """Task plot hook of the trainer: goal positions over updates (Fig. 10)."""
        from envs.grasp.plot import plot_run

        return plot_run(self, run_dir, history)


def _normalize_quat(q: jax.Array) -> jax.Array:
    """Unit quaternion from a DMP's 4 quaternion dims (identity if degenerate)."""
    n = jnp.linalg.norm(q)
    ok = jnp.isfinite(n) & (n > 1e-6)
    return jnp.where(ok, q / jnp.where(ok, n, 1.0), jnp.array([1.0, 0.0, 0.0, 0.0], q.dtype))


def make(overrides: Mapping[str, Any] | None = None) -> GraspTask:
    """Build the task from config overrides (strict: an unknown key is an error)."""
    return GraspTask(strict.from_dict(GraspConfig, dict(overrides or {}), "env"))

