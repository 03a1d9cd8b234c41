"""pi2jax's learners against black-box optimisers on one task, at the same rollouts.

Every method gets the same K trials per update and the same number of updates; its initial
exploration sigma_0 is chosen from a grid on separate tuning seeds (by the mean noise-free
cost of the policy after the last update), then it runs on N evaluation seeds. The table
gives the noise-free cost of the mean policy after some updates (mean +- sd over the seeds
and a 95% bootstrap interval of the mean) and the wall time per update (the N sessions
batched with vmap for the JAX methods; one after the other for pycma)::

    python bench/peers.py                       # via-point task of configs/viapoint.yaml
    python bench/peers.py --seeds 5 --tune-seeds 3 --updates 30 --at 10,30   # quick look
    python bench/peers.py --config configs/grasp_y.yaml --methods pi2,pibb-cma

    python bench/peers.py --suite all --out bench/results/peers_suite.json   # the task suite

``--suite`` runs the tasks of :data:`SUITE` (the learner settings of configs/viapoint.yaml on
each) and reports, per task and budget, every method's untuned result (sigma_0 = 20, the
config's; the self-setting methods: the DMP's own scale) and tuned result (sigma_0 chosen
per budget on the tuning seeds), with the ratio to the best tuned peer (pycma, evosax
CMA_ES and Sep_CMA_ES), at K rollouts per update for every method. All sigmas of the grid,
tuning and evaluation seeds and the untuned run of a method are one vmapped program.

The task, its DMP, the initial policy and the learner settings come from ``--config``
(any task: the costs are the expected costs over the task's contexts); ``--task`` replaces
its ``env.name``. Methods: the pi2jax learners of :data:`METHODS`, ``evosax:<Class>`` for
any evosax strategy (when evosax is installed) and ``pycma`` (when ``cma`` is installed).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from typing import Any, Callable

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import xla_flags  # noqa: E402  (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from pi2jax import batch, config as config_lib, learner  # noqa: E402
from pi2jax.learner import Costs, LearnerConfig  # noqa: E402

# name -> (label, LearnerConfig fields); None: the config's own learner and sigma (not tuned)
METHODS: dict[str, tuple[str, dict[str, Any] | None]] = {
    "pi2-config": ("PI² (config settings)", None),
    "pi2": ("PI²", {}),
    "pibb": ("PI^BB", dict(weighting="pibb")),
    "pi2-cma": ("PI²-CMA (diagonal)", dict(covariance="diagonal", covariance_rate=0.3)),
    "pibb-cma": ("PI^BB-CMA (diagonal)", dict(weighting="pibb", covariance="diagonal", covariance_rate=0.3)),
    "pibb-cma-full": ("PI^BB-CMA (full)", dict(weighting="pibb", covariance="full", covariance_rate=0.3)),
    "pibb-cma-reuse": ("PI^BB-CMA (diagonal) + reuse 3 best",
                       dict(weighting="pibb", covariance="diagonal", covariance_rate=0.3, reuse="best", n_reuse=3)),
    "cma_es": ("pi2jax optimizer=cma_es (evosax CMA_ES)", dict(optimizer="cma_es")),
}
DEFAULT_METHODS = ",".join(list(METHODS) + ["evosax:CMA_ES", "evosax:Sep_CMA_ES", "evosax:SimpleES", "pycma"])


@dataclasses.dataclass
class Result:
    label: str
    sigma: float
    costs: np.ndarray  # [N, U] noise-free cost after each update
    seconds_per_update: float
    tuning: dict[float, float]  # sigma -> mean final cost on the tuning seeds


# ----------------------------------------------------------------------------- runners


def _scaled_noise(exp, sigma: float | None):
    """The experiment's noise with the shape magnitudes set to ``sigma`` (relative layout of
    the noise groups kept: scaled so that the largest group is ``sigma``), or as configured."""
    if sigma is None:
        return exp.noise
    shape = np.asarray(exp.noise.shape, float)
    top = shape.max()
    return exp.noise._replace(shape=jnp.asarray(shape * (sigma / top if top > 0 else 1.0)))


def run_pi2jax(exp, cfg: LearnerConfig, noise, seeds: np.ndarray, n_updates: int) -> tuple[np.ndarray, float]:
    """Noise-free cost [N, U] of the mean after each update, and seconds per update (N batched)."""
    run = _pi2jax_program(exp.task, exp.policy, cfg, n_updates)
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds))
    jax.block_until_ready(run(keys, noise))  # compile (once per program and seed count)
    t = time.perf_counter()
    costs = jax.block_until_ready(run(keys, noise))
    return np.asarray(costs, float), (time.perf_counter() - t) / n_updates


_PROGRAMS: dict = {}


def _pi2jax_program(task, policy0, cfg: LearnerConfig, n_updates: int):
    """jit(vmap(session)) over keys [N], the noise an argument (one compilation per sigma grid)."""
    key = (id(task), cfg, n_updates)
    if key not in _PROGRAMS:

        def session(key, noise):
            state = learner.init(key, policy0, noise, cfg)

            def body(state, _):
                state, _ = batch.session_update(task, cfg, state)
                return state, batch.evaluate_policy(task, cfg, state.policy).cost

            return jax.lax.scan(body, state, None, n_updates)[1]

        _PROGRAMS[key] = jax.jit(jax.vmap(session, in_axes=(0, None)))
    return _PROGRAMS[key]


def _total_cost_fn(exp, cfg: LearnerConfig) -> Callable:
    """x [K, N] flat searched parameters -> [K] total costs (contexts averaged, control cost
    included), and the flat initial parameters [N], for optimisers outside the learner."""
    from pi2jax import baselines

    task, policy0 = exp.task, exp.policy
    scfg = dataclasses.replace(cfg, optimizer="pi2")

    @jax.jit
    def costs(x):
        pol = baselines.unflatten(x, policy0, scfg)
        per_trial = jax.vmap(task.rollout, in_axes=(None, 0))
        r = jax.vmap(per_trial, in_axes=(0, None))(pol, task.contexts)
        c = learner.expected_costs(Costs(immediate=r.immediate, terminal=r.terminal), axis=1)
        samples = learner.Samples(policy=pol, eps=pol)
        return baselines.total_costs(samples, c, scfg)

    @jax.jit
    def mean_cost(x):
        return batch.evaluate_policy(task, cfg, baselines.unflatten(x, policy0, scfg)).cost

    return costs, mean_cost, np.asarray(baselines.flatten(policy0, scfg), float)


def _evosax_session(es, x0, costs_fn, mean_cost, n_updates: int):
    """``session(key, std_init)``: one evosax run of ``n_updates`` from ``x0``, the noise-free
    cost of its mean after each update."""

    def session(key, s):
        params = es.default_params.replace(std_init=jnp.asarray(s, x0.dtype))
        k0, key = jax.random.split(key)
        state = es.init(k0, x0, params)

        def body(carry, _):
            state, key = carry
            key, ka, kt = jax.random.split(key, 3)
            x, state = es.ask(ka, state, params)
            state, _ = es.tell(kt, x, costs_fn(x), state, params)
            return (state, key), mean_cost(state.mean)

        return jax.lax.scan(body, (state, key), None, n_updates)[1]

    return session


def run_evosax(exp, cfg: LearnerConfig, name: str, sigma: float, seeds: np.ndarray, n_updates: int):
    """evosax strategy ``name`` straight on the raw flat parameters, std_init = sigma."""
    import evosax.algorithms as algorithms

    costs_fn, mean_cost, x0 = _total_cost_fn(exp, cfg)
    x0 = jnp.asarray(x0)
    es = getattr(algorithms, name)(population_size=cfg.n_trials, solution=x0)
    session = _evosax_session(es, x0, costs_fn, mean_cost, n_updates)
    run = jax.jit(jax.vmap(lambda key: session(key, jnp.asarray(sigma))))
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds))
    jax.block_until_ready(run(keys))
    t = time.perf_counter()
    costs = jax.block_until_ready(run(keys))
    return np.asarray(costs, float), (time.perf_counter() - t) / n_updates


def run_pycma(exp, cfg: LearnerConfig, sigma: float, seeds: np.ndarray, n_updates: int):
    """pycma's CMAEvolutionStrategy (default settings, popsize K), one session at a time."""
    import cma

    costs_fn, mean_cost, x0 = _total_cost_fn(exp, cfg)
    dtype = exp.policy.theta.dtype
    out = np.zeros((len(seeds), n_updates))
    t = time.perf_counter()
    for i, seed in enumerate(seeds):
        es = cma.CMAEvolutionStrategy(x0, sigma, {"popsize": cfg.n_trials, "seed": int(seed) + 1, "verbose": -9,
                                                  "tolfun": 0, "tolx": 0, "tolfunhist": 0, "tolstagnation": 10**9})
        for u in range(n_updates):
            x = np.asarray(es.ask())
            es.tell(list(x), np.asarray(costs_fn(jnp.asarray(x, dtype)), float).tolist())
            out[i, u] = float(mean_cost(jnp.asarray(es.mean, dtype)))
    return out, (time.perf_counter() - t) / n_updates


