"""Why shape-only PI² drifts back up on the physics-free toys (docs/formulation.md).

    python scripts/drift_study.py                         # all variants, both toys
    python scripts/drift_study.py --updates 60 --sessions 8

For every variant (eliteness h, fixed temperature lambda, number of trials K) it runs S
sessions of N updates as one ``lax.scan`` and prints the noise-free cost (mean over
sessions) at the start, at its minimum and at the end, and two diagnostics of the weights
of Eq. 8, averaged over the updates after the minimum:

* ``K_eff``: the effective number of trials ``1 / sum_k P_k^2`` at the early and the late
  time steps (first / last 30 % of the primitive), K for uniform weights and 1 for one-hot;
* ``late span``: the min-max span of the cost-to-go over trials there, relative to the
  span at t = 0.

Axis letters: ``S`` sessions, ``K`` trials, ``P`` primitives, ``T`` time steps.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import xla_flags  # noqa: E402  (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from pi2jax import config as config_lib  # noqa: E402
from pi2jax import exploration, learner, pi2, trainer  # noqa: E402
from pi2jax.learner import Costs  # noqa: E402

TOYS = {
    "two_primitives_shape": ("configs/two_primitives_shape.yaml", []),
    "viapoint_acc_only": ("configs/viapoint.yaml", ["env.via_weight=0.0"]),
    "viapoint": ("configs/viapoint.yaml", []),
}


def curves(config: str, overrides, n_sessions: int, n_updates: int, seed: int = 0, late: float = 0.3,
           weighting: str = "per_step"):
    """Learning curves and weight diagnostics of S sessions of a physics-free config.

    Args:
        weighting: ``per_step`` (the learner's Eq. 8 at every time step) or ``total``
            (shape strategy only: the probabilities of the total cost ``S[:, 0]`` at every
            time step, i.e. no per-time-step credit assignment) or ``span0`` (shape strategy
            only: every time step's exponent normalised by the span of the total cost,
            ``exp(-h (S_t - min S_t) / (max S_0 - min S_0))``, instead of its own span).

    Returns:
        dict with ``cost`` [N+1, S] (noise-free cost before and after every update),
        ``late_max_p`` [N, S], ``late_span`` [N, S] (see the module doc; primitive 0),
        ``early_k_eff`` / ``late_k_eff`` [N, S] (``1 / sum_k P_k^2`` at the first / last
        30 % of the steps), ``theta`` [N+1, S, P, D, B].
    """
    if weighting not in ("per_step", "total", "span0"):
        raise ValueError(f"weighting must be 'per_step', 'total' or 'span0', got {weighting!r}")
    # the std decay by gamma^u, as the study was measured (docs/formulation.md); an override wins
    exp = config_lib.build(config_lib.load(config, ["learner.decay_of=std", *overrides]))
    task, cfg = exp.task, exp.learner
    t = cfg.dmp.n_steps
    t_late = int(round((1.0 - late) * t))
    t_early = t - t_late
    if weighting != "per_step" and (cfg.strategy != "shape" or cfg.reuse != "none" or cfg.temperature):
        raise ValueError(f"weighting={weighting!r} is written for strategy 'shape', no reuse, no temperature")

    def weights(S, valid):
        """[K, T] probabilities of one primitive's cost-to-go S [K, T] for ``weighting``."""
        if weighting == "per_step":
            return pi2.probabilities(S, valid, cfg.eliteness, cfg.temperature)
        if weighting == "total":
            return jnp.broadcast_to(pi2.probabilities(S[:, :1], valid, cfg.eliteness), S.shape)
        span0 = jnp.max(S[:, 0]) - jnp.min(S[:, 0])  # all trials are finite on the toys
        return pi2.probabilities(S, valid, temperature=jnp.maximum(span0, 1e-300) / cfg.eliteness)

    def tell_variant(state, samples, costs):
        ev = learner.evaluate_costs(state.policy, samples.policy, costs, cfg)
        P_t = jax.vmap(lambda S: weights(S, ev.valid))(ev.per_step)  # [P, K, T]
        d_theta = jax.vmap(pi2.shape_update, in_axes=(0, None, 0, None))(P_t, ev.u, ev.coeff, ev.kernel_w)
        noise = exploration.decayed(state.noise_init, cfg.decay, state.update + 1)
        return state._replace(policy=state.policy._replace(theta=state.policy.theta + d_theta),
                              update=state.update + 1, noise=noise)

    def one(state):
        samples, state_after_ask = learner.ask(state, cfg)
        r = jax.vmap(jax.vmap(task.rollout, (None, 0)), (0, None))(samples.policy, task.contexts)
        costs = learner.expected_costs(Costs(r.immediate, r.terminal), axis=1)
        ev = learner.evaluate_costs(state.policy, samples.policy, costs, cfg)
        S = ev.per_step[0]  # [K, T], primitive 0
        P = weights(S, ev.valid)
        span = jnp.max(S, 0) - jnp.min(S, 0)  # [T]
        k_eff = 1.0 / jnp.sum(P**2, 0)  # [T]
        diag = (jnp.mean(jnp.max(P[:, t_late:], 0)), jnp.mean(span[t_late:]) / span[0],
                jnp.mean(k_eff[:t_early]), jnp.mean(k_eff[t_late:]))
        if weighting != "per_step":
            state = tell_variant(state_after_ask, samples, costs)
        else:
            state = learner.tell(state_after_ask, samples, costs, cfg)
        return state, (trainer.evaluate_policy(task, cfg, state.policy).cost, state.policy.theta), diag

    @jax.jit
    def run(states):
        c0 = jax.vmap(lambda s: trainer.evaluate_policy(task, cfg, s.policy).cost)(states)

        def body(states, _):
            states, c, d = jax.vmap(one)(states)
            return states, (c, d)

        _, ((c, th), diag) = jax.lax.scan(body, states, None, length=n_updates)
        return jnp.concatenate([c0[None], c]), jnp.concatenate([states.policy.theta[None], th]), diag

    states = trainer.init_sessions(jax.random.key(seed), exp.policy, exp.noise, cfg, n_sessions)
    cost, theta, diag = jax.tree.map(np.asarray, run(states))
    max_p, span, early_k, late_k = diag
    return dict(cost=cost, theta=theta, late_max_p=max_p, late_span=span, early_k_eff=early_k,
                late_k_eff=late_k, k=cfg.n_trials)


def summary(res: dict) -> dict:
    """Start / minimum / end of the mean learning curve and the diagnostics after the minimum."""
    c = res["cost"].mean(1)
    u_min = int(np.argmin(c))
    after = slice(max(u_min, 1) - 1, None)  # the updates that lead away from the minimum
    d_theta = np.abs(res["theta"][-1] - res["theta"][u_min]).mean(axis=(0, 1, 2))  # [B], over S, P, D
    return dict(
        start=float(c[0]), min=float(c[u_min]), u_min=u_min, end=float(c[-1]),
        rise=float((c[-1] - c[u_min]) / c[0]),
        late_max_p=float(res["late_max_p"][after].mean()), late_span=float(res["late_span"][after].mean()),
        early_k_eff=float(res["early_k_eff"][after].mean()), late_k_eff=float(res["late_k_eff"][after].mean()),
        d_theta=d_theta, k=res["k"],
    )


VARIANTS = {
    "h=10 (default)": ([], "per_step"),
    "h=2": (["learner.eliteness=2.0"], "per_step"),
    "h=10, K=40": (["learner.n_trials=40"], "per_step"),
    "h=2, K=40": (["learner.eliteness=2.0", "learner.n_trials=40"], "per_step"),
    "h=10, total-cost weights": ([], "total"),
    "h=10, span0 normalised": ([], "span0"),
    "h=10, K=40, span0": (["learner.n_trials=40"], "span0"),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--sessions", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--toys", nargs="*", default=["two_primitives_shape", "viapoint_acc_only"], choices=list(TOYS))
    ap.add_argument("--variants", nargs="*", default=None, help="names of VARIANTS to run (default: all)")
    ap.add_argument("--lambdas", type=float, nargs="*", default=None,
                    help="fixed temperatures to try (default: span0 / h and span0 / (10 h), span0 the "
                         "initial min-max span of the total cost)")
    args = ap.parse_args(argv)
    print("cost: mean over sessions, relative to the start; rise = (end - min) / start; "
          "K_eff = 1 / sum_k P_k^2 after the minimum (early / late 30 % of the steps)")
    print(f"{'toy':21s} {'variant':25s} {'start':>9s} {'min':>6s} {'u_min':>5s} {'end':>6s} {'rise':>6s} "
          f"{'K':>3s} {'K_eff early':>11s} {'K_eff late':>10s} {'late span':>9s}  |d theta_j| (min -> end), kernels 1..B")
    for toy in args.toys:
        config, base = TOYS[toy]
        variants = {k: v for k, v in VARIANTS.items() if args.variants is None or k in args.variants}
        exp = config_lib.build(config_lib.load(config, base))
        span0 = _initial_span(exp, args.sessions, args.seed)
        lams = args.lambdas if args.lambdas is not None else [span0 / exp.learner.eliteness, span0 / (10 * exp.learner.eliteness)]
        for lam in lams:
            variants[f"lambda={lam:.3g}"] = ([f"learner.temperature={lam}"], "per_step")
        for name, (ov, weighting) in variants.items():
            s = summary(curves(config, base + ov, args.sessions, args.updates, args.seed, weighting=weighting))
            print(f"{toy:21s} {name:25s} {s['start']:9.3g} {s['min'] / s['start']:6.3f} {s['u_min']:5d} "
                  f"{s['end'] / s['start']:6.3f} {s['rise']:6.3f} {s['k']:3d} {s['early_k_eff']:11.2f} "
                  f"{s['late_k_eff']:10.2f} {s['late_span']:9.2e}  " + " ".join(f"{v:.1f}" for v in s["d_theta"]),
                  flush=True)
    return 0


def _initial_span(exp, n_sessions: int, seed: int) -> float:
    """Mean over sessions of the min-max span of the total cost S[:, 0] of the first update's trials."""
    task, cfg = exp.task, exp.learner

    def span(state):
        samples, _ = learner.ask(state, cfg)
        r = jax.vmap(jax.vmap(task.rollout, (None, 0)), (0, None))(samples.policy, task.contexts)
        costs = learner.expected_costs(Costs(r.immediate, r.terminal), axis=1)
        S0 = learner.evaluate_costs(state.policy, samples.policy, costs, cfg).per_step[0, :, 0]
        return jnp.max(S0) - jnp.min(S0)

    states = trainer.init_sessions(jax.random.key(seed), exp.policy, exp.noise, cfg, n_sessions)
    return float(jnp.mean(jax.jit(jax.vmap(span))(states)))


if __name__ == "__main__":
    sys.exit(main())
