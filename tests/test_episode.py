"""``envs.episode``: the one loop of a scene's episode gives the same steps as ``lax.scan``
(one trial, JAX) and as a Python loop over N trials in lockstep (NumPy): the same carry, the
per-step outputs stacked on the steps' axis (axis 0 in JAX, axis 1 after the trials in
NumPy), ``loop``'s index a Python int in NumPy and the same sequence 0 .. n-1 in both."""

import jax.numpy as jnp
import numpy as np

from pi2jax_envs import episode


def _step(xp):
    def step(carry, i):
        total, seen = carry
        total = total * 0.5 + i  # depends on the order of the steps
        return (total, seen + 1), {"total": total, "twice": 2 * total}

    return step


def test_loop_is_the_same_in_jax_and_numpy_with_python_int_steps():
    n, length = 3, 5
    (tj, sj), yj = episode.loop(jnp, _step(jnp), (jnp.float32(1.0), jnp.int32(0)), length)
    seen = []

    def step_np(carry, i):
        assert type(i) is int
        seen.append(i)
        return _step(np)(carry, i)

    (tn, sn), yn = episode.loop(np, step_np, (np.ones(n, np.float32), 0), length)
    assert seen == list(range(length)) and sn == int(sj) == length
    assert yj["total"].shape == (length,) and yn["total"].shape == (n, length)
    for k in ("total", "twice"):
        for trial in range(n):
            np.testing.assert_array_equal(yn[k][trial], np.asarray(yj[k]))
    np.testing.assert_array_equal(tn, np.full(n, float(tj), np.float32))


def test_scan_takes_the_steps_along_axis_0_in_jax_and_axis_1_in_numpy():
    xs = np.arange(12.0, dtype=np.float32).reshape(3, 4)  # [N = 3 trials, T = 4 steps]

    def step(carry, x):
        return carry + x, carry * x

    cj, yj = episode.scan(jnp, step, jnp.float32(0.0), jnp.asarray(xs[1]))
    cn, yn = episode.scan(np, step, np.zeros(3, np.float32), xs)
    np.testing.assert_array_equal(cn[1], np.asarray(cj))
    np.testing.assert_array_equal(yn[1], np.asarray(yj))
    assert yn.shape == (3, 4) and yj.shape == (4,)
    assert episode.scan(np, lambda c, x: (c, None), 0, xs)[1] is None
