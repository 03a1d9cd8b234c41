"""Throughput of the pick-and-place rollout: physics steps/s and trials/s of the batched
closed-loop rollout (DMP + coupling + contacts + costs inside the physics ``lax.scan``) vs a
bare ``lax.scan`` of ``vmap(mjx.step)`` of the same model at the same batch size.

    python bench/bench_pickplace.py --batch 1 5 25 [--test-mode] [--native]

Each measurement: compile once, then the best of ``--repeats`` timed calls
(``block_until_ready``). ``--native`` adds the C MuJoCo twin (one trial at a time).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from pi2jax_envs.pickplace.env import make  # noqa: E402
from _timing import bare_physics, best_time  # noqa: E402  (bench/ is on sys.path when run as a script)

TEST_MODE = dict(duration=1.0, dmp_dt=0.02, substeps=4, n_basis=10)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 5, 25])
    ap.add_argument("--direction", default="up")
    ap.add_argument("--test-mode", action="store_true", help="T = 50 per primitive (CPU)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--native", action="store_true")
    a = ap.parse_args(argv)
    task = make({"direction": a.direction, **(TEST_MODE if a.test_mode else {})})
    n_phys = 2 * task.dmp.n_steps * task.config.substeps  # physics steps per trial
    print(f"device {jax.devices()[0]}, {n_phys} physics steps per trial "
          f"(2 x {task.dmp.n_steps} DMP steps x {task.config.substeps} substeps)")
    pol = task.initial_policy()
    bare = bare_physics(task.mjx_model, n_phys)

    print(f"{'batch':>5} {'rollout steps/s':>16} {'trials/s':>9} {'bare steps/s':>13} {'ratio':>6}")
    for b in a.batch:
        pols = jax.tree.map(lambda x: jnp.broadcast_to(x, (b,) + x.shape), pol)
        roll = jax.jit(jax.vmap(lambda p: task.rollout(p, task.contexts[0]).immediate))
        d0 = jax.vmap(lambda _: task.reset())(jnp.arange(b))
        t_roll = best_time(roll, pols, repeats=a.repeats)
        t_bare = best_time(bare, d0, repeats=a.repeats)
        sps, bsps = b * n_phys / t_roll, b * n_phys / t_bare
        print(f"{b:5d} {sps:16.0f} {b / t_roll:9.2f} {bsps:13.0f} {sps / bsps:6.2f}", flush=True)
    if a.native:
        from pi2jax_envs.pickplace.native import NativePickPlace

        sim = NativePickPlace(task)
        sim.rollout(pol)
        t0 = time.perf_counter()
        sim.rollout(pol)
        dt = time.perf_counter() - t0
        print(f"native C MuJoCo twin: {n_phys / dt:.0f} physics steps/s, {1 / dt:.2f} trials/s (batch 1)")


if __name__ == "__main__":
    main()
