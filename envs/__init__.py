"""MJX environments; importing this package registers them with ``pi2jax.tasks``.

* ``grasp``: grasping a bottle under object-position uncertainty (paper Sec. IV).
* ``pickplace``: pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V).
* ``hand``: the hand and bounded-force arm both scenes share.
"""

from . import grasp  # noqa: F401  (registers "grasp")
from . import pickplace  # noqa: F401  (registers "pickplace")
