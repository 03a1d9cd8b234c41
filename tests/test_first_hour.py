"""The traps of a first hour with pi2jax, one test each: the flagship
config's warning, resuming with another task's config, the silent library traps of
``LearnerConfig``, and the command line's rough edges. Toy tasks only, except the grasp
configs' warning (built, never compiled)."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

import toyrun
from pi2jax import cli, config as config_lib, dmp, evaluate, render, strict, tasks
from pi2jax.learner_types import LearnerConfig
from pi2jax.strict import ConfigError
from pi2jax.tasks import toy
from pi2jax.trainer import check_run, train

REPO = toyrun.REPO
GRASP_CONFIGS = ("grasp_x", "grasp_x_k5", "grasp_y", "test_grasp")

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


def run_cli(capsys, *argv):
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    """A finished tiny via-point run (seconds)."""
    out = tmp_path_factory.mktemp("first_hour") / "viapoint"
    train(toyrun.config(n_updates=2, checkpoint_every=1), out_dir=out, overrides=toyrun.OVERRIDES)
    return str(out)


# ------------------------------------------------------------------ 1. the flagship's warning


@pytest.mark.parametrize("name", GRASP_CONFIGS)
def test_grasp_configs_state_their_dmp_scaling_and_print_no_warning(name):
    """The paper's setup (Eq. 2's (g - x0) factor) stated in the config is not warned about."""
    cfg = config_lib.load(os.path.join(REPO, "configs", f"{name}.yaml"))
    assert cfg.env.get("dmp_scaling") == "amplitude"
    assert config_lib.build(cfg).warnings == ()


def test_defaulted_dmp_scaling_warns_in_one_short_line_and_stating_it_silences_it(tmp_path):
    data = yaml.safe_load(open(os.path.join(REPO, "configs", "two_primitives_goal.yaml")))
    data["env"].pop("dmp_scaling", None)
    data["run"].update(n_updates=1, n_sessions=1)
    report = check_run(data, tmp_path / "run", overrides=["run.cache_dir=null"])
    (line,) = report["warnings"]
    assert line.startswith("warning: ") and "\n" not in line and len(line) <= 240, (len(line), line)
    assert "env.dmp_scaling" in line and "point position y" in line and "none" in line
    stated = check_run(data, tmp_path / "run", overrides=["run.cache_dir=null", "env.dmp_scaling=amplitude"])
    assert stated["warnings"] == []


# ------------------------------------------------------------------ 2. resume with another config


def test_resume_with_another_tasks_config_names_both_tasks_first(toy_run):
    other = toyrun.config()
    other["env"] = {"name": "goal_target", "n_basis": 5, "dt": 0.02}
    other["exploration"] = {"shape_noise": [20.0], "goal_noise": [0.1]}  # differs too: not named first
    with pytest.raises(ConfigError) as e:
        train(other, out_dir=toy_run, resume=True)
    msg = str(e.value)
    assert "\n" not in msg and "env.name" in msg
    assert "'viapoint'" in msg and "'goal_target'" in msg
    assert "goal_noise" not in msg and "noise groups" not in msg, msg


def test_resume_with_a_config_of_another_shape_names_the_shape_first(toy_run):
    other = toyrun.config()
    other["env"]["n_basis"] = 7
    other["exploration"] = {"shape_noise": [10.0]}
    with pytest.raises(ConfigError) as e:
        train(other, out_dir=toy_run, resume=True, overrides=toyrun.OVERRIDES)
    msg = str(e.value)
    assert "n_basis (B): 5 -> 7" in msg and "exploration" not in msg, msg


# ------------------------------------------------------------------ 3. library traps

DMP = dmp.DmpConfig(n_dims=2, n_basis=5)


def test_eliteness_beside_a_temperature_is_refused_not_ignored():
    with pytest.raises(ValueError, match=r"eliteness=5.0 .*temperature=2.0"):
        LearnerConfig(dmp=DMP, eliteness=5.0, temperature=2.0)
    cfg = LearnerConfig(dmp=DMP, temperature=2.0)  # eliteness at its default: nothing to ignore
    with pytest.raises(ValueError, match="temperature"):  # a sweep of h under a fixed lambda
        jax.vmap(lambda h: dataclasses.replace(cfg, eliteness=h).temperature)(jnp.array([1.0, 5.0]))
    with pytest.raises(ConfigError, match="learner.*eliteness"):
        config_lib.load(toyrun.TEST_CONFIG, ["learner.eliteness=5.0", "learner.temperature=2.0"])
    # a jitted config with a temperature still passes through (both fields traced: no sweep of h)
    assert float(jax.jit(lambda c: dataclasses.replace(c, n_trials=3).temperature)(cfg)) == 2.0


def test_equal_values_of_any_scalar_type_share_one_program():
    f = jax.jit(lambda c: c.eliteness * c.control_cost + c.decay)
    for h in (5.0, 5, np.float64(5.0), np.float32(5.0), jnp.float32(5.0), jnp.asarray(5.0)):
        f(LearnerConfig(dmp=DMP, eliteness=h, control_cost=jnp.float32(1.0), decay=np.float32(0.5)))
    assert f._cache_size() == 1
    assert hash(LearnerConfig(dmp=DMP, eliteness=jnp.float32(5.0))) == hash(LearnerConfig(dmp=DMP, eliteness=5.0))


def test_tracing_a_static_field_says_it_is_static():
    with pytest.raises(ValueError) as e:
        jax.vmap(lambda k: LearnerConfig(dmp=DMP, n_trials=k).eliteness)(jnp.array([2, 3]))
    msg = str(e.value)
    assert "n_trials" in msg and "static" in msg and "VmapTracer" not in msg, msg


# ------------------------------------------------------------------ 4. the command line


def test_help_usage_names_evaluate_render_and_report(capsys):
    status, out, _ = run_cli(capsys, "--help")
    assert status == 0
    usage = out.split("\n\n")[0]
    assert all(flag in usage for flag in ("--evaluate", "--render", "--report")), usage


def test_show_config_prints_no_rst_markup():
    text = cli.show_config("test_viapoint")
    assert "``" not in text and ":class:" not in text and ":func:" not in text
    assert '`"amplitude"` (Eq. 2\'s `(g - x0)`)' in text and "a named `Schedule`" in text


def test_evaluate_of_a_config_file_says_it_is_one(capsys):
    path = os.path.join(REPO, "configs", "test_viapoint.yaml")
    status, _, err = run_cli(capsys, "--evaluate", path)
    assert status == 2
    assert "Not a directory" not in err and "is a config file, not a run directory" in err, err
    assert f"train.py {path}" in err and "--evaluate RUN_DIR" in err


def test_mistyped_config_name_suggests_the_closest(capsys):
    status, _, err = run_cli(capsys, "--check", "grasp_xx")
    assert status == 2 and "did you mean 'grasp_x'" in err, err


@dataclasses.dataclass(frozen=True)
class OffsetConfig(toy.PointConfig):
    """The via-point task with contexts: ``offsets`` (m), one context each (ignored by the cost)."""

    offsets: tuple[float, ...] = (-0.05, 0.0, 0.05)


def _offset_task(overrides):
    task = toy.PointTask(strict.from_dict(OffsetConfig, dict(overrides), "env"), "viapoint_offsets")
    task.contexts = jnp.asarray(task.config.offsets, jnp.float32)[:, None]
    return task


@pytest.mark.medium
def test_evaluate_outside_the_trained_contexts_warns(tmp_path):
    tasks.register("viapoint_offsets", _offset_task)
    data = toyrun.config(n_updates=1, plots=False)
    data["env"]["name"] = "viapoint_offsets"
    run = tmp_path / "run"
    train(data, out_dir=run)
    far = evaluate.evaluate_run(run, ["env.offsets=[0.5]"], write=False)
    (note,) = [n for n in far["notes"] if "trained" in n]
    assert "\n" not in note and "env.offsets=[0.5]" in note and "0.5" in note and "0.05" in note, note
    inside = evaluate.evaluate_run(run, ["env.offsets=[0.02, -0.05]"], write=False)
    assert not [n for n in inside["notes"] if "trained" in n]


def test_render_skips_the_mjx_evaluation_on_a_cpu_unless_asked(toy_run, monkeypatch, capsys):
    got = []
    monkeypatch.setattr(render, "render_run", lambda *a, **k: got.append(k["mjx"]) or {})
    for argv in ([toy_run], [toy_run, "--mjx"], [toy_run, "--no-mjx"]):
        assert render.main(argv) == 0
    cpu = jax.default_backend() == "cpu"
    assert got == [not cpu, True, False]
    assert "--mjx" in capsys.readouterr().out or not cpu


def test_render_install_hint_keeps_the_constraints(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "imageio", None)
    with pytest.raises(render.RenderError) as e:
        render._encoder()
    assert 'pip install -e ".[render]" -c constraints.txt' in str(e.value)
    assert '".[render]" -c constraints.txt' in render.HELP.replace("\n", " ")
