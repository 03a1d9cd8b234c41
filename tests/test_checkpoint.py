"""Orbax checkpoints of the batched learner state: bitwise round trip, partial saves."""

import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import dmp, learner
from pi2jax.checkpoint import CheckpointError, Checkpoints, from_arrays, to_arrays
from pi2jax.exploration import Noise
from pi2jax.batch import init_sessions

# orbax's event-loop threads may report errors at exit after a failed save / restore
pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


@pytest.fixture(scope="module")
def states():
    """A batched state [S=3] with a non-empty trial buffer (reuse best) and typed keys."""
    cfg = learner.LearnerConfig(dmp=dmp.DmpConfig(n_dims=2, n_basis=4, dt=0.1), n_trials=4, reuse="best", n_reuse=2)
    policy = learner.Policy(theta=jnp.ones((1, 2, 4)), goal=jnp.ones((1, 2)))
    noise = Noise(shape=jnp.full((1, 2), 3.0), goal=jnp.full((1, 2), 0.1))
    s = init_sessions(jax.random.key(7), policy, noise, cfg, 3)

    def one(state):  # one update with made-up costs, so the buffer holds trials
        samples, state = learner.ask(state, cfg)
        imm = jnp.sum(samples.policy.theta**2, axis=(2, 3))[:, :, None] * jnp.ones((1, 1, cfg.dmp.n_steps))
        return learner.tell(state, samples, learner.Costs(imm, jnp.zeros((4, 1))), cfg)

    return jax.jit(jax.vmap(one))(s)


def assert_bitwise(a, b):
    fa, fb = to_arrays(a), to_arrays(b)
    assert fa.keys() == fb.keys()
    for k in fa:
        assert fa[k].dtype == fb[k].dtype and fa[k].shape == fb[k].shape, k
        assert fa[k].tobytes() == fb[k].tobytes(), k


def test_round_trip_bitwise(tmp_path, states):
    assert bool(states.buffer.valid.any())
    with Checkpoints(tmp_path / "ck") as ck:
        ck.save(3, states, {"name": "x"})
        restored, cfg = ck.restore(3, states)
    assert cfg == {"name": "x"}
    assert_bitwise(restored, states)
    assert jax.dtypes.issubdtype(restored.key.dtype, jax.dtypes.prng_key)
    # the restored keys draw the same numbers
    same = jax.vmap(lambda k: jax.random.normal(k, (3,)))
    np.testing.assert_array_equal(same(restored.key), same(states.key))


def test_raw_uint32_keys_and_empty_leaves(tmp_path):
    tree = {"key": jax.random.PRNGKey(3), "empty": np.zeros((0, 5), np.float32), "x": np.arange(3.0)}
    with Checkpoints(tmp_path / "ck") as ck:
        ck.save(0, tree, {})
        out, _ = ck.restore(0, tree)
    assert out["key"].dtype == jnp.uint32 and out["empty"].shape == (0, 5)
    np.testing.assert_array_equal(out["key"], tree["key"])


def test_keeps_latest_and_lists_steps(tmp_path, states):
    with Checkpoints(tmp_path / "ck", keep=2) as ck:
        for s in (0, 2, 4, 5):
            ck.save(s, states, {})
        assert ck.steps() == [4, 5] and ck.latest() == 5


def test_no_device_sharding_stored(tmp_path, states):
    """Arrays are stored as plain numpy (no sharding), so a GPU checkpoint restores on CPU."""
    with Checkpoints(tmp_path / "ck") as ck:
        ck.save(1, states, {})
        meta = ck._manager.item_metadata(1)
    for name, m in dict(meta.state.tree).items():
        assert getattr(m, "sharding", None) is None, name


def test_partial_checkpoints_are_ignored_and_do_not_block_saves(tmp_path, states):
    d = tmp_path / "ck"
    with Checkpoints(d) as ck:
        ck.save(2, states, {"step": 2})
    # what a run killed mid-save leaves: temporary dirs, for a later step and for step 2 itself
    for name in ("4.orbax-checkpoint-tmp-1700000000000", "2.orbax-checkpoint-tmp-1700000000001"):
        shutil.copytree(d / "2", d / name)
        os.remove(d / name / "state" / "manifest.ocdbt")
    with Checkpoints(d) as ck:
        assert ck.steps() == [2] and ck.latest() == 2
        restored, cfg = ck.restore(2, states)
        assert cfg == {"step": 2}
        assert_bitwise(restored, states)
        ck.save(4, states, {"step": 4})  # the step of the stale partial save
        assert ck.steps() == [2, 4]
        assert ck.restore(4, states)[1] == {"step": 4}
    with Checkpoints(d) as ck:
        assert ck.latest() == 4


def test_damaged_checkpoint_names_the_step(tmp_path, states):
    d = tmp_path / "ck"
    with Checkpoints(d) as ck:
        ck.save(6, states, {})
    shutil.rmtree(d / "6" / "state" / "ocdbt.process_0")
    os.remove(d / "6" / "state" / "manifest.ocdbt")
    with Checkpoints(d) as ck, pytest.raises(CheckpointError, match="step 6"):
        ck.restore(6, states)


def test_mismatching_template_names_the_entry(states):
    arrays = to_arrays(states)
    wrong = states._replace(policy=states.policy._replace(theta=jnp.zeros((3, 1, 2, 5))))
    with pytest.raises(CheckpointError, match="policy.theta"):
        from_arrays(arrays, wrong)
    with pytest.raises(CheckpointError, match="lacks"):
        from_arrays({k: v for k, v in arrays.items() if k != "update"}, states)


def test_failed_save_raises(tmp_path, states):
    d = tmp_path / "ck"
    ck = Checkpoints(d)
    shutil.rmtree(d)
    d.write_text("not a directory")  # every write under it fails, also as root
    try:
        with pytest.raises(CheckpointError, match="step 1"):
            ck.save(1, states, {})
    finally:
        ck.close()
