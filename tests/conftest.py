"""Shared fixtures (x64, keys, paths) and the test tiers.

Tiers (markers in pyproject.toml): ``python3 -m pytest -m "not slow and not medium"`` is
the fast tier (equations, configs, run directories, the toy trainer); ``-m "not slow"`` adds
the ``medium`` tests (learner jit / vmap / loop sweeps, C MuJoCo parity, toy studies) and is
the README's test command; ``-m slow`` is the rest (compiled MJX, train.py subprocesses,
sharding, the repeated variants of a sweep), which ``.ci/run`` runs after it; ``-m
very_slow`` selects the tests too slow for any of these (they are skipped unless the marker
expression names them).
"""

import os
import sys
from pathlib import Path

# The XLA flags the command line runs with (pi2jax/xla_flags.py: a CPU scheduler that hangs
# on big MJX batches, slower compiles), before JAX starts; flags already in XLA_FLAGS win.
# ``import pi2jax`` itself leaves XLA_FLAGS alone. Train.py subprocesses inherit them.
from pi2jax import xla_flags

xla_flags.apply()

import jax  # noqa: E402
import pytest  # noqa: E402

# tests import the reference transcription as a plain module
sys.path.insert(0, os.path.dirname(__file__))

REPO = Path(__file__).resolve().parent.parent


def pytest_configure(config):
    """Keep compiled XLA programs between runs in pytest's cache folder (``.pytest_cache``),
    unless the user chose a compilation cache or runs with ``-p no:cacheprovider``: a
    second run of the fast tier then spends seconds, not a minute, compiling."""
    cache = getattr(config, "cache", None)
    if cache is None or os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
        return
    jax.config.update("jax_compilation_cache_dir", str(cache.mkdir("jax-compilation")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def pytest_collection_modifyitems(config, items):
    if "very_slow" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="very slow: select it with -m very_slow")
    for item in items:
        if "very_slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def x64():
    """float64 for the duration of a test (``pytestmark = pytest.mark.usefixtures("x64")``)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def key():
    """A fixed PRNG key; split it for each consumer."""
    return jax.random.key(0)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (train.py, configs/)."""
    return REPO


@pytest.fixture(scope="session")
def configs_dir() -> Path:
    """The experiment configs of the repository."""
    return REPO / "configs"


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished toy run (``toyrun.start``), trained once per test module that uses it."""
    from toyrun import start

    out = tmp_path_factory.mktemp("finished") / "run"
    start(out)
    return out


@pytest.fixture
def copy(finished, tmp_path):
    """A copy of :func:`finished` for one test to change."""
    import shutil

    out = tmp_path / "run"
    shutil.copytree(finished, out)
    return out


@pytest.fixture
def outside(tmp_path):
    """A directory outside the run, with a file and folders named like checkpoint steps,
    that must survive whatever is done to the run."""
    d = tmp_path / "outside"
    d.mkdir()
    (d / "data.txt").write_text("IMPORTANT DATA\n")
    for n in ("3", "6", "12"):
        (d / n).mkdir()
        (d / n / "keep.txt").write_text(n)
    return d


@pytest.fixture
def figures(monkeypatch):
    """(file name, figure) of every figure passed to ``pi2jax.plots.save`` (which still writes it)."""
    from pi2jax import plots

    seen = []
    real = plots.save

    def save(fig, path, dpi=100):
        seen.append((os.path.basename(path), fig))
        return real(fig, path, dpi)

    monkeypatch.setattr(plots, "save", save)
    return seen
