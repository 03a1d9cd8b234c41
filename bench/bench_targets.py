#!/usr/bin/env python
"""Every speed target of pi2jax in one table: each a whole ``train.py`` process timed here.

CPU rows always (their ``train.py`` processes run with ``JAX_PLATFORMS=cpu``); GPU rows only
where JAX sees a GPU (otherwise "not measured"). Each row gives the figure, its target, and
whether it is met or by how much it is missed. Runs use a fresh compilation cache for the
"cold" rows and the same cache again for the "warm" ones.

GPU rows, for each MJX implementation (``env.impl``: jax, warp): ``configs/grasp_x.yaml`` at
1000 sessions x 10 updates (no plots), cold then warm (the warm run must compile nothing);
the training throughput of that run and of a pick-and-place run (physics steps of the trials
of one update over its median update time, the first update left out) against C MuJoCo on
every host core (the scene's native engine stepping a batch of trials in lockstep, measured
in the same process); Warp over JAX; 1000 sessions on 2 GPUs over 1 where there are two;
``scripts/reproduce_paper.py`` (training and analysis) at the configs' session counts cold and
warm, and at 50 sessions.

    python bench/bench_targets.py                 # every CPU row (about 10 min on 2 cores), GPU rows on a GPU
    python bench/bench_targets.py --quick         # without the 50-session row
    python bench/bench_targets.py --backend mjx   # the CPU physics rows with MJX instead of auto
    python bench/bench_targets.py --only gpu      # the GPU rows alone (and the C MuJoCo reference)
    python bench/bench_targets.py --only gpu --parts grasp --impls warp   # one part, one implementation

The README's test command is timed by ``.ci/run`` on a fresh clone (its log prints it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import statistics
import subprocess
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
    missed = lambda r: f"missed by {(r - 1) * 100:.1f} %" if r < 1.01 else f"missed by {r:.2f}x"  # noqa: E731
    if target is None:
        verdict = "-"
    elif higher_is_better:
        verdict = "met" if value >= target else missed(target / value)
    elif target == 0:
        verdict = "met" if value == 0 else f"missed ({value:g})"
    else:
        verdict = "met" if value <= target else missed(value / target)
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


def steps_per_trial(cfg, task) -> int:
    """Physics steps of one trial of a grasp or pick-and-place task (``cfg``: its config)."""
    c = task.config
    if cfg.env["name"] == "grasp":  # the DMP then the lift
        return (task.dmp.n_steps + c.n_lift) * c.substeps
    return 2 * task.scene.dmp.n_steps * c.substeps  # pick-and-place: two primitives


def native_steps_per_s(config: str, n_trials: int) -> tuple[float, int]:
    """C MuJoCo physics steps/s of a scene's native engine on every host core: ``n_trials``
    trials of the initial policy's motions (slightly perturbed, so that they differ) stepped
    in lockstep by the worker pool (warm-up batch first). Returns (steps/s, workers)."""
    import numpy as np

    from pi2jax import config as config_lib

    cfg = config_lib.load(os.path.join(CONFIGS, config), ["run.backend=native"])
    exp = config_lib.build(cfg)
    task = exp.task
    nat = task.native
    rng = np.random.default_rng(0)
    pol = task.initial_policy()
    if cfg.env["name"] == "grasp":
        traj = task.trajectory(pol)
        x, xd = np.asarray(traj.x), np.asarray(traj.xd)
        ctx = np.resize(np.asarray(task.contexts), (n_trials, 3))
        xs = x[None] + rng.normal(0.0, 1e-3, (n_trials,) + x.shape)
        xds = np.broadcast_to(xd, (n_trials,) + xd.shape).copy()
        run = lambda n: nat.outcomes(xs[:n], xds[:n], ctx[:n])  # noqa: E731
    else:
        theta = np.asarray(pol.theta, np.float32)[None] + rng.normal(0.0, 1e-3, (n_trials,) + pol.theta.shape)
        goal = np.broadcast_to(np.asarray(pol.goal, np.float32), (n_trials,) + pol.goal.shape).copy()
        run = lambda n: nat.traces(theta[:n].astype(np.float32), goal[:n])  # noqa: E731
    workers = nat.pool.workers if hasattr(nat, "pool") else nat.workers
    nat.start()
    run(workers * 2)  # workers up and warm
    t = time.perf_counter()
    run(n_trials)
    dt = time.perf_counter() - t
    nat.close()
    return n_trials * steps_per_trial(cfg, task) / dt, workers


def train_throughput(run_dir: str, sessions: int) -> tuple[float, float]:
    """(physics steps/s, median seconds per update) of a run: the trials of one update (K C
    per session for the update, C for its evaluation) over the median update time, the
    first update (which compiles) left out."""
    from pi2jax import config as config_lib

    rows = [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl")) if line.strip()]
    times = [r["update_time"] for r in rows if r.get("update_time") is not None][1:]
    cfg = config_lib.load(os.path.join(run_dir, "config.yaml"))
    exp = config_lib.build(cfg)
    task = exp.task
    c = int(task.contexts.shape[0])
    trials = sessions * (exp.learner.n_trials + 1) * c
    med = statistics.median(times)
    return trials * steps_per_trial(cfg, task) / med, med


def paper_args(jobs: int, batch: bool = True) -> list[str]:
    """How the whole-paper rows run ``scripts/reproduce_paper.py``: its batches (``--batch``)
    ``jobs`` processes at a time (``--jobs``; 1: one process)."""
    return [*(["--batch"] if batch else []), *(["--jobs", str(jobs)] if jobs > 1 else [])]


def paper_once(cache: str, out: str, sessions: int | None, jobs: int, batch: bool = True) -> tuple[float, str]:
    """Wall seconds of ``scripts/reproduce_paper.py`` (training and analysis) as a whole process,
    and where they went (:func:`paper_breakdown`)."""
    cmd = [sys.executable, os.path.join(REPO, "scripts", "reproduce_paper.py"), "--out", out, "--cache-dir", cache,
           *paper_args(jobs, batch), "--publish", os.path.join(out, "results"),
           "--allow-dirty", "--allow-other-commit"]  # timed records in a scratch folder, not docs/
    if sessions is not None:
        cmd += ["--sessions", str(sessions)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    with open(os.path.join(out + ".log"), "w") as f:
        f.write(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        raise SystemExit(f"reproduce_paper.py failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    return wall, paper_breakdown(proc.stdout)


_BATCH = re.compile(r"^== one batch: (.+)$")
_BATCH_DONE = re.compile(r"^== batch of \d+ trained in (\d+) s$")
_ALONE = re.compile(r"^== (\S+): trained \((\d+) s\), analysed \((\d+) s\)")
_ANALYSED = re.compile(r"^== \S+: trained in one batch with .*, analysed \((\d+) s\)")
_CHILD = re.compile(r"^== (.+): exit \d+ after (\d+) s")


def paper_breakdown(stdout: str) -> str:
    """Where a ``reproduce_paper.py`` run's time went, from its log: each batch's and each
    lone experiment's training seconds, the analyses' total, or with ``--jobs`` each child
    process's seconds (they overlap)."""
    parts, batch, analysis = [], None, 0
    for line in stdout.splitlines():
        if m := _BATCH.match(line):
            batch = m.group(1).split(", ")
        elif (m := _BATCH_DONE.match(line)) and batch:
            parts.append(f"{'+'.join(batch)} {m.group(1)} s")
            batch = None
        elif m := _ALONE.match(line):
            parts.append(f"{m.group(1)} {m.group(2)} s")
            analysis += int(m.group(3))
        elif m := _ANALYSED.match(line):
            analysis += int(m.group(1))
        elif m := _CHILD.match(line):
            parts.append(f"{'+'.join(m.group(1).split(', '))} {m.group(2)} s (a process)")
    if analysis:
        parts.append(f"analyses {analysis} s")
    return "; ".join(parts)


