"""The pick-and-place scene without MJX: what the MJX task (``env.py``) and the C MuJoCo
engine (``native.py``) both build on, defined once.

:class:`PickPlaceScene` holds the C MuJoCo model (``pickplace.xml`` with the config's time
step and solver; the hand collides with the source and the target shelf only), the
addresses of hand and tube, the arm, the shelves, the DMP settings, the demonstration and
its fitted initial policy, and everything of a trial that is not the simulator: the closed
loop's control law (:meth:`PickPlaceScene.control`: DMP step with the avoidance coupling of
Eq. 25 and the reach envelope), what a step's physics means for the cost
(:meth:`PickPlaceScene.observe`: held or not, Eq. 26's immediate cost, the tube's height
above the target shelf), the blow-up test and the costs and metrics of a trial from its
:class:`Trace` (:meth:`PickPlaceScene.costs_from_trace`), and the placed test
(:meth:`PickPlaceScene.placed`). ``control`` and ``observe`` are pure JAX on one trial: the
MJX rollout calls them inside its physics scan, the C MuJoCo engine calls them jitted and
vmapped over its N trials between physics steps.

Axis letters: ``P`` = 2 primitives, ``T`` DMP steps per primitive, ``D`` = 7 dims, ``B`` kernels.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import episode, hand
from .config import PickPlaceConfig
from .demonstration import demonstration
from .geometry import TUBE_RADIUS, avoidance, soft_reach, tube_silhouette
from pi2jax import dmp
from pi2jax.types import Policy, Rollout

__all__ = ["XML_PATH", "HAND_QUAT", "WAM_SHOULDER", "WAM_REACH", "WAM_PALM", "WAM_MARGIN", "wam_base", "POS", "HAND", "SHELVES", "PLACED_TOL", "DIM_GROUPS", "COST_TERMS", "METRIC_UNITS",
           "Control", "Observation", "Trace", "PickPlaceScene"]

XML_PATH = os.path.join(os.path.dirname(__file__), "pickplace.xml")

# Hand frame -> world: palm normal (local +z) along +y, thumb -> fingers (local +y) along +x,
# local +x up (finger 1 above finger 2). (w, x, y, z).
HAND_QUAT = np.array([0.5, -0.5, -0.5, -0.5])
POS = slice(0, 3)
HAND = slice(3, 7)  # spread, f1 flex, f2 flex, thumb flex
SHELVES = ("shelf1", "shelf2", "shelf3", "shelf4")
PLACED_TOL = 0.02  # m: "placed" = tube bottom within this of the target shelf when the release starts

# The WAM (envs/assets/wam.xml): shoulder height above its base, the longest shoulder ->
# wrist-centre distance, wrist centre -> palm face; the fraction of that reach at which the
# hand places the tube on the highest and the lowest target (see wam_base)
WAM_SHOULDER = 0.346
WAM_REACH = float(np.hypot(0.045, 0.55) + np.hypot(0.045, 0.30))
WAM_PALM = 0.12
WAM_MARGIN = 0.95
WAM_SIDE = 0.25  # m, the base's offset along x from the cupboard's centre (see wam_base)
WAM_LOWER = 0.035  # m, the shoulder below the middle of the heights used (see wam_base)

# Names and units of the DMP's 7 dimensions, by noise group (``task.dim_groups``): (name,
# unit, dims), the fields of ``pi2jax.plots.DimGroup``.
DIM_GROUPS = (
    ("end-effector position", "m", ("x", "y", "z")),
    ("hand joints", "rad", ("spread", "finger 1", "finger 2", "thumb")),
)
# the metrics that are additive terms of the cost (``task.cost_terms``, Eq. 26)
COST_TERMS = ("cost_G", "cost_avoid", "cost_acc", "terminal")
# the unit of every metric of :meth:`PickPlaceScene.costs_from_trace` (``task.metric_units``,
# the axes of the metrics plot)
METRIC_UNITS = {
    "cost_total": "no unit",
    "cost_G": "no unit",
    "cost_avoid": "no unit",
    "cost_acc": "no unit",
    "terminal": "m, tube bottom to shelf top",
    "dropped_frac": "fraction of transport steps",
    "avoid_active_frac": "fraction of DMP 2 steps",
    "F1": "m",
    "F2": "m",
    "min_y2": "m",
    "blowup": "1 = physics blew up, else 0",
}


class Control(NamedTuple):
    """One DMP step of the closed loop (:meth:`PickPlaceScene.control`).

    Attributes:
        state: the DMP state after the step. x: [D] DMP position. target: [3] the arm's
        commanded palm position (after the reach envelope). acc: [] |xdd| of the position
        dims, capped. avoid: [3] coupling acceleration (Eq. 25). dist: [] tube-shelf distance.
    """

    state: Any
    x: Any
    target: Any
    acc: Any
    avoid: Any
    dist: Any


class Observation(NamedTuple):
    """What a step's physics means for the cost (:meth:`PickPlaceScene.observe`).

    Attributes:
        cost: [] immediate cost (Eq. 26, divided by T). G: [] the not-held indicator G(t).
        held: [] 1 while the thumb and a finger touch the tube.
        terminal: [] |height of the tube's lowest point above the target shelf top| (m),
            Eq. 26's terminal cost when taken at the release step.
    """

    cost: Any
    G: Any
    held: Any
    terminal: Any


class Trace(NamedTuple):
    """Per-step record of one trial (either engine), fields [P*T, ...] ([N] leading when
    batched).

    Attributes:
        cost: immediate cost (Eq. 26, divided by T). G: the not-held indicator G(t).
        x: [D] DMP position. target: [3] the arm's commanded palm position (after the reach).
        tube: [7] tube pose. avoid: [3] coupling acceleration. dist: tube-shelf distance.
        acc: |xdd| of the position dims. held: 1 while thumb and a finger touch the tube.
        ok: [] no blow-up. terminal: [] Eq. 26's terminal cost of DMP 2.
    """

    cost: Any
    G: Any
    x: Any
    target: Any
    tube: Any
    avoid: Any
    dist: Any
    acc: Any
    held: Any
    ok: Any
    terminal: Any


def wam_base(config: PickPlaceConfig) -> tuple[np.ndarray, np.ndarray]:
    """(pos [3], quat [4]) of the WAM's base in front of the cupboard (``env.arm=wam``).

    The paper: "the upper three [shelves] are within the workspace of the robot", and the
    highest and lowest shelf used are at its edges. The base is placed so that this holds for
    the demonstrated movements of both directions, with the hand at its fixed orientation
    (palm normal +y, so the wrist centre is ``WAM_PALM`` = 0.12 m behind the palm face):

    - the highest palm point of either demonstration is ``hi`` = shelf4's top +
      ``grasp_height`` + ``clearance`` (moving in over shelf4), the lowest ``lo`` = shelf2's
      top + ``grasp_height`` (placed on shelf2), both with the palm at the grasp depth
      ``y_g`` = tube axis - tube radius - ``palm_gap``;
    - the shoulder (the J1 / J2 axes) is ``WAM_LOWER`` = 3.5 cm below the height midway,
      ``(hi + lo) / 2``, facing the cupboard (base x along +y, so J1 = 0 points at it): the
      heights a horizontal palm reaches at this distance are not symmetric about the
      shoulder (the wrist's joint ranges), and were measured with :func:`envs.hand.solve_ik`
      (bisection over the palm height at the grasp depth: 0.959 .. 2.092 m with the shoulder
      at the midway 1.490 m: 6.2 cm above hi, 0.9 cm short of lo), so lowering it by half
      the difference centres them on the heights used;
    - it stands ``WAM_SIDE`` = 0.25 m to the side (x) of the cupboard's centre, so that the
      rest pose (``rest_pos``, 0.42 m in front of the grasp) is not inside the folded arm's
      shortest reach (0.26 m from the shoulder to the wrist centre at J4 = 3.1 rad);
    - it stands back from the wrist centre at those two points (``y_g - 0.12``) by the
      distance that puts both at ``WAM_MARGIN`` = 95 % of the wrist's reach (0.855 m):
      ``sqrt((0.95 * 0.855)^2 - 0.25^2 - ((hi - lo) / 2)^2)``.

    With the defaults: hi = 2.03 m, lo = 0.95 m, the shoulder at (0.25, -0.598, 1.455) m,
    the base 1.109 m up (a pedestal); the palm reaches about 2.5 cm beyond hi and below lo
    at the grasp depth (``tests/test_arm.py``). Shelf1's top (0.30 m) is far out of reach.
    """
    tops = _shelf_tops()
    hi = tops[3] + config.grasp_height + config.clearance
    lo = tops[1] + config.grasp_height
    tube_y = _tube_rest()[1]
    wrist_y = tube_y - TUBE_RADIUS - config.palm_gap - WAM_PALM
    half = (hi - lo) / 2.0
    reach = WAM_MARGIN * WAM_REACH
    if not half ** 2 + WAM_SIDE ** 2 < reach ** 2:
        raise ValueError(f"the shelves used ({lo:.3f} .. {hi:.3f} m) are farther apart than the WAM reaches")
    back = np.sqrt(reach ** 2 - WAM_SIDE ** 2 - half ** 2)
    pos = np.array([WAM_SIDE, wrist_y - back, (hi + lo) / 2.0 - WAM_LOWER - WAM_SHOULDER])
    quat = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # yaw +90 deg: base x -> world +y
    return pos, quat


def _shelf_tops() -> np.ndarray:
    """[4] the tops of shelf1 .. shelf4 in ``pickplace.xml`` (m)."""
    spec = mujoco.MjSpec.from_file(XML_PATH)
    return np.array([spec.geom(n).pos[2] + spec.geom(n).size[2] for n in SHELVES])


def _tube_rest() -> np.ndarray:
    """[3] the tube's centre in ``pickplace.xml``."""
    return np.asarray(mujoco.MjSpec.from_file(XML_PATH).body("tube").pos, float)


def load_model(config: PickPlaceConfig) -> mujoco.MjModel:
    """The C MuJoCo model: the config's time step and solver; the hand collides with the
    source and the target board only (the third is out of its way: 28 hand-shelf contact
    slots in MJX instead of 42); with ``arm=wam`` the hand at the WAM's wrist, its base at
    :func:`wam_base`."""
    away = {"shelf2" if config.direction == "up" else "shelf4": {"conaffinity": 0}}
    base = wam_base(config) if config.arm == "wam" else None
    return hand.load_model(XML_PATH, config.timestep, config.solver_iterations, config.ls_iterations, geoms=away,
                           arm=config.arm, base=base)


class PickPlaceScene:
    """The pick-and-place scene of a config, without MJX (see the module docstring).

    Attributes:
        config: the settings. dmp: DMP settings shared by both primitives (D = 7).
        mj_model: the C MuJoCo model. ids: addresses of hand and tube (``envs/hand.Ids``).
        arm: the arm's gains and limits. shelves_np: [4, 4] boards (y_front, y_back, z_bot,
        z_top). tube_start: [3]. source_top, target_top: shelf tops (m). x_rest: [7] start of
        DMP 1. g_demo: [2, D] the demonstration's segment ends (the initial goals).
    """

    def __init__(self, config: PickPlaceConfig):
        self.config = c = config
        self.dmp = c.dmp_config(7, c.duration)
        self.mj_model = m = load_model(c)
        self.ids = hand.Ids(m, "tube", home=(np.asarray(c.rest_pos, float), HAND_QUAT))
        self.arm = hand.arm_of(c, self.mj_model, self.ids)
        shelves = []
        for n in SHELVES:
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
            p, s = m.geom_pos[g], m.geom_size[g]
            shelves.append([p[1] - s[1], p[1] + s[1], p[2] - s[2], p[2] + s[2]])
        self.shelves_np = np.asarray(shelves)
        self.tube_start = np.asarray(self.ids.obj_rest, float)
        self.source_top = float(self.shelves_np[2, 3])
        self.target_top = float(self.shelves_np[3 if c.direction == "up" else 1, 3])
        self.x_rest = np.r_[c.rest_pos, 0.0, 0.0, 0.0, 0.0]
        self._demo = np.stack(demonstration(c, self.dmp.n_steps, self.x_rest, self.tube_start,
                                            self.source_top, self.target_top))
        self.g_demo = self._demo[:, -1]
        self._init_policy = None
        self._batched_law = None

    # ------------------------------------------------------------------ policy
    def demonstration(self) -> np.ndarray:
        """The demonstrated reach-close-transport-release movement [P, T, D] (Fig. 12)."""
        return self._demo.copy()

    def initial_policy(self) -> Policy:
        """theta [2, 7, B] fitted to the demonstration; goals [2, 7] = its segment ends."""
        if self._init_policy is None:
            th = jnp.stack([dmp.fit(self.dmp, jnp.asarray(d)) for d in self._demo])
            self._init_policy = Policy(theta=th, goal=jnp.asarray(self.g_demo))
        return self._init_policy

    # ------------------------------------------------------------------ the closed loop
    def control(self, p, j, policy: Policy, state: dmp.DmpState, tube_q) -> Control:
        """One DMP step of primitive ``p`` at step ``j`` in closed loop (pure JAX, one trial).

        Args:
            p: [] int primitive (0 reach / close, 1 transport / release).
            j: [] int step within the primitive; at j = 0 the primitive starts at rest.
            policy: theta [2, D, B], goal [2, D].
            state: DMP state after the previous step.
            tube_q: [7] tube pose (qpos) before this step.
        """
        c = self.config
        x_rest = jnp.asarray(self.x_rest, policy.goal.dtype)
        x0 = jnp.where(p == 0, x_rest, policy.goal[0])
        goal = policy.goal[p]
        fresh = dmp.init_state(self.dmp, x0, goal)
        state = jax.tree.map(lambda a, b: jnp.where(j == 0, a, b), fresh, state)
        avoid, dist = avoidance(tube_silhouette(tube_q), jnp.asarray(self.shelves_np, tube_q.dtype), c)
        avoid = jnp.where(p == 1, avoid, 0.0)
        coupling = jnp.concatenate([avoid, jnp.zeros(4, avoid.dtype)])
        state, out = dmp.step(self.dmp, x0, goal, policy.theta[p], state, coupling)
        x = state.x
        target = x[POS]
        if c.reach_limit:
            target = target.at[2].set(soft_reach(x[2], c.reach_min_z, c.reach_max_z, c.reach_softness))
        acc = jnp.linalg.norm(out.a[POS])
        acc = jnp.minimum(jnp.nan_to_num(acc, nan=c.acc_cap, posinf=c.acc_cap), c.acc_cap)
        return Control(state=state, x=x, target=target, acc=acc, avoid=avoid, dist=dist)

    def observe(self, p, j, ctl: Control, fingers, tube_q) -> Observation:
        """The cost side of a step (pure JAX, one trial), after its physics.

        Args:
            p, j: the step (as :meth:`control`). ctl: its control. fingers: [3] contacts of
            finger 1, finger 2, the thumb with the tube. tube_q: [7] the tube pose after it.
        """
        held = fingers[2] * jnp.maximum(fingers[0], fingers[1])
        cost, g = self.step_cost(p, j, held, ctl.acc, jnp.linalg.norm(ctl.avoid))
        return Observation(cost=cost, G=g, held=held,
                           terminal=jnp.abs(tube_silhouette(tube_q)[2] - self.target_top))

    def initial_state(self, policy: Policy) -> dmp.DmpState:
        """The DMP state before the first step (the closed loop restarts it at j = 0)."""
        return dmp.init_state(self.dmp, jnp.asarray(self.x_rest, policy.goal.dtype), policy.goal[0])

    def step_cost(self, p, j, held, acc, avoid_norm):
        """Immediate cost of Eq. 26 (already divided by N = T) and G(t); numpy or JAX."""
        c, n = self.config, self.dmp.n_steps
        transport = (p == 1) & (j < self.release_index)
        g = transport * (1.0 - held)
        return (c.grasp_weight * g + avoid_norm + acc / c.acc_divisor) / n, g

    @property
    def release_index(self) -> int:
        """Step of DMP 2 at which the release starts (terminal cost)."""
        return int(round(self.config.release_start * (self.dmp.n_steps - 1)))

    @property
    def worst_step_cost(self) -> float:
        """The largest immediate cost of one step (a blown-up trial gets it at every step)."""
        c = self.config
        return (c.grasp_weight + c.avoid_gain * c.avoid_range + c.acc_cap / c.acc_divisor) / self.dmp.n_steps

    def batched_law(self):
        """(:meth:`control`, :meth:`observe`, :meth:`initial_state`) jitted and vmapped over
        the N trials of a lockstep batch (the step's ``p``, ``j`` shared), made once."""
        if self._batched_law is None:
            over_n = (None, None, 0, 0, 0)  # p, j shared; policy, state / control, tube pose per trial
            self._batched_law = (jax.jit(jax.vmap(self.control, in_axes=over_n)),
                                 jax.jit(jax.vmap(self.observe, in_axes=over_n)), jax.jit(jax.vmap(self.initial_state)))
        return self._batched_law

    def episode(self, xp, engine, state, policy: Policy) -> Trace:
        """The trial's closed loop, written once for every engine (:mod:`envs.episode`): both
        DMPs, every step :meth:`control` from the tube pose before it, the arm towards the
        commanded palm position (its velocity from the last one, the fixed orientation
        ``HAND_QUAT``) and the servos towards the hand dims for one DMP step of physics, then
        :meth:`observe` of the finger contacts and the tube pose after it.

        The control law and its cost side run in the policy's dtype, the physics in the
        engine's: MJX (``xp = jax.numpy``) calls :meth:`control` and :meth:`observe` on one
        trial inside its scan; C MuJoCo (``xp = numpy``, N trials in lockstep, float64) calls
        them jitted and vmapped over the N trials (:meth:`batched_law`), casting between.

        Args:
            xp: ``jax.numpy`` (one trial, MJX) or ``numpy`` (N trials in lockstep, C MuJoCo).
            engine: the physics (:class:`envs.episode.Engine`); state: its state after the reset.
            policy: theta [P, D, B], goal [P, D] ([N] leading in NumPy, as JAX arrays).

        Returns:
            The trial's :class:`Trace` (fields [P*T, ...]; [N, P*T, ...] in NumPy).
        """
        n, ir, dt = self.dmp.n_steps, self.release_index, self.config.dmp_dt
        if xp is np:
            control, observe, initial_state = self.batched_law()
            f = policy.theta.dtype
            to_law = lambda a: a.astype(f)  # noqa: E731  (the physics' float64 to the law's dtype)
            to_physics = lambda a: np.asarray(a, float)  # noqa: E731
        else:
            control, observe, initial_state = self.control, self.observe, self.initial_state
            to_law = to_physics = lambda a: a  # noqa: E731
        q0 = engine.obj_pose(state)
        lead = q0.shape[:-1]
        quat = hand.normalize_quat(np, HAND_QUAT)  # = HAND_QUAT, a unit quaternion

        def step(carry, i):
            st, law_state, prev, ok, term = carry
            p, j = i // n, i % n
            ctl = control(p, j, policy, law_state, to_law(engine.obj_pose(st)))
            x, target = to_physics(ctl.x), to_physics(ctl.target)
            q = xp.broadcast_to(xp.asarray(quat, target.dtype), target.shape[:-1] + (4,))
            st = engine.step(st, hand.Command(target, q, (target - prev) / dt, x[..., HAND]))
            tube = engine.obj_pose(st)
            ok = ok & engine.healthy(st)
            obs = observe(p, j, ctl, to_law(engine.finger_contacts(st)), to_law(tube))
            term = xp.where((p == 1) & (j == ir), to_physics(obs.terminal), term)
            row = dict(cost=obs.cost, G=obs.G, x=x, target=target, tube=tube, avoid=ctl.avoid, dist=ctl.dist,
                       acc=ctl.acc, held=obs.held)
            return (st, ctl.state, target, ok, term), {k: to_physics(v) for k, v in row.items()}

        prev0 = xp.broadcast_to(xp.asarray(self.x_rest[POS], q0.dtype), lead + (3,))
        carry = (state, initial_state(policy), prev0, xp.ones(lead, bool), xp.zeros(lead, q0.dtype))
        (_, _, _, ok, term), rows = episode.loop(xp, step, carry, 2 * n)
        return Trace(**rows, ok=ok & self.moved_ok(xp, q0[..., :3], rows["tube"][..., -1, :3]), terminal=term)

    # ------------------------------------------------------------------ tests and costs
    def healthy(self, xp, qpos, qvel):
        """[...] the physics has not blown up (:func:`hand.healthy` with the config's bounds)."""
        return hand.healthy(xp, qpos, qvel, self.config.max_qpos, self.config.max_speed)

    def moved_ok(self, xp, start, end):
        """[...] the tube ended within ``blowup_dist`` of its start."""
        return hand.stayed(xp, start, end, self.config.blowup_dist)

    def costs_from_trace(self, tr: Trace, policy: Policy) -> Rollout:
        """Rollout (immediate [2, T], terminal [2], metrics) from one trial's :class:`Trace`
        (either engine)."""
        c, n = self.config, self.dmp.n_steps
        w = self.worst_step_cost
        imm = jnp.nan_to_num(jnp.reshape(tr.cost, (2, n)), nan=w, posinf=w)
        imm = jnp.where(tr.ok, imm, w)
        term = jnp.minimum(jnp.nan_to_num(tr.terminal, nan=c.terminal_cap), c.terminal_cap)
        term = jnp.where(tr.ok, term, c.terminal_cap)
        avoid_n = jnp.linalg.norm(tr.avoid, axis=-1).reshape(2, n)
        g, acc = jnp.reshape(tr.G, (2, n)), jnp.reshape(tr.acc, (2, n))
        y2 = jnp.reshape(tr.x, (2, n, -1))[1, :, 1]
        init = self.g_demo
        metrics = {
            "cost_total": jnp.sum(imm) + term,
            "cost_G": c.grasp_weight * jnp.sum(g) / n,
            "cost_avoid": jnp.sum(avoid_n) / n,
            "cost_acc": jnp.sum(acc) / c.acc_divisor / n,
            "terminal": term,
            "dropped_frac": jnp.sum(g) / self.release_index,
            "avoid_active_frac": jnp.mean(avoid_n[1] > 0),
            "F1": policy.goal[0, 2] - init[0, 2],
            "F2": policy.goal[1, 2] - init[1, 2],
            "min_y2": jnp.min(y2),
            "blowup": 1.0 - jnp.asarray(tr.ok).astype(imm.dtype),
        }
        return Rollout(immediate=imm, terminal=jnp.stack([jnp.zeros_like(term), term]), metrics=metrics)

    @staticmethod
    def placed(xp, metrics):
        """[...] 1.0 where the tube was placed: no blow-up, held throughout the transport and
        its bottom within ``PLACED_TOL`` of the target shelf's top when the release starts."""
        ok = (metrics["blowup"] == 0) & (metrics["dropped_frac"] == 0) & (metrics["terminal"] < PLACED_TOL)
        return xp.asarray(ok).astype(float)
