"""Grasping under object position uncertainty (paper Sec. IV), as an MJX task.

The names below are loaded on first use, so that importing the C MuJoCo engine
(``pi2jax_envs.grasp.native``, e.g. in a worker process) does not import MJX.
"""

import importlib

__all__ = ["ROBUST_GRASP", "GraspConfig", "GraspTask", "make"]

_WHERE = {"ROBUST_GRASP": "config", "GraspConfig": "config", "GraspTask": "env", "make": "env"}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
