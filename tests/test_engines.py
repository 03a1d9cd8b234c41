"""The engine table (:mod:`pi2jax.engines`): which engine runs a task for each ``run.backend``,
what ``auto`` picks on each platform, the refusals, and an engine added in one call."""

import pytest

from pi2jax import batch, config as config_lib, engines, tasks
from pi2jax.errors import ConfigError

from toyrun import REPO


def test_each_setting_selects_the_engine_the_table_says():
    toy = tasks.make("viapoint")
    grasp = config_lib.build(config_lib.load(f"{REPO}/configs/test_grasp.yaml")).task
    assert engines.select(toy, "auto", "cpu").name == "mjx-jax"  # no C MuJoCo rollout
    assert engines.select(grasp, "auto", "cpu").name == "native"
    assert engines.select(grasp, "auto", "gpu").name == "mjx-jax"
    assert engines.select(grasp, "mjx").name == "mjx-jax" and engines.select(grasp, "native").name == "native"
    with pytest.raises(ConfigError, match="run.backend=native: task 'viapoint' has no C MuJoCo rollout"):
        engines.select(toy, "native")
    with pytest.raises(ConfigError, match="run.backend must be auto or one of"):
        engines.select(toy, "bullet")
    view = batch.backend_task(grasp, "native")
    assert isinstance(view, tasks.TaskView) and view.engine == "native" and view.stages is not None
    assert view.contexts is grasp.contexts and tasks.capabilities(view).success_metric == "success"
    assert not hasattr(view, "scene")  # the view names what it holds: no forwarding of the rest


def test_an_engine_is_added_in_one_call():
    toy = tasks.make("viapoint")
    calls = []

    def view(task):
        calls.append(task)
        return tasks.TaskView(task, task.rollout, "echo")

    engines.register(engines.Backend("echo", "echo", runs=lambda c: c.name == "viapoint",
                                     refusal=lambda c: "viapoint only", auto=lambda c, platform: False, view=view))
    try:
        assert engines.select(toy, "auto").name == "mjx-jax"  # auto never prefers it
        assert batch.backend_task(toy, "echo").engine == "echo" and calls == [toy]
        with pytest.raises(ValueError, match="already registered"):
            engines.register(engines.BACKENDS[-1])
    finally:
        engines.BACKENDS[:] = [b for b in engines.BACKENDS if b.name != "echo"]
