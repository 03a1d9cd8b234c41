"""Pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V), as an MJX task.

The names below are loaded on first use, so that importing the C MuJoCo engine
(``pi2jax_envs.pickplace.native``, e.g. in a worker process) does not import MJX.
"""

from pi2jax_envs import lazy_names

__all__ = ["PickPlaceConfig", "PickPlaceTask", "make"]

_WHERE = {"PickPlaceConfig": "config", "PickPlaceTask": "env", "make": "env"}
__getattr__, __dir__ = lazy_names(__name__, _WHERE, __all__)
