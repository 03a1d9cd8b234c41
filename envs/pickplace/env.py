"""Pick-and-place between cupboard shelves with a sequence of two DMPs (paper Sec. V, Eq. 25-26).

Scene (``pickplace.xml``): a cupboard with four shelf boards (tops at z = 0.30, 0.80, 1.30,
1.80 m; front edges at y = 0; the upper three within reach), a tube (30 cm, r = 4 cm, a
12-sided convex prism so MJX can collide it with the box shelves) standing on the centre
shelf (shelf3), and the 4-DOF hand of ``envs/assets/hand.xml`` held by the arm at a fixed
orientation, palm pointing at the shelves (+y). The tube collides with the hand and the
shelves (shelf2-4), the hand with the source (shelf3) and the target shelf.

Sequence (Fig. 12): two 7-D DMPs, ``x = [hand x, y, z, spread, f1 flex, f2 flex, thumb flex]``:
  DMP 1 reaches from the rest pose to the grasp pose g1 (preshaping the fingers) and closes
  the hand; DMP 2 transports the tube to the higher (``direction='up'``, shelf4) or lower
  (``'down'``, shelf2) shelf, to g2, and releases it. The initial theta of both is fitted
  (``dmp.fit``) to a demonstrated movement (``demonstration.py``); the hand dims are not
  learned (their noise group is 0). ``dmp_scaling`` (or ``amplitude_factor``) switches Eq. 2's (g - x0) factor.
Closed loop: every DMP step the position dims of DMP 2 get the obstacle-avoidance coupling
  acceleration (Eq. 25) computed from the simulated tube pose (``geometry.avoidance``), then
  the arm is told the DMP position (through the vertical reach, below) and the servos the
  hand dims, for ``substeps`` physics steps. ``env.arm``: ``wam`` (the configs' choice) is a
  7-DOF WAM-like arm standing in front of the cupboard (``envs/assets/wam.xml``, its base
  from ``scene.wam_base``: shelf2 and shelf4 at the edges of its workspace, shelf1 out of
  it), driven by the paper's controller (``envs/arm_control.py``: pseudo-inverse inverse
  kinematics, inverse dynamics feed-forward, low-gain joint PD, every physics step), whose
  joint ranges bound where the hand can go; ``free`` (the field's default) moves the free
  hand by a bounded wrench (at most ``arm_max_force`` = 40 N, ``envs/hand.py``).
Reach envelope (``reach_limit``, off by default): when on, the arm reaches hand heights in
  ``[reach_min_z, reach_max_z]`` only; commanded heights are saturated smoothly (softplus,
  ``reach_softness``). It is an assumption the paper does not make (it says only that
  shelves 2 and 4 are at the edges of the workspace); switch it on to measure its effect.
Cost (Eq. 26), per primitive, immediate costs divided by N = T:
  ``r_t = (grasp_weight G(t) + |xdd_avoid| + |xdd| / acc_divisor) / T`` where ``|xdd|`` is
  the norm of the DMP's 3-D position acceleration (coupling included), G(t) = 1 during the
  transport part of DMP 2 (before ``release_start``) while the tube is not held (thumb and
  finger 1 or 2 touching it), else 0; terminal cost of DMP 2 = |height of the tube's lowest
  point above the target shelf top| when the release starts; DMP 1 has no terminal cost.
Blow-ups (non-finite or huge state, ``max_qpos`` / ``max_speed``, or the tube >
  ``blowup_dist`` from its start) get the worst finite cost: every immediate cost at its
  maximum and the terminal cost at ``terminal_cap``.
Engines: the trial's closed loop (:meth:`envs.pickplace.scene.PickPlaceScene.episode`), the
  control law, costs and tests are the scene's, shared by this MJX rollout and the C MuJoCo
  engine (``native.py``, ``run.backend=native``).

Axis letters: ``P`` = 2 primitives, ``T`` DMP steps per primitive, ``D`` = 7 dims, ``B`` kernels.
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
from .config import PickPlaceConfig
from .geometry import TUBE_HALF, TUBE_RADIUS, avoidance, soft_reach, tube_silhouette
from .native import NativePickPlace
from .scene import (COST_TERMS, DIM_GROUPS, METRIC_UNITS, HAND, HAND_QUAT, PLACED_TOL, POS, XML_PATH, Control, PickPlaceScene,
                    Trace)
from pi2jax import dmp, strict
from pi2jax.types import Policy, Rollout

__all__ = ["PickPlaceConfig", "PickPlaceTask", "Trace", "Control", "make", "XML_PATH", "HAND_QUAT", "PLACED_TOL",
           "avoidance", "tube_silhouette", "soft_reach", "TUBE_HALF", "TUBE_RADIUS"]


class PickPlaceTask(LazyMjx, NativeEngineOwner):
    """Pick-and-place with PI²SEQ: one trial per :meth:`rollout` call (see module doc).

    Attributes:
        name: "pickplace".
        config: the settings.
        scene: the scene without MJX (:class:`envs.pickplace.scene.PickPlaceScene`), shared
            with the C MuJoCo engine; its fields below are also the task's.
        dmp: DMP settings shared by both primitives (D = 7).
        n_primitives: P = 2.
        noise_groups: (3, 4): end-effector position, hand joints (not learned).
        dim_groups: names and units of the dims of each noise group (plots).
        cost_terms: the metrics that are additive terms of the cost (plots).
        success_metric: None (the rollout's metrics hold no success flag; the replay's
            ``placed`` is one).
        metric_units: the unit of each metric (plots).
        plot_replaces: ("dmp_paths",): :meth:`plot`'s ``paths.png`` draws the end-effector
            paths with the shelves and the avoidance-active steps.
        contexts: [1, 1] a single context.
        ids: addresses of hand and tube (``envs/hand.Ids``). arm: the arm's gains and limits.
        mj_model: the C MuJoCo model; mjx_model: the same on device (``env.impl``).
        x_rest: [7] start of DMP 1. shelves: [4, 4] boards (y_front, y_back, z_bot, z_top).
        target_top: [] top of the target shelf (m).
    """

    name = "pickplace"
    n_primitives = 2
    # pickplace_up at 50 sessions on one H100: Warp 2.1 s per update, JAX 3.45 s, final costs'
    # intervals overlapping (docs/gpu.md)
    warp_measured = True
    noise_groups = (3, 4)
    dim_groups = DIM_GROUPS
    cost_terms = COST_TERMS
    success_metric = None  # the rollout has none; native_replay reports "placed"
    metric_units = METRIC_UNITS
    plot_replaces = ("dmp_paths",)
    native_engine = NativePickPlace  # the C MuJoCo engine (``native``, made on first use)

    def __init__(self, config: PickPlaceConfig):
        self.config = config
        self.scene = s = PickPlaceScene(config)
        self.dmp, self.mj_model, self.ids, self.arm = s.dmp, s.mj_model, s.ids, s.arm
        self._check_impl()  # the MJX model itself is built on first use (LazyMjx)
        self.contexts = jnp.zeros((1, 1))
        self.shelves_np, self.shelves = s.shelves_np, jnp.asarray(s.shelves_np)
        self.tube_start, self.source_top, self.target_top = s.tube_start, s.source_top, s.target_top
        self.x_rest, self.g_demo = s.x_rest, s.g_demo

    # ------------------------------------------------------------------ policy and control (the scene's)
    def demonstration(self) -> np.ndarray:
        """The demonstrated reach-close-transport-release movement [P, T, D] (Fig. 12)."""
        return self.scene.demonstration()

    def initial_policy(self) -> Policy:
        """theta [2, 7, B] fitted to the demonstration; goals [2, 7] = its segment ends."""
        return self.scene.initial_policy()

    def control(self, p, j, policy: Policy, state: dmp.DmpState, tube_q: jax.Array) -> Control:
        """One DMP step in closed loop (:meth:`PickPlaceScene.control`)."""
        return self.scene.control(p, j, policy, state, tube_q)

    def step_cost(self, p, j, held, acc, avoid_norm):
        """Immediate cost of Eq. 26 and G(t) (:meth:`PickPlaceScene.step_cost`)."""
        return self.scene.step_cost(p, j, held, acc, avoid_norm)

    @property
    def release_index(self) -> int:
        """Step of DMP 2 at which the release starts (terminal cost)."""
        return self.scene.release_index

    @property
    def worst_step_cost(self) -> float:
        return self.scene.worst_step_cost

    # ------------------------------------------------------------------ physics (MJX)
    def reset(self, context: jax.Array | None = None, world=None) -> mjx.Data:
        """Initial physics state: the hand at rest, the tube on the centre shelf (``world``:
        the trial's world for ``env.impl=warp``, :meth:`trial_world`)."""
        del context
        x = jnp.asarray(self.x_rest)
        return mjx_side().reset_mjx(self.mjx_model, self.trial_data0(world), self.ids, x[POS], jnp.asarray(HAND_QUAT),
                                    x[HAND], jnp.asarray(self.tube_start))

    def physics_step(self, d: mjx.Data, target: jax.Array, vel: jax.Array, ctrl: jax.Array) -> mjx.Data:
        """The arm towards palm position ``target`` [3] (velocity ``vel`` [3]) at the fixed
        orientation, the servos towards ``ctrl`` [4]; ``substeps`` MJX steps (one DMP step)."""
        cmd = hand.Command(target, jnp.asarray(HAND_QUAT, target.dtype), vel, ctrl)
        return mjx_side().step_mjx(self.mjx_model, d, self.ids, self.arm, cmd, self.config.substeps)

    def finger_contacts(self, d: mjx.Data, world=None) -> jax.Array:
        """[3] 1.0 where finger 1, finger 2, the thumb touch the tube, else 0.0."""
        return self.trial_finger_contacts(d, world)

    def tube_pose(self, d) -> jax.Array:
        """[7] the tube's qpos (MJX or C MuJoCo data)."""
        return d.qpos[self.ids.obj_qadr:self.ids.obj_qadr + 7]

    def simulate(self, policy: Policy, context: jax.Array | None = None) -> Trace:
        """Run one trial in MJX (:meth:`PickPlaceScene.episode`); its per-step :class:`Trace`
        (fields [P*T, ...])."""
        world = self.trial_world(policy, context)  # None for the JAX implementation
        return self.scene.episode(jnp, MjxEngine(self, world), self.reset(context, world), policy)

    def costs_from_trace(self, tr: Trace, policy: Policy) -> Rollout:
        """Rollout (immediate [2, T], terminal [2], metrics) from a :class:`Trace`
        (:meth:`PickPlaceScene.costs_from_trace`; either engine)."""
        return self.scene.costs_from_trace(tr, policy)

    def rollout(self, policy: Policy, context: jax.Array | None = None) -> Rollout:
        """Simulate one trial (both primitives, closed loop) in MJX.

        Args:
            policy: theta [2, D, B], goal [2, D] (exploration already added).
            context: ignored (a single context).

        Returns:
            Rollout with immediate [2, T], terminal [2] (Eq. 26) and scalar metrics.
        """
        return self.costs_from_trace(self.simulate(policy, context), policy)

    def native_rollout(self, policy: Policy, context: jax.Array | None = None) -> Rollout:
        """:meth:`rollout` with the physics in C MuJoCo (``run.backend=native``).

        The trial runs on the host (``jax.pure_callback``): every trial of a batch (vmapped
        over contexts, trials and sessions) is one call of :meth:`NativePickPlace.traces`,
        which steps them in lockstep on all cores with the scene's own control law and cost
        side (:meth:`PickPlaceScene.control`, :meth:`PickPlaceScene.observe`, jitted and
        vmapped in the engine); the costs are :meth:`costs_from_trace` in JAX, as for MJX.
        The callback runs in the trainer's process, so this rollout is for CPU programs.
        """
        prepared = self.native_prepare(policy, context)
        f = policy.theta.dtype
        rows, d = 2 * self.dmp.n_steps, self.dmp.n_dims
        sd = lambda *shape: jax.ShapeDtypeStruct(shape, f)  # noqa: E731
        shapes = Trace(cost=sd(rows), G=sd(rows), x=sd(rows, d), target=sd(rows, 3), tube=sd(rows, 7),
                       avoid=sd(rows, 3), dist=sd(rows), acc=sd(rows), held=sd(rows),
                       ok=jax.ShapeDtypeStruct((), jnp.bool_), terminal=sd())
        tr = jax.pure_callback(self.native_host, shapes, prepared, vmap_method="broadcast_all")
        return self.native_finish(policy, context, prepared, tr)

    def native_prepare(self, policy: Policy, context: jax.Array | None = None) -> tuple:
        """First stage of :meth:`native_rollout` (JAX, one trial): the policy (theta
        [P, D, B], goal [P, D]); the engine integrates the DMPs in the closed loop itself."""
        del context  # a single context
        self.native.start()  # at trace time: the workers boot while the program compiles
        return policy.theta, policy.goal

    def native_host(self, prepared) -> Trace:
        """Second stage (NumPy, a whole batch): the trials of ``prepared`` (theta
        [..., P, D, B], goal [..., P, D]) in C MuJoCo, in lockstep on all cores."""
        return self._native_traces(*prepared)

    def native_finish(self, policy: Policy, context, prepared, trace) -> Rollout:
        """Last stage (JAX, one trial): the costs of the trial's trace, as :meth:`rollout`'s."""
        del context, prepared
        return self.costs_from_trace(Trace(*trace), policy)

    def _native_traces(self, theta, goal) -> Trace:
        """Host side of :meth:`native_rollout`: theta [..., P, D, B], goal [..., P, D]."""
        self.native.start()
        return over_leading(self.native.traces, (theta, goal), 3)

    def native_replay(self, policy: Policy, context=None, on_step: Callable | None = None) -> dict:
        """The trial in C MuJoCo (the engine of ``envs/pickplace/native.py``), for rendering
        and evaluation.

        Args:
            policy: theta [2, D, B], goal [2, D]. context: ignored (a single context).
            on_step: called as ``on_step(mj_model, mj_data)`` after every DMP step.

        Returns:
            the metrics (floats, as :meth:`rollout`'s) plus ``success`` and ``placed``
            (:meth:`PickPlaceScene.placed`: 1.0 when the tube was held throughout the
            transport and its bottom is within 2 cm of the target shelf's top when the
            release starts) and ``trace``.
        """
        del context
        r, tr = self.native.rollout(policy, on_step=on_step)
        out = {k: float(v) for k, v in r.metrics.items()}
        out["placed"] = float(self.scene.placed(np, r.metrics))
        out["success"] = out["placed"]
        out["trace"] = tr
        return out

    def plot(self, run_dir: str, history: dict) -> list[str]:
        """Task plot hook: features F1-F3 over updates and paths before / after (Fig. 13-14)."""
        from .plot import plot_run

        return plot_run(self, run_dir, history)


def make(overrides: Mapping[str, Any] | None = None) -> PickPlaceTask:
    """Build the task from config overrides (strict: an unknown key is an error)."""
    return PickPlaceTask(strict.from_dict(PickPlaceConfig, dict(overrides or {}), "env"))