# ----------------------------------------------------------------------------- protocol


def run_method(method: str, exp, sigmas, tune_seeds, seeds, n_updates) -> Result:
    """Tune sigma_0 on ``tune_seeds`` (final mean cost), then run on ``seeds``."""
    if method == "pycma":
        label, fn = "pycma CMA-ES", lambda s, seeds: run_pycma(exp, exp.learner, s, seeds, n_updates)
    elif method.startswith("evosax:"):
        name = method.split(":", 1)[1]
        label, fn = f"evosax {name}", lambda s, seeds: run_evosax(exp, exp.learner, name, s, seeds, n_updates)
    else:
        label, fields = METHODS[method]
        if fields is None:
            costs, spu = run_pi2jax(exp, exp.learner, exp.noise, seeds, n_updates)
            return Result(label, float(np.max(exp.noise.shape)), costs, spu, {})
        cfg = dataclasses.replace(exp.learner, **fields)
        label = f"{label}"
        fn = lambda s, seeds: run_pi2jax(exp, cfg, _scaled_noise(exp, s), seeds, n_updates)  # noqa: E731
    tuning = {}
    for s in sigmas:
        c, _ = fn(s, tune_seeds)
        final = c[:, -1]
        tuning[s] = float(np.mean(np.where(np.isfinite(final), final, np.inf)))
    best = min(tuning, key=tuning.get)
    costs, spu = fn(best, seeds)
    return Result(label, best, costs, spu, tuning)


