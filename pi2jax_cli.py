"""The ``pi2jax-train`` console script and ``train.py``: signals handled from the first line.

Until :func:`pi2jax.cli.main` takes them over, SIGINT / SIGTERM are only recorded (a handler
that raises would fire inside some import, where library code may swallow it); ``main``
then acts on them at its first safe point. This module, the command line and its signal
handling import only the standard library, and they are loaded without running the
package ``pi2jax``'s ``__init__`` (which imports JAX, seconds): a bad argument is refused,
and a signal answered, before that. Before any of that, :func:`pi2jax.xla_flags.apply` puts
the XLA flags pi2jax recommends into ``XLA_FLAGS`` (those you have not set yourself), so
that JAX, imported later, starts with them; ``import pi2jax`` alone leaves them unset.
"""

import signal
import sys

__all__ = ["main"]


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


def main(prog: str = "pi2jax-train") -> int:
    """Run the command line with signals recorded from here on; returns the exit status."""
    caught = []
    previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    _import_early("xla_flags").apply()  # before anything imports JAX (the standard library only)
    for name in ("signals", "run_cli"):  # what pi2jax.cli imports
        _import_early(name)
    return _import_early("cli").main(prog=prog, caught=caught, previous=previous, until_exit=True)


def console_main() -> None:
    """Entry point of the ``pi2jax-train`` console script."""
    sys.exit(main())
