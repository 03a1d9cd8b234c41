"""The types that the learner, the trainer and the environments share: ``Policy``,
``Rollout``, the ``Task`` protocol (required) and the optional capabilities a tool uses when
a task has them (``HasConfig``, ``HasMetricRoles``, ``HasDimGroups``, ``HasPlot``,
``HasTrajectory``, ``HasNativeRollout``, ``HasNativeReplay``; ``Capabilities`` is the checked
record of one task's, from :func:`pi2jax.tasks.capabilities`).

A leaf module: it imports no other pi2jax module but :mod:`pi2jax.dmp`, so an environment
can depend on these types without pulling in the learner or the trainer.

Axis letters: ``C`` contexts, ``P`` primitives, ``T`` time steps, ``D`` DMP dimensions,
``B`` basis functions.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, NamedTuple, Protocol, runtime_checkable

import jax
import numpy as np

from pi2jax import dmp

__all__ = [
    "Policy",
    "Rollout",
    "Task",
    "DimGroup",
    "HasConfig",
    "HasMetricRoles",
    "HasDimGroups",
    "HasMetricUnits",
    "HasPlotReplaces",
    "GENERIC_PLOTS",
    "HasPlot",
    "HasTrajectory",
    "HasNativeRollout",
    "HasNativeReplay",
    "OPTIONAL_CAPABILITIES",
    "Capabilities",
    "cost_term_names",
]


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
        metrics: dict of [] scalars (cost components, success, ...), for logging; a
            metric of any other shape is refused when the rollout is traced.
    """

    immediate: jax.Array
    terminal: jax.Array
    metrics: dict


@runtime_checkable
class Task(Protocol):
    """What the trainer needs from an environment (checked by :func:`pi2jax.tasks.make`).

    A task simulates ONE trial (one parameter set) in ONE context; the trainer batches it
    with ``vmap`` over contexts ``C``, trials ``K`` and sessions ``S``.

    Attributes:
        name: the name it is registered under.
        dmp: DMP settings shared by all primitives (D dims, B kernels, T steps).
        n_primitives: P.
        noise_groups: sizes of the groups of DMP dims that share a noise magnitude,
            e.g. ``(3, 4, 4)`` for position / quaternion / fingers; sums to D.
        contexts: [C, ...] array (C >= 1), one row per context (e.g. object offset).

    ``initial_policy()`` returns theta [P, D, B] and goal [P, D]; ``rollout`` returns
    immediate [P, T], terminal [P] and scalar metrics. The optional capabilities below
    (``HasConfig`` ...) add what some tools use.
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


# ---------------------------------------------------------------------------- optional capabilities
#
# What a tool uses when a task has it, under exactly these attribute names. None is needed:
# a task with only the Task protocol trains, evaluates and plots. Each is checked where the
# task is made (pi2jax.tasks.make), and the tools read them through one record,
# pi2jax.tasks.capabilities(task).


class DimGroup(NamedTuple):
    """Names of one noise group of DMP dimensions, for plot labels.

    Attributes:
        name: e.g. "palm position".
        unit: e.g. "m", "rad"; "" when dimensionless.
        dims: one name per dimension of the group, e.g. ("x", "y", "z").
    """

    name: str
    unit: str
    dims: tuple[str, ...]


@runtime_checkable
class HasConfig(Protocol):
    """``config``: the task's settings, a dataclass instance; its fields are the ``env:``
    section of an experiment config (saved resolved in ``config.yaml``, listed by
    ``--show-config``)."""

    config: Any


@runtime_checkable
class HasMetricRoles(Protocol):
    """Which ``Rollout.metrics`` entries play a role (declare either or both).

    Attributes:
        success_metric: name of the metric that is the success flag or score in [0, 1]
            (``--evaluate`` counts sessions with it >= its threshold), or None: the task
            has none. Undeclared, a metric named ``success`` is taken.
        cost_terms: names of the metrics that are additive terms of the cost (the cost
            components plot). Undeclared, metrics named ``terminal`` or with ``cost`` in
            their name are taken.
    """

    success_metric: str | None
    cost_terms: tuple[str, ...]


@runtime_checkable
class HasMetricUnits(Protocol):
    """``metric_units``: ``{metric name: unit}`` for the ``Rollout.metrics`` entries, shown on
    the axes of the metrics plot, e.g. ``{"bottle_lift": "m", "success": "score 0-1",
    "contact_f1": "fraction of lift steps"}``; a metric it does not name is labelled
    "no unit declared"."""

    metric_units: Mapping[str, str]


@runtime_checkable
class HasPlotReplaces(Protocol):
    """``plot_replaces``: names of the generic figures of :mod:`pi2jax.plots`
    (:data:`GENERIC_PLOTS`) that the task's own ``plot`` draws better (e.g. its motion paths
    with the scene drawn in: ``("dmp_paths",)``); ``write_all`` leaves those out, so a run
    has one figure of each thing. Needs ``plot``."""

    plot_replaces: tuple[str, ...]


# the figures of pi2jax.plots.write_all, by name (the file is NAME.png), that a task may replace
GENERIC_PLOTS = ("learning_curve", "cost_components", "metrics", "goals", "goals_plane", "dmp_trajectories",
                 "dmp_paths")


@runtime_checkable
class HasDimGroups(Protocol):
    """``dim_groups``: one :class:`DimGroup` (or ``(name, unit, dims)``) per entry of
    ``noise_groups``, each with as many dims as that group, for the goal plots' labels."""

    dim_groups: tuple[DimGroup, ...]


