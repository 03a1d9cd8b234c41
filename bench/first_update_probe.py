"""Can the first update's costs tell which exploration level a task wants?

For each task of the suite (``bench/peers.py``), K trials drawn around the initial policy
at levels spread geometrically over ``lo .. hi`` times the DMP's own scale
(``pi2jax.exploration.dmp_noise``), their noise-free costs, and from them the level a
self-setting rule could read off one update: the probability-weighted geometric mean level
(PI^BB's probabilities, Eq. 8 on the total costs, h = 10) and the level of the best trial,
over many seeds. Beside them, the level the tuned runs of the suite record chose (the best
tuned pi2jax variant's sigma_0 over the DMP scale, per budget)::

    python bench/first_update_probe.py                      # levels 0.25 .. 16, 200 seeds
    python bench/first_update_probe.py --lo 0.1 --hi 10 --seeds 500

If the read-off levels were close to the tuned ones, a first update spent on a spread of
levels could set sigma_0; the printed table says whether they are.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import peers  # noqa: E402  (the suite's tasks)
from pi2jax import batch, config as config_lib, exploration  # noqa: E402
from pi2jax import pi2 as eq  # noqa: E402


def probe(exp, levels: np.ndarray, n_seeds: int, eliteness: float = 10.0) -> dict[str, np.ndarray]:
    """[n_seeds] weighted geometric mean level and best trial's level of one update whose K
    trials explore at ``levels`` [K] times the DMP scale around ``exp.policy``."""
    own = jnp.asarray(exploration.dmp_noise(exp.task.dmp, exp.task.x0, exp.policy.goal), exp.policy.theta.dtype)
    pol = exp.policy
    m = jnp.asarray(levels, pol.theta.dtype)
    k = len(levels)

    def one(key):
        eps = jax.random.normal(key, (k,) + pol.theta.shape, pol.theta.dtype) * own[None, :, :, None] * m[:, None, None, None]
        trials = pol._replace(theta=pol.theta[None] + eps, goal=jnp.broadcast_to(pol.goal, (k,) + pol.goal.shape))
        cost = jax.vmap(lambda p: batch.evaluate_policy(exp.task, exp.learner, p).cost)(trials)
        probs = eq.probabilities(cost, jnp.isfinite(cost), eliteness, None)
        return jnp.exp(jnp.sum(probs * jnp.log(m))), m[jnp.argmin(cost)]

    weighted, best = jax.jit(jax.vmap(one))(jax.random.split(jax.random.key(0), n_seeds))
    return {"weighted": np.asarray(weighted), "best": np.asarray(best)}


def tuned_levels(record: dict, task: str, exp) -> dict[str, float]:
    """The best tuned pi2jax variant's sigma_0 over the DMP scale, per budget, from the record."""
    scale = float(np.max(exploration.dmp_noise(exp.task.dmp, exp.task.x0, exp.policy.goal)))
    methods = record["tasks"][task]["methods"]
    ours = peers.pi2jax_labels(record)
    out = {}
    for u in map(str, record["protocol"]["at"]):
        best = min(ours, key=lambda lab: methods[lab]["tuned"][u]["mean"])
        out[u] = methods[best]["tuned"][u]["sigma_0"] / scale
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lo", type=float, default=0.25)
    ap.add_argument("--hi", type=float, default=16.0)
    ap.add_argument("--trials", type=int, default=10, help="K")
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--record", default=os.path.join(HERE, "results", "peers_suite.json"))
    ap.add_argument("--tasks", default="all", help="comma-separated names of peers.SUITE, or 'all'")
    a = ap.parse_args(argv)
    peers._register_suite_tasks()
    with open(a.record) as f:
        record = json.load(f)
    levels = a.lo * (a.hi / a.lo) ** (np.arange(a.trials) / (a.trials - 1))
    at = record["protocol"]["at"]
    names = list(peers.SUITE) if a.tasks == "all" else a.tasks.split(",")
    print(f"K = {a.trials} trials at {a.lo:g} .. {a.hi:g} times the DMP scale (geometric), {a.seeds} seeds; "
          f"levels in units of the DMP scale")
    head = ["task", "weighted level: median (10-90 %)", "best trial's level: median"] + [
        f"tuned σ₀ u={u}" for u in at]
    print("\n| " + " | ".join(head) + " |\n|" + "|".join("---" for _ in head) + "|")
    for name in names:
        exp = config_lib.build(config_lib.load(os.path.join(HERE, "..", "configs", "viapoint.yaml"), peers.SUITE[name][1]))
        r = probe(exp, levels, a.seeds)
        w = r["weighted"]
        tuned = tuned_levels(record, name, exp) if name in record["tasks"] else {}
        cells = [name, f"{np.median(w):.2f} ({np.percentile(w, 10):.2f}-{np.percentile(w, 90):.2f})",
                 f"{np.median(r['best']):.2f}"] + [f"{tuned[str(u)]:.2f}" if tuned else "-" for u in at]
        print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
