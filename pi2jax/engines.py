"""The engines that simulate a task's trials, in one table: :data:`BACKENDS`.

An engine is a :class:`Backend`: its name, the ``run.backend`` value that selects it, which
tasks it can run (from their checked capabilities, :func:`pi2jax.tasks.capabilities`), where
``run.backend=auto`` prefers it, and ``view``, the task as the engine runs it (a task whose
``rollout`` is the engine's). The batch functions (:mod:`pi2jax.batch`), ``--evaluate`` and
the published tables only ever see that view, so they hold no engine-specific code.

* ``mjx-jax``: the task's own ``rollout`` (MJX's JAX implementation, ``env.impl=jax``), any device.
* ``mjx-warp``: the same ``rollout`` with MuJoCo Warp inside MJX (``env.impl=warp``): the task
  builds the Warp model and sizes its Data to the batch (``envs/mjx_warp.py``).
* ``native``: the task's C MuJoCo rollout (``native_rollout``, staged where the task offers
  ``native_prepare`` / ``native_host`` / ``native_finish``) on the host's cores.

A new engine is one more :class:`Backend` given to :func:`register` (docs/architecture.md).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax

from pi2jax import tasks
from pi2jax.errors import ConfigError

__all__ = ["Backend", "BACKENDS", "NativeStages", "NativeView", "native_stages", "native_view", "register", "select"]


class Backend(NamedTuple):
    """One engine.

    Attributes:
        name: the engine's name (``meta.json``'s ``engine``, the docs).
        setting: the ``run.backend`` value that selects it (``mjx``, ``native``, ...).
        runs: ``(capabilities) -> bool``: whether it can simulate a task with these
            :class:`pi2jax.types.Capabilities`.
        refusal: ``(capabilities) -> str``: why not, for the error when it is asked for.
        auto: ``(capabilities, platform) -> bool``: whether ``run.backend=auto`` picks it on
            JAX's ``platform`` (``cpu``, ``gpu``, ``tpu``); the first that says so wins.
        view: ``(task) -> task``: the task as the engine runs it.
    """

    name: str
    setting: str
    runs: Callable
    refusal: Callable
    auto: Callable
    view: Callable


def _mjx_view(task):
    prepare = tasks.capabilities(task).prepare_mjx  # build the device model outside any trace
    if prepare is not None:
        prepare()
    return task


class NativeStages(NamedTuple):
    """The C MuJoCo rollout of a task in three stages (:class:`pi2jax.types.HasNativeStages`)."""

    prepare: Callable
    host: Callable
    finish: Callable


class NativeView(tasks.TaskView):
    """A task whose ``rollout`` is its C MuJoCo one (``run.backend=native``): the task's
    protocol attributes and capabilities (:class:`pi2jax.tasks.TaskView`), and ``stages``,
    its :class:`NativeStages` or None."""

    def __init__(self, task: tasks.Task):
        caps = tasks.capabilities(task)
        super().__init__(task, caps.native_rollout, "native")
        self.stages = (NativeStages(caps.native_prepare, caps.native_host, caps.native_finish)
                       if caps.native_stages else None)


def native_stages(task: tasks.Task) -> NativeStages | None:
    """The :class:`NativeStages` of a task as :func:`backend_task` gives it for the native
    backend, or None (the MJX task, or a native rollout that is not staged)."""
    return task.stages if isinstance(task, NativeView) else None


def native_view(task: tasks.Task) -> NativeView:
    """The task as the C MuJoCo engine runs it (``rollout`` = its ``native_rollout``, with
    its stages where it has them)."""
    return NativeView(task)


BACKENDS: list[Backend] = [
    Backend("native", "native",
            runs=lambda c: c.native_rollout is not None and c.mjx_impl != "warp",
            refusal=lambda c: (f"task {c.name!r} has no C MuJoCo rollout (native_rollout); use run.backend=mjx"
                               if c.native_rollout is None else
                               "it simulates in C MuJoCo, but env.impl=warp asks for MJX's Warp implementation: use "
                               "run.backend=mjx (or auto) with env.impl=warp, or env.impl=jax"),
            auto=lambda c, platform: platform == "cpu", view=native_view),
    Backend("mjx-warp", "mjx", runs=lambda c: c.mjx_impl == "warp", refusal=lambda c: "env.impl is not warp",
            auto=lambda c, platform: True, view=_mjx_view),
    Backend("mjx-jax", "mjx", runs=lambda c: c.mjx_impl != "warp", refusal=lambda c: "env.impl is warp",
            auto=lambda c, platform: True, view=_mjx_view),
]


def register(backend: Backend, first: bool = False) -> None:
    """Add an engine to :data:`BACKENDS` (``first``: before the others, so that ``auto``
    asks it first)."""
    if any(b.name == backend.name for b in BACKENDS):
        raise ValueError(f"an engine named {backend.name!r} is already registered")
    BACKENDS.insert(0, backend) if first else BACKENDS.append(backend)


def select(task: tasks.Task, setting: str, platform: str | None = None) -> Backend:
    """The engine that runs ``task`` for ``run.backend=setting`` (``auto``: the first in
    :data:`BACKENDS` that runs the task and prefers ``platform``, default JAX's).

    Raises:
        ConfigError: no engine of that setting runs the task (the reason named).
    """
    caps = tasks.capabilities(task)
    platform = platform or jax.default_backend()
    if setting == "auto":
        for b in BACKENDS:
            if b.runs(caps) and b.auto(caps, platform):
                return b
        raise ConfigError(f"run.backend=auto: no engine runs task {caps.name!r}")
    named = [b for b in BACKENDS if b.setting == setting]
    for b in named:
        if b.runs(caps):
            return b
    if not named:
        settings = sorted({b.setting for b in BACKENDS})
        raise ConfigError(f"run.backend must be auto or one of {settings}, got {setting!r}")
    raise ConfigError(f"run.backend={setting}: " + named[0].refusal(caps))