NAMES = {
    "cold": "GPU: 1000 grasp sessions x 10 updates ({impl}), compilation included",
    "warm": "GPU: the same run again ({impl}, warm cache), programs compiled",
    "warm_s": "GPU: the same run again ({impl}, warm cache), wall",
    "ratio": "GPU: grasp training physics steps/s over C MuJoCo on all host cores ({impl})",
    "pp_ratio": "GPU: pick-and-place training physics steps/s over C MuJoCo on all host cores ({impl})",
    "warp": "GPU: Warp over JAX implementation, grasp training steps/s",
    "paper": "GPU: reproduce_paper.py at the configs' session counts, analysis included, cold",
    "paper_warm": "GPU: the same again, warm cache",
    "paper50": "GPU: reproduce_paper.py at 50 sessions, analysis included",
    "gpus2": "GPU: 1000 grasp sessions on 2 GPUs over 1 GPU (updates/s)",
}
# (target, row keywords) of every GPU row
TARGETS = {"cold": (60.0, {}), "warm": (0.0, dict(unit="")), "warm_s": (20.0, {}),
           "ratio": (20.0, dict(unit="x", higher_is_better=True)),
           "pp_ratio": (20.0, dict(unit="x", higher_is_better=True)), "warp": (None, dict(unit="x")),
           "paper": (90.0, {}), "paper_warm": (30.0, {}), "paper50": (180.0, {}),
           "gpus2": (1.8, dict(unit="x", higher_is_better=True))}


