#!/usr/bin/env python
"""Every speed target of pi2jax in one table: each a whole ``train.py`` process timed here.

CPU rows always (their ``train.py`` processes run with ``JAX_PLATFORMS=cpu``); GPU rows only
where JAX sees a GPU (otherwise "not measured"). Each row gives the figure, its target, and
whether it is met or by how much it is missed. Runs use a fresh compilation cache for the
"cold" rows and the same cache again for the "warm" ones.

GPU rows: ``configs/grasp_x.yaml`` at 1000 sessions x 10 updates (MJX, no plots), cold then
warm (the warm run must compile nothing); the training throughput of that run (physics steps
of the trials of one update over its median update time, the first update left out) against
C MuJoCo on every host core (the grasp's native engine, ``envs/grasp/native.py``, stepping a
batch of trials of the same model in lockstep, measured in the same process).

    python bench/bench_targets.py                 # every CPU row (about 10 min on 2 cores), GPU rows on a GPU
    python bench/bench_targets.py --quick         # without the 50-session row
    python bench/bench_targets.py --backend mjx   # the CPU physics rows with MJX instead of auto
    python bench/bench_targets.py --only gpu      # the GPU rows alone (and the C MuJoCo reference)

The README's test command is timed by ``.ci/run`` on a fresh clone (its log prints it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time

from pi2jax import xla_flags  # (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_startup import REPO, run_once  # noqa: E402
from bench_scale import timing_lock as holding  # noqa: E402  (the lock bench_gpu.py --lock takes turns on)

CONFIGS = os.path.join(REPO, "configs")


def row(name: str, value: float | None, target: float | None, note: str = "", unit: str = "s",
        higher_is_better: bool = False) -> tuple:
    """(target, measured, goal, verdict, note); ``value`` None: not measured."""
    sfx = " s" if unit == "s" else unit
    goal = "-" if target is None else (f">= {target:g}{sfx}" if higher_is_better else f"<= {target:g}{sfx}")
    if value is None:
        return (name, "not measured", goal, "-", note)
    shown = f"{value:.1f} s" if unit == "s" else (f"{value:.2f}{unit}" if unit else f"{value:g}")
    if target is None:
        verdict = "-"
    elif higher_is_better:
        verdict = "met" if value >= target else f"missed by {target / value:.2f}x"
    elif target == 0:
        verdict = "met" if value == 0 else f"missed ({value:g})"
    else:
        verdict = "met" if value <= target else f"missed by {value / target:.2f}x"
    return (name, shown, goal, verdict, note)


@contextlib.contextmanager
def platform(name: str | None):
    """``JAX_PLATFORMS`` for the ``train.py`` processes started inside."""
    old = os.environ.get("JAX_PLATFORMS")
    if name is not None:
        os.environ["JAX_PLATFORMS"] = name
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("JAX_PLATFORMS", None)
        else:
            os.environ["JAX_PLATFORMS"] = old


def cpu_rows(a, tmp: str) -> list[tuple]:
    rows = []
    cache = os.path.join(tmp, "xla-cpu")
    with platform("cpu"):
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
    return rows


def native_steps_per_s(n_trials: int) -> tuple[float, int]:
    """C MuJoCo physics steps/s of the grasp's native engine on every host core: ``n_trials``
    trials of the initial policy's sampled motions in lockstep (warm-up batch first).
    Returns (steps/s, workers)."""
    import numpy as np

    from pi2jax import config as config_lib

    exp = config_lib.build(config_lib.load(os.path.join(CONFIGS, "grasp_x.yaml"), ["run.backend=native"]))
    task = exp.task
    traj = task.trajectory(task.initial_policy())
    x, xd = np.asarray(traj.x), np.asarray(traj.xd)
    ctx = np.resize(np.asarray(task.contexts), (n_trials, 3))
    rng = np.random.default_rng(0)
    xs = x[None] + rng.normal(0.0, 1e-3, (n_trials,) + x.shape)  # distinct trials of the same motion
    xds = np.broadcast_to(xd, (n_trials,) + xd.shape).copy()
    nat = task.native
    nat.start()
    nat.outcomes(xs[: nat.workers * 2], xds[: nat.workers * 2], ctx[: nat.workers * 2])  # workers up and warm
    t = time.perf_counter()
    nat.outcomes(xs, xds, ctx)
    dt = time.perf_counter() - t
    steps = (task.dmp.n_steps + task.config.n_lift) * task.config.substeps
    workers = nat.workers
    nat.close()
    return n_trials * steps / dt, workers


def train_throughput(run_dir: str, sessions: int) -> tuple[float, float]:
    """(physics steps/s, median seconds per update) of a grasp_x run: the trials of one
    update (K C per session for the update, C for its evaluation) over the median update
    time, the first update (which compiles) left out."""
    from pi2jax import config as config_lib

    rows = [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl")) if line.strip()]
    times = [r["update_time"] for r in rows if r.get("update_time") is not None][1:]
    exp = config_lib.build(config_lib.load(os.path.join(run_dir, "config.yaml")))
    task, cfg = exp.task, exp.learner
    c = int(task.contexts.shape[0])
    trials = sessions * (cfg.n_trials + 1) * c
    steps = (task.dmp.n_steps + task.config.n_lift) * task.config.substeps
    med = statistics.median(times)
    return trials * steps / med, med


def gpu_rows(a, tmp: str, gpu: bool) -> list[tuple]:
    names = {
        "cold": "GPU: 1000 grasp sessions x 10 updates, compilation included",
        "warm": "GPU: the same run again (warm cache), programs compiled",
        "warm_s": "GPU: the same run again (warm cache), wall",
        "ratio": "GPU: training physics steps/s over C MuJoCo on all host cores",
        "paper": "GPU: reproduce_paper.py at the paper's session counts",
        "paper50": "GPU: reproduce_paper.py at 50 sessions",
    }
    paper = [row(names["paper"], None, 120.0, "run scripts/reproduce_paper.py itself"),
             row(names["paper50"], None, 300.0, "run scripts/reproduce_paper.py itself")]
    if not gpu:
        return [row(names[k], None, t, "no GPU here", **kw) for k, t, kw in
                (("cold", 60.0, {}), ("warm", 0.0, dict(unit="")), ("ratio", 10.0, dict(unit="x", higher_is_better=True)))
                ] + paper
    rows = []
    cache = os.path.join(tmp, "xla-gpu")
    grasp = os.path.join(CONFIGS, "grasp_x.yaml")
    s = a.gpu_sessions
    over = ["run.backend=mjx", "run.plots=false", f"run.n_sessions={s}"]
    cold_dir, warm_dir = os.path.join(tmp, "gpu0"), os.path.join(tmp, "gpu1")
    t, n = run_once(grasp, cache, cold_dir, over)
    rows.append(row(names["cold"].replace("1000", str(s)), t, 60.0, f"{n} programs compiled"))
    t2, n2 = run_once(grasp, cache, warm_dir, over)
    rows.append(row(names["warm"].replace("1000", str(s)), float(n2), 0.0, "persistent cache, run.cache_dir", unit=""))
    rows.append(row(names["warm_s"].replace("1000", str(s)), t2, None, "whole process"))
    sps, med = train_throughput(warm_dir, s)
    nat, workers = native_steps_per_s(a.native_trials)
    rows.append(row(names["ratio"], sps / nat, 10.0,
                    f"training {sps:.3g} steps/s ({med:.2f} s/update at {s} sessions); C MuJoCo {nat:.3g} steps/s "
                    f"on {workers} workers ({a.native_trials} trials)", unit="x", higher_is_better=True))
    return rows + paper


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--backend", default="auto", choices=("auto", "mjx", "native"), help="run.backend of the CPU rows")
    p.add_argument("--quick", action="store_true", help="leave out the 50-session grasp axis")
    p.add_argument("--only", choices=("cpu", "gpu"), help="only the CPU or only the GPU rows")
    p.add_argument("--gpu-sessions", type=int, default=1000, help="sessions of the GPU run (target: 1000)")
    p.add_argument("--native-trials", type=int, default=960, help="trials of the C MuJoCo reference batch")
    p.add_argument("--lock", help="hold this file's lock during the GPU rows (benchmarks beside them time only after)")
    a = p.parse_args(argv)
    gpu = any(d.platform == "gpu" for d in jax.devices())
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}); host cores: {os.cpu_count()}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="pi2jax-targets-") as tmp:
        if a.only != "gpu":
            rows += cpu_rows(a, tmp)
        if a.only != "cpu":
            with holding(a.lock):
                rows += gpu_rows(a, tmp, gpu)
    head = ("target", "measured", "goal", "verdict", "note")
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(5)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    for r in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
