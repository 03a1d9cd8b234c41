"""Tasks: the interface and its check, finding them by name (entry points), and
physics-free toy tasks.

``toy`` is not imported here: like every task module it loads when a task of it is made.
"""

from pi2jax.tasks.base import (
    ENTRY_POINT_GROUP,
    Capabilities,
    Rollout,
    Task,
    TaskError,
    TaskView,
    capabilities,
    check,
    check_rollout,
    checked_rollout,
    default_config,
    make,
    names,
    register,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "Capabilities",
    "Rollout",
    "Task",
    "TaskError",
    "TaskView",
    "capabilities",
    "check",
    "check_rollout",
    "checked_rollout",
    "default_config",
    "make",
    "names",
    "register",
]
