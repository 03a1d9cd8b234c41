"""Training runs side by side: engine, time per update and the final cost with its interval.

    python3 bench/compare_runs.py RUN_DIR [RUN_DIR ...] [--json out.json] [--label NAME=RUN_DIR ...]

Reads each run directory's ``meta.json`` (the engine of its last session: simulator, MJX
implementation, Warp's CUDA graph mode, device) and ``metrics.jsonl`` (per update: every
session's cost, its components and the update's wall time). Prints one row per run:

* ``first s``: wall time of the initial evaluation and of the first update (on a fresh
  machine mostly compilation: XLA's programs and, for Warp, its kernels);
* ``s/update``: the median wall time of the updates after the first (the steady rate);
* ``final cost``: the mean over sessions of the last update's cost with its 95 % bootstrap
  interval (:func:`pi2jax.stats.summary`);
* ``success``: sessions whose final policy succeeded (grasp: the bottle lifted in every
  context; pick-and-place: the tube placed, ``envs/pickplace/scene.py`` ``placed``), with
  the Wilson interval.

Two runs of one config on two engines agree when their final-cost intervals overlap; the
JSON (``--json``) keeps the per-session final costs, so other tests can be run on them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import stats  # noqa: E402


def _records(run: str) -> list[dict]:
    with open(os.path.join(run, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def _success(last: dict) -> np.ndarray | None:
    comp = last.get("components", {})
    if "success" in comp:  # grasp: the share of contexts lifted; success = all of them
        return np.asarray(comp["success"], float) >= 1.0 - 1e-6
    if {"blowup", "dropped_frac", "terminal"} <= set(comp):  # pick-and-place: the tube placed
        from pi2jax_envs.pickplace.scene import PickPlaceScene

        return PickPlaceScene.placed(np, {k: np.asarray(comp[k], float) for k in ("blowup", "dropped_frac",
                                                                                    "terminal")}) > 0.5
    return None


def summarize(run: str, label: str | None = None) -> dict:
    """The row of one run directory (see the module docstring)."""
    with open(os.path.join(run, "meta.json")) as f:
        meta = json.load(f)
    session = meta["sessions"][-1]
    rows = _records(run)
    last = rows[-1]
    times = [r.get("update_time") for r in rows]
    steady = [t for r, t in zip(rows, times) if t is not None and r["update"] >= 2]
    cost = np.asarray(last["cost"], float)
    ok = _success(last)
    return {
        "label": label or os.path.basename(os.path.normpath(run)),
        "config": os.path.basename(session["command"][1]) if len(session.get("command", [])) > 1 else None,
        "engine": session.get("engine", {}),
        "device": (session.get("devices") or ["?"])[0],
        "versions": session.get("versions", {}),
        "commit": session.get("git", {}).get("commit"),
        "sessions": int(cost.size),
        "updates": int(last["update"]),
        "first_s": [rows[0].get("elapsed"), times[1] if len(times) > 1 else None],
        "s_per_update": float(np.median(steady)) if steady else None,
        "final_cost": stats.summary(cost),
        "final_costs": cost.tolist(),
        "success": stats.count(ok) if ok is not None else None,
        "initial_cost": float(np.mean(rows[0]["cost"])),
    }


def _fmt_s(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def table(rows: list[dict]) -> str:
    head = ("| run | engine | device | S | updates | first s (eval, update 1) | s/update | initial cost "
            "| final cost (95 %) | success |")
    out = [head, "|" + " --- |" * 10]
    for r in rows:
        e = r["engine"]
        eng = e.get("name", e.get("simulator", "?")) + (f" (graph {e['warp_graph']})" if "warp_graph" in e else "")
        out.append(f"| {r['label']} | {eng} | {r['device']} | {r['sessions']} | {r['updates']} "
                   f"| {_fmt_s(r['first_s'][0])}, {_fmt_s(r['first_s'][1])} | {_fmt_s(r['s_per_update'])} "
                   f"| {r['initial_cost']:.4g} | {stats.fmt(r['final_cost'], 4)} "
                   f"| {stats.fmt_count(r['success']) if r['success'] else '-'} |")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="*", help="run directories")
    p.add_argument("--label", action="append", default=[], metavar="NAME=RUN_DIR", help="a run with its own label")
    p.add_argument("--json", help="write the rows here")
    a = p.parse_args(argv)
    named = [tuple(s.split("=", 1)) for s in a.label]
    if any(len(n) != 2 for n in named):
        p.error("--label takes NAME=RUN_DIR")
    runs = [(None, r) for r in a.runs] + [(n, r) for n, r in named]
    if not runs:
        p.error("no run directories given")
    rows = [summarize(r, n) for n, r in runs]
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
