"""Finding tasks by name (package entry points, loaded only when asked for) and checking
what a task offers against the contract of :mod:`pi2jax.types`.

A package offers tasks by declaring, in its ``pyproject.toml``::

    [project.entry-points."pi2jax.tasks"]
    my_task = "my_package.my_module:make"

where ``make(overrides: Mapping[str, Any]) -> Task`` builds the task from its config
fields. :func:`names` lists the declared names from the installed metadata without
importing any task module; :func:`make` imports only the module of the task it builds and
checks it (:func:`check`). :func:`register` adds a factory at run time (a notebook, a test)
without packaging.

The contract: the ``Task`` protocol (required) and the optional capabilities
(``pi2jax.types.OPTIONAL_CAPABILITIES``), read by the tools through one record,
:func:`capabilities`. A task that breaks it is refused with a :class:`TaskError` of one
line naming the task, the attribute and what is wrong; a rollout whose outputs have the
wrong shapes is refused when it is traced (:func:`check_rollout`).
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
from typing import Any, Callable, Mapping

import numpy as np

from pi2jax import dmp, strict
from pi2jax.errors import TaskError
from pi2jax.types import GENERIC_PLOTS, NATIVE_STAGES, OPTIONAL_CAPABILITIES, Capabilities, DimGroup, Rollout, Task

__all__ = [
    "ENTRY_POINT_GROUP",
    "Rollout",
    "Task",
    "Capabilities",
    "TaskError",
    "Factory",
    "register",
    "make",
    "names",
    "check",
    "capabilities",
    "check_rollout",
    "checked_rollout",
    "default_config",
]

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
    """Build the task ``name``, ``overrides`` its config fields, and check it (:func:`check`).

    Raises:
        ValueError: if no task of that name is on offer (the message lists those that are).
        TaskError: its entry point cannot be loaded, or the task breaks the contract (one
            line naming the attribute).
    """
    factory = _REGISTERED.get(name)
    if factory is None:
        eps = _entry_points()
        if name not in eps:
            raise ValueError(_unknown(name, sorted(set(eps) | set(_REGISTERED))))
        try:
            factory = eps[name].load()
        except Exception as e:  # noqa: BLE001  (a package's module that fails to import, a wrong name)
            raise TaskError(f"task {name!r}: its entry point {eps[name].value!r} cannot be loaded: "
                            f"{type(e).__name__}: {' '.join(str(e).split())[:200]}") from None
    task = factory(dict(overrides or {}))
    _remember(task, check(task, name))
    return task


def default_config(name: str) -> Any:
    """The config dataclass of task ``name`` with its defaults (the task's ``config`` when
    made without overrides), or None for a task without one. Builds the task."""
    return capabilities(make(name)).config


def _unknown(name: str, known: list[str]) -> str:
    if not known:
        return (f"unknown task {name!r}: no tasks are on offer; is pi2jax installed with its metadata "
                f"(pip install -e .)? Tasks are found through the entry point group {ENTRY_POINT_GROUP!r}")
    import difflib

    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown task {name!r}{hint} (known: {strict.name_list(known)})"


# ---------------------------------------------------------------------------- the contract

# what each attribute of the Task protocol must be, for the messages
REQUIRED = {
    "name": "a str, the name it is registered under",
    "dmp": "a pi2jax.dmp.DmpConfig (D dims, B kernels, T steps)",
    "n_primitives": "an int P >= 1",
    "noise_groups": "a tuple of ints > 0 summing to D (dmp.n_dims)",
    "contexts": "an array [C, ...] with a leading context axis, C >= 1",
    "initial_policy": "a method () -> Policy(theta [P, D, B], goal [P, D])",
    "rollout": "a method (policy, context) -> Rollout(immediate [P, T], terminal [P], metrics {name: []})",
}

_MISSING = object()

_SIGNATURES = {  # of the optional methods (pi2jax.types)
    "plot": "(run_dir, history) -> anything",
    "trajectory": "(policy) -> dmp.Trajectory",
    "native_rollout": "(policy, context) -> Rollout, as rollout",
    "native_replay": "(policy, context, on_step=None) -> dict",
    "native_prepare": "(policy, context) -> pytree",
    "native_host": "(prepared batch) -> pytree",
    "native_finish": "(policy, context, prepared, hosted) -> Rollout",
    "prepare_mjx": "() -> None",
}


def _who(task: Any, name: str | None) -> str:
    if name is None:
        try:
            name = task.name
        except Exception:  # noqa: BLE001  (the name is only for the message)
            name = None
        if not isinstance(name, str):
            name = type(task).__name__
    return f"task {name!r}"


def _read(task: Any, attr: str, who: str) -> Any:
    try:
        return getattr(task, attr)
    except AttributeError:
        return _MISSING
    except Exception as e:  # noqa: BLE001  (a property that fails is a broken contract)
        raise TaskError(f"{who}: reading {attr} raised {type(e).__name__}: {' '.join(str(e).split())[:200]}") from None


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _shape(x: Any) -> tuple[int, ...] | None:
    """The shape of an array (NumPy, JAX, a tracer or a ShapeDtypeStruct), or None."""
    shape = getattr(x, "shape", None)
    if not isinstance(shape, tuple) or not hasattr(x, "dtype"):
        return None
    return shape


def _kind(x: Any) -> str:
    shape = _shape(x)
    return f"an array of shape {shape}" if shape is not None else f"a {type(x).__name__}"


def check(task: Any, name: str | None = None) -> Capabilities:
    """Check ``task`` against the ``Task`` protocol and the optional capabilities it has.

    Nothing of the task is called: the types and sizes of its attributes are checked
    (:func:`check_rollout` checks what ``rollout`` returns, when it is traced).

    Args:
        task: the task.
        name: the name it was made under (for the message; default ``task.name``).

    Returns:
        Its :class:`~pi2jax.types.Capabilities`.

    Raises:
        TaskError: one line naming the task, the attribute and what is wrong.
    """
    who = _who(task, name)
    values = {}
    for attr, what in REQUIRED.items():
        v = _read(task, attr, who)
        if v is _MISSING:
            raise TaskError(f"{who} has no attribute {attr!r}; the Task protocol needs {what}")
        values[attr] = v
    if not isinstance(values["name"], str) or not values["name"]:
        raise TaskError(f"{who}: name is {_kind(values['name'])}; it must be {REQUIRED['name']}")
    cfg = values["dmp"]
    if not isinstance(cfg, dmp.DmpConfig):
        raise TaskError(f"{who}: dmp is {_kind(cfg)}; it must be {REQUIRED['dmp']}")
    p = values["n_primitives"]
    if not _is_int(p) or p < 1:
        raise TaskError(f"{who}: n_primitives is {p!r}; it must be {REQUIRED['n_primitives']}")
    groups = values["noise_groups"]
    if not isinstance(groups, (tuple, list)) or not groups or not all(_is_int(g) and g > 0 for g in groups):
        raise TaskError(f"{who}: noise_groups is {groups!r}; it must be {REQUIRED['noise_groups']}")
    if sum(groups) != cfg.n_dims:
        raise TaskError(f"{who}: noise_groups {tuple(groups)} sum to {sum(groups)}, not D = dmp.n_dims = {cfg.n_dims}")
    contexts = values["contexts"]
    shape = _shape(contexts)
    if shape is None:
        raise TaskError(f"{who}: contexts is {_kind(contexts)}; it must be {REQUIRED['contexts']} "
                        "(e.g. jnp.asarray(...), jnp.zeros((1, 1)) for a single context)")
    if len(shape) < 1 or shape[0] < 1:
        raise TaskError(f"{who}: contexts has shape {shape}; it must be {REQUIRED['contexts']}")
    if np.dtype(contexts.dtype).kind not in "biuf":
        raise TaskError(f"{who}: contexts has dtype {contexts.dtype}; it must hold numbers")
    for attr in ("initial_policy", "rollout"):
        if not callable(values[attr]):
            raise TaskError(f"{who}: {attr} is {_kind(values[attr])}; it must be {REQUIRED[attr]}")
    optional = _optional(task, who, tuple(groups))
    if optional.get("plot_replaces") and "plot" not in optional:
        raise TaskError(f"{who}: plot_replaces names {', '.join(optional['plot_replaces'])} but the task has no "
                        f"plot {_SIGNATURES['plot']} to draw them")
    stages = [a for a in NATIVE_STAGES if a in optional]
    if stages and len(stages) < len(NATIVE_STAGES):
        missing = [a for a in NATIVE_STAGES if a not in optional]
        raise TaskError(f"{who} has {', '.join(stages)} but not {', '.join(missing)}: a staged C MuJoCo rollout "
                        f"needs all of {', '.join(NATIVE_STAGES)}")
    if stages and "native_rollout" not in optional:
        raise TaskError(f"{who} has the native rollout stages but no native_rollout {_SIGNATURES['native_rollout']}")
    return Capabilities(name=values["name"], **optional)


def _optional(task: Any, who: str, groups: tuple[int, ...]) -> dict[str, Any]:
    """The optional capabilities of ``task`` (fields of :class:`Capabilities`), checked."""
    out: dict[str, Any] = {}
    for attr in OPTIONAL_CAPABILITIES:
        v = _read(task, attr, who)
        if v is _MISSING or (v is None and attr != "success_metric"):
            continue
        if attr == "config":
            if not dataclasses.is_dataclass(v) or isinstance(v, type):
                raise TaskError(f"{who}: config is {_kind(v)}; it must be a dataclass instance (its fields are the "
                                "env section of a config)")
        elif attr == "success_metric":
            if v is not None and (not isinstance(v, str) or not v):
                raise TaskError(f"{who}: success_metric is {v!r}; it must be the name of a metric, or None")
            out["success_declared"] = True
        elif attr == "cost_terms":
            if isinstance(v, str) or not isinstance(v, (tuple, list)) or not all(isinstance(n, str) for n in v):
                raise TaskError(f"{who}: cost_terms is {v!r}; it must be a tuple of metric names")
            v = tuple(v)
        elif attr == "dim_groups":
            v = _dim_groups(v, who, groups)
        elif attr == "metric_units":
            if not isinstance(v, Mapping) or not all(isinstance(k, str) and isinstance(u, str) for k, u in v.items()):
                raise TaskError(f"{who}: metric_units is {_kind(v) if not isinstance(v, Mapping) else repr(v)[:200]}; "
                                "it must be a dict {metric name: unit str}")
            v = dict(v)
        elif attr == "plot_replaces":
            if isinstance(v, str) or not isinstance(v, (tuple, list)) or not all(n in GENERIC_PLOTS for n in v):
                raise TaskError(f"{who}: plot_replaces is {v!r}; it must be a tuple of names among "
                                f"{', '.join(GENERIC_PLOTS)}")
            v = tuple(v)
        elif attr == "context_fields":
            if isinstance(v, str) or not isinstance(v, (tuple, list)) or not all(isinstance(n, str) for n in v):
                raise TaskError(f"{who}: context_fields is {v!r}; it must be a tuple of env field names")
            v = tuple(v)
        elif attr == "mjx_impl":
            if v not in ("jax", "warp"):
                raise TaskError(f"{who}: mjx_impl is {v!r}; it must be 'jax' or 'warp'")
        elif not callable(v):
            raise TaskError(f"{who}: {attr} is {_kind(v)}; it must be a method {_SIGNATURES[attr]}")
        out[attr] = v
    return out


def _dim_groups(value: Any, who: str, groups: tuple[int, ...]) -> tuple[DimGroup, ...]:
    if not isinstance(value, (tuple, list)) or len(value) != len(groups):
        n = len(value) if isinstance(value, (tuple, list)) else type(value).__name__
        raise TaskError(f"{who}: dim_groups has {n} entries; it must have one (name, unit, dims) per noise group "
                        f"({len(groups)}: noise_groups {groups})")
    out = []
    for i, (g, size) in enumerate(zip(value, groups)):
        ok = isinstance(g, (tuple, list)) and len(g) == 3 and isinstance(g[0], str) and isinstance(g[1], str)
        dims = g[2] if ok else None
        if not ok or isinstance(dims, str) or not isinstance(dims, (tuple, list)) \
                or not all(isinstance(d, str) for d in dims):
            raise TaskError(f"{who}: dim_groups[{i}] is {g!r}; it must be (name: str, unit: str, dims: tuple of str)")
        if len(dims) != size:
            raise TaskError(f"{who}: dim_groups[{i}] names {len(dims)} dims but noise group {i} has {size}")
        out.append(DimGroup(g[0], g[1], tuple(dims)))
    return tuple(out)


# where a task object keeps its checked capabilities (in its own __dict__, as
# functools.cached_property does: a global table would keep every task alive through the
# bound methods of its record), with the id of the object they were computed for, so that a
# copy of the task (copy.copy copies its __dict__) computes its own
_CAPABILITIES_ATTR = "__pi2jax_capabilities__"


def capabilities(task: Task) -> Capabilities:
    """The checked optional capabilities of ``task`` (:func:`check`): what the tools use,
    the one reader of a task's optional attributes.

    Computed once per task object: by :func:`make`, else on the first call (a task built
    without :func:`make` is checked then). A task whose attributes change after that is a
    new task: make it again. An object that cannot hold the record (``__slots__``) is
    checked on every call.

    Raises:
        TaskError: the task breaks the contract (:func:`check`).
    """
    try:
        kept = vars(task).get(_CAPABILITIES_ATTR)
    except TypeError:  # no __dict__
        kept = None
    if kept is not None and kept[0] == id(task):
        return kept[1]
    caps = check(task)
    _remember(task, caps)
    return caps


def _remember(task: Task, caps: Capabilities) -> None:
    try:
        object.__setattr__(task, _CAPABILITIES_ATTR, (id(task), caps))  # frozen dataclasses too
    except (AttributeError, TypeError):  # __slots__, a built-in type: checked on every call
        pass


class TaskView:
    """A task as an engine runs it: the same task with the engine's ``rollout``.

    It holds, named one by one, the attributes of the ``Task`` protocol (``name``, ``dmp``,
    ``n_primitives``, ``noise_groups``, ``contexts``, ``initial_policy``), the task's checked
    optional capabilities (:class:`~pi2jax.types.Capabilities`, the same values) and
    ``rollout``; nothing else of the task is reachable through it (``task`` is the task
    itself, for what is not the engine's concern).

    Args:
        task: the task. rollout: ``(policy, context) -> Rollout``, the engine's.
        engine: the engine's name (``native``: C MuJoCo).
    """

    def __init__(self, task: Task, rollout: Callable, engine: str):
        caps = capabilities(task)
        self.task, self.engine, self.rollout = task, engine, rollout
        self.name, self.dmp, self.n_primitives = task.name, task.dmp, task.n_primitives
        self.noise_groups, self.contexts, self.initial_policy = task.noise_groups, task.contexts, task.initial_policy
        for attr in OPTIONAL_CAPABILITIES:
            value = getattr(caps, attr)
            if value is not None or (attr == "success_metric" and caps.success_declared):
                setattr(self, attr, value)


def check_rollout(task: Task, rollout: Any, caps: Capabilities | None = None) -> Rollout:
    """Check what one trial's ``rollout`` returned (shapes only: works on tracers).

    Expected: immediate [P, T] with T = ``dmp.n_steps``, terminal [P], metrics a dict of
    [] scalars holding the declared ``success_metric`` and ``cost_terms``.

    Returns:
        ``rollout`` itself.

    Raises:
        TaskError: naming the task, the output and its shape.
    """
    caps = caps or capabilities(task)
    who = f"task {caps.name!r}"
    p, t = task.n_primitives, task.dmp.n_steps
    for attr in ("immediate", "terminal", "metrics"):
        if not hasattr(rollout, attr):
            raise TaskError(f"{who}: rollout returned {type(rollout).__name__}, not a Rollout(immediate, terminal, "
                            "metrics)")
    for attr, want, axes in (("immediate", (p, t), "[P, T]"), ("terminal", (p,), "[P]")):
        got = _shape(getattr(rollout, attr))
        if got != want:
            raise TaskError(f"{who}: rollout's {attr} has shape {got if got is not None else _kind(getattr(rollout, attr))}"
                            f", not {axes} = {want} (P = n_primitives, T = dmp.n_steps)")
    metrics = rollout.metrics
    if not isinstance(metrics, Mapping):
        raise TaskError(f"{who}: rollout's metrics is {_kind(metrics)}; it must be a dict of [] scalars")
    for k, v in metrics.items():
        if not isinstance(k, str):
            raise TaskError(f"{who}: rollout's metrics has the key {k!r}; metric names must be str")
        shape = _shape(v) if not isinstance(v, (int, float)) else ()
        if shape != ():
            raise TaskError(f"{who}: rollout metric {k!r} has shape {shape if shape is not None else _kind(v)}; metrics "
                            "must be [] scalars per trial (reduce it over T in the rollout, e.g. its sum or mean)")
    declared = ([caps.success_metric] if caps.success_declared and caps.success_metric else []) + list(caps.cost_terms or ())
    for k in declared:
        if k not in metrics:
            role = "success_metric" if k == caps.success_metric else "cost_terms"
            raise TaskError(f"{who}: {role} names {k!r}, which is not a rollout metric (metrics: {', '.join(metrics)})")
    return rollout


def checked_rollout(task: Task, fn: Callable | None = None) -> Callable:
    """``fn`` (default ``task.rollout``) with :func:`check_rollout` applied to what it returns:
    inside ``jit`` / ``vmap`` the check runs once, when the trial is traced."""
    caps = capabilities(task)
    fn = task.rollout if fn is None else fn

    def rollout(policy, context):
        return check_rollout(task, fn(policy, context), caps)

    return rollout
