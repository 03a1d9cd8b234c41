"""Timing helper shared by the benchmark scripts."""

import time

import jax


def best_time(fn, *args, repeats: int = 2) -> float:
    """Best wall time in seconds of ``fn(*args)`` over ``repeats`` runs, after one warm-up
    (compilation) run; every run is waited for with ``jax.block_until_ready``."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best
