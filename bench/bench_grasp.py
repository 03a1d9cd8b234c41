"""Throughput of the batched grasp rollout next to a bare ``mjx.step`` scan.

For each batch size N (trials x contexts, one grasp trial per row), times

* rollout: ``jit(vmap(GraspTask.rollout))`` over N (policy, context) pairs, i.e. DMP
  integration, the arm wrench and servo commands, contacts, lift and costs;
* bare:    ``jit`` of a ``lax.scan`` of ``vmap(mjx.step)`` on the same model, batch and
  number of physics steps ((T + lift steps) x substeps), with constant controls;

and prints physics steps/s, trials/s and the ratio rollout / bare (1.0 = no overhead over
the physics). ``--native`` adds the C MuJoCo engine (``NativeGrasp.outcomes``: the batch in
lockstep over one worker process per core) at the same batch sizes.

Usage: python bench/bench_grasp.py [--batch 5 10 20] [--dmp-dt 0.01] [--repeats 2] [--native]
"""

from __future__ import annotations

import argparse
import time

from pi2jax import xla_flags  # (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from pi2jax_envs.grasp import GraspConfig, GraspTask  # noqa: E402
from _timing import bare_physics, best_time  # noqa: E402  (bench/ is on sys.path when run as a script)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, nargs="+", default=[5, 10])
    p.add_argument("--dmp-dt", type=float, default=0.01)
    p.add_argument("--substeps", type=int, default=2)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--native", action="store_true")
    a = p.parse_args(argv)

    task = GraspTask(GraspConfig(dmp_dt=a.dmp_dt, substeps=a.substeps))
    cfg = task.config
    n_phys = (task.dmp.n_steps + cfg.n_lift) * cfg.substeps
    pol = task.initial_policy()
    rollout = jax.jit(jax.vmap(task.rollout))

    bare = bare_physics(task.mjx_model, n_phys)

    print(f"device {jax.devices()[0].platform}; T = {task.dmp.n_steps} DMP steps + {cfg.n_lift} lift "
          f"steps, {cfg.substeps} substeps of {cfg.timestep * 1e3:.1f} ms = {n_phys} physics steps/trial")
    print(f"{'batch':>6} {'rollout s':>10} {'steps/s':>10} {'trials/s':>9} "
          f"{'bare s':>8} {'steps/s':>10} {'ratio':>6}")
    for n in a.batch:
        ctx = jnp.resize(task.contexts, (n, 3))
        pols = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), pol)
        t_roll = best_time(rollout, pols, ctx, repeats=a.repeats)
        d0 = jax.jit(jax.vmap(task.reset))(ctx)
        t_bare = best_time(bare, d0, repeats=a.repeats)
        print(f"{n:>6} {t_roll:>10.3f} {n * n_phys / t_roll:>10.0f} {n / t_roll:>9.2f} "
              f"{t_bare:>8.3f} {n * n_phys / t_bare:>10.0f} {t_bare / t_roll:>6.2f}", flush=True)

    if a.native:
        from pi2jax_envs.grasp.native import NativeGrasp

        nat = NativeGrasp(task.scene)
        traj = task.trajectory(pol)
        print(f"native C MuJoCo, {nat.workers} worker processes:")
        for n in a.batch:
            x = np.repeat(np.asarray(traj.x, float)[None], n, 0)
            xd = np.repeat(np.asarray(traj.xd, float)[None], n, 0)
            ctx = np.resize(np.asarray(task.contexts, float), (n, 3))
            nat.outcomes(x, xd, ctx)  # warm-up: the workers start
            t = time.perf_counter()
            nat.outcomes(x, xd, ctx)
            dt = time.perf_counter() - t
            print(f"{n:>6} {dt:>10.3f} {n * n_phys / dt:>10.0f} {n / dt:>9.2f}", flush=True)
        nat.close()


if __name__ == "__main__":
    main()
