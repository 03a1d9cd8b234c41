"""run.loggers: the rows of metrics.jsonl also go to TensorBoard (read back from the event
files) and W&B (only where wandb is installed); a resume extends them; an unknown name and a
missing package are refused in one line."""

import glob
import json
import os
import struct
import sys

import numpy as np
import pytest

from pi2jax import config as config_lib
from pi2jax import loggers, resume, run_dir, trainer
from pi2jax.strict import ConfigError
from toyrun import OVERRIDES, config

TB = OVERRIDES + ["run.loggers=[tensorboard]"]


def _events(path):
    """The Event protos of one TFRecord file: 8-byte length, 4-byte crc, data, 4-byte crc."""
    from tensorboardX.proto.event_pb2 import Event

    out = []
    with open(path, "rb") as f:
        data = f.read()
    i = 0
    while i < len(data):
        (n,) = struct.unpack("<Q", data[i:i + 8])
        event = Event()
        event.ParseFromString(data[i + 12:i + 12 + n])
        out.append(event)
        i += 12 + n + 4
    return out


def _scalars(run, tag):
    """{step: value} of ``tag`` over the event files of ``run``, as TensorBoard shows them: in
    the order of the files' names, a session's restart (SessionLog START) hides the steps
    logged from it on by earlier files."""
    from tensorboardX.proto.event_pb2 import SessionLog

    files = sorted(glob.glob(os.path.join(run, "tensorboard", "events.out.tfevents.*")))
    assert files, os.listdir(run)
    seen = {}
    for path in files:
        for e in _events(path):
            if e.HasField("session_log") and e.session_log.status == SessionLog.START:
                seen = {s: v for s, v in seen.items() if s < e.step}
            for v in e.summary.value:
                if v.tag == tag:
                    seen[e.step] = v.simple_value
    return dict(sorted(seen.items())), files


def _cost_means(run):
    with open(os.path.join(run, "metrics.jsonl")) as f:
        return {r["update"]: r["cost_mean"] for r in map(json.loads, f)}


@pytest.mark.medium
def test_tensorboard_gets_the_rows_of_metrics_and_a_resume_extends_them(tmp_path):
    pytest.importorskip("tensorboardX")
    out = str(tmp_path / "run")
    trainer.train(config(n_updates=4, checkpoint_every=2), out_dir=out, overrides=TB)
    logged, files = _scalars(out, "cost/mean")
    want = _cost_means(out)
    assert sorted(logged) == sorted(want) == [0, 1, 2, 3, 4] and len(files) == 1
    np.testing.assert_allclose([logged[u] for u in want], list(want.values()), rtol=1e-6)  # float32 scalars
    comps, _ = _scalars(out, "components/via")
    assert sorted(comps) == [0, 1, 2, 3, 4]
    assert run_dir.RunDir(out).why_not_a_run() is None  # tensorboard/ is a run's own entry

    # resume extends; the rows of updates after the checkpoint resumed from are logged again
    trainer.train(None, out_dir=out, resume=True, overrides=["run.n_updates=6"])
    logged, files = _scalars(out, "cost/mean")
    want = _cost_means(out)
    assert sorted(logged) == sorted(want) == list(range(7)) and len(files) == 2
    np.testing.assert_allclose([logged[u] for u in want], list(want.values()), rtol=1e-6)
    starts = [e.step for e in _events(files[1]) if e.HasField("session_log")]
    assert starts == [5]  # the resumed session's first update: what it logs from there on wins


def test_loggers_are_free_on_resume_and_off_by_default(tmp_path):
    pytest.importorskip("tensorboardX")
    assert "run.loggers" in resume.FREE
    assert config_lib.RunConfig().loggers == ()
    out = str(tmp_path / "run")
    trainer.train(config(n_updates=2, checkpoint_every=2), out_dir=out, overrides=OVERRIDES)
    assert not os.path.exists(os.path.join(out, "tensorboard"))
    trainer.train(None, out_dir=out, resume=True, overrides=["run.n_updates=3", "run.loggers=[tensorboard]"])
    logged, _ = _scalars(out, "cost/mean")
    assert sorted(logged) == [3]


@pytest.mark.parametrize("value, match", [
    ("[tensorbord]", r"run\.loggers\[0\]: 'tensorbord' is not a logger; run\.loggers takes \['tensorboard', 'wandb'\]"),
    ("[tensorboard,tensorboard]", r"run\.loggers names a logger twice"),
    ("tensorboard", r"run\.loggers: expected a list"),
    ("[3]", r"run\.loggers\[0\]: expected a string"),
])
def test_a_bad_logger_is_refused_naming_the_field(tmp_path, value, match):
    with pytest.raises(ConfigError, match=match) as e:
        trainer.validate(config(), out_dir=str(tmp_path / "run"), overrides=[f"run.loggers={value}"])
    assert "\n" not in str(e.value)
    assert not os.path.exists(tmp_path / "run")


@pytest.mark.parametrize("name, module", [("tensorboard", "tensorboardX"), ("wandb", "wandb")])
def test_a_missing_package_is_refused_naming_the_extra(tmp_path, monkeypatch, name, module):
    monkeypatch.setitem(sys.modules, module, None)  # import fails, find_spec finds nothing
    with pytest.raises(ConfigError) as e:
        trainer.validate(config(), out_dir=str(tmp_path / "run"), overrides=[f"run.loggers=[{name}]"])
    msg = str(e.value)
    assert "\n" not in msg and "run.loggers" in msg and f'pip install -e ".[{name}]" -c constraints.txt' in msg
    with pytest.raises(ConfigError, match=rf"\.\[{name}\]"):  # --check too
        trainer.check_run(config(), overrides=[f"run.loggers=[{name}]"])
    with pytest.raises(ConfigError, match=rf"\.\[{name}\]"):
        loggers.make_loggers([name], str(tmp_path))


def test_in_memory_refuses_loggers():
    with pytest.raises(ConfigError, match="in_memory=True"):
        trainer.train(config(), overrides=TB, in_memory=True)


def test_scalars_of_a_row_have_stable_tags():
    assert set(loggers.LOGGERS) == set(config_lib.LOGGER_NAMES)
    row = {"update": 1, "cost_mean": 2.0, "cost_std": 0.5, "cost": [1.5, 2.5], "components": {"via": [1.0, 3.0]},
           "explore_cost": [[1.0, 2.0], [3.0, 4.0]], "noise_shape": [[20.0, 10.0]], "noise_goal": [[0.0, 0.0]],
           "update_time": 0.1, "elapsed": 3.0}
    assert loggers.scalars(row) == {
        "cost/mean": 2.0, "cost/std": 0.5, "components/via": 2.0, "explore_cost/mean": 2.5,
        "noise/shape/0_0": 20.0, "noise/shape/0_1": 10.0, "noise/goal/0_0": 0.0, "noise/goal/0_1": 0.0,
        "time/update": 0.1, "time/elapsed": 3.0}
    first = loggers.scalars({**row, "update_time": None, "explore_cost": None})
    assert "time/update" not in first and "explore_cost/mean" not in first


def test_wandb_logs_offline_into_the_run_directory(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    out = str(tmp_path / "run")
    trainer.train(config(n_updates=2, checkpoint_every=2), out_dir=out, overrides=OVERRIDES + ["run.loggers=[wandb]"])
    runs = glob.glob(os.path.join(out, "wandb", "offline-run-*"))
    assert len(runs) == 1, os.listdir(os.path.join(out, "wandb"))
    assert run_dir.RunDir(out).why_not_a_run() is None
