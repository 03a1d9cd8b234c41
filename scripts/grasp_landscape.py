"""Why do some grasp sessions stop short? The expected cost along one goal coordinate.

For a finished grasp run (``scripts/reproduce_paper.py`` or ``train.py``), take every session
whose learned policy does not succeed (``pi2jax.evaluate.SUCCESS_THRESHOLD``) at all training
offsets and evaluate that policy with one goal coordinate shifted by each of ``--shifts``
(cm), at the training offsets, in one batch of :func:`pi2jax.evaluate.batched_per_context`
on the run's backend (the run is loaded with :func:`pi2jax.evaluate.load_run`). The initial
policy and the sessions that do succeed are shifted too, for comparison.

A failing session whose cost falls monotonically as its goal moves forward was only short of
exploration (a better goal lay within reach of the noise); one whose cost first rises has a
barrier between its goal and the one that works, which exploration of the size it had at the
end could not cross.

    python3 scripts/grasp_landscape.py runs/paper50/grasp_x --dim 0 --shifts -2,-1,0,1,2,3,4,5,6,8
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import xla_flags  # noqa: E402  (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from pi2jax import batch, compile_cache, evaluate  # noqa: E402
from pi2jax.learner import Policy  # noqa: E402

SUCCESS_MIN = evaluate.SUCCESS_THRESHOLD


def shifted(policies: Policy, dim: int, shifts_m: np.ndarray) -> Policy:
    """[N*H] policies: every policy with goal[:, dim] moved by every shift (policy-major)."""
    n, h = policies.theta.shape[0], len(shifts_m)
    theta = jnp.repeat(policies.theta, h, axis=0)
    goal = jnp.repeat(policies.goal, h, axis=0)
    goal = goal.at[:, :, dim].add(jnp.tile(jnp.asarray(shifts_m, goal.dtype), n)[:, None])
    return Policy(theta=theta, goal=goal)


def summarise(cost: np.ndarray, success: np.ndarray, shifts: np.ndarray, flat: float = 0.01) -> dict:
    """Counts over sessions of the cost along the shifted coordinate.

    Args:
        cost: [N, H] expected cost of N sessions at H shifts (sorted, one of them 0).
        success: [N, H, C] success per shift and training offset.
        shifts: [H] shifts (m).
        flat: cost differences below this count as no difference.

    Returns:
        fixed: sessions that succeed at every offset at some shift; monotone: of those, the
        ones whose cost never rises (by more than ``flat``) from shift 0 to the nearest such
        shift; plateau: sessions whose cost varies by less than ``flat`` over -1..+1 cm while
        their best shift is at least 0.1 cheaper (no gradient within the final noise).
    """
    i0 = int(np.argmin(np.abs(shifts)))
    near = np.abs(shifts) <= 0.01 + 1e-9
    fixed = mono = plateau = 0
    for c, s in zip(cost, success):
        every = np.all(s >= SUCCESS_MIN, axis=1)
        if every.any():
            fixed += 1
            hits = np.flatnonzero(every)
            j = int(hits[np.argmin(np.abs(hits - i0))])
            path = c[i0:j + 1] if j >= i0 else c[j:i0 + 1][::-1]
            mono += bool(np.all(np.diff(path) <= flat))
        plateau += bool(np.ptp(c[near]) < flat and c[i0] - c.min() >= 0.1)
    return dict(fixed=fixed, monotone=mono, plateau=plateau)


def report(labels: list[str], cost: np.ndarray, succ: np.ndarray, shifts: np.ndarray, dim: int) -> dict:
    """Print the table (one row per policy) and the summary over the failing sessions."""
    h = len(shifts)
    print("| session | " + " | ".join(f"{100 * v:+.0f}" for v in shifts) + " | best shift | succeeds everywhere at |")
    print("|---|" + "---|" * (h + 2))
    for r, label in enumerate(labels):
        every = np.all(succ[r] >= SUCCESS_MIN, axis=1)
        at = ", ".join(f"{100 * v:+.0f}" for v in shifts[every]) or "none"
        best = shifts[int(np.argmin(cost[r]))]
        print(f"| {label} | " + " | ".join(f"{c:.3f}" for c in cost[r]) + f" | {100 * best:+.0f} | {at} |")
    fails = [r for r, label in enumerate(labels) if label.startswith("fail")]
    summ = summarise(cost[fails], succ[fails], shifts)
    print(f"\nfailing sessions that succeed everywhere after a pure shift of goal[{dim}]: "
          f"{summ['fixed']} / {len(fails)}; of those, reached by a cost that never rises on the "
          f"way: {summ['monotone']}; failing sessions on a plateau (cost within 0.01 over the "
          f"shifts -1..+1 cm, and at least 0.1 above their best): {summ['plateau']}")
    return summ


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", help="a finished grasp run, or with --from-json the JSON of an earlier call")
    ap.add_argument("--dim", type=int, default=0, help="goal coordinate to shift (0 = x, 1 = y, 2 = z)")
    ap.add_argument("--shifts", default="-2,-1,0,1,2,3,4,5,6,8", help="shifts in cm, comma-separated")
    ap.add_argument("--successful", type=int, default=5, help="how many succeeding sessions to add")
    ap.add_argument("--out", default=None, help="write the result as JSON here")
    ap.add_argument("--from-json", action="store_true", help="reprint the tables of an earlier --out")
    ap.add_argument("--cache-dir", default=None, help="JAX persistent compilation cache (default: pi2jax's)")
    args = ap.parse_args(argv)
    if args.from_json:
        with open(args.run_dir) as f:
            res = json.load(f)
        print(f"# {res['run_dir']}: expected cost with goal[{res['dim']}] shifted (cm); "
              f"{res['failing']} of {res['sessions']} sessions fail somewhere\n")
        report([r["label"] for r in res["rows"]], np.asarray([r["cost"] for r in res["rows"]]),
               np.asarray([r["success"] for r in res["rows"]]), np.asarray(res["shifts"]), res["dim"])
        return 0
    compile_cache.enable(args.cache_dir or "auto")

    run = evaluate.load_run(args.run_dir)
    exp, learned = run.experiment, run.learned
    task = exp.task
    s = learned.theta.shape[0]
    evaluate_batch = evaluate.batched_per_context(batch.backend_task(task, exp.config.run.backend), exp.learner)
    shifts = np.array([float(v) for v in args.shifts.split(",")]) / 100.0

    success = np.asarray(jax.device_get(evaluate_batch(learned)).metrics["success"])  # [S, C]
    ok = np.all(success >= SUCCESS_MIN, axis=1)
    failing = np.flatnonzero(~ok)
    good = np.flatnonzero(ok)[: args.successful]
    rows = [("initial", None)] + [(f"fail s{i}", i) for i in failing] + [(f"ok s{i}", i) for i in good]
    pols = [jax.tree.map(lambda x: x[None], exp.policy)] + [
        jax.tree.map(lambda x, i=i: x[i:i + 1], learned) for _, i in rows[1:]]
    probe = shifted(jax.tree.map(lambda *xs: jnp.concatenate(xs), *pols), args.dim, shifts)
    t0 = time.perf_counter()
    ev = jax.device_get(evaluate_batch(probe))
    secs = time.perf_counter() - t0
    total, metrics = ev.cost, ev.metrics
    h = len(shifts)
    cost = np.asarray(total).mean(1).reshape(len(rows), h)  # [N, H] expected cost
    succ = np.asarray(metrics["success"]).reshape(len(rows), h, -1)  # [N, H, C]

    ctx = np.asarray(task.contexts)
    offs = " ".join(f"{100 * c:+.0f}" for c in ctx[:, int(np.argmax(np.abs(ctx).sum(0)))])
    print(f"# {args.run_dir}: expected cost with goal[{args.dim}] shifted (cm); "
          f"{len(failing)} of {s} sessions fail somewhere; offsets {offs} cm; {secs:.0f} s for "
          f"{probe.theta.shape[0]} policies x {len(task.contexts)} offsets\n")
    summ = report([label for label, _ in rows], cost, succ, shifts, args.dim)
    if args.out:
        out = [dict(label=label, session=None if i is None else int(i), cost=cost[r].tolist(),
                    success=succ[r].tolist()) for r, (label, i) in enumerate(rows)]
        with open(args.out, "w") as f:
            json.dump(dict(run_dir=args.run_dir, dim=args.dim, shifts=shifts.tolist(), rows=out,
                           failing=len(failing), sessions=s, seconds=secs, **summ), f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
