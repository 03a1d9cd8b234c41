"""Grasping under object position uncertainty (paper Sec. IV), as an MJX task.

The names below are loaded on first use, so that importing the C MuJoCo engine
(``pi2jax_envs.grasp.native``, e.g. in a worker process) does not import MJX.
"""

from pi2jax_envs import lazy_names

__all__ = ["ROBUST_GRASP", "GraspConfig", "GraspTask", "make"]

_WHERE = {"ROBUST_GRASP": "config", "GraspConfig": "config", "GraspTask": "env", "make": "env"}
__getattr__, __dir__ = lazy_names(__name__, _WHERE, __all__)
