"""Finding tasks by name: package entry points, loaded only when asked for.

A package offers tasks by declaring, in its ``pyproject.toml``::

    [project.entry-points."pi2jax.tasks"]
    my_task = "my_package.my_module:make"

where ``make(overrides: Mapping[str, Any]) -> Task`` builds the task from its config
fields. :func:`names` lists the declared names from the installed metadata without
importing any task module; :func:`make` imports only the module of the task it builds.
:func:`register` adds a factory at run time (a notebook, a test) without packaging.
"""

from __future__ import annotations

import importlib.metadata
from typing import Any, Callable, Mapping

from pi2jax.types import Rollout, Task

__all__ = ["ENTRY_POINT_GROUP", "Rollout", "Task", "Factory", "register", "make", "names"]

ENTRY_POINT_GROUP = "pi2jax.tasks"

Factory = Callable[[Mapping[str, Any]], Task]

_REGISTERED: dict[str, Factory] = {}


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def register(name: str, factory: Factory) -> None:
    """Offer ``factory(overrides) -> Task`` under ``name`` for this process; it takes
    precedence over an installed entry point of the same name."""
    _REGISTERED[name] = factory


def names() -> list[str]:
    """Names of the tasks on offer (entry points and :func:`register`), sorted; imports none."""
    return sorted(set(_entry_points()) | set(_REGISTERED))


def make(name: str, overrides: Mapping[str, Any] | None = None) -> Task:
    """Build the task ``name``; ``overrides`` are its config fields.

    Raises:
        ValueError: if no task of that name is on offer (the message lists those that are).
    """
    factory = _REGISTERED.get(name)
    if factory is None:
        eps = _entry_points()
        if name not in eps:
            raise ValueError(_unknown(name, sorted(set(eps) | set(_REGISTERED))))
        factory = eps[name].load()
    return factory(dict(overrides or {}))


def _unknown(name: str, known: list[str]) -> str:
    if not known:
        return (f"unknown task {name!r}: no tasks are on offer; is pi2jax installed with its metadata "
                f"(pip install -e .)? Tasks are found through the entry point group {ENTRY_POINT_GROUP!r}")
    import difflib

    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown task {name!r}{hint} (known: {', '.join(known)})"
