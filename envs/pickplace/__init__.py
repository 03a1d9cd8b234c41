"""Pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V), as an MJX task."""

from .config import PickPlaceConfig
from .env import PickPlaceTask, make

__all__ = ["PickPlaceConfig", "PickPlaceTask", "make"]

