"""Pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V), as an MJX task."""

from .config import PickPlaceConfig
from .env import PickPlaceTask, make

__all__ = ["PickPlaceConfig", "PickPlaceTask", "make", "register"]


def register() -> None:
    """Register ``make`` under the name "pickplace" in the task registry of ``pi2jax.tasks``."""
    from pi2jax.tasks import register as _register

    _register(PickPlaceTask.name, make)


register()