def bootstrap_interval(x: np.ndarray, level: float = 0.95, n: int = 10000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``x``."""
    rng = np.random.default_rng(seed)
    means = rng.choice(x, size=(n, len(x)), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def table(results: list[Result], at: list[int]) -> str:
    head = ["method", "sigma_0"] + [f"u={u}: mean ± sd [95% CI]" for u in at] + ["ms/update"]
    rows = []
    for r in results:
        cells = [r.label, f"{r.sigma:g}"]
        for u in at:
            x = r.costs[:, u - 1]
            lo, hi = bootstrap_interval(x)
            cells.append(f"{np.mean(x):.4f} ± {np.std(x, ddof=1):.4f} [{lo:.4f}, {hi:.4f}]")
        cells.append(f"{1e3 * r.seconds_per_update:.2f}")
        rows.append(cells)
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(c) + " |" for c in rows]
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/viapoint.yaml", help="experiment config (task, learner, noise)")
    ap.add_argument("--task", default=None, help="task name replacing env.name of the config")
    ap.add_argument("--methods", default=DEFAULT_METHODS, help="comma-separated; see METHODS, evosax:<Class>, pycma")
    ap.add_argument("--seeds", type=int, default=20, help="N evaluation seeds")
    ap.add_argument("--tune-seeds", type=int, default=10, help="separate seeds for choosing sigma_0")
    ap.add_argument("--sigmas", default="5,20,80,320", help="grid of sigma_0 (largest shape noise group)")
    ap.add_argument("--updates", type=int, default=100)
    ap.add_argument("--trials", type=int, default=None, help="K per update (default: the config's)")
    ap.add_argument("--at", default="10,30,100", help="updates at which costs are reported")
    ap.add_argument("--x64", action="store_true", help="float64")
    ap.add_argument("--suite", default=None,
                    help="run the task suite (comma-separated names of SUITE, or 'all') instead of one task")
    ap.add_argument("--out", default=None, help="with --suite: write the summary as JSON here")
    ap.add_argument("--tables", default=None, metavar="RECORD",
                    help="print the verdict and single-sigma tables of a suite record (JSON) and exit")
    ap.add_argument("overrides", nargs="*", help="dotted config overrides, e.g. env.n_basis=5")
    a = ap.parse_args(argv)
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    if a.tables:
        import json

        with open(a.tables) as f:
            record = json.load(f)
        for label in pi2jax_labels(record):
            if label.endswith(SELF_SETTING_SUFFIX):
                print(verdict_table(record, label) + "\n")
        print(single_sigma_table(record))
        return None
    if a.suite:
        return suite_main(a)
    overrides = list(a.overrides) + ([f"env.name={a.task}"] if a.task else [])
    overrides += [f"learner.n_trials={a.trials}"] if a.trials else []
    exp = config_lib.build(config_lib.load(a.config, overrides))
    at = [int(u) for u in a.at.split(",")]
    if max(at) > a.updates:
        raise SystemExit(f"--at {a.at} goes past --updates {a.updates}")
    sigmas = [float(s) for s in a.sigmas.split(",")]
    seeds = np.arange(a.seeds)
    tune_seeds = 10_000 + np.arange(a.tune_seeds)
    results = []
    for m in a.methods.split(","):
        if m == "pycma" or m.startswith("evosax:"):
            try:
                __import__("cma" if m == "pycma" else "evosax")
            except ImportError:
                print(f"skipping {m}: not installed (pip install -e '.[baselines]')", file=sys.stderr)
                continue
        t = time.perf_counter()
        r = run_method(m, exp, sigmas, tune_seeds, seeds, a.updates)
        tuned = ", ".join(f"{s:g}: {v:.4g}" for s, v in r.tuning.items())
        print(f"{m}: sigma_0 = {r.sigma:g} (tuning final costs {tuned or 'not tuned'}) in {time.perf_counter() - t:.0f} s",
              file=sys.stderr, flush=True)
        results.append(r)
    K = exp.learner.n_trials
    print(f"task {exp.config.env['name']} ({a.config}), K = {K} rollouts per update x {a.updates} updates = "
          f"{K * a.updates} rollouts, {a.seeds} seeds, sigma_0 from {{{a.sigmas}}} on {a.tune_seeds} other seeds; "
          f"noise-free cost of the mean; {jax.devices()[0].platform}, float{'64' if a.x64 else '32'}")
    print(table(results, at))


# ----------------------------------------------------------------------------- task suite

SUITE: dict[str, tuple[str, list[str]]] = {
    # name -> (description, overrides of configs/viapoint.yaml)
    "viapoint": ("via-point (0.5, 0.9) at 0.5 s, 2-D", ["env.name=viapoint"]),
    "viapoint_moved": ("via-point moved to (0.3, 0.2) at 0.7 s, 2-D", ["env.name=viapoint_moved"]),
    "via3d": ("3-D DMP through two via-points", ["env.name=via3d"]),
    "reach_disc": ("2-D reach around a disc, hinge penalty", ["env.name=reach_disc"]),
    "reach_obstacle": ("toy reach_obstacle (disc on the line), dmp_scaling none",
                       ["env.name=reach_obstacle", "env.dmp_scaling=none"]),
}
"""The suite's tasks: the learner settings of ``configs/viapoint.yaml`` (K = 10, shape
learning) on each task."""

SUITE_PI2JAX: dict[str, tuple[str, dict[str, Any]]] = {
    "pi2": ("PI²", {}),
    "pibb": ("PI^BB", dict(weighting="pibb")),
    "pibb-cma": ("PI^BB-CMA (diagonal)", dict(weighting="pibb", covariance="diagonal", covariance_rate=0.3)),
    "pibb-levels": ("PI^BB-levels", dict(weighting="pibb", covariance="levels", covariance_rate=0.3)),
    "pibb-csa": ("PI^BB-CSA", dict(weighting="pibb", covariance="csa", covariance_rate=0.3)),
    "pi2-csa": ("PI²-CSA", dict(covariance="csa", covariance_rate=0.3)),
}
SUITE_PEERS = ("pycma", "evosax:CMA_ES", "evosax:Sep_CMA_ES")
SELF_SETTING = ("pibb-levels", "pibb-csa", "pi2-csa")
"""The methods whose untuned run starts from the DMP's own scale (``exploration.dmp_noise``)."""
SELF_SETTING_SUFFIX = " (untuned: DMP scale)"
"""What the labels of :data:`SELF_SETTING` carry in a suite record."""
RECOMMENDED = "pibb-csa"
"""The self-setting default: PI^BB weighting, diagonal covariance with CSA, sigma_0 from the DMP."""
UNTUNED_SIGMA = 20.0
"""sigma_0 of every other method's untuned run: the one of configs/viapoint.yaml."""