def gpu_rows(a, tmp: str, gpu: bool) -> list[tuple]:
    def named(key, value, note, impl="jax"):
        target, kw = TARGETS[key]
        r = row(NAMES[key].format(impl=impl).replace("1000", str(a.gpu_sessions)), value, target, note, **kw)
        if gpu:
            print("  " + " | ".join(map(str, r)), flush=True)  # each figure as it is measured
        return r

    if not gpu:
        return [named(k, None, "no GPU here") for k in NAMES]
    n_gpus = sum(d.platform == "gpu" for d in jax.devices())
    rows, sps = [], {}
    s = a.gpu_sessions
    for impl in a.impls if "grasp" in a.parts else ():
        cache = os.path.join(tmp, f"xla-gpu-{impl}")
        over = ["run.backend=mjx", f"env.impl={impl}", "run.plots=false", f"run.n_sessions={s}"]
        cold_dir, warm_dir = os.path.join(tmp, f"gpu0-{impl}"), os.path.join(tmp, f"gpu1-{impl}")
        grasp = os.path.join(CONFIGS, "grasp_x.yaml")
        t, n = run_once(grasp, cache, cold_dir, over)
        rows.append(named("cold", t, f"{n} programs compiled", impl))
        t2, n2 = run_once(grasp, cache, warm_dir, over)
        rows.append(named("warm", float(n2), "persistent cache, run.cache_dir", impl))
        rows.append(named("warm_s", t2, "whole process", impl))
        sps[impl], med = train_throughput(warm_dir, s)
        nat, workers = native_steps_per_s("grasp_x.yaml", a.native_trials)
        rows.append(named("ratio", sps[impl] / nat, f"training {sps[impl]:.3g} steps/s ({med:.2f} s/update at {s} "
                          f"sessions); C MuJoCo {nat:.3g} steps/s on {workers} workers", impl))
    for impl in a.impls if "pickplace" in a.parts else ():
        cache = os.path.join(tmp, f"xla-gpu-{impl}")
        pp_dir = os.path.join(tmp, f"pp-{impl}")
        ps = a.pickplace_sessions
        run_once(os.path.join(CONFIGS, "pickplace_up.yaml"), cache, pp_dir,
                 ["run.backend=mjx", f"env.impl={impl}", "run.plots=false", f"run.n_sessions={ps}", "run.n_updates=5"])
        pp, med = train_throughput(pp_dir, ps)
        nat, workers = native_steps_per_s("pickplace_up.yaml", a.native_trials)
        rows.append(named("pp_ratio", pp / nat, f"training {pp:.3g} steps/s ({med:.2f} s/update at {ps} sessions); "
                          f"C MuJoCo {nat:.3g} steps/s on {workers} workers", impl))
    if "jax" in sps and "warp" in sps:
        rows.append(named("warp", sps["warp"] / sps["jax"], f"{sps['warp']:.3g} / {sps['jax']:.3g} steps/s"))
    if n_gpus >= 2 and "jax" in sps:
        over = ["run.backend=mjx", "run.plots=false", f"run.n_sessions={s}"]
        one = os.path.join(tmp, "gpu1-jax")
        two = os.path.join(tmp, "gpus2")
        run_once(os.path.join(CONFIGS, "grasp_x.yaml"), os.path.join(tmp, "xla-gpu-jax"), two, [*over, "run.devices=2"])
        ratio = train_throughput(two, s)[0] / train_throughput(one, s)[0]
        rows.append(named("gpus2", ratio, f"run.devices=2 over 1 ({n_gpus} GPUs here)"))
    else:
        rows.append(named("gpus2", None, f"{n_gpus} GPU here"))
    if "paper" in a.parts:
        cache = os.path.join(tmp, "xla-paper")
        how = " ".join(paper_args(a.paper_jobs, not a.paper_unbatched)) or "one process"
        t, where = paper_once(cache, os.path.join(tmp, "paper0"), None, a.paper_jobs, not a.paper_unbatched)
        rows.append(named("paper", t, f"{how}: {where}"))
        t, where = paper_once(cache, os.path.join(tmp, "paper1"), None, a.paper_jobs, not a.paper_unbatched)
        rows.append(named("paper_warm", t, f"{how}: {where}"))
        t, where = paper_once(cache, os.path.join(tmp, "paper50"), 50, a.paper_jobs, not a.paper_unbatched)
        rows.append(named("paper50", t, f"{how}, warm cache: {where}"))
    else:
        rows += [named(k, None, "--parts paper") for k in ("paper", "paper_warm", "paper50")]
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--backend", default="auto", choices=("auto", "mjx", "native"), help="run.backend of the CPU rows")
    p.add_argument("--quick", action="store_true", help="leave out the 50-session grasp axis")
    p.add_argument("--only", choices=("cpu", "gpu"), help="only the CPU or only the GPU rows")
    p.add_argument("--gpu-sessions", type=int, default=1000, help="sessions of the GPU run (target: 1000)")
    p.add_argument("--native-trials", type=int, default=960, help="trials of the C MuJoCo reference batch")
    p.add_argument("--impls", nargs="+", default=["jax", "warp"], choices=("jax", "warp"),
                   help="MJX implementations of the GPU rows (env.impl)")
    p.add_argument("--pickplace-sessions", type=int, default=200, help="sessions of the pick-and-place GPU run")
    p.add_argument("--parts", nargs="+", default=["grasp", "pickplace", "paper"], choices=("grasp", "pickplace", "paper"),
                   help="which GPU rows: the 1000-session grasp (and 2 GPUs), pick-and-place, the whole paper")
    p.add_argument("--paper-jobs", type=int, default=3,
                   help="reproduce_paper.py --jobs of the whole-paper rows: its batches (grasp axes, strategies, "
                        "pick-and-place down) this many processes at a time on the one GPU (1: one process)")
    p.add_argument("--paper-unbatched", action="store_true",
                   help="the whole-paper rows without --batch (each experiment its own programs)")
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
