"""MJX environments of pi2jax, installed as the package ``pi2jax_envs`` (the folder is ``envs/``).

* ``grasp``: grasping a bottle under object-position uncertainty (paper Sec. IV).
* ``pickplace``: pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V).
* ``hand``: the hand and bounded-force arm both scenes share.

The tasks are found by name through the ``pi2jax.tasks`` entry points in ``pyproject.toml``
(``pi2jax.tasks.make("grasp")``); importing this package registers nothing.
"""

import importlib
import sys


def lazy_names(package: str, where: dict[str, str], names: list[str]):
    """``(__getattr__, __dir__)`` for a task package whose names load on first use from its
    modules (``where``: name -> module), so that importing its C MuJoCo engine (e.g. in a
    worker process) does not import MJX."""

    def __getattr__(name):
        if name in where:
            return getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(list(vars(sys.modules[package])) + names)

    return __getattr__, __dir__