def _grid_noise(exp, sigmas: np.ndarray, counts: list[int]):
    """Noise pytree [N, P, D]: each sigma of ``sigmas`` repeated ``counts`` times."""
    per = [np.broadcast_to(np.asarray(_scaled_noise(exp, float(s)).shape, float), np.shape(exp.noise.shape))
           for s in sigmas]
    shape = np.concatenate([np.repeat(p[None], c, axis=0) for p, c in zip(per, counts)])
    goal = np.broadcast_to(np.asarray(exp.noise.goal, float), (shape.shape[0],) + np.shape(exp.noise.goal))
    dtype = exp.policy.theta.dtype
    return exp.noise._replace(shape=jnp.asarray(shape, dtype), goal=jnp.asarray(goal, dtype))


def _batched_pi2jax(exp, cfg: LearnerConfig, keys, noise, n_updates: int) -> np.ndarray:
    """Noise-free cost [N, U] of N sessions (key and noise each [N, ...]) in one program."""
    key = ("suite", id(exp.task), cfg, n_updates)
    if key not in _PROGRAMS:

        def session(key, noise):
            state = learner.init(key, exp.policy, noise, cfg)

            def body(state, _):
                state, _ = batch.session_update(exp.task, cfg, state)
                return state, batch.evaluate_policy(exp.task, cfg, state.policy).cost

            return jax.lax.scan(body, state, None, n_updates)[1]

        _PROGRAMS[key] = jax.jit(jax.vmap(session))
    return np.asarray(jax.block_until_ready(_PROGRAMS[key](keys, noise)), float)


