"""Tasks: the interface, finding them by name (entry points), and physics-free toy tasks.

``toy`` is not imported here: like every task module it loads when a task of it is made.
"""

from pi2jax.tasks.base import ENTRY_POINT_GROUP, Rollout, Task, make, names, register

__all__ = ["ENTRY_POINT_GROUP", "Rollout", "Task", "make", "names", "register"]
