"""Throughput of the full training step against the bare simulator, swept over the batch.

For each task and each number of sessions S (batch = S x (K + 1) x C trials per update: the
K exploratory motions and the noise-free evaluation, in every context), times

* train:  the trainer's jitted step (``pi2jax.trainer.batched``): ask, DMP, physics, costs,
          expected costs, tell, evaluation; compile time and steady-state time per update;
* bare:   a jitted ``lax.scan`` of ``vmap(mjx.step)`` of the same model at the same batch and
          number of physics steps, with constant controls (a), and
* native: C MuJoCo ``mujoco.rollout`` of the same model, batch and horizon with one thread
          per CPU core of this host (b),

and prints physics steps/s, trials/s, updates/s, compile time, peak device memory, and the
ratios train / bare (target >= 0.9 on a GPU) and train / native (target >= 10 on a GPU).
The sweep stops early once throughput stops rising (< 5 % gain) or a step exceeds
``--max-seconds``.

Usage:
    python bench/bench_scale.py                                  # CPU-sized defaults
    python bench/bench_scale.py --tasks grasp pickplace --sessions 8 32 128 512   # a GPU
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import config as config_lib  # noqa: E402
from pi2jax import trainer  # noqa: E402
from _timing import bare_physics, best_time  # noqa: E402  (bench/ is on sys.path when run as a script)

CONFIGS = {"grasp": "configs/grasp_x.yaml", "pickplace": "configs/pickplace_up.yaml"}


def physics_steps_per_trial(task) -> int:
    c = task.config
    if task.name == "grasp":
        return (task.dmp.n_steps + c.n_lift) * c.substeps
    return task.n_primitives * task.dmp.n_steps * c.substeps


def peak_memory_gb() -> float:
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use", 0) / 2**30


def bench_bare(task, n: int, n_phys: int, repeats: int) -> float:
    ctx = jnp.resize(task.contexts, (n,) + task.contexts.shape[1:])
    d0 = jax.jit(jax.vmap(task.reset))(ctx)
    return best_time(bare_physics(task.mjx_model, n_phys), d0, repeats=repeats)


def bench_native(task, n: int, n_phys: int) -> float:
    """Seconds for n trials of n_phys steps with mujoco.rollout on all cores."""
    m = task.mj_model
    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    init = np.tile(state, (n, 1))
    ctrl = np.tile(d.ctrl, (n, n_phys, 1))
    mj_rollout.rollout(m, datas, init[:1], ctrl[:1, :10])  # warm up the pool
    t = time.perf_counter()
    mj_rollout.rollout(m, datas, init, ctrl)
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["grasp"], choices=sorted(CONFIGS))
    ap.add_argument("--sessions", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--max-seconds", type=float, default=120.0, help="stop the sweep past this step time")
    ap.add_argument("--no-native", action="store_true")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="config overrides for every task, e.g. env.dmp_dt=0.02 for a quick CPU check")
    a = ap.parse_args(argv)
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}) x{len(jax.devices())}; host cores: {os.cpu_count()}")
    rows = []
    for name in a.tasks:
        last = 0.0
        for s in a.sessions:
            exp = config_lib.build(config_lib.load(CONFIGS[name], [f"run.n_sessions={s}", *a.set]))
            task, cfg = exp.task, exp.learner
            k_all = cfg.n_trials + 1  # exploration + evaluation
            n = s * k_all * task.contexts.shape[0]
            n_phys = physics_steps_per_trial(task)
            fns = trainer.batched(task, cfg, exp.policy, exp.noise, s)
            states = fns.init(0)
            t = time.perf_counter()
            states, info = fns.step(states)
            jax.block_until_ready(info)
            compile_s = time.perf_counter() - t
            best = np.inf
            for _ in range(a.repeats):
                t = time.perf_counter()
                states, info = fns.step(states)
                jax.block_until_ready(info)
                best = min(best, time.perf_counter() - t)
            t_bare = bench_bare(task, n, n_phys, a.repeats)
            t_nat = np.nan if a.no_native else bench_native(task, n, n_phys)
            sps = n * n_phys / best
            row = dict(task=name, S=s, batch=n, update_s=best, compile_s=compile_s, steps_s=sps,
                       trials_s=n / best, updates_s=1 / best, bare_steps_s=n * n_phys / t_bare,
                       native_steps_s=n * n_phys / t_nat, mem_gb=peak_memory_gb())
            rows.append(row)
            print(f"{name:>9} S={s:<5} batch={n:<7} update {best:8.3f} s (compile {compile_s:6.1f} s) "
                  f"{sps:12.0f} steps/s  bare {row['bare_steps_s']:12.0f}  native {row['native_steps_s']:10.0f}",
                  flush=True)
            if best > a.max_seconds or (last and sps < 1.05 * last):
                break
            last = sps
    print()
    print("| task | S | batch (trials) | s/update | updates/s | trials/s | physics steps/s | bare mjx.step steps/s "
          "| train/bare | native steps/s (all cores) | train/native | compile s | peak mem GB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['task']} | {r['S']} | {r['batch']} | {r['update_s']:.3f} | {r['updates_s']:.2f} | "
              f"{r['trials_s']:.0f} | {r['steps_s']:.3g} | {r['bare_steps_s']:.3g} | "
              f"{r['steps_s'] / r['bare_steps_s']:.2f} | {r['native_steps_s']:.3g} | "
              f"{r['steps_s'] / r['native_steps_s']:.2f} | {r['compile_s']:.1f} | {r['mem_gb']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
