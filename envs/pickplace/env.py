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
  learned (their noise group is 0). ``amplitude_factor`` switches Eq. 2's (g - x0) factor.
Closed loop: every DMP step the position dims of DMP 2 get the obstacle-avoidance coupling
  acceleration (Eq. 25) computed from the simulated tube pose (``geometry.avoidance``), then
  the arm (a bounded wrench, at most ``arm_max_force`` = 40 N, ``envs/hand.py``) is told the
  DMP position (through the vertical reach, below) and the servos the hand dims, for
  ``substeps`` physics steps.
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
Blow-ups (non-finite state, or the tube > ``blowup_dist`` from its start) get the worst
  finite cost: every immediate cost at its maximum and the terminal cost at ``terminal_cap``.

Axis letters: ``P`` = 2 primitives, ``T`` DMP steps per primitive, ``D`` = 7 dims, ``B`` kernels.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from .. import hand, hand_mjx
from .config import PickPlaceConfig
from .demonstration import demonstration
from .geometry import TUBE_HALF, TUBE_RADIUS, avoidance, soft_reach, tube_silhouette
from pi2jax import dmp, strict
from pi2jax.types import Policy, Rollout

__all__ = ["PickPlaceConfig", "PickPlaceTask", "Trace", "make", "XML_PATH", "HAND_QUAT",
           "avoidance", "tube_silhouette", "soft_reach", "TUBE_HALF", "TUBE_RADIUS"]

XML_PATH = os.path.join(os.path.dirname(__file__), "pickplace.xml")

# Hand frame -> world: palm normal (local +z) along +y, thumb -> fingers (local +y) along +x,
# local +x up (finger 1 above finger 2). (w, x, y, z).
HAND_QUAT = np.array([0.5, -0.5, -0.5, -0.5])
POS = slice(0, 3)
HAND = slice(3, 7)  # spread, f1 flex, f2 flex, thumb flex
SHELVES = ("shelf1", "shelf2", "shelf3", "shelf4")


PLACED_TOL = 0.02  # m: "placed" = tube bottom within this of the target shelf when the release starts