@runtime_checkable
class HasPlot(Protocol):
    """``plot(run_dir, history)``: the task's own figures, written into ``run_dir`` at the
    end of a run (``history`` as :func:`pi2jax.metrics.load_history` returns it); a failure
    is a warning, never a failed run."""

    def plot(self, run_dir: str, history: dict) -> Any: ...


@runtime_checkable
class HasTrajectory(Protocol):
    """``trajectory(policy)``: the DMP trajectory [P, T, D] the rollout follows (benchmarks,
    the task's own plots)."""

    def trajectory(self, policy: Policy) -> dmp.Trajectory: ...


@runtime_checkable
class HasNativeRollout(Protocol):
    """``native_rollout(policy, context)``: the same trial as ``rollout`` in C MuJoCo on the
    host's cores, callable from jitted code (``run.backend=native``; ``auto`` picks it on
    a CPU). Returns a :class:`Rollout` of the same shapes as ``rollout``."""

    def native_rollout(self, policy: Policy, context: jax.Array) -> Rollout: ...


@runtime_checkable
class HasNativeStages(Protocol):
    """``native_rollout`` in three stages, so that the trainer's programs hold no host
    callback (JAX's persistent compilation cache stores no program that has one):

    * ``native_prepare(policy, context) -> pytree``: JAX, one trial (vmapped): what the
      host needs (e.g. the DMP's commands);
    * ``native_host(prepared) -> pytree``: NumPy, the prepared inputs of a whole batch with
      any leading axes ([S, K, C, ...]): the C MuJoCo trials, the same leading axes out;
    * ``native_finish(policy, context, prepared, hosted) -> Rollout``: JAX, one trial, as
      ``rollout``.

    ``native_rollout`` must equal ``native_finish(p, c, a, pure_callback(native_host, a))``
    with ``a = native_prepare(p, c)``. A task has all three or none."""

    def native_prepare(self, policy: Policy, context: jax.Array) -> Any: ...

    def native_host(self, prepared: Any) -> Any: ...

    def native_finish(self, policy: Policy, context: jax.Array, prepared: Any, hosted: Any) -> Rollout: ...


NATIVE_STAGES = ("native_prepare", "native_host", "native_finish")


@runtime_checkable
class HasNativeReplay(Protocol):
    """``native_replay(policy, context, on_step=None)``: one trial in C MuJoCo calling
    ``on_step(mj_model, mj_data)`` after every control step (``--render``); returns a dict
    of its outcome (``success`` where the task has one)."""

    def native_replay(self, policy: Policy, context: jax.Array, on_step: Callable | None = None) -> dict: ...


@runtime_checkable
class HasPrepareMjx(Protocol):
    """``prepare_mjx()``: build what the task's MJX rollout needs (its device model and
    data) now. A task that builds them on first use has it; the MJX backend calls it before
    the trainer's programs are traced, so that they are built once, outside any trace."""

    def prepare_mjx(self) -> None: ...


@runtime_checkable
class HasMjxImpl(Protocol):
    """``mjx_impl``: ``"jax"`` or ``"warp"``, the MJX implementation the task's ``rollout``
    simulates with (``env.impl``). ``run.backend=auto`` keeps a Warp task on MJX (never C
    MuJoCo), and ``run.backend=native`` refuses it."""

    mjx_impl: str


