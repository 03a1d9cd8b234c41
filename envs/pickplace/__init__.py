"""Pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V), as an MJX task.

The names below are loaded on first use, so that importing the C MuJoCo engine
(``pi2jax_envs.pickplace.native``, e.g. in a worker process) does not import MJX.
"""

import importlib

__all__ = ["PickPlaceConfig", "PickPlaceTask", "make"]

_WHERE = {"PickPlaceConfig": "config", "PickPlaceTask": "env", "make": "env"}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
