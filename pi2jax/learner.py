"""PI² / PI²SEQ learner: state pytree and pure ``init / ask / tell``.

One learning session optimises the shape ``theta`` and goal ``g`` of every primitive of a
sequence. ``ask`` draws K exploratory parameter sets, the caller simulates them (in C
contexts, averaged with :func:`expected_costs`), and ``tell`` applies the PI² shape update
(Eq. 7-11) and the goal / subgoal update (Eq. 14-16, 17-22) for the configured strategy.
All functions are jit-able and vmap-able over a leading session axis ``S``::

    state = jax.vmap(lambda k: init(k, policy, noise, cfg))(keys)        # [S, ...]
    samples, state = jax.vmap(lambda s: ask(s, cfg))(state)              # samples [S, K, ...]
    state = jax.vmap(lambda s, x, c: tell(s, x, c, cfg))(state, samples, costs)

Axis letters: ``S`` sessions, ``K`` trials, ``C`` contexts, ``P`` primitives, ``T`` time
steps, ``D`` DMP dimensions, ``B`` basis functions.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pi2jax import dmp, exploration, pi2
from pi2jax.exploration import Noise

__all__ = [
    "Policy",
    "Samples",
    "Costs",
    "Buffer",
    "LearnerState",
    "LearnerConfig",
    "REUSE_MODES",
    "expected_costs",
    "init",
    "ask",
    "tell",
    "evaluate_costs",
    "policy_control_cost",
]

REUSE_MODES = ("none", "best", "importance")


class Policy(NamedTuple):
    """Parameters of a sequence of P primitives (the start of primitive d+1 is the goal of d).

    Attributes:
        theta: [P, D, B] shape parameters.
        goal: [P, D] (sub)goals.
    """

    theta: jax.Array
    goal: jax.Array


class Samples(NamedTuple):
    """K exploratory parameter sets.

    Attributes:
        policy: Policy with a leading K axis, ``theta + eps`` and ``g + eps_g``: what to simulate.
        eps: Policy with a leading K axis, the exploration that was added.
    """

    policy: Policy
    eps: Policy


class Costs(NamedTuple):
    """Costs of K trials (contexts already averaged).

    Attributes:
        immediate: [K, P, T] immediate costs r_t (control cost excluded: ``tell`` adds it).
        terminal: [K, P] terminal costs phi_tN of each primitive.
    """

    immediate: jax.Array
    terminal: jax.Array


class Buffer(NamedTuple):
    """Trials kept from the previous update (reuse or importance mixing).

    Attributes:
        policy: Policy [M, ...], the simulated (absolute) parameters.
        costs: Costs [M, ...].
        valid: [M] bool; empty slots are False.
        mean: Policy, the mean they were drawn around (for importance mixing).
        noise: Noise, the magnitudes they were drawn with.
    """

    policy: Policy
    costs: Costs
    valid: jax.Array
    mean: Policy
    noise: Noise


class LearnerState(NamedTuple):
    """State of one learning session.

    Attributes:
        policy: current parameters (theta [P, D, B], goal [P, D]).
        noise: current exploration magnitudes (fields [P, D]).
        noise_init: initial magnitudes (decay is ``gamma^u`` times these).
        update: [] int32, number of updates so far (u).
        key: PRNG key.
        buffer: trials kept for the next update.
    """

    policy: Policy
    noise: Noise
    noise_init: Noise
    update: jax.Array
    key: jax.Array
    buffer: Buffer


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Static settings of the learner (hashable).

    Attributes:
        dmp: DMP settings shared by all primitives (gives T, B and the kernels).
        n_primitives: P.
        n_trials: K, new exploratory parameter sets per update.
        strategy: one of ``pi2.STRATEGIES``.
        reuse: ``none``, ``best`` (keep the ``n_reuse`` best trials of the previous
            update, Section IV-B1) or ``importance`` (importance mixing, Section IV-D).
        n_reuse: trials kept by ``best``.
        eliteness: h of the normalised exponent (Eq. 8), used when ``temperature`` is None.
        temperature: explicit lambda of Eq. 8, or None.
        decay: gamma, exploration decays as ``gamma^u``.
        control_cost: r with ``R = r I`` (Eq. 7).
        min_refresh: minimal refresh rate of importance mixing.
    """

    dmp: dmp.DmpConfig
    n_primitives: int = 1
    n_trials: int = 10
    strategy: str = "sequence"
    reuse: str = "none"
    n_reuse: int = 0
    eliteness: float = 10.0
    temperature: float | None = None
    decay: float = 0.9
    control_cost: float = 0.0
    min_refresh: float = 0.01

    def __post_init__(self):
        if self.strategy not in pi2.STRATEGIES:
            raise ValueError(f"strategy must be one of {pi2.STRATEGIES}, got {self.strategy!r}")
        if self.reuse not in REUSE_MODES:
            raise ValueError(f"reuse must be one of {REUSE_MODES}, got {self.reuse!r}")
        if not isinstance(self.n_trials, int) or self.n_trials < 2:
            raise ValueError(f"n_trials (K) must be an int >= 2, got {self.n_trials!r}")
        if not isinstance(self.n_primitives, int) or self.n_primitives < 1:
            raise ValueError(f"n_primitives must be an int >= 1, got {self.n_primitives!r}")
        if not isinstance(self.n_reuse, int) or self.n_reuse < 0:
            raise ValueError(f"n_reuse must be an int >= 0, got {self.n_reuse!r}")
        if self.reuse == "best" and self.n_reuse < 1:
            raise ValueError(f"reuse='best' needs n_reuse >= 1, got {self.n_reuse!r}")
        if not self.eliteness > 0:
            raise ValueError(f"eliteness (h) must be > 0, got {self.eliteness!r}")
        if self.temperature is not None and not self.temperature > 0:
            raise ValueError(f"temperature (lambda) must be > 0, got {self.temperature!r}")
        if not 0 < self.decay <= 1:
            raise ValueError(f"decay (gamma) must be in (0, 1], got {self.decay!r}")
        if not self.control_cost >= 0:
            raise ValueError(f"control_cost must be >= 0, got {self.control_cost!r}")
        if not 0 < self.min_refresh <= 1:
            raise ValueError(f"min_refresh must be in (0, 1], got {self.min_refresh!r}")

    @property
    def explores_shape(self) -> bool:
        return self.strategy in ("shape", "greedy", "sequence")

    @property
    def explores_goal(self) -> bool:
        return self.strategy in ("goal", "greedy", "sequence")

    @property
    def buffer_size(self) -> int:
        return {"none": 0, "best": self.n_reuse, "importance": self.n_trials}[self.reuse]


