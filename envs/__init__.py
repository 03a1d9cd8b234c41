"""MJX environments; importing this package registers them with ``pi2jax.tasks``."""

from envs import grasp  # noqa: F401  (registers "grasp")
try:  # pick-and-place (issue 5); guarded so a broken optional env never blocks the others
    from envs import pickplace  # noqa: F401  (registers "pickplace")
except ImportError:  # pragma: no cover
    pass