def _batched_evosax(exp, name: str, keys, sigma, n_updates: int) -> np.ndarray:
    import evosax.algorithms as algorithms

    cfg = exp.learner
    costs_fn, mean_cost, x0 = _total_cost_fn(exp, cfg)
    x0 = jnp.asarray(x0)
    es = getattr(algorithms, name)(population_size=cfg.n_trials, solution=x0)

    session = _evosax_session(es, x0, costs_fn, mean_cost, n_updates)
    return np.asarray(jax.block_until_ready(jax.jit(jax.vmap(session))(keys, jnp.asarray(sigma))), float)


def suite_sessions(method: str, exp, sigmas, tune_seeds, seeds, n_updates) -> dict[str, Any]:
    """Every sigma of the grid on the tuning and the evaluation seeds, and the untuned run on
    the evaluation seeds, as few programs as possible (sessions batched with vmap).

    Returns: {"grid_tune": [S, Nt, U], "grid_eval": [S, N, U], "untuned": [N, U],
    "untuned_sigma": float, "seconds": float}.
    """
    t0 = time.perf_counter()
    sig = np.asarray(sigmas, float)
    nt, ne, ns = len(tune_seeds), len(seeds), len(sigmas)
    all_seeds = np.concatenate([np.tile(np.concatenate([tune_seeds, seeds]), ns), seeds])
    counts = [nt + ne] * ns
    if method in SUITE_PI2JAX:
        cfg = dataclasses.replace(exp.learner, **SUITE_PI2JAX[method][1])
        if method in SELF_SETTING:
            from pi2jax import exploration

            own = exploration.dmp_noise(exp.task.dmp, exp.task.x0, exp.policy.goal)
            untuned_sigma = float(np.max(own))
            noise = _grid_noise(exp, sig, counts)
            noise = noise._replace(shape=jnp.concatenate([noise.shape, jnp.broadcast_to(
                jnp.asarray(own, noise.shape.dtype), (ne,) + noise.shape.shape[1:])]))
            noise = noise._replace(goal=jnp.concatenate([noise.goal, noise.goal[:ne]]))
        else:
            untuned_sigma = UNTUNED_SIGMA
            noise = _grid_noise(exp, np.append(sig, UNTUNED_SIGMA), counts + [ne])
        keys = jax.vmap(jax.random.key)(jnp.asarray(all_seeds))
        costs = _batched_pi2jax(exp, cfg, keys, noise, n_updates)
    elif method.startswith("evosax:"):
        untuned_sigma = UNTUNED_SIGMA
        per = np.concatenate([np.repeat(sig, nt + ne), np.full(ne, UNTUNED_SIGMA)])
        keys = jax.vmap(jax.random.key)(jnp.asarray(all_seeds))
        costs = _batched_evosax(exp, method.split(":", 1)[1], keys, per, n_updates)
    elif method == "pycma":
        untuned_sigma = UNTUNED_SIGMA
        parts = [run_pycma(exp, exp.learner, float(s), np.concatenate([tune_seeds, seeds]), n_updates)[0] for s in sig]
        parts.append(run_pycma(exp, exp.learner, UNTUNED_SIGMA, seeds, n_updates)[0])
        costs = np.concatenate(parts)
    else:
        raise SystemExit(f"unknown suite method {method!r}")
    grid = costs[: ns * (nt + ne)].reshape(ns, nt + ne, n_updates)
    return dict(grid_tune=grid[:, :nt], grid_eval=grid[:, nt:], untuned=costs[ns * (nt + ne):],
                untuned_sigma=untuned_sigma, seconds=time.perf_counter() - t0)