def expected_costs(costs: Costs, axis: int = 1) -> Costs:
    """Expected cost of each exploratory motion over contexts (Section IV-B1).

    Args:
        costs: Costs with a context axis, e.g. immediate [K, C, P, T], terminal [K, C, P].
        axis: the context axis.

    Returns:
        Costs without it (immediate [K, P, T], terminal [K, P]); a trial that is not finite
        in any context stays not finite, so it is invalid for the update.
    """
    return jax.tree.map(lambda x: jnp.mean(x, axis=axis), costs)


def _check_shapes(policy: Policy, noise: Noise, cfg: LearnerConfig) -> None:
    p, d, b = cfg.n_primitives, cfg.dmp.n_dims, cfg.dmp.n_basis
    checks = {
        "policy.theta": (policy.theta.shape, (p, d, b)),
        "policy.goal": (policy.goal.shape, (p, d)),
        "noise.shape": (noise.shape.shape, (p, d)),
        "noise.goal": (noise.goal.shape, (p, d)),
    }
    for name, (got, want) in checks.items():
        if tuple(got) != want:
            raise ValueError(f"{name} has shape {tuple(got)}, expected (P, D[, B]) = {want}")


def init(key: jax.Array, policy: Policy, noise: Noise, cfg: LearnerConfig) -> LearnerState:
    """Initial learner state.

    Args:
        key: PRNG key of this session.
        policy: initial parameters (e.g. from ``dmp.fit`` on a demonstration).
        noise: initial exploration magnitudes Sigma_init (fields [P, D]).
        cfg: learner settings.
    """
    policy = jax.tree.map(jnp.asarray, policy)
    noise = jax.tree.map(lambda x: jnp.asarray(x, policy.theta.dtype), noise)
    _check_shapes(policy, noise, cfg)
    m, t = cfg.buffer_size, cfg.dmp.n_steps
    dtype = policy.theta.dtype
    buffer = Buffer(
        policy=jax.tree.map(lambda x: jnp.broadcast_to(x, (m,) + x.shape), policy),
        costs=Costs(
            immediate=jnp.full((m, cfg.n_primitives, t), jnp.inf, dtype),
            terminal=jnp.full((m, cfg.n_primitives), jnp.inf, dtype),
        ),
        valid=jnp.zeros((m,), bool),
        mean=policy,
        noise=noise,
    )
    return LearnerState(
        policy=policy, noise=noise, noise_init=noise, update=jnp.zeros((), jnp.int32), key=key, buffer=buffer
    )