class Trace(NamedTuple):
    """Per-step record of one trial (MJX: jax arrays; native twin: NumPy), fields [P*T, ...].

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


class PickPlaceTask:
    """Pick-and-place with PI²SEQ: one trial per :meth:`rollout` call (see module doc).

    Attributes:
        name: "pickplace".
        config: the settings.
        dmp: DMP settings shared by both primitives (D = 7).
        n_primitives: P = 2.
        noise_groups: (3, 4): end-effector position, hand joints (not learned).
        contexts: [1, 1] a single context.
        ids: addresses of hand and tube (``envs/hand.Ids``). arm: the arm's gains and limits.
        x_rest: [7] start of DMP 1. shelves: [4, 4] boards (y_front, y_back, z_bot, z_top).
        target_top: [] top of the target shelf (m).
    """

    name = "pickplace"
    n_primitives = 2
    noise_groups = (3, 4)

    def __init__(self, config: PickPlaceConfig):
        self.config = c = config
        self.dmp = c.dmp_config(7, c.duration)
        # the hand collides with the source and the target board only (the third is out of
        # its way): 28 hand-shelf contact slots in MJX instead of 42
        away = {"shelf2" if c.direction == "up" else "shelf4": {"conaffinity": 0}}
        self.mj_model = m = hand.load_model(XML_PATH, c.timestep, c.solver_iterations, c.ls_iterations,
                                            geoms=away)
        self.mjx_model = hand_mjx.put_model(m, c.impl)
        self.contexts = jnp.zeros((1, 1))
        self.ids = hand.Ids(m, "tube")
        self.arm = hand.Arm(max_force=c.arm_max_force, max_torque=c.arm_max_torque)
        shelves = []
        for n in SHELVES:
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
            p, s = m.geom_pos[g], m.geom_size[g]
            shelves.append([p[1] - s[1], p[1] + s[1], p[2] - s[2], p[2] + s[2]])
        self.shelves_np = np.asarray(shelves)
        self.shelves = jnp.asarray(self.shelves_np)
        self.tube_start = self.ids.obj_rest
        self.source_top = float(self.shelves_np[2, 3])
        self.target_top = float(self.shelves_np[3 if c.direction == "up" else 1, 3])
        self.x_rest = np.r_[c.rest_pos, 0.0, 0.0, 0.0, 0.0]
        self._demo1, self._demo2 = demonstration(c, self.dmp.n_steps, self.x_rest, self.tube_start,
                                                 self.source_top, self.target_top)
        self.g_demo = np.stack([self._demo1[-1], self._demo2[-1]])
        self._data0 = mjx.make_data(self.mjx_model)
        self._init_policy = None
        self._native = None

    # ------------------------------------------------------------------ policy
    def demonstration(self) -> np.ndarray:
        """The demonstrated reach-close-transport-release movement [P, T, D] (Fig. 12)."""
        return np.stack([self._demo1, self._demo2])

    def initial_policy(self) -> Policy:
        """theta [2, 7, B] fitted to the demonstration; goals [2, 7] = its segment ends."""
        if self._init_policy is None:
            th = jnp.stack([dmp.fit(self.dmp, jnp.asarray(self._demo1)),
                            dmp.fit(self.dmp, jnp.asarray(self._demo2))])
            self._init_policy = Policy(theta=th, goal=jnp.asarray(self.g_demo))
        return self._init_policy

    # ------------------------------------------------------------------ control (shared)
    def control(self, p, j, policy: Policy, state: dmp.DmpState, tube_q: jax.Array):
        """One DMP step of primitive ``p`` at step ``j`` in closed loop (pure JAX; the MJX
        rollout and the C MuJoCo twin both call it).

        Args:
            p: [] int primitive (0 reach / close, 1 transport / release).
            j: [] int step within the primitive; at j = 0 the primitive starts at rest.
            policy: theta [2, D, B], goal [2, D].
            state: DMP state after the previous step.
            tube_q: [7] tube pose (qpos).

        Returns:
            (state, x [D] DMP position, target [3] the arm's commanded palm position,
            acc_norm [] |xdd| of the position dims, avoid [3] coupling acceleration,
            dist [] tube-shelf distance).
        """
        c = self.config
        x_rest = jnp.asarray(self.x_rest, policy.goal.dtype)
        x0 = jnp.where(p == 0, x_rest, policy.goal[0])
        goal = policy.goal[p]
        fresh = dmp.init_state(self.dmp, x0, goal)
        state = jax.tree.map(lambda a, b: jnp.where(j == 0, a, b), fresh, state)
        avoid, dist = avoidance(tube_silhouette(tube_q), self.shelves, c)
        avoid = jnp.where(p == 1, avoid, 0.0)
        coupling = jnp.concatenate([avoid, jnp.zeros(4, avoid.dtype)])
        state, out = dmp.step(self.dmp, x0, goal, policy.theta[p], state, coupling)
        x = state.x
        target = x[POS]
        if c.reach_limit:
            target = target.at[2].set(soft_reach(x[2], c.reach_min_z, c.reach_max_z, c.reach_softness))
        acc = jnp.linalg.norm(out.a[POS])
        acc = jnp.minimum(jnp.nan_to_num(acc, nan=c.acc_cap, posinf=c.acc_cap), c.acc_cap)
        return state, x, target, acc, avoid, dist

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
        c = self.config
        return (c.grasp_weight + c.avoid_gain * c.avoid_range + c.acc_cap / c.acc_divisor) / self.dmp.n_steps

    # ------------------------------------------------------------------ physics (MJX)
    def reset(self, context: jax.Array | None = None) -> mjx.Data:
        """Initial physics state: the hand at rest, the tube on the centre shelf."""
        del context
        x = jnp.asarray(self.x_rest)
        return hand_mjx.reset_mjx(self.mjx_model, self._data0, self.ids, x[POS], jnp.asarray(HAND_QUAT),
                              x[HAND], jnp.asarray(self.tube_start))

    def physics_step(self, d: mjx.Data, target: jax.Array, vel: jax.Array, ctrl: jax.Array) -> mjx.Data:
        """The arm towards palm position ``target`` [3] (velocity ``vel`` [3]) at the fixed
        orientation, the servos towards ``ctrl`` [4]; ``substeps`` MJX steps (one DMP step)."""
        cmd = hand.Command(target, jnp.asarray(HAND_QUAT, target.dtype), vel, ctrl)
        return hand_mjx.step_mjx(self.mjx_model, d, self.ids, self.arm, cmd, self.config.substeps)

    def finger_contacts(self, d: mjx.Data) -> jax.Array:
        """[3] 1.0 where finger 1, finger 2, the thumb touch the tube, else 0.0."""
        return hand_mjx.finger_contacts_mjx(d, self.ids, self.config.contact_dist)

    def tube_pose(self, d) -> jax.Array:
        """[7] the tube's qpos (MJX or C MuJoCo data)."""
        return d.qpos[self.ids.obj_qadr:self.ids.obj_qadr + 7]

    def simulate(self, policy: Policy, context: jax.Array | None = None) -> Trace:
        """Run one trial in MJX; its per-step :class:`Trace` (fields [P*T, ...])."""
        n, ir = self.dmp.n_steps, self.release_index
        d = self.reset(context)
        state = dmp.init_state(self.dmp, jnp.asarray(self.x_rest), policy.goal[0])
        q0 = self.tube_pose(d)

        def body(carry, i):
            d, state, prev, ok, term = carry
            p, j = i // n, i % n
            state, x, target, acc, avoid, dist = self.control(p, j, policy, state, self.tube_pose(d))
            d = self.physics_step(d, target, (target - prev) / self.config.dmp_dt, x[HAND])
            f = self.finger_contacts(d)
            held = f[2] * jnp.maximum(f[0], f[1])
            tq = self.tube_pose(d)
            ok = ok & jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
            term = jnp.where((p == 1) & (j == ir), jnp.abs(tube_silhouette(tq)[2] - self.target_top), term)
            cost, g = self.step_cost(p, j, held, acc, jnp.linalg.norm(avoid))
            out = (cost, g, x, target, tq, avoid, dist, acc, held)
            return (d, state, target, ok, term), out

        prev0 = jnp.asarray(self.x_rest[POS], d.qpos.dtype)
        carry0 = (d, state, prev0, jnp.bool_(True), jnp.zeros((), d.qpos.dtype))
        (d, _, _, ok, term), out = jax.lax.scan(body, carry0, jnp.arange(2 * n))
        moved = jnp.linalg.norm(jnp.nan_to_num(out[4][-1, :3] - q0[:3], nan=1e6))
        return Trace(*out, ok=ok & (moved < self.config.blowup_dist), terminal=term)

    def costs_from_trace(self, tr: Trace, policy: Policy) -> Rollout:
        """Rollout (immediate [2, T], terminal [2], metrics) from a :class:`Trace`."""
        c, n = self.config, self.dmp.n_steps
        imm = jnp.nan_to_num(jnp.reshape(tr.cost, (2, n)), nan=self.worst_step_cost,
                             posinf=self.worst_step_cost)
        imm = jnp.where(tr.ok, imm, self.worst_step_cost)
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

    def rollout(self, policy: Policy, context: jax.Array | None = None) -> Rollout:
        """Simulate one trial (both primitives, closed loop) in MJX.

        Args:
            policy: theta [2, D, B], goal [2, D] (exploration already added).
            context: ignored (a single context).

        Returns:
            Rollout with immediate [2, T], terminal [2] (Eq. 26) and scalar metrics.
        """
        return self.costs_from_trace(self.simulate(policy, context), policy)

    def native_replay(self, policy: Policy, context=None, on_step: Callable | None = None) -> dict:
        """The trial in C MuJoCo (the native twin, ``envs/pickplace/native.py``).

        Args:
            policy: theta [2, D, B], goal [2, D]. context: ignored (a single context).
            on_step: called as ``on_step(mj_model, mj_data)`` after every DMP step.

        Returns:
            the twin's metrics (floats, as :meth:`rollout`'s) plus ``success`` and ``placed``
            (1.0 when the tube was held throughout the transport and its bottom is within
            2 cm of the target shelf's top when the release starts) and ``trace``.
        """
        from .native import NativePickPlace

        if self._native is None:
            self._native = NativePickPlace(self)
        r, tr = self._native.rollout(policy, on_step=on_step)
        out = {k: float(v) for k, v in r.metrics.items()}
        out["placed"] = float(out["blowup"] == 0 and out["dropped_frac"] == 0 and out["terminal"] < PLACED_TOL)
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
