"""The persistent compilation cache is on by default (``run.cache_dir: auto``), never
replaces a cache the process already chose, and makes a second run of the same config
compile nothing."""

import os
import re
import subprocess
import sys

import jax
import pytest

from pi2jax import compile_cache, config as config_lib
from pi2jax.strict import ConfigError

from toyrun import REPO, TEST_CONFIG, TRAIN

pytestmark = pytest.mark.medium


def test_auto_is_under_the_users_cache_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compile_cache.resolve("auto") == str(tmp_path / "pi2jax" / "xla")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert compile_cache.resolve("auto") == os.path.join(os.path.expanduser("~"), ".cache", "pi2jax", "xla")
    assert compile_cache.resolve(None) is None
    assert compile_cache.resolve("~/x") == os.path.join(os.path.expanduser("~"), "x")


def test_on_by_default_and_refusing_empty_paths():
    assert config_lib.load(TEST_CONFIG).run.cache_dir == "auto"
    assert config_lib.load(TEST_CONFIG, ["run.cache_dir=null"]).run.cache_dir is None
    for bad in ("''", "' '"):
        with pytest.raises(ConfigError, match="run.cache_dir"):
            config_lib.load(TEST_CONFIG, [f"run.cache_dir={bad}"])


def test_a_cache_chosen_before_is_kept(tmp_path):
    chosen = compile_cache.active_dir()
    if chosen is None:  # pytest ran with -p no:cacheprovider: choose one, as a harness would
        jax.config.update("jax_compilation_cache_dir", str(tmp_path / "chosen"))
        chosen = str(tmp_path / "chosen")
    assert compile_cache.enable(str(tmp_path / "other")) == chosen
    assert jax.config.jax_compilation_cache_dir == chosen and not (tmp_path / "other").exists()


@pytest.mark.slow  # two train.py processes
def test_a_second_run_of_the_same_config_compiles_nothing(tmp_path):
    cache = tmp_path / "xla"
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}

    def run(name):
        subprocess.run([sys.executable, TRAIN, TEST_CONFIG, "--out-dir", str(tmp_path / name), "--quiet",
                        f"run.cache_dir={cache}"], cwd=REPO, env=env, check=True, capture_output=True)
        return sorted(n for n in os.listdir(cache) if n.endswith("-cache"))

    first = run("a")
    assert first  # the programs of the run are kept
    assert run("b") == first  # and the second run adds none: it compiled nothing


@pytest.mark.slow  # two grasp traces, C MuJoCo and MJX (a long trace)
@pytest.mark.parametrize("backend", ["native", "mjx"])
def test_grasp_along_x_and_y_is_one_program(backend):
    """The axis and offsets are data (the contexts argument), not constants of the program."""
    from pi2jax import batch

    texts = []
    # x is lowered twice: a first lowering in a process differs from later ones (JAX shares
    # private functions such as isclose between the programs it has lowered); a train.py
    # run of x and one of y are fresh processes with the same history, so here y is
    # compared with x lowered after the same history
    for over in (["env.axis=x"], ["env.axis=x"], ["env.axis=y", "env.offsets=[-0.05,0.0,0.05,0.01,0.02]"]):
        exp = config_lib.build(config_lib.load(f"{REPO}/configs/test_grasp.yaml", [*over, f"run.backend={backend}"]))
        fns = batch.batched(batch.backend_task(exp.task, backend), exp.learner, exp.policy, exp.noise, 2)
        states = jax.eval_shape(fns.init, 0)
        texts.append(fns.programs["update"].lower(states, fns.contexts, fns.params).as_text())
    # and the numbers JAX gives private functions (@_take_55) count what it lowered before
    texts = [re.sub(r"@([A-Za-z_][\w.]*?)_\d+\b", r"@\1", t) for t in texts]
    assert texts[1] == texts[2]


def test_no_cache_flag_is_the_null_override():
    from pi2jax import cli

    _, config, overrides = cli.parse_args([TEST_CONFIG, "run.n_updates=2", "--no-cache"])
    assert config == TEST_CONFIG and overrides == ["run.n_updates=2", "run.cache_dir=null"]
    assert config_lib.load(config, overrides).run.cache_dir is None