def ask(state: LearnerState, cfg: LearnerConfig) -> tuple[Samples, LearnerState]:
    """Draw K exploratory parameter sets (Eq. 6, 12-13).

    Returns:
        (samples with a leading K axis, state with its key advanced).
    """
    key, k_noise = jax.random.split(state.key)
    eps_theta, eps_goal = exploration.sample_noise(k_noise, state.noise, cfg.n_trials, cfg.dmp.n_basis)
    if not cfg.explores_shape:
        eps_theta = jnp.zeros_like(eps_theta)
    if not cfg.explores_goal:
        eps_goal = jnp.zeros_like(eps_goal)
    eps = Policy(theta=eps_theta, goal=eps_goal)
    explored = jax.tree.map(lambda m, e: m[None] + e, state.policy, eps)
    return Samples(policy=explored, eps=eps), state._replace(key=key)


def _flat(policy: Policy) -> jax.Array:
    k = policy.theta.shape[0]
    return jnp.concatenate([policy.theta.reshape(k, -1), policy.goal.reshape(k, -1)], axis=1)


def _flat_std(noise: Noise, n_basis: int) -> jax.Array:
    shape_std = jnp.broadcast_to(noise.shape[..., None], noise.shape.shape + (n_basis,))
    return jnp.concatenate([shape_std.reshape(-1), noise.goal.reshape(-1)])


def evaluate_costs(policy: Policy, trials: Policy, costs: Costs, cfg: LearnerConfig):
    """Costs-to-go of a set of trials around ``policy`` (Eq. 7, 17, 19).

    Args:
        policy: current mean (theta [P, D, B], goal [P, D]).
        trials: simulated parameters [K, ...].
        costs: their costs [K, ...].
        cfg: learner settings.

    Returns:
        dict with ``eps`` (Policy [K, ...], trials minus mean), ``coeff`` [P, K, T, D] and
        ``u`` [T, B] (the factored projected noise ``M_t eps = u_t coeff``),
        ``S`` [P, K, T] per-step cost-to-go of each primitive, ``S_seq`` [K, P] sequence
        cost-to-go, ``valid`` [K].
    """
    eps = jax.tree.map(lambda x, m: x - m[None], trials, policy)
    w = dmp.kernels(cfg.dmp, dmp.phase(cfg.dmp)).astype(policy.theta.dtype)  # [T, B]
    R = cfg.control_cost * jnp.eye(cfg.dmp.n_basis, dtype=policy.theta.dtype)
    R_proj = jnp.eye(cfg.dmp.n_basis, dtype=policy.theta.dtype) if cfg.control_cost == 0 else R
    valid = pi2.valid_trials(costs.immediate, costs.terminal)
    immediate = jnp.where(valid[:, None, None], costs.immediate, 0.0)
    terminal = jnp.where(valid[:, None], costs.terminal, 0.0)

    u = pi2.projection_vectors(w, R_proj)  # [T, B]

    def per_primitive(theta_p, eps_p, imm_p, term_p):
        coeff = pi2.noise_coefficients(w, eps_p)  # [K, T, D]
        ctrl = pi2.control_cost(theta_p, u, coeff, R) if cfg.control_cost > 0 else None
        return coeff, pi2.cost_to_go(imm_p, term_p, ctrl)

    coeff, S = jax.vmap(per_primitive, in_axes=(0, 1, 1, 1))(
        policy.theta, eps.theta, immediate, terminal
    )  # [P, K, T, D], [P, K, T]
    S = jnp.where(valid[None, :, None], S, jnp.inf)
    S_seq = pi2.sequence_cost_to_go(S[:, :, 0].T)  # [K, P]
    return dict(eps=eps, coeff=coeff, u=u, S=S, S_seq=S_seq, valid=valid, kernel_w=w)


