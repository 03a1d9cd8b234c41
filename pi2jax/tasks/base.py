"""The task interface the trainer uses, and the task registry.

A task simulates ONE trial (one parameter set) in ONE context; the trainer batches it
with ``vmap`` over contexts ``C``, trials ``K`` and sessions ``S``. Environments register
a factory by name (``register``), and the trainer builds them with ``make(name, overrides)``.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, NamedTuple, Protocol, runtime_checkable

import jax

from pi2jax import dmp
from pi2jax.learner import Policy

__all__ = ["Rollout", "Task", "register", "make", "names"]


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

    Attributes:
        name: registry name.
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


_REGISTRY: dict[str, Callable[[Mapping[str, Any]], Task]] = {}


def register(name: str, factory: Callable[[Mapping[str, Any]], Task]) -> None:
    """Register ``factory(overrides) -> Task`` under ``name``."""
    _REGISTRY[name] = factory


def _load_plugins() -> None:
    try:  # the MJX environments live in the top-level ``envs`` package
        import envs  # noqa: F401
    except ModuleNotFoundError as e:
        if e.name != "envs":  # envs is there but broken: say so rather than hide its tasks
            raise


def names() -> list[str]:
    """Registered task names."""
    _load_plugins()
    return sorted(_REGISTRY)


def make(name: str, overrides: Mapping[str, Any] | None = None) -> Task:
    """Build a registered task; ``overrides`` are its config fields."""
    _load_plugins()
    if name not in _REGISTRY:
        import difflib

        close = difflib.get_close_matches(name, list(_REGISTRY), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"unknown task {name!r}{hint} (known: {', '.join(sorted(_REGISTRY))})")
    return _REGISTRY[name](dict(overrides or {}))
