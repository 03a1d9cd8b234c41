"""The XLA flags pi2jax recommends on the CPU, applied by the command line, offered to you.

``import pi2jax`` leaves ``XLA_FLAGS`` alone: your own JAX code runs with XLA's defaults.
``train.py`` / ``pi2jax-train``, ``python -m pi2jax.evaluate`` (``.render``, ``.report``),
the scripts and benchmarks and the test suite call :func:`apply` before JAX's first
computation. From Python, do the same before your first computation::

    import pi2jax
    pi2jax.xla_flags.apply()   # adds what you have not set yourself; returns what it added

Why (the flags change how XLA compiles and schedules for the CPU, not what it computes,
except for the float32 rounding noted below):

* ``--xla_cpu_enable_concurrency_optimized_scheduler=false``: XLA's concurrency-optimised
  CPU scheduler hangs (all threads idle, the result never ready) on the batched MJX rollouts
  here once a batch reaches a few hundred trials (seen with jax 0.10.2: grasp, 10 sessions x
  5 motions x 5 positions).
* ``--xla_cpu_use_fusion_emitters=false``, on jaxlib 0.10 only (later lines may not know the
  flag, and XLA refuses unknown flags): XLA's CPU fusion emitters, that line's default,
  compile the MJX programs 11-38 % slower than its older emitters and run some far slower:
  MJX's forward kinematics of the 7-joint arm (``env.arm=wam``) took 14.8 ms a call against
  0.8 ms, its pick-and-place rollout 59 s against 0.65 s (jaxlib 0.10.2;
  ``bench/bench_xla_flags.py``, docs/benchmarks.md). Float32 results differ from the
  emitters' in the last bits (another operation order).

A flag you set yourself in ``XLA_FLAGS`` (either value) is never changed. XLA reads
``XLA_FLAGS`` once, when JAX starts its first backend: after that :func:`apply` still edits
the variable (a child process inherits it) but warns, once, that the flags take effect only
in a new process. Each run's ``meta.json`` records the ``XLA_FLAGS`` it ran with.

The standard library only, and no JAX: ``pi2jax_cli`` loads this module before anything
imports JAX.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import MutableMapping

__all__ = ["recommended", "apply"]

_warned = False


def _jaxlib_version() -> str:
    """The installed jaxlib's version from its metadata (jaxlib itself is not imported)."""
    try:
        from importlib.metadata import version

        return version("jaxlib")
    except Exception:  # noqa: BLE001  (not installed as a distribution: leave XLA's defaults)
        return ""


def _flags() -> list[tuple[str, str]]:
    """(flag name, value) that pi2jax recommends for the installed jaxlib."""
    flags = [("xla_cpu_enable_concurrency_optimized_scheduler", "false")]
    if _jaxlib_version().startswith("0.10."):
        flags.append(("xla_cpu_use_fusion_emitters", "false"))
    return flags


def _is_set(name: str, xla_flags: str) -> bool:
    """Whether ``xla_flags`` (an ``XLA_FLAGS`` value) sets the flag ``name`` (any value)."""
    for token in xla_flags.split():
        key = token.lstrip("-").split("=", 1)[0]
        if key in (name, "no" + name):
            return True
    return False


def recommended(environ: MutableMapping[str, str] = os.environ) -> list[str]:
    """The flags (``--name=value``) pi2jax recommends that ``environ["XLA_FLAGS"]`` does not set."""
    current = environ.get("XLA_FLAGS", "")
    return [f"--{name}={value}" for name, value in _flags() if not _is_set(name, current)]


def _backend_started() -> bool:
    """Whether JAX has started a backend (XLA has read ``XLA_FLAGS``), without starting one."""
    if sys.modules.get("jax") is None:
        return False
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def apply(environ: MutableMapping[str, str] = os.environ) -> list[str]:
    """Add :func:`recommended` to ``environ["XLA_FLAGS"]``; returns the flags it added.

    Call it before JAX's first computation: XLA reads ``XLA_FLAGS`` when JAX starts its first
    backend. If that has happened already (and ``environ`` is this process's), the flags are
    still added, for child processes, and a warning says so (once a process)."""
    global _warned
    added = recommended(environ)
    if not added:
        return []
    environ["XLA_FLAGS"] = " ".join([environ.get("XLA_FLAGS", "").strip(), *added]).strip()
    if environ is os.environ and _backend_started() and not _warned:
        _warned = True
        warnings.warn(
            f"pi2jax.xla_flags.apply(): JAX has started its backend already, so {' '.join(added)} "
            "take effect only in a new process (call apply() before the first JAX computation)",
            RuntimeWarning,
            stacklevel=2,
        )
    return added
