#!/usr/bin/env python
"""Run PI² / PI²SEQ learning sessions from a YAML config (thin wrapper on pi2jax.cli).

SIGINT / SIGTERM are handled from the first line: until :func:`pi2jax.cli.main` takes them
over, a signal is only recorded (a handler that raises would fire inside some import, where
library code may swallow it); ``main`` then acts on it at its first safe point. The command
line and its signal handling import only the standard library, so they are loaded without
the package ``pi2jax``, whose ``__init__`` imports JAX (seconds): a bad argument is refused
before that.
"""

import signal
import sys

_caught = []  # signals that came before pi2jax.cli took them over


def _record(signum, frame):
    _caught.append(signum)


def _import_early(name):
    """``pi2jax.<name>`` without running ``pi2jax/__init__`` (it imports JAX); the package,
    imported later as usual, uses this very module (it is in ``sys.modules``)."""
    import importlib
    import importlib.machinery
    import importlib.util

    full = f"pi2jax.{name}"
    if full in sys.modules:
        return sys.modules[full]
    package = importlib.util.find_spec("pi2jax")
    spec = None
    if package is not None and package.submodule_search_locations:
        spec = importlib.machinery.PathFinder.find_spec(full, package.submodule_search_locations)
    if spec is None:
        return importlib.import_module(full)
    module = importlib.util.module_from_spec(spec)
    sys.modules[full] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[full]
        raise
    return module


if __name__ == "__main__":
    _previous = {s: signal.signal(s, _record) for s in (signal.SIGINT, signal.SIGTERM)}
    for _name in ("signals", "run_cli"):  # what pi2jax.cli imports
        _import_early(_name)
    sys.exit(_import_early("cli").main(caught=_caught, previous=_previous, until_exit=True))

from pi2jax.cli import EPILOG, main, parse_args  # noqa: E402,F401  (parse_args, EPILOG: for callers)
