#!/usr/bin/env python
"""MJX's two implementations trained side by side: the same config, sessions and seed with
``env.impl=jax`` and ``env.impl=warp``, each a whole ``train.py`` process timed here.

Per implementation: wall seconds (compilation included, a fresh cache), median seconds per
update, the initial and final noise-free cost over sessions (mean [95 % bootstrap interval]),
and the scene's success over sessions at the end (grasp: the mean share of contexts lifted;
pick-and-place: sessions whose tube is placed, [95 % Wilson interval]). Then Warp minus JAX
of the final cost with a bootstrap interval of the difference of means (the sessions of the
two runs are independent draws): the implementations agree where it holds 0.

    python bench/bench_impls.py configs/grasp_x.yaml --sessions 50
    python bench/bench_impls.py configs/pickplace_up.yaml --sessions 50 --json out.json
    python bench/bench_impls.py configs/test_grasp.yaml --sessions 3 run.n_updates=2   # a CPU smoke run

On a machine that allows only short commands, one implementation per command, the second
compared with the first: ``--impls jax --json jax.json``, then ``--impls warp --with jax.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_startup import REPO, run_once  # noqa: E402

from pi2jax import config as config_lib  # noqa: E402
from pi2jax import stats, tasks, trainer  # noqa: E402


def success(run_dir: str) -> dict:
    """The scene's success at the end of a run, over its sessions."""
    hist = trainer.load_history(run_dir)
    c = hist["components"]
    cfg = config_lib.load(os.path.join(run_dir, "config.yaml"), recorded=True)
    if cfg.env["name"] == "grasp":
        return dict(kind="share of contexts lifted", **stats.summary(c["success"][-1]))
    env = {k: v for k, v in cfg.env.items() if k != "name"}
    scene = tasks.make(cfg.env["name"], env).scene
    placed = np.asarray(scene.placed(np, {k: v[-1] for k, v in c.items()})) > 0.5
    return dict(kind="sessions placing the tube", **stats.count(placed))


def measure(config: str, impl: str, sessions: int, overrides: list[str], tmp: str, cache_dir: str | None = None) -> dict:
    out = os.path.join(tmp, impl)
    wall, compiled = run_once(config, os.path.join(cache_dir or tmp, f"cache-{impl}"), out,
                              [f"env.impl={impl}", "run.backend=mjx", "run.plots=false", f"run.n_sessions={sessions}",
                               *overrides])
    hist = trainer.load_history(out)
    cost = np.asarray(hist["cost"])  # [updates + 1, S]
    times = [float(t) for t in np.asarray(hist["update_time"], float) if np.isfinite(t)][1:]
    return dict(impl=impl, wall_s=wall, programs=compiled, update_s=statistics.median(times) if times else None,
                initial=stats.summary(cost[0]), final=stats.summary(cost[-1]), final_values=cost[-1].tolist(),
                success=success(out))


def difference(a: list[float], b: list[float], n_boot: int = 10000, seed: int = 0) -> dict:
    """mean(b) - mean(a) with a bootstrap interval (independent resamples of a and b)."""
    a, b = np.asarray(a), np.asarray(b)
    rng = np.random.default_rng(seed)
    d = rng.choice(b, (n_boot, b.size)).mean(1) - rng.choice(a, (n_boot, a.size)).mean(1)
    lo, hi = np.quantile(d, [0.025, 0.975])
    return dict(mean=float(b.mean() - a.mean()), lo=float(lo), hi=float(hi), agree=bool(lo <= 0.0 <= hi))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.add_argument("--sessions", type=int, default=50)
    p.add_argument("--impls", nargs="+", default=["jax", "warp"], choices=("jax", "warp"))
    p.add_argument("--json", help="write the figures here (after each implementation)")
    p.add_argument("--cache-dir", help="keep each implementation's compilation cache in DIR/cache-<impl> "
                   "(default: fresh temporary ones, so every wall time is cold)")
    p.add_argument("--with", dest="earlier", metavar="JSON",
                   help="rows an earlier run wrote with --json (another --impls, e.g. on another call of a "
                        "time-limited machine), compared with this run's")
    a = p.parse_intermixed_args(argv)
    print(f"config: {os.path.relpath(os.path.abspath(a.config), REPO)} {' '.join(a.overrides)}; {a.sessions} sessions")
    print(f"{'impl':<5} {'wall s':>7} {'programs':>8} {'s/update':>8}  {'initial cost':<26} {'final cost':<26} success",
          flush=True)
    rows = []
    if a.earlier:
        with open(a.earlier) as f:
            earlier = json.load(f)
        same = dict(config=os.path.abspath(a.config), overrides=a.overrides, sessions=a.sessions)
        theirs = dict(config=os.path.abspath(earlier["config"]), overrides=earlier["overrides"],
                      sessions=earlier["sessions"])
        if theirs != same:
            raise SystemExit(f"--with {a.earlier}: measured {theirs}, not {same}; nothing to compare")
        rows = [r for r in earlier["rows"] if r["impl"] not in a.impls]
    with tempfile.TemporaryDirectory(prefix="pi2jax-impls-") as tmp:
        for impl in a.impls:  # each row printed and saved as soon as it is measured
            r = measure(a.config, impl, a.sessions, a.overrides, tmp, a.cache_dir)
            rows.append(r)
            s = r["success"]
            succ = stats.fmt_count(s) if "k" in s else stats.fmt(s)
            print(f"{r['impl']:<5} {r['wall_s']:>7.1f} {r['programs']:>8d} {r['update_s'] or float('nan'):>8.2f}  "
                  f"{stats.fmt(r['initial']):<26} {stats.fmt(r['final']):<26} {succ} ({s['kind']})", flush=True)
            _save(a, rows, None)
    by = {r["impl"]: r for r in rows}
    diff = difference(by["jax"]["final_values"], by["warp"]["final_values"]) if len(by) == 2 else None
    if diff:
        print(f"final cost, warp - jax: {diff['mean']:+.4f} [{diff['lo']:+.4f}, {diff['hi']:+.4f}]: "
              f"{'agree' if diff['agree'] else 'differ'} (95 % bootstrap interval of the difference)")
    _save(a, rows, diff)
    return 0


def _save(a, rows: list[dict], diff: dict | None) -> None:
    """The figures so far into ``--json`` (rewritten after every implementation, so a run cut
    short keeps what it measured)."""
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dict(config=a.config, overrides=a.overrides, sessions=a.sessions, rows=rows, warp_minus_jax=diff),
                      f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