def _finite_mean(x: np.ndarray, axis=None):
    return np.mean(np.where(np.isfinite(x), x, np.inf), axis=axis)


def summarise(runs: dict[str, dict], sigmas, at: list[int]) -> dict[str, Any]:
    """Per method and budget: untuned and tuned (sigma_0 chosen per budget on the tuning
    seeds) mean / sd / 95% CI over the evaluation seeds, and the ratios of the means to the
    best tuned peer and to the best tuned pi2jax variant."""
    out: dict[str, Any] = {}
    for m, r in runs.items():
        rec = {"untuned": {"sigma_0": r["untuned_sigma"]}, "tuned": {}, "tuning": {}}
        for u in at:
            x = r["untuned"][:, u - 1]
            rec["untuned"][str(u)] = _stats(x)
            tune = _finite_mean(r["grid_tune"][:, :, u - 1], axis=1)  # [S]
            best = int(np.argmin(tune))
            rec["tuning"][str(u)] = {f"{s:g}": float(v) for s, v in zip(sigmas, tune)}
            rec["tuned"][str(u)] = dict(_stats(r["grid_eval"][best, :, u - 1]), sigma_0=float(sigmas[best]))
        out[m] = rec
    for u in map(str, at):
        peer = min((out[m]["tuned"][u]["mean"] for m in out if m in SUITE_PEERS), default=np.nan)
        ours = min((out[m]["tuned"][u]["mean"] for m in out if m in SUITE_PI2JAX), default=np.nan)
        for m in out:
            for kind in ("untuned", "tuned"):
                rec = out[m][kind][u]
                rec["to_best_peer"] = rec["mean"] / peer
                rec["to_best_pi2jax"] = rec["mean"] / ours
    return out


