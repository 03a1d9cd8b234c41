"""JAX's persistent compilation cache, on by default (``run.cache_dir``).

Compiling the batched update takes seconds to a minute and the programs of a config do
not change between runs, so every run, evaluation and test keeps them on disk: a second
run of the same config loads them instead of compiling (``bench/bench_startup.py`` shows
it). The cache belongs to the process: the first choice wins, and one made before pi2jax
(``JAX_COMPILATION_CACHE_DIR``, ``jax.config.update``, a test harness) is never replaced.

MuJoCo Warp (``env.impl=warp``) compiles its kernels on first use (over a minute on a GPU)
and keeps them in its own kernel cache; :func:`enable` puts that cache beside JAX's
(:func:`warp_dir`: ``<cache>-warp``) through ``WARP_CACHE_PATH``, which Warp reads when it
starts, unless the process has set one. Nothing imports Warp here.
"""

from __future__ import annotations

import os

import jax

__all__ = ["default_dir", "resolve", "enable", "active_dir", "warp_dir"]


def default_dir() -> str:
    """``$XDG_CACHE_HOME/pi2jax/xla``, or ``~/.cache/pi2jax/xla``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "pi2jax", "xla")


def resolve(cache_dir: str | None) -> str | None:
    """The directory ``run.cache_dir`` names (``auto``: :func:`default_dir`; None: off)."""
    if cache_dir is None:
        return None
    return default_dir() if cache_dir == "auto" else os.path.abspath(os.path.expanduser(cache_dir))


def warp_dir(cache_dir: str) -> str:
    """Warp's kernel cache beside the compilation cache ``cache_dir``: ``<cache_dir>-warp``."""
    return os.path.normpath(cache_dir) + "-warp"


def active_dir() -> str | None:
    """The compilation cache this process uses, or None."""
    return jax.config.jax_compilation_cache_dir or os.environ.get("JAX_COMPILATION_CACHE_DIR") or None


def enable(cache_dir: str | None) -> str | None:
    """Turn the persistent cache on at ``run.cache_dir`` unless the process has one.

    Every program is kept, however fast it compiled (JAX's default keeps only those over
    one second, which leaves a toy run compiling dozens of small programs each time).

    Returns:
        The cache directory in use (possibly one chosen earlier), or None if off.
    """
    if active_dir() is not None:
        _warp_beside(active_dir())
        return active_dir()
    path = resolve(cache_dir)
    if path is None:
        return None
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None  # an unwritable cache only costs compile time: never a refusal
    _warp_beside(path)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def _warp_beside(path: str) -> None:
    """``WARP_CACHE_PATH`` = :func:`warp_dir` of ``path``, unless the process set one."""
    os.environ.setdefault("WARP_CACHE_PATH", warp_dir(path))
