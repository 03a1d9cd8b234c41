"""Finding tasks by name: entry points, no import side effects, no shadowing by a user's
own ``envs`` package."""

import os
import subprocess
import sys

import pytest

from pi2jax import tasks
from pi2jax.tasks import toy

TOY = ("goal_target", "two_primitives", "viapoint")


def _python(code: str, cwd, repo_root):
    """Run ``code`` in a fresh interpreter in ``cwd``, with this checkout's pi2jax first."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(repo_root), os.environ.get("PYTHONPATH")])))
    res = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout


def test_names_list_every_task_without_importing_one(tmp_path, repo_root):
    out = _python(
        "import sys; from pi2jax import tasks; print(','.join(tasks.names()));"
        "loaded = [m for m in sys.modules if m.startswith(('pi2jax.tasks.toy', 'pi2jax_envs', 'envs', 'mujoco'))];"
        "assert not loaded, loaded",
        tmp_path,
        repo_root,
    )
    assert set(out.strip().split(",")) >= {*TOY, "grasp", "pickplace"}


def test_toy_task_needs_no_physics(tmp_path, repo_root):
    """A toy run imports neither MuJoCo nor MJX."""
    _python(
        "import pi2jax, sys; from pi2jax import tasks; tasks.make('viapoint'); "
        "assert 'mujoco' not in sys.modules and 'pi2jax_envs' not in sys.modules",
        tmp_path,
        repo_root,
    )


@pytest.mark.parametrize("name", TOY)
def test_toy_entry_points_build_their_preset(name):
    task = tasks.make(name, {"n_basis": 7})
    assert isinstance(task, toy.PointTask) and isinstance(task, tasks.Task)
    assert task.name == name and task.dmp.n_basis == 7
    assert task.config == toy.make(name, {"n_basis": 7}).config


def test_unknown_task_names_a_close_match():
    with pytest.raises(ValueError, match=r"unknown task 'viapiont'; did you mean 'viapoint'\?"):
        tasks.make("viapiont")


def test_register_offers_a_task_for_this_process():
    tasks.register("test_tasks_point", lambda overrides: toy.make("viapoint", overrides))
    assert "test_tasks_point" in tasks.names()
    assert tasks.make("test_tasks_point", {"via_weight": 2.0}).config.via_weight == 2.0


@pytest.mark.slow
def test_user_envs_package_does_not_shadow_the_environments(tmp_path, repo_root):
    """In a directory with its own ``envs`` package, ``grasp`` is still the project's."""
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "__init__.py").write_text("raise ImportError('the user envs package was imported')\n")
    out = _python(
        "import sys; from pi2jax import tasks; t = tasks.make('grasp');"
        "assert 'envs' not in sys.modules, sys.modules['envs'];"
        "print(type(t).__module__, t.name, t.n_primitives)",
        tmp_path,
        repo_root,
    )
    module, name, n_primitives = out.splitlines()[-1].split()  # MJX may print warnings first
    assert module.startswith("pi2jax_envs.") and name == "grasp" and n_primitives == "1"
