"""Throughput of the pick-and-place rollout in both engines: physics steps/s and trials/s of
the batched closed-loop rollout (DMP + coupling + contacts + costs) in MJX
(``jit(vmap(PickPlaceTask.rollout))``) and in C MuJoCo (``jit(vmap(native_rollout))``:
lockstep trials over one worker process per core), next to a bare ``lax.scan`` of
``vmap(mjx.step)`` of the same model at the same batch size.

    python bench/bench_pickplace.py --batch 5 250 --test-mode [--engines mjx native] [--no-bare]

A batch of 250 is a 50-session update (S = 50 sessions x K = 5 trials x C = 1 context).
Each measurement: one warm-up call (compilation; for C MuJoCo also the workers' start),
then the best of ``--repeats`` timed calls (``block_until_ready``).
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import xla_flags  # noqa: E402  (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from pi2jax_envs.pickplace.env import make  # noqa: E402
from _timing import bare_physics, best_time  # noqa: E402  (bench/ is on sys.path when run as a script)

TEST_MODE = dict(duration=1.0, dmp_dt=0.02, substeps=4, n_basis=10)  # configs/test_pickplace.yaml


def policies(task, n: int, seed: int = 0):
    """The demonstrated policy and n - 1 draws around it (shape noise 10, goal noise 2 cm on
    the position dims, as the configs explore) [n, ...]."""
    pol = task.initial_policy()
    k1, k2 = jax.random.split(jax.random.key(seed))
    pos = jnp.zeros(pol.goal.shape).at[:, :3].set(1.0)
    theta = pol.theta[None] + 10.0 * jax.random.normal(k1, (n, *pol.theta.shape)) * pos[None, :, :, None]
    goal = pol.goal[None] + 0.02 * jax.random.normal(k2, (n, *pol.goal.shape)) * pos[None]
    return pol._replace(theta=theta.at[0].set(pol.theta), goal=goal.at[0].set(pol.goal))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[5, 250])
    ap.add_argument("--direction", default="up")
    ap.add_argument("--test-mode", action="store_true", help="T = 50 per primitive, as configs/test_pickplace.yaml")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--engines", nargs="+", default=["mjx", "native"], choices=("mjx", "native"))
    ap.add_argument("--no-bare", action="store_true", help="skip the bare mjx.step scan")
    a = ap.parse_args(argv)
    task = make({"direction": a.direction, **(TEST_MODE if a.test_mode else {})})
    n_phys = 2 * task.dmp.n_steps * task.config.substeps  # physics steps per trial
    print(f"device {jax.devices()[0]}, {n_phys} physics steps per trial "
          f"(2 x {task.dmp.n_steps} DMP steps x {task.config.substeps} substeps), "
          f"C MuJoCo workers: {task.native.pool.workers}")
    rollouts = {"mjx": task.rollout, "native": task.native_rollout}
    print(f"{'engine':>7} {'batch':>5} {'steps/s':>10} {'trials/s':>9} {'s/batch':>8}")
    for b in a.batch:
        pols = policies(task, b)
        for engine in a.engines:
            roll = jax.jit(jax.vmap(lambda p, f=rollouts[engine]: f(p, task.contexts[0]).immediate))
            t = best_time(roll, pols, repeats=a.repeats)
            print(f"{engine:>7} {b:5d} {b * n_phys / t:10.0f} {b / t:9.2f} {t:8.2f}", flush=True)
        if not a.no_bare:
            d0 = jax.vmap(lambda _: task.reset())(jnp.arange(b))
            t = best_time(bare_physics(task.mjx_model, n_phys), d0, repeats=a.repeats)
            print(f"{'bare':>7} {b:5d} {b * n_phys / t:10.0f} {b / t:9.2f} {t:8.2f}", flush=True)
    task.native.close()


if __name__ == "__main__":
    main()
