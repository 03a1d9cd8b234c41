"""Grasping under object position uncertainty (paper Sec. IV), as an MJX task."""

from .config import ROBUST_GRASP, GraspConfig
from .env import GraspTask, make

__all__ = ["ROBUST_GRASP", "GraspConfig", "GraspTask", "make"]

