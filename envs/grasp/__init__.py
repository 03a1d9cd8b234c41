"""Grasping under object position uncertainty (paper Sec. IV), as an MJX task."""

from .config import ROBUST_GRASP, GraspConfig
from .env import GraspTask, make

__all__ = ["ROBUST_GRASP", "GraspConfig", "GraspTask", "make", "register"]


def register() -> None:
    """Register ``make`` under the name "grasp" in the task registry of ``pi2jax.tasks``."""
    from pi2jax.tasks import register as _register

    _register(GraspTask.name, make)


register()