def _stats(x: np.ndarray) -> dict[str, float]:
    lo, hi = bootstrap_interval(np.where(np.isfinite(x), x, np.nanmax(np.where(np.isfinite(x), x, np.nan))))
    return dict(mean=float(_finite_mean(x)), sd=float(np.std(x, ddof=1)), ci95=[lo, hi])


def suite_table(name: str, summary: dict[str, Any], labels: dict[str, str], at: list[int]) -> str:
    head = (["method", "untuned σ₀"] + [f"untuned u={u}" for u in at] + [f"tuned u={u} (σ₀)" for u in at]
            + [f"tuned / best peer u={u}" for u in at])
    lines = [f"{name}", "", "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for m, rec in summary.items():
        un = [f"{rec['untuned'][str(u)]['mean']:.4g} ({rec['untuned'][str(u)]['to_best_peer']:.2f}×)" for u in at]
        tu = [f"{rec['tuned'][str(u)]['mean']:.4g} ({rec['tuned'][str(u)]['sigma_0']:g})" for u in at]
        ra = [f"{rec['tuned'][str(u)]['to_best_peer']:.2f}" for u in at]
        lines.append("| " + " | ".join([labels[m], f"{rec['untuned']['sigma_0']:.3g}"] + un + tu + ra) + " |")
    return "\n".join(lines)


def verdict_table(record: dict[str, Any], label: str) -> str:
    """The untuned run of method ``label`` on every task: its mean cost at each budget over
    that of the best tuned pi2jax variant and over that of the best tuned peer."""
    at = record["protocol"]["at"]
    head = ["task"] + [f"u={u}: / best tuned pi2jax" for u in at] + [f"u={u}: / best tuned peer" for u in at]
    lines = [f"{label}, untuned, against the tuned best (sigma_0 chosen per budget on the tuning seeds)", "",
             "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for name, t in record["tasks"].items():
        un = t["methods"][label]["untuned"]
        cells = [f"{un[str(u)]['to_best_pi2jax']:.2f}" for u in at] + [f"{un[str(u)]['to_best_peer']:.2f}" for u in at]
        lines.append("| " + " | ".join([name] + cells) + " |")
    return "\n".join(lines)


def pi2jax_labels(record: dict[str, Any]) -> list[str]:
    """The labels of the record's pi2jax variants (every method but the peers)."""
    first = next(iter(record["tasks"].values()))["methods"]
    return [lab for lab in first if not (lab.startswith("pycma") or lab.startswith("evosax"))]


def single_sigma(record: dict[str, Any], labels: list[str] | None = None) -> dict[str, Any]:
    """What one sigma_0 for every task costs: for each pi2jax variant, sigma_0 of the grid and
    budget, the mean cost on the tuning seeds over the best of every variant and sigma_0 on
    those seeds (the per-task tuned best), worst over the tasks.

    Returns: {budget: {"rows": [(label, sigma_0, worst ratio, its task)], "best": that row
    with the lowest worst ratio}}. A self-setting default within ``x`` of the per-task tuned
    best on every task does better than any of these rows, whose lowest worst ratio says how
    far one setting for all tasks is from it.
    """
    labels = labels or pi2jax_labels(record)
    out: dict[str, Any] = {}
    for u in map(str, record["protocol"]["at"]):
        best = {t: min(v for lab in labels for v in task["methods"][lab]["tuning"][u].values())
                for t, task in record["tasks"].items()}
        rows = []
        for lab in labels:
            for sig in next(iter(record["tasks"].values()))["methods"][lab]["tuning"][u]:
                ratios = {t: task["methods"][lab]["tuning"][u][sig] / best[t] for t, task in record["tasks"].items()}
                worst = max(ratios, key=ratios.get)
                rows.append((lab, float(sig), float(ratios[worst]), worst))
        out[u] = {"rows": rows, "best": min(rows, key=lambda r: r[2])}
    return out


def single_sigma_table(record: dict[str, Any]) -> str:
    """:func:`single_sigma` as a table: per variant and sigma_0, the worst ratio over the
    tasks at each budget (and the task), and the best such setting per budget."""
    res = single_sigma(record)
    at = list(res)
    head = ["variant", "σ₀"] + [f"u={u}: worst / tuned best (task)" for u in at]
    lines = ["One σ₀ for every task: the cost on the tuning seeds over the per-task tuned best of all "
             "pi2jax variants, worst over the tasks", "",
             "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for i, row in enumerate(res[at[0]]["rows"]):
        cells = [f"{res[u]['rows'][i][2]:.2f} ({res[u]['rows'][i][3]})" for u in at]
        lines.append("| " + " | ".join([row[0], f"{row[1]:g}"] + cells) + " |")
    lines.append("")
    lines.append("Best single setting per budget: " + "; ".join(
        f"u={u}: {res[u]['best'][0]} at σ₀ = {res[u]['best'][1]:g}, {res[u]['best'][2]:.2f}× on {res[u]['best'][3]}"
        for u in at))
    return "\n".join(lines)


def _register_suite_tasks() -> None:
    """Offer the suite's tasks in this process when the installed entry points predate them."""
    from pi2jax import tasks
    from pi2jax.tasks import toy, via

    known = set(tasks.names())
    for name, factory in (("viapoint_moved", toy.viapoint_moved), ("reach_disc", toy.reach_disc),
                          ("via3d", via.via3d)):
        if name not in known:
            tasks.register(name, factory)


def suite_main(a) -> None:
    import json

    _register_suite_tasks()
    at = [int(u) for u in a.at.split(",")]
    sigmas = [float(s) for s in a.sigmas.split(",")]
    seeds, tune_seeds = np.arange(a.seeds), 10_000 + np.arange(a.tune_seeds)
    methods = a.methods.split(",") if a.methods != DEFAULT_METHODS else list(SUITE_PI2JAX) + list(SUITE_PEERS)
    labels = {m: SUITE_PI2JAX[m][0] if m in SUITE_PI2JAX else ("pycma CMA-ES" if m == "pycma" else m.replace(":", " "))
              for m in methods}
    for m in SELF_SETTING:
        if m in labels:
            labels[m] += SELF_SETTING_SUFFIX
    names = a.suite.split(",") if a.suite != "all" else list(SUITE)
    record: dict[str, Any] = dict(
        protocol=dict(trials_per_update=10, updates=a.updates, at=at, seeds=a.seeds, tune_seeds=a.tune_seeds,
                      sigmas=sigmas, untuned_sigma=UNTUNED_SIGMA, device=jax.devices()[0].platform,
                      dtype="float64" if a.x64 else "float32"),
        tasks={})
    for name in names:
        desc, overrides = SUITE[name]
        exp = config_lib.build(config_lib.load(a.config, overrides + list(a.overrides)))
        runs = {}
        for m in methods:
            runs[m] = suite_sessions(m, exp, sigmas, tune_seeds, seeds, a.updates)
            print(f"{name} {m}: {runs[m]['seconds']:.0f} s", file=sys.stderr, flush=True)
        summary = summarise(runs, sigmas, at)
        record["tasks"][name] = dict(description=desc, methods={labels[m]: summary[m] for m in methods},
                                     seconds={labels[m]: runs[m]["seconds"] for m in methods})
        print(suite_table(f"### {name}: {desc}", summary, labels, at) + "\n", flush=True)
    recommended = labels.get(RECOMMENDED)
    if recommended is not None:
        print(verdict_table(record, recommended) + "\n", flush=True)
    if len(names) > 1:
        print(single_sigma_table(record), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(record, f, indent=1)


if __name__ == "__main__":
    main()
