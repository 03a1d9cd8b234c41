"""``train(..., in_memory=True)``: the same run without a run directory, for notebooks."""

import os

import numpy as np
import pytest

from pi2jax.strict import ConfigError
from pi2jax.trainer import train

from toyrun import OVERRIDES, config


def test_in_memory_writes_nothing_and_returns_what_a_run_directory_would_hold(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the config's run.out_dir (runs/test_viapoint) is relative
    seen, messages = [], []
    states, history = train(config(n_updates=4), overrides=OVERRIDES, in_memory=True, log=messages.append,
                            progress_fn=lambda u, row: seen.append((u, row["cost_mean"])))
    assert os.listdir(tmp_path) == []
    assert history["update"].tolist() == [0, 1, 2, 3, 4] and history["cost"].shape == (5, 3)
    assert [u for u, _ in seen] == [0, 1, 2, 3, 4]  # update 0 (the initial policy) too
    assert messages[0].startswith("update 0/4") and messages[-1].startswith("done: in memory")
    assert history["cost"][-1].mean() < history["cost"][0].mean()
    assert states.policy.theta.shape == (3, 1, 2, 5) and np.asarray(states.update).tolist() == [4] * 3
    # the same numbers as the run written to disk
    disk_states, disk_history = train(config(n_updates=4), out_dir=tmp_path / "run", overrides=OVERRIDES)
    for k in ("cost", "explore_cost", "goal", "noise_shape"):
        np.testing.assert_array_equal(history[k], disk_history[k], err_msg=k)
    np.testing.assert_array_equal(np.asarray(states.policy.theta), np.asarray(disk_states.policy.theta))


@pytest.mark.parametrize("kw, needle", [
    (dict(resume=True), "no resume"),
    (dict(handle_signals=True), "no handle_signals"),
])
def test_in_memory_takes_nothing_that_needs_files(kw, needle):
    with pytest.raises(ConfigError, match=needle):
        train(config(), in_memory=True, **kw)
