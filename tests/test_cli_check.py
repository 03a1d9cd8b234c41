"""``--check`` (a summary of what a run would do, without compiling or writing),
``--show-config``, ``--list-configs``, ``--version`` and configs named by their name."""

import dataclasses
import os
import subprocess
import sys

import pytest

from pi2jax import cli, compile_cache, config as config_lib
from pi2jax.learner_types import LearnerConfig
from pi2jax.trainer import train

from toyrun import OVERRIDES, REPO, TEST_CONFIG, TRAIN, config


def run_cli(capsys, *argv):
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_check_prints_one_summary_and_writes_nothing(tmp_path, capsys):
    cache, out = tmp_path / "cache", tmp_path / "run"
    status, text, err = run_cli(capsys, TEST_CONFIG, "--check", "--out-dir", out, f"run.cache_dir={cache}",
                                "run.n_sessions=3")
    assert status == 0, err
    lines = dict(line.split("  ", 1) for line in text.splitlines())
    assert [k.strip() for k in lines] == ["config", "task", "sizes", "batch", "memory", "backend", "compile cache",
                                          "run directory"]
    assert "viapoint" in lines["task"] and "P=1 primitives, D=2 dims, B=5 kernels, T=50 steps, C=1 contexts" in text
    assert "S=3 sessions x K=5 trials x C=1 contexts = 15 trials per update" in text
    assert "at least" in lines["memory"] and "available" in lines["memory"]
    assert "mjx" in lines["backend"] and "JAX on cpu" in lines["backend"]
    assert f"on: {compile_cache.active_dir() or cache}" in text  # a cache the process already has wins
    assert f"{out}: new" in text
    assert not out.exists() and not cache.exists()  # nothing written, not even the cache


def test_check_needs_no_run_directory(capsys):
    status, text, err = run_cli(capsys, TEST_CONFIG, "--check", "run.out_dir=null", "--no-cache")
    assert status == 0, err
    assert "not set (run.out_dir is null)" in text and "compile cache" in text


def test_check_of_an_existing_run_counts_its_checkpoints_and_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    train(config(n_updates=2, checkpoint_every=1), out_dir=out, overrides=OVERRIDES)
    status, text, err = run_cli(capsys, TEST_CONFIG, "--check", "--out-dir", out)
    assert status == 2
    assert "an existing run (2 checkpoints, latest update 2); a new run would be refused" in text
    assert len(err.strip().splitlines()) == 1 and "--resume" in err and "--overwrite" in err
    status, text, _ = run_cli(capsys, TEST_CONFIG, "--check", "--out-dir", out, "--overwrite")
    assert status == 0 and "--overwrite replaces it" in text


def test_a_config_can_be_named_by_its_installed_name(capsys):
    configs = cli.packaged_configs()
    assert {"grasp_x", "test_viapoint", "viapoint"} <= set(configs)
    assert os.path.samefile(configs["test_viapoint"], TEST_CONFIG)
    status, text, _ = run_cli(capsys, "--list-configs")
    assert status == 0 and any(line.split()[0] == "grasp_x" for line in text.splitlines())
    status, text, err = run_cli(capsys, "test_viapoint", "--check", "run.out_dir=null")
    assert status == 0 and "test_viapoint: 6 updates" in text, err


def test_show_config_gives_every_field_its_value_default_and_meaning(capsys):
    status, text, err = run_cli(capsys, "--show-config", TEST_CONFIG)
    assert status == 0, err
    assert "learner.n_trials: 5   (default: 10)" in text
    assert "K, new exploratory parameter sets per update." in text
    assert "env.n_basis: 5   (default: 10)" in text and "B kernels per dimension." in text
    assert "run.n_updates: 6   (default: 50)" in text and "exploration.shape_noise: [20.0]" in text
    for section, cls in (("learner", config_lib.LearnerSection), ("run", config_lib.RunConfig),
                         ("exploration", config_lib.ExplorationConfig)):
        for f in dataclasses.fields(cls):
            assert f"  {section}.{f.name}: " in text, (section, f.name)
    assert "(not documented)" not in text


def test_show_config_of_a_task_lists_its_defaults(capsys):
    status, text, err = run_cli(capsys, "--show-config", "goal_target")
    assert status == 0, err
    assert "env.target: [0.7, 1.3]" in text  # the preset's default
    assert "exploration.shape_noise: (required)" in text and "1 for this task" in text
    status, text, _ = run_cli(capsys, "--show-config", "goal_target", "env.target_weight=3.0")
    assert status == 0 and "env.target_weight: 3.0   (default: 10.0)" in text
    status, _, err = run_cli(capsys, "--show-config", "no_such_thing")
    assert status == 2 and len(err.strip().splitlines()) == 1 and "no_such_thing" in err


def test_every_config_field_is_documented():
    docs = cli._attribute_docs(LearnerConfig)
    assert all(f.name in docs for f in dataclasses.fields(config_lib.LearnerSection))
    for cls in (config_lib.RunConfig, config_lib.ExplorationConfig, config_lib.ExperimentConfig):
        docs = cli._attribute_docs(cls)
        assert all(docs.get(f.name) for f in dataclasses.fields(cls)), cls


@pytest.mark.slow
def test_version_and_check_from_the_command_line():
    res = subprocess.run([sys.executable, TRAIN, "--version"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    names = [line.split()[0] for line in res.stdout.splitlines()]
    assert names == ["pi2jax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "python"]
    res = subprocess.run([sys.executable, TRAIN, "--check", "configs/grasp_x.yaml"], cwd=REPO, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode in (0, 2), res.stderr
    assert res.stdout.splitlines()[0].startswith("config ")  # only the summary: MJX's import notice dropped
    assert "S=3 sessions x K=2 trials x C=5 contexts = 30 trials per update" in res.stdout
    assert "D=11 dims" in res.stdout and "native (C MuJoCo" in res.stdout
    res = subprocess.run([sys.executable, TRAIN, "--help"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert all(flag in res.stdout for flag in ("--check", "--show-config", "--list-configs", "--version", "meta.json"))


def test_check_prints_the_zero_amplitude_warning(tmp_path, capsys):
    """reach_obstacle's y starts and ends at 0: under amplitude scaling its shape noise is wasted."""
    from pi2jax import tasks
    from pi2jax.tasks import toy

    tasks.register("reach_obstacle", toy.reach_obstacle)
    cfg = tmp_path / "reach.yaml"
    cfg.write_text("name: reach\nenv: {name: reach_obstacle}\nexploration: {shape_noise: [20.0]}\n"
                   "run: {n_updates: 2, n_sessions: 1}\n")
    status, text, err = run_cli(capsys, cfg, "--check", "--no-cache")
    assert status == 0, err
    assert text.splitlines()[-1].startswith("warning: env.dmp_scaling: amplitude (the default, Eq. 2)")
    assert "point position y" in text and "state none" in text
    status, text, err = run_cli(capsys, cfg, "--check", "--no-cache", "env.dmp_scaling=none")
    assert status == 0, err
    assert "warning" not in text
