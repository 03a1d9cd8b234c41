"""Pick-and-place between cupboard shelves with a sequence of two DMPs (paper Sec. V, Eq. 25-26).

Scene (``pickplace.xml``): a cupboard with four shelf boards (tops at z = 0.30, 0.80, 1.30,
1.80 m; front edges at y = 0; the upper three within reach), a tube (30 cm, r = 4 cm, a
12-sided convex prism so MJX can collide it with the box shelves) standing on the centre
shelf (shelf3), and the 4-DOF hand of ``envs/assets/hand.xml`` with a fixed orientation,
palm pointing at the shelves (+y). Only tube-hand and tube-shelf contacts exist (26 MJX
contact slots).

Sequence (Fig. 12): two 7-D DMPs, ``x = [hand x, y, z, spread, f1 flex, f2 flex, thumb flex]``:
  DMP 1 reaches from the rest pose to the grasp pose g1 (preshaping the fingers) and closes
  the hand; DMP 2 transports the tube to the higher (``direction='up'``, shelf4) or lower
  (``'down'``, shelf2) shelf, to g2, and releases it. The initial theta of both is fitted
  (``dmp.fit``) to a demonstrated reach-close-transport-release trajectory built from
  minimum-jerk segments; the hand dims are not learned (their noise group is 0).
Closed loop: every DMP step the position dims of DMP 2 get the obstacle-avoidance coupling
  acceleration (Eq. 25) computed from the simulated tube pose (:func:`avoidance`), then the
  mocap body follows the DMP position (through the arm's vertical reach, below) and the
  four position servos follow the hand dims, for ``substeps`` physics steps.
Reach envelope: the arm reaches hand heights in ``[reach_min_z, reach_max_z]`` only (the
  shelves 2 and 4 are at the edges of its workspace, paper Sec. V); commanded heights are
  saturated smoothly (softplus, ``reach_softness``). With the demonstrated mid-height grasp
  the tube's bottom can clear shelf4's front edge by at most ~5 cm when moving up, and the
  tube cannot be lowered onto shelf2 when moving down: grasping lower (up) / higher (down)
  is what buys headroom, so the paper's F1 / F2 adaptations are physically meaningful here.
  Without such a limit, DMP 2's tube path depends on g1, g2 only through g2 - g1
  (DMPs are translation invariant), and a common shift of the two goals would change nothing.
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

__all__ = [
    "PickPlaceConfig",
    "PickPlaceTask",
    "make",
    "XML_PATH",
    "HAND_QUAT",
    "avoidance",
    "tube_silhouette",
    "soft_reach",
]

XML_PATH = os.path.join(os.path.dirname(__file__), "pickplace.xml")

# Hand frame -> world: palm normal (local +z) along +y, thumb -> fingers (local +y) along +x,
# local +x up (finger 1 above finger 2). (w, x, y, z).
HAND_QUAT = np.array([0.5, -0.5, -0.5, -0.5])
POS = slice(0, 3)
HAND = slice(3, 7)  # spread, f1 flex, f2 flex, thumb flex
SHELVES = ("shelf1", "shelf2", "shelf3", "shelf4")
TUBE_HALF = 0.15  # m, half height of the tube
TUBE_RADIUS = 0.04


@dataclasses.dataclass(frozen=True)
class PickPlaceConfig:
    """Settings of the pick-and-place task (strict: unknown keys are errors).

    Attributes:
        direction: ``up`` (to shelf4) or ``down`` (to shelf2).
        duration: seconds per primitive (both DMPs share one DmpConfig).
        dmp_dt: DMP time step (s); T = duration / dmp_dt; one control update per step.
        n_basis: B, kernels per dimension.
        substeps: physics steps per DMP step (timestep = dmp_dt / substeps).
        solver_iterations: Newton iterations. ls_iterations: line-search iterations.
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
        reach_min_z: lowest hand height the arm reaches (m).
        reach_max_z: highest hand height the arm reaches (m).
        reach_softness: width (m) of the smooth saturation at the reach limits.
        avoid_range: no avoidance beyond this tube-shelf distance (0.15 m in the paper).
        avoid_gain: F = avoid_gain (avoid_range - |p|) (30 in the paper).
        avoid_z_scale: the field's z component is multiplied by this (1/3, footnote 4).
        top_tolerance: tube points less than this below a board's top (contact penetration)
            still count as standing on it (not repelled).
        grasp_weight: weight of G(t) (4 in Eq. 26).
        acc_divisor: |xdd| is divided by this (250 in Eq. 26).
        acc_cap: cap on |xdd| (m/s^2) in the cost (also the value of a non-finite one).
        terminal_cap: cap on the terminal cost (m); a blown-up trial gets it.
        contact_dist: a finger touches the tube when a contact distance is below this (m).
        blowup_dist: a trial blew up when the tube ends further than this from its start (m).
    """

    direction: str = "up"
    duration: float = 2.5
    dmp_dt: float = 0.01
    n_basis: int = 20
    substeps: int = 2
    solver_iterations: int = 4
    ls_iterations: int = 8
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
    reach_min_z: float = 1.01
    reach_max_z: float = 2.01
    reach_softness: float = 0.01
    avoid_range: float = 0.15
    avoid_gain: float = 30.0
    avoid_z_scale: float = 1.0 / 3.0
    top_tolerance: float = 0.005
    grasp_weight: float = 4.0
    acc_divisor: float = 250.0
    acc_cap: float = 100.0
    terminal_cap: float = 1.0
    contact_dist: float = 1e-3
    blowup_dist: float = 3.0

    def __post_init__(self):
        if self.direction not in ("up", "down"):
            raise strict.ConfigError(f"env.direction must be 'up' or 'down', got {self.direction!r}")
        for name in ("duration", "dmp_dt", "reach_softness", "avoid_range", "acc_divisor"):
            if not getattr(self, name) > 0:
                raise strict.ConfigError(f"env.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("substeps", "n_basis", "solver_iterations", "ls_iterations"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise strict.ConfigError(f"env.{name} must be a positive int, got {v!r}")
        fr = (self.reach_end, self.close_end)
        if not 0 < fr[0] < fr[1] <= 1:
            raise strict.ConfigError("env: need 0 < reach_end < close_end <= 1")
        vt = tuple(self.via_times) + (self.release_start, self.release_end)
        if not (0 < vt[0] and all(a < b for a, b in zip(vt[:-1], vt[1:])) and vt[-1] <= 1):
            raise strict.ConfigError("env: need 0 < via_times < release_start < release_end <= 1")
        if not self.reach_min_z < self.reach_max_z:
            raise strict.ConfigError("env: need reach_min_z < reach_max_z")

    @property
    def timestep(self) -> float:
        return self.dmp_dt / self.substeps


# ----------------------------------------------------------------------------- geometry
def tube_silhouette(qpos7: jax.Array) -> jax.Array:
    """Axis-aligned bounding rectangle of the tube's silhouette in the y-z plane.

    Args:
        qpos7: [7] tube free-joint position and quaternion (w, x, y, z).

    Returns:
        [4] ``(y_min, y_max, z_min, z_max)``.
    """
    pos, q = qpos7[:3], qpos7[3:7]
    w, x, y, z = q[0], q[1], q[2], q[3]
    axis = jnp.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    axis = axis / jnp.maximum(jnp.linalg.norm(axis), 1e-9)
    b, t = pos - TUBE_HALF * axis, pos + TUBE_HALF * axis
    a2 = axis[1:]
    a2 = a2 / jnp.maximum(jnp.linalg.norm(a2), 1e-9)
    n2 = jnp.stack([-a2[1], a2[0]]) * TUBE_RADIUS
    corners = jnp.stack([b[1:] + n2, b[1:] - n2, t[1:] + n2, t[1:] - n2])  # [4, 2] (y, z)
    return jnp.stack([corners[:, 0].min(), corners[:, 0].max(), corners[:, 1].min(), corners[:, 1].max()])


def _interval_sep(a0, a1, b0, b1):
    """Signed separation of object interval [a0, a1] from shelf interval [b0, b1]: > 0 if
    the object lies beyond b1, < 0 if before b0, 0 if they overlap; plus the overlap depth
    and the side (+-1) towards which the object would leave the overlap fastest."""
    above, below = a0 - b1, b0 - a1
    sep = jnp.where(above > 0, above, jnp.where(below > 0, -below, 0.0))
    depth = jnp.minimum(a1 - b0, b1 - a0)
    side = jnp.where(a0 + a1 > b0 + b1, 1.0, -1.0)
    return sep, depth, side


def _rect_vector(q, r):
    """Vector p (shelf point -> object point) between rectangles q (object) and r (shelf),
    both ``(y0, y1, z0, z1)``, and its length; when they overlap, a unit direction out of
    the overlap along the shallowest axis with length 0."""
    sy, dy, side_y = _interval_sep(q[0], q[1], r[0], r[1])
    sz, dz, side_z = _interval_sep(q[2], q[3], r[2], r[3])
    p = jnp.stack([sy, sz])
    dist = jnp.linalg.norm(p)
    overlap = (sy == 0) & (sz == 0)
    out = jnp.where(dy < dz, jnp.stack([side_y, 0.0]), jnp.stack([0.0, side_z]))
    unit = jnp.where(overlap, out, p / jnp.maximum(dist, 1e-9))
    return unit, jnp.where(overlap, 0.0, dist)


def avoidance(sil: jax.Array, shelves: jax.Array, cfg: PickPlaceConfig):
    """Obstacle-avoidance acceleration from the shelves (paper Sec. V-A, Eq. 25, fn. 3-4).

    ``p`` runs from the closest shelf point to the closest tube point, in the y-z plane (the
    boards span the cupboard's width). Tube points above a board's top face (behind its
    front edge, above its top) are not repelled by that board, so the tube can stand on
    it; its front face (and front-top edge) and underside are. Beyond ``avoid_range`` there
    is no avoidance, otherwise ``xdd = F p / |p|``, ``F = avoid_gain (avoid_range - |p|)``,
    with the z component scaled by ``avoid_z_scale``.

    Args:
        sil: [4] tube silhouette ``(y0, y1, z0, z1)`` (see :func:`tube_silhouette`).
        shelves: [NS, 4] shelf boards ``(y_front, y_back, z_bottom, z_top)``.
        cfg: task settings.

    Returns:
        (acc [3] in world x, y, z; distance [] to the closest shelf, inf if none counts).
    """

    def one(r):
        # parts of the tube that a board repels: in front of its front face, or below its top
        front = jnp.stack([sil[0], jnp.minimum(sil[1], r[0]), sil[2], sil[3]])
        top = r[3] - cfg.top_tolerance
        below = jnp.stack([sil[0], sil[1], sil[2], jnp.minimum(sil[3], top)])
        u1, d1 = _rect_vector(front, r)
        u2, d2 = _rect_vector(below, r)
        d1 = jnp.where(sil[0] <= r[0], d1, jnp.inf)
        d2 = jnp.where(sil[2] < top, d2, jnp.inf)
        take1 = d1 <= d2
        return jnp.where(take1, u1, u2), jnp.where(take1, d1, d2)

    units, dists = jax.vmap(one)(shelves)
    k = jnp.argmin(dists)
    unit, dist = units[k], dists[k]
    force = jnp.where(dist < cfg.avoid_range, cfg.avoid_gain * (cfg.avoid_range - dist), 0.0)
    acc = jnp.stack([0.0, force * unit[0], force * unit[1] * cfg.avoid_z_scale])
    return acc, dist


def soft_reach(z: jax.Array, lo: float, hi: float, width: float) -> jax.Array:
    """Smoothly saturate a commanded height to the arm's reach ``[lo, hi]``."""
    z = hi - width * jax.nn.softplus((hi - z) / width)
    return lo + width * jax.nn.softplus((z - lo) / width)


def _minjerk_segments(points: np.ndarray, times: np.ndarray, n: int) -> np.ndarray:
    """Piecewise minimum-jerk path through ``points`` [W, D] reached at sample ``times`` [W]
    (the first at 0), held after the last; [n, D]."""
    out = np.empty((n, points.shape[1]))
    out[:] = points[-1]
    for a, b, pa, pb in zip(times[:-1], times[1:], points[:-1], points[1:]):
        seg = np.asarray(dmp.minimum_jerk(pa, pb, int(b - a) + 1))
        out[int(a):int(b) + 1] = seg
    return out


# ----------------------------------------------------------------------------- task
class PickPlaceTask:
    """Pick-and-place with PI²SEQ: one trial per :meth:`rollout` call (see module doc).

    Attributes:
        name: "pickplace".
        config: the settings.
        dmp: DMP settings shared by both primitives (D = 7).
        n_primitives: P = 2.
        noise_groups: (3, 4): end-effector position, hand joints (not learned).
        contexts: [1, 1] a single context.
        x_rest: [7] start of DMP 1. shelves: [4, 4] boards (y_front, y_back, z_bot, z_top).
        target_top: [] top of the target shelf (m).
    """

    name = "pickplace"
    n_primitives = 2
    noise_groups = (3, 4)

    def __init__(self, config: PickPlaceConfig):
        self.config = c = config
        # No amplitude scaling (Eq. 2's (g - x0) factor): the transport starts and ends at
        # the same depth y and x, and a dimension with g = x0 could not be shaped at all.
        self.dmp = dmp.DmpConfig(n_dims=7, n_basis=c.n_basis, duration=c.duration, dt=c.dmp_dt,
                                 scale_by_amplitude=False)
        m = mujoco.MjModel.from_xml_path(XML_PATH)
        m.opt.timestep = c.timestep
        m.opt.iterations = c.solver_iterations
        m.opt.ls_iterations = c.ls_iterations
        self.mj_model = m
        self.mjx_model = mjx.put_model(m)
        self.contexts = jnp.zeros((1, 1))

        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        shelves = []
        for n in SHELVES:
            g = gid(n)
            p, s = m.geom_pos[g], m.geom_size[g]
            shelves.append([p[1] - s[1], p[1] + s[1], p[2] - s[2], p[2] + s[2]])
        self.shelves_np = np.asarray(shelves)
        self.shelves = jnp.asarray(self.shelves_np)
        self.hand_qadr = int(m.jnt_qposadr[jid("hand_free")])
        self.tube_qadr = int(m.jnt_qposadr[jid("tube_free")])
        self.tube_dadr = int(m.jnt_dofadr[jid("tube_free")])
        self.finger_qadr = np.array([m.jnt_qposadr[jid(n)] for n in
                                     ("spread1", "spread2", "f1_flex", "f2_flex", "th_flex")])
        self.tube_geom = gid("tube")
        finger_of_geom = common.finger_of_geom(m)
        self.finger_of_geom_np = finger_of_geom
        self._finger_of_geom = jnp.asarray(finger_of_geom)
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tube")
        self.tube_start = np.asarray(m.body_pos[body], float)
        src = self.shelves_np[2, 3]
        self.target_top = float(self.shelves_np[3 if c.direction == "up" else 1, 3])
        self.source_top = float(src)

        self.x_rest = np.r_[c.rest_pos, 0.0, 0.0, 0.0, 0.0]
        self._demo1, self._demo2 = self._demonstration()
        self.g_demo = np.stack([self._demo1[-1], self._demo2[-1]])
        self._data0 = mjx.make_data(self.mjx_model)
        self._init_policy = None

    # ------------------------------------------------------------------ policy
    def _demonstration(self) -> tuple[np.ndarray, np.ndarray]:
        c, n = self.config, self.dmp.n_steps
        ty, tz = self.tube_start[1], self.tube_start[2] - TUBE_HALF  # tube axis y, bottom z
        g1_pos = np.array([self.tube_start[0], ty - TUBE_RADIUS - c.palm_gap, tz + c.grasp_height])
        rise = self.target_top - self.source_top
        g2_pos = g1_pos + np.array([0.0, 0.0, rise])
        pre = np.array([0.0, c.preshape_flex, c.preshape_flex, c.preshape_flex])
        closed = np.array([0.0, c.closed_flex, c.closed_flex, c.closed_flex])
        opened = np.array([0.0, c.open_flex, c.open_flex, c.open_flex])
        last = n - 1
        # DMP 1: reach with preshaping, then close
        t = lambda f: int(round(f * last))
        pos1 = _minjerk_segments(np.stack([self.x_rest[POS], g1_pos]), np.array([0, t(c.reach_end)]), n)
        hand1 = _minjerk_segments(np.stack([self.x_rest[HAND], pre, closed]),
                                  np.array([0, t(c.reach_end), t(c.close_end)]), n)
        # DMP 2: out (lifting off), to the target height + clearance, in, place; then release
        v = c.via_times
        w = np.stack([
            g1_pos,
            g1_pos + [0.0, -c.pull_out, c.lift_off],
            g2_pos + [0.0, -c.pull_out, c.clearance],
            g2_pos + [0.0, 0.0, c.clearance],
            g2_pos,
        ])
        pos2 = _minjerk_segments(w, np.array([0] + [t(f) for f in v]), n)
        hand2 = _minjerk_segments(np.stack([closed, closed, opened]),
                                  np.array([0, t(c.release_start), t(c.release_end)]), n)
        return np.c_[pos1, hand1], np.c_[pos2, hand2]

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
            (state, x [D] commanded DMP position, mocap [3] commanded hand position,
            acc_norm [] |xdd| of the position dims, avoid [3] coupling acceleration,
            dist [] tube-shelf distance).
        """
        c = self.config
        x_rest = jnp.asarray(self.x_rest, policy.goal.dtype)
        x0 = jnp.where(p == 0, x_rest, policy.goal[0])
        goal = policy.goal[p]
        theta = policy.theta[p]
        fresh = dmp.init_state(self.dmp, x0, goal)
        state = jax.tree.map(lambda a, b: jnp.where(j == 0, a, b), fresh, state)
        avoid, dist = avoidance(tube_silhouette(tube_q), self.shelves, c)
        avoid = jnp.where(p == 1, avoid, 0.0)
        coupling = jnp.concatenate([avoid, jnp.zeros(4, avoid.dtype)])
        state, out = dmp.step(self.dmp, x0, goal, theta, state, coupling)
        x = state.x
        mocap = x[POS].at[2].set(soft_reach(x[2], c.reach_min_z, c.reach_max_z, c.reach_softness))
        acc = jnp.linalg.norm(out.a[POS])
        acc = jnp.minimum(jnp.nan_to_num(acc, nan=c.acc_cap, posinf=c.acc_cap), c.acc_cap)
        return state, x, mocap, acc, avoid, dist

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
        q = self._data0.qpos
        x0 = jnp.asarray(self.x_rest)
        quat = jnp.asarray(HAND_QUAT)
        q = q.at[self.hand_qadr:self.hand_qadr + 3].set(x0[POS])
        q = q.at[self.hand_qadr + 3:self.hand_qadr + 7].set(quat)
        q = q.at[self.finger_qadr].set(x0[jnp.array([3, 3, 4, 5, 6])])
        q = q.at[self.tube_qadr:self.tube_qadr + 3].set(jnp.asarray(self.tube_start))
        q = q.at[self.tube_qadr + 3:self.tube_qadr + 7].set(jnp.array([1.0, 0, 0, 0]))
        d = self._data0.replace(qpos=q, mocap_pos=x0[POS][None], mocap_quat=quat[None], ctrl=x0[HAND])
        return mjx.forward(self.mjx_model, d)

    def physics_step(self, d: mjx.Data, mocap: jax.Array, ctrl: jax.Array) -> mjx.Data:
        """Command the hand and run ``substeps`` MJX steps (one DMP step of time)."""
        d = d.replace(mocap_pos=mocap[None], ctrl=ctrl)
        return common.substeps(self.mjx_model, d, self.config.substeps)

    def finger_contacts(self, d: mjx.Data) -> jax.Array:
        """[3] 1.0 where finger 1, finger 2, the thumb touch the tube, else 0.0."""
        return common.finger_contacts(d, self.tube_geom, self._finger_of_geom, self.config.contact_dist)

    def simulate(self, policy: Policy, context: jax.Array | None = None) -> dict:
        """Run one trial in MJX and return per-step traces (every field [P*T, ...]):
        ``cost`` immediate cost, ``G``, ``x`` [D] DMP position, ``mocap`` [3], ``tube`` [7]
        tube pose, ``avoid`` [3], ``dist``, ``acc``; plus ``terminal`` [] and ``ok`` []."""
        n = self.dmp.n_steps
        d = self.reset(context)
        state = dmp.init_state(self.dmp, jnp.asarray(self.x_rest), policy.goal[0])
        q0 = d.qpos[self.tube_qadr:self.tube_qadr + 7]
        ir = self.release_index

        def body(carry, i):
            d, state, ok, term = carry
            p, j = i // n, i % n
            tube_q = d.qpos[self.tube_qadr:self.tube_qadr + 7]
            state, x, mocap, acc, avoid, dist = self.control(p, j, policy, state, tube_q)
            d = self.physics_step(d, mocap, x[HAND])
            f = self.finger_contacts(d)
            held = f[2] * jnp.maximum(f[0], f[1])
            tq = d.qpos[self.tube_qadr:self.tube_qadr + 7]
            ok = ok & jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
            h = jnp.abs(tube_silhouette(tq)[2] - self.target_top)
            term = jnp.where((p == 1) & (j == ir), h, term)
            cost, g = self.step_cost(p, j, held, acc, jnp.linalg.norm(avoid))
            out = dict(cost=cost, G=g, x=x, mocap=mocap, tube=tq, avoid=avoid, dist=dist, acc=acc,
                       held=held)
            return (d, state, ok, term), out

        carry0 = (d, state, jnp.bool_(True), jnp.zeros((), d.qpos.dtype))
        (d, _, ok, term), tr = jax.lax.scan(body, carry0, jnp.arange(2 * n))
        moved = jnp.linalg.norm(jnp.nan_to_num(tr["tube"][-1, :3] - q0[:3], nan=1e6))
        tr["ok"] = ok & (moved < self.config.blowup_dist)
        tr["terminal"] = term
        return tr

    def costs_from_trace(self, tr: dict, policy: Policy):
        """Rollout (immediate [2, T], terminal [2], metrics) from :meth:`simulate`'s traces."""
        c, n = self.config, self.dmp.n_steps
        ok = tr["ok"]
        imm = jnp.nan_to_num(tr["cost"].reshape(2, n), nan=self.worst_step_cost,
                             posinf=self.worst_step_cost)
        imm = jnp.where(ok, imm, self.worst_step_cost)
        term = jnp.minimum(jnp.nan_to_num(tr["terminal"], nan=c.terminal_cap), c.terminal_cap)
        term = jnp.where(ok, term, c.terminal_cap)
        terminal = jnp.stack([jnp.zeros_like(term), term])
        avoid_n = jnp.linalg.norm(tr["avoid"], axis=-1).reshape(2, n)
        g = tr["G"].reshape(2, n)
        acc = tr["acc"].reshape(2, n)
        y2 = tr["x"].reshape(2, n, -1)[1, :, 1]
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
            "blowup": 1.0 - ok.astype(imm.dtype),
        }
        return Rollout(immediate=imm, terminal=terminal, metrics=metrics)

    def rollout(self, policy: Policy, context: jax.Array | None = None) -> Rollout:
        """Simulate one trial (both primitives, closed loop) in MJX.

        Args:
            policy: theta [2, D, B], goal [2, D] (exploration already added).
            context: ignored (a single context).

        Returns:
            Rollout with immediate [2, T], terminal [2] (Eq. 26) and scalar metrics.
        """
        return self.costs_from_trace(self.simulate(policy, context), policy)


    def plot(self, run_dir: str, history: dict) -> list[str]:
        """Task plot hook: features F1-F3 over updates and paths before / after (Fig. 13-14)."""
        from envs.pickplace.plot import plot_run

        return plot_run(self, run_dir, history)


def make(overrides: Mapping[str, Any] | None = None) -> PickPlaceTask:
    """Build the task from config overrides (strict: an unknown key is an error)."""
    return PickPlaceTask(strict.from_dict(PickPlaceConfig, dict(overrides or {}), "env"))
