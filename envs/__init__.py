"""MJX environments; importing this package registers them with ``pi2jax.tasks``."""

from envs import grasp  # noqa: F401  (registers "grasp")
