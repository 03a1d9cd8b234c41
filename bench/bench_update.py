#!/usr/bin/env python
"""Wall time of one PI² update (ask + tell, jitted, after warm-up) with random costs.

Default problem: K = 20 trials, D = 11 DMP dims, B = 20 basis functions, T = 2000 steps,
P = 1 primitive; once for a single session and once vmapped over S sessions.

    python bench/bench_update.py                 # S = 1 and S = 1000
    python bench/bench_update.py --sessions 100  # lower S on a small machine
"""

from __future__ import annotations

import argparse
import time

from pi2jax import xla_flags  # (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from pi2jax import dmp, learner  # noqa: E402
from pi2jax.exploration import Noise  # noqa: E402


def make_update(cfg: learner.LearnerConfig):
    def update(state, costs):
        samples, state = learner.ask(state, cfg)
        return learner.tell(state, samples, costs, cfg)

    return update


def timeit(fn, args, repeats: int) -> list[float]:
    jax.block_until_ready(fn(*args))  # compile + warm-up
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return times


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sessions", type=int, default=1000, help="S for the batched case (default 1000)")
    p.add_argument("--trials", type=int, default=20, help="K")
    p.add_argument("--dims", type=int, default=11, help="D")
    p.add_argument("--basis", type=int, default=20, help="B")
    p.add_argument("--steps", type=int, default=2000, help="T")
    p.add_argument("--primitives", type=int, default=1, help="P")
    p.add_argument("--strategy", default="sequence", help="shape | goal | greedy | sequence")
    p.add_argument("--reuse", default="none", help="none | best | importance")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)

    dcfg = dmp.DmpConfig(n_dims=a.dims, n_basis=a.basis, duration=a.steps * 0.001, dt=0.001)
    assert dcfg.n_steps == a.steps
    cfg = learner.LearnerConfig(
        dmp=dcfg, n_primitives=a.primitives, n_trials=a.trials, strategy=a.strategy, reuse=a.reuse,
        n_reuse=2 if a.reuse == "best" else 0,
    )
    P, D, B, K, T = a.primitives, a.dims, a.basis, a.trials, a.steps
    policy = learner.Policy(theta=jnp.zeros((P, D, B)), goal=jnp.ones((P, D)))
    noise = Noise(shape=jnp.full((P, D), 5.0), goal=jnp.full((P, D), 0.05))
    update = make_update(cfg)

    rows = []
    for s in (1, a.sessions):
        k_init, k_cost = jax.random.split(jax.random.key(0))
        keys = jax.random.split(k_init, s)
        states = jax.vmap(lambda k: learner.init(k, policy, noise, cfg))(keys)
        costs = learner.Costs(
            immediate=jax.random.uniform(k_cost, (s, K, P, T)),
            terminal=jax.random.uniform(jax.random.fold_in(k_cost, 1), (s, K, P)),
        )
        if s == 1:  # the plain single-session function, no vmap
            fn = jax.jit(update)
            args = (jax.tree.map(lambda x: x[0], states), jax.tree.map(lambda x: x[0], costs))
        else:
            fn = jax.jit(jax.vmap(update))
            args = (states, costs)
        times = timeit(fn, args, a.repeats)
        rows.append((s, float(np.median(times)), float(np.min(times))))

    print(f"PI² update (ask + tell), strategy={a.strategy}, reuse={a.reuse}, K={K} D={D} B={B} T={T} P={P}")
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), {a.repeats} timed repeats after warm-up")
    print(f"{'sessions':>9} | {'median [ms]':>12} | {'min [ms]':>9} | {'per session [ms]':>16}")
    print("-" * 9 + "-+-" + "-" * 12 + "-+-" + "-" * 9 + "-+-" + "-" * 16)
    for s, med, mn in rows:
        print(f"{s:>9} | {med * 1e3:>12.3f} | {mn * 1e3:>9.3f} | {med * 1e3 / s:>16.4f}")


if __name__ == "__main__":
    main()
