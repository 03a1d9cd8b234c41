"""The types that the learner, the trainer and the environments share: ``Policy``,
``Rollout`` and the ``Task`` protocol.

A leaf module: it imports no other pi2jax module but :mod:`pi2jax.dmp`, so an environment
can depend on these types without pulling in the learner or the trainer.

Axis letters: ``C`` contexts, ``P`` primitives, ``T`` time steps, ``D`` DMP dimensions,
``B`` basis functions.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import jax

from pi2jax import dmp

__all__ = ["Policy", "Rollout", "Task"]


class Policy(NamedTuple):
    """Parameters of a sequence of P primitives (the start of primitive d+1 is the goal of d).

    Attributes:
        theta: [P, D, B] shape parameters.
        goal: [P, D] (sub)goals.
    """

    theta: jax.Array
    goal: jax.Array


class Rollout(NamedTuple):
    """Result of one trial in one context.

    Attributes:
        immediate: [P, T] immediate costs r_t of each primitive (no control cost).
        terminal: [P] terminal cost of each primitive.
        metrics: dict of [] scalars (cost components, success, ...), for logging.
    """

    immediate: jax.Array
    terminal: jax.Array
    metrics: dict


@runtime_checkable
class Task(Protocol):
    """What the trainer needs from an environment.

    A task simulates ONE trial (one parameter set) in ONE context; the trainer batches it
    with ``vmap`` over contexts ``C``, trials ``K`` and sessions ``S``.

    Attributes:
        name: the name it is registered under.
        dmp: DMP settings shared by all primitives (D dims, B kernels, T steps).
        n_primitives: P.
        noise_groups: sizes of the groups of DMP dims that share a noise magnitude,
            e.g. ``(3, 4, 4)`` for position / quaternion / fingers; sums to D.
        contexts: [C, ...] array, one row per context (e.g. object offset).
    """

    name: str
    dmp: dmp.DmpConfig
    n_primitives: int
    noise_groups: tuple[int, ...]
    contexts: jax.Array

    def initial_policy(self) -> Policy:
        """Initial parameters (theta [P, D, B], goal [P, D])."""
        ...

    def rollout(self, policy: Policy, context: jax.Array) -> Rollout:
        """Simulate one trial with ``policy`` (exploration already added) in ``context``."""
        ...
