"""Grasping under object position uncertainty (paper Sec. IV, Eq. 23-24) in MuJoCo MJX.

Scene (``grasp.xml``): the 4-DOF three-fingered hand of ``envs/assets/hand.xml`` (BH280-like)
and a bottle (cylinder r = 5 cm, h = 22 cm, ``bottle_mass`` = 0.4 kg) standing on a table
(the plane z = 0). The hand approaches along +x from behind and above; the perceived bottle
position is the origin. The hand (palm and fingers) collides with the table and the bottle.

Control: the 11-D DMP (paper Sec. IV-A) gives, every DMP step (``dmp_dt`` = 0.01 s),
    x[0:3]  palm position and x[3:7] palm quaternion (normalised) -> the arm, a bounded
            Cartesian PD wrench on the free hand (``envs/hand.py``: at most
            ``arm_max_force`` = 40 N and ``arm_max_torque`` = 5 N m, gravity compensated),
            with the DMP velocity as feed-forward (``env.arm=wam``: a 7-DOF WAM-like arm
            driven by the paper's controller, ``envs/arm_control.py``);
    x[7:11] [spread, finger 1 flex, finger 2 flex, thumb flex] -> targets of the four
            position servos (kp = 5 N m/rad, |torque| <= 1.5 N m; thumb twice that).
Physics: ``substeps`` MJX steps per DMP step (5 ms by default), implicitfast integrator,
Newton solver with 4 iterations and 8 line-search iterations, pyramidal friction cones.

Trial (Fig. 8): 4 s DMP (3 s reach + 1 s closing in the demonstration), then a scripted
1 s lift: the arm is commanded to raise the palm by ``lift_height`` (15 cm, minimum jerk),
the finger targets hold their last DMP value.
Eq. 24 on a real lift: success = mean over the 3 fingers of the fraction of the lift steps
(those with a commanded rise >= ``lift_min``) in which the finger touches the bottle (contact
distance < ``contact_dist``) while the bottle is held up: its centre has risen since the lift
began by at least ``lift_ratio`` x the commanded rise - ``lift_tol`` (0.5 x rise - 5 mm) and
its axis is within ``max_tilt`` (30 deg) of vertical. A bottle that stays on the table while
the fingers touch it (too heavy, too slippery) scores 0. Terminal cost = 1 - success.
Metrics also give ``bottle_lift`` (m, end minus start height of the bottle centre),
``lifted`` (1 when it rose by at least ``lifted_height`` = 10 cm and is upright) and
``lowest_hand_z`` (m, the lowest point of the hand's capsules over the trial; table top 0).
Immediate cost (Eq. 23, without the control cost, which the learner adds):
``acc_weight * sum_d xdd_t[d]**2 * dmp_dt`` per DMP step.

Physics blow-ups (non-finite or huge qpos/qvel, or the bottle more than ``blowup_dist`` from
where it started) give the worst finite cost: terminal 1 and immediate costs raised so that they
sum to at least ``blowup_cost``; non-finite DMP accelerations are replaced by a capped value.

Axis letters: ``C`` contexts, ``P`` primitives (1), ``T`` DMP steps, ``L`` lift steps,
``D`` = 11 dims, ``B`` kernels.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:  # mujoco.mjx is imported where an MJX rollout is traced (LazyMjx)
    from mujoco import mjx

from .. import hand
from ..mjx_lazy import LazyMjx, MjxEngine, mjx_side
from ..workers import NativeEngineOwner, over_leading
from .config import ROBUST_GRASP, GraspConfig, quat_pitch
from .native import NativeGrasp
from .scene import (COST_TERMS, DIM_GROUPS, METRIC_UNITS, HAND, POS, QUAT, XML_PATH, GraspScene, Outcome, lift_success,
                    load_model, tilt_cos)
from pi2jax import dmp, strict
from pi2jax.types import Policy, Rollout

__all__ = ["GraspConfig", "GraspTask", "make", "ROBUST_GRASP", "XML_PATH", "quat_pitch",
           "load_model", "lift_success", "tilt_cos"]


class GraspTask(LazyMjx, NativeEngineOwner):
    """The grasping task: one trial in one context per :meth:`rollout` call.

    Attributes:
        name: "grasp".
        config: the settings.
        dmp: DMP settings (D = 11, T = 4 s / dmp_dt).
        n_primitives: P = 1.
        noise_groups: (3, 4, 4): position, quaternion, hand joints.
        dim_groups: names and units of the dims of each noise group (plots).
        cost_terms: the metrics that are additive terms of the cost (plots).
        success_metric: "success", Eq. 24's score in [0, 1].
        metric_units: the unit of each metric (plots).
        plot_replaces: ("dmp_paths",): :meth:`plot`'s ``paths.png`` draws the palm paths
            with the bottle at every offset.
        scene: the scene without MJX (:class:`envs.grasp.scene.GraspScene`), shared with
            the C MuJoCo engine.
        x0: [D] initial state of the DMP.
        contexts: [C, 3] bottle displacement from its perceived position (m).
        ids: addresses of hand and bottle (``envs/hand.Ids``). arm: the arm's gains and limits.
        mj_model: the C MuJoCo model; mjx_model: the same on device (``env.impl``).
        lift_rise, lift_rate: [L] commanded rise (m) and its rate (m/s) per lift step.
    """

    name = "grasp"
    n_primitives = 1
    noise_groups = (3, 4, 4)
    dim_groups = DIM_GROUPS
    cost_terms = COST_TERMS
    success_metric = "success"
    metric_units = METRIC_UNITS
    plot_replaces = ("dmp_paths",)
    context_fields = ("axis", "offsets")  # grasp along x and along y: one program, other contexts
    warp_measured = True  # grasp_x at 50 sessions on one H200: Warp 1.3 s per update, JAX 2.9 s, same final cost
    native_engine = NativeGrasp  # the C MuJoCo engine (``native``, made on first use)

    def __init__(self, config: GraspConfig):
        self.config = config
        self.scene = s = GraspScene(config)
        self.dmp, self.mj_model, self.ids, self.arm = s.dmp, s.mj_model, s.ids, s.arm
        self._check_impl()  # the MJX model itself is built on first use (LazyMjx)
        self.contexts = jnp.asarray(s.contexts)
        self.x0 = jnp.asarray(s.x0)
        self.preshape = jnp.asarray(s.preshape)
        self.grasp_goal = jnp.asarray(s.grasp_goal)
        self.bottle_rest = jnp.asarray(s.bottle_rest)  # perceived position, resting height
        self.lift_rise, self.lift_rate = s.lift_rise, s.lift_rate  # [L] each, NumPy (not traced)

    # ------------------------------------------------------------------ policy
    def demonstration(self) -> jax.Array:
        """The demonstrated movement [T, D] (:meth:`GraspScene.demonstration`)."""
        return self.scene.demonstration()

    def initial_policy(self) -> Policy:
        """theta [1, D, B] fitted to :meth:`demonstration`; goal [1, D] = the grasp posture."""
        theta = dmp.fit(self.dmp, self.demonstration())
        return Policy(theta=theta[None], goal=self.grasp_goal[None])

    def trajectory(self, policy: Policy) -> dmp.Trajectory:
        """Open-loop DMP trajectory of the (single) primitive, every field [T, ...]."""
        return dmp.integrate(self.dmp, self.x0, policy.goal[0], policy.theta[0])

    def lift_commands(self, last: jax.Array):
        """Palm positions [L, 3] and velocities [L, 3] of the scripted lift from the DMP's
        last sample ``last`` [D]."""
        rise, rate = (jnp.asarray(a, last.dtype) for a in (self.lift_rise, self.lift_rate))
        up = jnp.zeros((rise.shape[0], 3), last.dtype).at[:, 2].set(1.0)
        return last[POS] + rise[:, None] * up, rate[:, None] * up

    # ------------------------------------------------------------------ physics
    def reset(self, context: jax.Array, world=None) -> mjx.Data:
        """Initial physics state: hand at the DMP start, bottle at perceived + ``context`` [3]
        (``world``: the trial's world for ``env.impl=warp``, :meth:`trial_world`)."""
        x0 = self.x0
        return mjx_side().reset_mjx(self.mjx_model, self.trial_data0(world), self.ids, x0[POS], x0[QUAT], x0[HAND],
                                    self.bottle_rest + context)

    def physics_step(self, d: mjx.Data, x: jax.Array, vel: jax.Array) -> mjx.Data:
        """One DMP step: the arm towards palm pose ``x[0:7]`` with velocity ``vel`` [3], the
        servos towards ``x[7:11]``, ``substeps`` MJX steps."""
        cmd = hand.Command(x[POS], hand.normalize_quat(jnp, x[QUAT]), vel, x[HAND])
        return mjx_side().step_mjx(self.mjx_model, d, self.ids, self.arm, cmd, self.config.substeps)

    def finger_contacts(self, d: mjx.Data, world=None) -> jax.Array:
        """[3] 1.0 where finger 1, finger 2, the thumb touch the bottle, else 0.0."""
        return self.trial_finger_contacts(d, world)

    def bottle_pos(self, d: mjx.Data) -> jax.Array:
        """[3] bottle centre."""
        return d.qpos[self.ids.obj_qadr:self.ids.obj_qadr + 3]

    def lowest_hand_z(self, d: mjx.Data) -> jax.Array:
        """[] lowest point of the hand's collision capsules (m; the table top is z = 0)."""
        return hand.lowest_z(jnp, d.geom_xpos, d.geom_xmat, self.mjx_model.geom_size, self.ids)

    def _bottle_quat(self, d) -> jax.Array:
        return d.qpos[self.ids.obj_qadr + 3:self.ids.obj_qadr + 7]

    def rollout(self, policy: Policy, context: jax.Array) -> Rollout:
        """Simulate one trial (DMP, then the scripted lift) in one context.

        Args:
            policy: theta [1, D, B], goal [1, D] (exploration already added).
            context: [3] bottle displacement from its perceived position (m).

        Returns:
            Rollout with immediate [1, T] (acceleration cost, Eq. 23), terminal [1]
            (1 - success of lifting, Eq. 24) and scalar metrics.
        """
        world = self.trial_world(policy, context)  # None for the JAX implementation
        traj = self.trajectory(policy)
        d = self.reset(context, world)
        outcome = self.scene.episode(jnp, MjxEngine(self, world), d, traj.x, traj.xd)
        return self.costs_from_outcome(traj, outcome)

    def lift_score(self, xp, contacts, bottle_rise, upright_cos, rise):
        """Eq. 24 per finger (:meth:`GraspScene.lift_score`); both engines."""
        return self.scene.lift_score(xp, contacts, bottle_rise, upright_cos, rise)

    def native_rollout(self, policy: Policy, context: jax.Array) -> Rollout:
        """:meth:`rollout` with the physics in C MuJoCo (``run.backend=native``).

        The DMP trajectory and the costs are the same JAX code as :meth:`rollout`; the trial
        itself runs on the host (``jax.pure_callback``), where every trial of a batch
        (vmapped over contexts, trials and sessions) is one call of
        :meth:`NativeGrasp.outcomes` that steps them in lockstep on all cores. The callback
        runs in the trainer's process, so this rollout is for CPU programs (``run.backend``).
        """
        prepared = self.native_prepare(policy, context)
        f = prepared[0].x.dtype
        shapes = Outcome(ok=jax.ShapeDtypeStruct((), jnp.bool_), per_finger=jax.ShapeDtypeStruct((3,), f),
                         lift=jax.ShapeDtypeStruct((), f), upright_cos=jax.ShapeDtypeStruct((), f),
                         lowest_z=jax.ShapeDtypeStruct((), f))
        outcome = jax.pure_callback(self.native_host, shapes, prepared, vmap_method="broadcast_all")
        return self.native_finish(policy, context, prepared, outcome)

    def native_prepare(self, policy: Policy, context: jax.Array) -> tuple:
        """First stage of :meth:`native_rollout` (JAX, one trial): the DMP trajectory (the
        host simulates its x, xd [T, D]; the costs read it again) and the context [3]."""
        self.native.start()  # at trace time: the workers boot while the program compiles
        traj = self.trajectory(policy)
        return traj, jnp.asarray(context, traj.x.dtype)

    def native_host(self, prepared) -> Outcome:
        """Second stage (NumPy, a whole batch): the trials of ``prepared`` (trajectories
        [..., T, D], contexts [..., 3]) in C MuJoCo, stepped in lockstep on all cores."""
        traj, context = prepared
        return self._native_outcomes(traj.x, traj.xd, context)

    def native_finish(self, policy: Policy, context: jax.Array, prepared, outcome) -> Rollout:
        """Last stage (JAX, one trial): the costs of the trial's outcome, as :meth:`rollout`'s."""
        del policy, context
        return self.costs_from_outcome(prepared[0], Outcome(*outcome))

    def _native_outcomes(self, x, xd, context) -> Outcome:
        """Host side of :meth:`native_rollout`: x, xd [..., T, D], context [..., 3]."""
        self.native.start()
        return over_leading(self.native.outcomes, (x, xd, context), 2)

    def costs_from_outcome(self, traj, outcome: Outcome) -> Rollout:
        """Rollout from the trial's physics outcome (either engine):
        :meth:`GraspScene.costs_from_outcome`."""
        return self.scene.costs_from_outcome(traj, outcome)

    def native_replay(self, policy: Policy, context, on_step: Callable | None = None) -> dict:
        """The trial in C MuJoCo (the engine of ``envs/grasp/native.py``), for rendering and
        evaluation.

        Args:
            policy: theta [1, D, B], goal [1, D].
            context: [3] bottle displacement (m).
            on_step: called as ``on_step(mj_model, mj_data)`` after every DMP and lift step.

        Returns:
            the twin's result: success, per_finger [3], bottle_lift, lifted, bottle_end [3],
            blowup, lowest_hand_z (lowest point of the hand's collision geoms over the trial).
        """
        traj = self.trajectory(policy)
        return self.native.rollout(np.asarray(traj.x), context, xd=np.asarray(traj.xd), on_step=on_step)

    def plot(self, run_dir: str, history: dict) -> list[str]:
        """Task plot hook of the trainer: goal positions over updates (Fig. 10)."""
        from .plot import plot_run

        return plot_run(self, run_dir, history)


def make(overrides: Mapping[str, Any] | None = None) -> GraspTask:
    """Build the task from config overrides (strict: an unknown key is an error)."""
    return GraspTask(strict.from_dict(GraspConfig, dict(overrides or {}), "env"))

