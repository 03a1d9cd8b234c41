"""MJX environments; importing this package registers them with ``pi2jax.tasks``.

* ``grasp``: grasping a bottle under object-position uncertainty (paper Sec. IV).
* ``pickplace``: pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V).
"""

from envs import grasp  # noqa: F401  (registers "grasp")
from envs import pickplace  # noqa: F401  (registers "pickplace")