@runtime_checkable
class HasContextFields(Protocol):
    """``context_fields``: the names of the task's config fields (the ``env`` section) that
    choose only its contexts, the [C, ...] data the trainer's programs take as an argument
    (grasp: the axis and the offsets of the object). Experiments whose configs differ only
    in these (and in the learner's traced settings) run one program, so they can train in
    one batch (:func:`pi2jax.group.train_group`)."""

    context_fields: tuple[str, ...]


# attribute name -> its protocol; pi2jax.tasks checks each one a task has
OPTIONAL_CAPABILITIES: dict[str, type] = {
    "config": HasConfig,
    "success_metric": HasMetricRoles,
    "cost_terms": HasMetricRoles,
    "dim_groups": HasDimGroups,
    "metric_units": HasMetricUnits,
    "plot_replaces": HasPlotReplaces,
    "plot": HasPlot,
    "trajectory": HasTrajectory,
    "native_rollout": HasNativeRollout,
    "native_replay": HasNativeReplay,
    **{name: HasNativeStages for name in NATIVE_STAGES},
    "prepare_mjx": HasPrepareMjx,
    "mjx_impl": HasMjxImpl,
    "context_fields": HasContextFields,
}


class Capabilities(NamedTuple):
    """The optional capabilities of one task, checked (``pi2jax.tasks.capabilities``).

    Each field is the task's attribute of that name, or None where the task has none.

    Attributes:
        name: the task's name.
        config: a dataclass instance, or None.
        success_metric: the declared success metric's name, or None (with
            ``success_declared`` False: undeclared, see :meth:`success_name`).
        success_declared: whether the task declares ``success_metric`` (None included).
        cost_terms: the declared cost terms, or None (undeclared: inferred from names).
        dim_groups: :class:`DimGroup` per noise group, or None.
        metric_units: ``{metric: unit}`` (a dict), or None.
        plot_replaces: the :data:`GENERIC_PLOTS` the task's ``plot`` replaces, or None.
        plot, trajectory, native_rollout, native_replay, native_prepare, native_host,
            native_finish, prepare_mjx: the bound methods, or None.
        mjx_impl: ``"jax"`` or ``"warp"`` (:class:`HasMjxImpl`), or None (a task without MJX).
        context_fields: env fields that choose only the contexts (:class:`HasContextFields`), or None.
    """

    name: str
    config: Any = None
    success_metric: str | None = None
    success_declared: bool = False
    cost_terms: tuple[str, ...] | None = None
    dim_groups: tuple[DimGroup, ...] | None = None
    plot: Callable | None = None
    trajectory: Callable | None = None
    native_rollout: Callable | None = None
    native_replay: Callable | None = None
    native_prepare: Callable | None = None
    native_host: Callable | None = None
    native_finish: Callable | None = None
    prepare_mjx: Callable | None = None
    metric_units: dict[str, str] | None = None
    plot_replaces: tuple[str, ...] | None = None
    mjx_impl: str | None = None
    context_fields: tuple[str, ...] | None = None

    @property
    def native_stages(self) -> bool:
        """Whether the task's C MuJoCo rollout comes in stages (:class:`HasNativeStages`)."""
        return self.native_prepare is not None

    def success_name(self, metric_names) -> str | None:
        """The success metric among ``metric_names``: the declared one, else ``success``
        if there is a metric of that name, else None."""
        if self.success_declared:
            return self.success_metric
        return "success" if "success" in metric_names else None

    def cost_term_names(self, components: Mapping[str, Any], cost: Any) -> list[str]:
        """The entries of ``components`` that are additive terms of the cost: the declared
        ``cost_terms`` (and ``control_cost``), else the rule of :func:`cost_term_names`."""
        return cost_term_names(components, cost, self.cost_terms)


def cost_term_names(components: Mapping[str, Any], cost: Any, declared: tuple[str, ...] | None = None) -> list[str]:
    """Which of a run's cost components (``{name: values}``, the learner's ``control_cost``
    among them) are additive terms of its ``cost`` (values of the same shape), in their order.

    Declared (``cost_terms``, :class:`HasMetricRoles`): those, and ``control_cost``.
    Undeclared: the components whose name contains "cost" or is "terminal"; if none is found
    besides the control cost, all components if they add up to ``cost`` everywhere (so they
    are its terms), else only the named ones.
    """
    if declared is not None:
        return [k for k in components if k in declared or k == "control_cost"]
    named = [k for k in components if "cost" in k or k == "terminal"]
    if [k for k in named if k != "control_cost"]:
        return named
    total = sum(np.asarray(v, float) for v in components.values())
    if components and np.allclose(total, cost, rtol=1e-4, atol=1e-9):
        return list(components)
    return named
