"""Tasks: the interface, the registry and physics-free toy tasks."""

from pi2jax.tasks.base import Rollout, Task, make, names, register
from pi2jax.tasks import toy  # noqa: F401  (registers the toy tasks)

__all__ = ["Rollout", "Task", "make", "names", "register", "toy"]
