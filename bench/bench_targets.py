#!/usr/bin/env python
"""Every speed target of pi2jax in one table: each a whole ``train.py`` process timed here.

CPU rows always; GPU rows only where JAX sees a GPU (otherwise "not measured"). Each row
gives the figure, its target, and by how much it is missed. Runs use a fresh compilation
cache for the "cold" rows and the same cache again for the "warm" ones.

    python bench/bench_targets.py                 # every CPU row (about 10 min on 2 cores)
    python bench/bench_targets.py --quick         # without the 50-session row
    python bench/bench_targets.py --backend mjx   # the physics rows with MJX instead of auto

The README's test command is timed by ``.ci/run`` on a fresh clone (its log prints it).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import jax

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_startup import REPO, run_once  # noqa: E402

CONFIGS = os.path.join(REPO, "configs")


def row(name: str, seconds: float | None, target: float | None, note: str = "") -> tuple:
    if seconds is None:
        return (name, "not measured", "-" if target is None else f"<= {target:g} s", "-", note)
    verdict = "-" if target is None else ("met" if seconds <= target else f"missed by {seconds / target:.2f}x")
    return (name, f"{seconds:.1f} s", "-" if target is None else f"<= {target:g} s", verdict, note)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--backend", default="auto", choices=("auto", "mjx", "native"), help="run.backend of the physics rows")
    p.add_argument("--quick", action="store_true", help="leave out the 50-session grasp axis")
    a = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="pi2jax-targets-") as tmp:
        cache = os.path.join(tmp, "xla")
        toy = os.path.join(CONFIGS, "test_viapoint.yaml")
        run_once(toy, cache, os.path.join(tmp, "toy0"), [])
        t, n = run_once(toy, cache, os.path.join(tmp, "toy1"), [])
        rows.append(row("CPU: configs/test_viapoint.yaml, warm cache", t, 3.0, f"{n} programs compiled"))
        grasp = os.path.join(CONFIGS, "grasp_x.yaml")
        over = [f"run.backend={a.backend}", "run.plots=false"]
        t, n = run_once(grasp, cache, os.path.join(tmp, "quick0"), over)
        rows.append(row(f"CPU: quick start grasp_x 3 x 10, first run ({a.backend})", t, 60.0, f"{n} programs compiled"))
        t, n = run_once(grasp, cache, os.path.join(tmp, "quick1"), over)
        rows.append(row(f"CPU: quick start grasp_x 3 x 10, warm cache ({a.backend})", t, 20.0, f"{n} programs compiled"))
        if not a.quick:
            t, n = run_once(grasp, cache, os.path.join(tmp, "axis50"), [*over, "run.n_sessions=50"])
            rows.append(row(f"CPU: grasp axis at 50 sessions x 10 updates ({a.backend})", t, 600.0,
                            "compilation included"))
    rows.append(row("CPU: the README's test command, fresh clone", None, 300.0, "timed by .ci/run"))
    gpu = any(d.platform == "gpu" for d in jax.devices())
    note = "" if gpu else "no GPU here"
    for name, target in (("GPU: reproduce_paper.py at the paper's session counts", 120.0),
                         ("GPU: reproduce_paper.py at 50 sessions", 300.0),
                         ("GPU: 1000 grasp sessions x 10 updates, compilation included", 60.0)):
        rows.append(row(name, None, target, note or "not yet part of this benchmark"))
    widths = [max(len(str(r[i])) for r in rows + [("target", "", "", "", "")]) for i in range(5)]
    head = ("target", "measured", "goal", "verdict", "note")
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    for r in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