def tell(state: LearnerState, samples: Samples, costs: Costs, cfg: LearnerConfig) -> LearnerState:
    """One PI² update from the costs of the samples given by :func:`ask`.

    Shapes are updated with Eq. 7-11 from each primitive's own per-step cost-to-go; goals
    with Eq. 14-16 (``greedy``: each primitive's own total cost) or Eq. 17-22 (``goal``,
    ``sequence``: cost of the rest of the sequence). Reused trials keep their costs and are
    re-expressed relative to the current parameters, ``eps' = theta_old + eps - theta``.

    Args:
        state: learner state (the one returned by ``ask``).
        samples: the K samples of this update.
        costs: their costs (immediate [K, P, T], terminal [K, P]), contexts averaged.
        cfg: learner settings.

    Returns:
        The next state (update count + 1, noise decayed, buffer refilled).
    """
    key, k_mix = jax.random.split(state.key)
    buf = state.buffer
    new_valid = pi2.valid_trials(costs.immediate, costs.terminal)
    if cfg.reuse == "best":
        trials = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), samples.policy, buf.policy)
        tcosts = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), costs, buf.costs)
        tvalid = jnp.concatenate([new_valid, buf.valid])
    elif cfg.reuse == "importance":
        keep_old, take_new = exploration.importance_mixing(
            k_mix,
            _flat(buf.policy),
            buf.valid,
            _flat(jax.tree.map(lambda x: x[None], buf.mean))[0],
            _flat_std(buf.noise, cfg.dmp.n_basis),
            _flat(samples.policy),
            _flat(jax.tree.map(lambda x: x[None], state.policy))[0],
            _flat_std(state.noise, cfg.dmp.n_basis),
            cfg.min_refresh,
        )
        chosen = jnp.concatenate([keep_old, take_new])
        idx = jnp.argsort(~chosen, stable=True)[: cfg.n_trials]
        trials = jax.tree.map(lambda a, b: jnp.concatenate([a, b])[idx], buf.policy, samples.policy)
        tcosts = jax.tree.map(lambda a, b: jnp.concatenate([a, b])[idx], buf.costs, costs)
        tvalid = jnp.concatenate([buf.valid, new_valid])[idx]
    else:
        trials, tcosts, tvalid = samples.policy, costs, new_valid

    ev = evaluate_costs(state.policy, trials, tcosts, cfg)
    valid = ev["valid"] & tvalid
    policy = state.policy

    if cfg.explores_shape:
        P_t = jax.vmap(lambda S: pi2.probabilities(S, valid, cfg.eliteness, cfg.temperature))(ev["S"])
        d_theta = jax.vmap(pi2.shape_update, in_axes=(0, None, 0, None))(P_t, ev["u"], ev["coeff"], ev["kernel_w"])
        policy = policy._replace(theta=policy.theta + d_theta)  # Eq. 11
    if cfg.explores_goal:
        S_goal = ev["S"][:, :, 0].T if cfg.strategy == "greedy" else ev["S_seq"]  # [K, P]
        P_g = pi2.probabilities(S_goal, valid, cfg.eliteness, cfg.temperature)  # Eq. 14 / 20
        d_goal = jnp.einsum("kp,kpd->pd", P_g, ev["eps"].goal)  # Eq. 15 / 21
        policy = policy._replace(goal=policy.goal + d_goal)  # Eq. 16 / 22

    if cfg.reuse == "best":
        idx = exploration.best_indices(ev["S_seq"][:, 0], valid, cfg.n_reuse)
        buf = Buffer(
            policy=jax.tree.map(lambda x: x[idx], trials),
            costs=jax.tree.map(lambda x: x[idx], tcosts),
            valid=valid[idx],
            mean=state.policy,
            noise=state.noise,
        )
    elif cfg.reuse == "importance":
        buf = Buffer(policy=trials, costs=tcosts, valid=valid, mean=state.policy, noise=state.noise)

    update = state.update + 1
    noise = exploration.decayed(state.noise_init, cfg.decay, update)
    return LearnerState(
        policy=policy, noise=noise, noise_init=state.noise_init, update=update, key=key, buffer=buf
    )


def policy_control_cost(policy: Policy, cfg: LearnerConfig) -> jax.Array:
    """Control cost of a noise-free trial, ``sum_t 1/2 theta^T R theta`` (Eq. 7 with eps = 0).

    Args:
        policy: theta [P, D, B], goal [P, D].
        cfg: learner settings (``control_cost`` r, ``R = r I``; T steps).

    Returns:
        [P] control cost of each primitive over its T steps.
    """
    per_step = 0.5 * cfg.control_cost * jnp.sum(policy.theta**2, axis=(-1, -2))
    return per_step * cfg.dmp.n_steps
