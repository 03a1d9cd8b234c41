"""MJX environments of pi2jax, installed as the package ``pi2jax_envs`` (the folder is ``envs/``).

* ``grasp``: grasping a bottle under object-position uncertainty (paper Sec. IV).
* ``pickplace``: pick-and-place between cupboard shelves with PI²SEQ (paper Sec. V).
* ``hand``: the hand and bounded-force arm both scenes share.

The tasks are found by name through the ``pi2jax.tasks`` entry points in ``pyproject.toml``
(``pi2jax.tasks.make("grasp")``); importing this package registers nothing.
"""
