"""Helpers shared by the benchmark scripts: best-of-N timing and the bare simulator."""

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


def bare_physics(mjx_model, n_steps: int):
    """The simulator alone, as the baseline of a rollout: ``jit`` of a ``lax.scan`` of
    ``vmap(mjx.step)`` over ``n_steps`` physics steps with constant controls.

    Returns:
        ``run(d) -> qpos``, with ``d`` an ``mjx.Data`` batch [N, ...] and qpos [N, nq].
    """
    from mujoco import mjx

    step = jax.vmap(lambda d: mjx.step(mjx_model, d))

    @jax.jit
    def run(d):
        d, _ = jax.lax.scan(lambda dd, _: (step(dd), None), d, None, length=n_steps)
        return d.qpos

    return run
