"""Plots of a run's history (matplotlib, Agg backend, PNG files).

* ``learning_curve.png`` - evaluation cost of every session over updates, their mean and
  the band of the middle 80 % of sessions (paper Figs. 9, 13, 15 draw mu +- sigma). Where the
  costs span more than 1.5 decades (and are all > 0) the cost axis is logarithmic and the
  line is the geometric mean ``exp(mean log c)``. Runs longer than 200 updates get a log
  update axis too (symlog, so update 0 stays on it). :func:`band` computes the line and band.

Every band is the 10-90 % quantile range over sessions (:data:`BAND`), never mu +- sigma: a
quantile of the sessions' values lies within their range, so a band of costs that are >= 0
never goes below 0 and one of a success score in [0, 1] never leaves [0, 1] (mu -+ sigma of
three sessions of which one fails does both), and it is the same band on a log axis. The
legend or title of every figure says so (:func:`band_label`).
* ``dmp_trajectories.png`` - the DMP trajectory of every dimension over time, initial
  (dashed) vs learned (thin: each session; thick: their mean), one panel per DMP dimension
  and per primitive of the sequence: for every task with a ``trajectory(policy)`` method
  (:class:`pi2jax.types.HasTrajectory`; the toy tasks have one), from the initial policy and
  ``final_policy.npz``. ``dmp_paths.png`` - the same motions as paths in the plane (x-y; for
  3-D also x-z), for each dim group of 2 or 3 dims whose name says it is a position
  (``"... position"``, e.g. ``("palm position", "m", ("x", "y", "z"))``); no such group, no
  path plot.
* ``cost_components.png`` - the total cost and its additive terms, mean and band over
  sessions (Fig. 9 right); ``metrics.png`` - every other metric of the task (success, contact
  fractions, distances, ...), one panel each, so no two units share an axis, each with the
  unit the task declares (``metric_units``).
* ``goals.png`` - the goal over updates relative to its initial value, mean and band over
  sessions (Fig. 14), one panel per primitive and noise group (position, orientation,
  joints: each with its own unit); ``goals_plane.png`` for 2-D / 3-D goals: the goal
  trajectories of all sessions in the plane (Fig. 10). Neither is written when the goal
  never changed (shape-only learning).

Names and units come from the optional task capabilities of :mod:`pi2jax.types`:
``dim_groups`` (one :class:`DimGroup` per noise group), ``cost_terms`` (names of the
metrics that are additive cost terms) and ``metric_units``; without them groups are
numbered, cost terms guessed (see :func:`cost_terms`) and metrics labelled "no unit
declared". Costs are weighted sums of terms of different units: their axes say "no unit".
A task whose own ``plot`` draws a generic figure better declares it in ``plot_replaces``
(e.g. the scenes' ``paths.png``, with the scene drawn in, replaces ``dmp_paths.png``).

A task may add its own plots with an optional method ``task.plot(run_dir, history)``
(``history`` as returned by :func:`pi2jax.trainer.load_history`); it returns nothing or
a list of written paths. Env plot modules use :func:`save` and :func:`mean_std` from here.

Axis letters: ``U`` evaluation points (updates 0..n), ``S`` sessions, ``P`` primitives,
``T`` time steps, ``D`` DMP dimensions.
"""

from __future__ import annotations

import io
import os
import warnings
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pi2jax import safe_io  # noqa: E402
from pi2jax.types import Capabilities, DimGroup, Policy, Task, cost_term_names  # noqa: E402

__all__ = [
    "DimGroup",
    "LOG_DECADES",
    "LOG_X_UPDATES",
    "BAND",
    "COST_LABEL",
    "save",
    "band",
    "band_label",
    "use_log_cost",
    "mean_std",
    "dim_groups",
    "cost_terms",
    "goals_changed",
    "learning_curve",
    "compare_learning_curves",
    "cost_components",
    "metrics",
    "goals",
    "goals_plane",
    "trajectories_of",
    "position_groups",
    "dmp_trajectories",
    "dmp_paths",
    "write_all",
]

LOG_DECADES = 1.5  # a cost axis is logarithmic when max / min of the costs exceeds 10**1.5
LOG_X_UPDATES = 200  # an update axis is (sym)logarithmic beyond this many updates
BAND = (0.1, 0.9)  # every band: these quantiles over sessions
COST_LABEL = "cost (no unit) of the noise-free motion"


def save(fig, path: str, dpi: int = 100) -> str:
    """Lay out, write as PNG and close ``fig``; returns ``path``.

    Raises:
        OSError: the file could not be written (full disk, file-size limit, ...); its
            ``filename`` is ``path``.
    """
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    try:
        safe_io.write_atomic(path, buf.getvalue())  # replaces a planted link, never writes through it
    except safe_io.UnsafePath:
        raise
    except OSError as e:
        e.filename, e.filename2 = os.fspath(path), None  # the plot, not its temporary
        raise
    return path


def band(y, log: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre and band over the last axis of ``y`` [U, S] (NaNs ignored).

    The band is the :data:`BAND` quantile range of the sessions' values (linear
    interpolation between them), so it lies within their range: it never leaves the range
    the metric can take. The centre is the mean; with ``log`` (``y`` > 0) the geometric mean
    ``exp(mean log y)``, and non-positive values are left out (an all non-positive row gives
    NaN: nothing is drawn there). With one session the band is that session's value.

    Returns:
        (centre [U], low [U], high [U]).
    """
    y = np.asarray(y, dtype=float)
    if log:
        y = np.where((y > 0) & np.isfinite(y), y, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "mean of empty slice": a row of NaNs
        m = np.exp(np.nanmean(np.log(y), axis=-1)) if log else np.nanmean(y, axis=-1)
        lo, hi = np.nanquantile(y, BAND, axis=-1)
    return m, lo, hi


def band_label(n_sessions: int | None = None, log: bool = False) -> str:
    """What the line and the band of :func:`band` are, for a legend or a title."""
    of = f"{n_sessions} sessions" if n_sessions else "sessions"
    lo, hi = (round(100 * q) for q in BAND)
    return f"{'geometric mean' if log else 'mean'}, band: {lo}–{hi} % of {of}"


def use_log_cost(costs, decades: float = LOG_DECADES) -> bool:
    """Whether a cost axis should be logarithmic: every finite cost > 0 and
    ``max / min > 10**decades``."""
    c = np.asarray(costs, dtype=float)
    c = c[np.isfinite(c)]
    return bool(c.size and np.all(c > 0) and c.max() / c.min() > 10.0**decades)


def mean_std(ax, x, y, label=None, color=None, alpha: float = 0.25, log: bool = False):
    """The mean (line) and the 10-90 % band of sessions (:func:`band`) over the last axis of
    ``y`` [U, S] (NaNs ignored); with ``log`` the geometric mean, for a log axis. (The name
    is the historical one: the band is no longer mu +- sigma.)"""
    m, lo, hi = band(y, log)
    (line,) = ax.plot(x, m, color=color, lw=2, label=label)
    ax.fill_between(x, lo, hi, color=line.get_color(), alpha=alpha, lw=0)
    return line


def _colors(n: int) -> list:
    """n distinct colours: the tab10 cycle, or a colormap beyond ten."""
    if n <= 10:
        return [f"C{i}" for i in range(n)]
    return list(plt.get_cmap("turbo")(np.linspace(0.05, 0.95, n)))


def dim_groups(task: Task | Capabilities | None, n_dims: int) -> list[DimGroup]:
    """The task's ``dim_groups``, else one numbered group per ``task.noise_groups`` entry
    (or one group of all D dims: no task, or its :class:`Capabilities` alone), dims named
    ``d0, d1, ...`` and no unit."""
    caps = _capabilities(task)
    if caps is not None and caps.dim_groups:
        return list(caps.dim_groups)
    sizes = (n_dims,) if task is None or isinstance(task, Capabilities) else tuple(task.noise_groups)
    if sum(sizes) != n_dims:
        sizes = (n_dims,)
    out, start = [], 0
    for g, size in enumerate(sizes):
        dims = tuple(f"d{j}" for j in range(start, start + size))
        out.append(DimGroup(f"noise group {g + 1}" if len(sizes) > 1 else "goal", "", dims))
        start += size
    return out


def cost_terms(history: dict[str, Any], task: Task | Capabilities | None = None) -> list[str]:
    """Names of the components that are additive terms of the cost, by the contract's rule
    (:func:`pi2jax.types.cost_term_names`): the task's declared ``cost_terms`` if it has
    them; else the components whose name contains "cost" or is "terminal"; else (none found
    besides the control cost) all components, if they add up to the total cost at every
    update and session (so they are its terms).
    """
    caps = _capabilities(task)
    return cost_term_names(history["components"], history["cost"], caps.cost_terms if caps is not None else None)


def goals_changed(history: dict[str, Any]) -> bool:
    """True if any session's goal moved from its initial value (not a shape-only run)."""
    g = np.asarray(history["goal"], dtype=float)
    return bool(np.any(g != g[:1]))


def compare_learning_curves(histories: dict[str, dict[str, Any]], path: str, title: str = "") -> str:
    """Learning curves (mean and 10-90 % band, :func:`band`) of several runs in one plot (e.g.
    the four strategies of the paper's Fig. 15), against the number of trials."""
    fig, ax = plt.subplots(figsize=(6, 4))
    log = use_log_cost(np.concatenate([np.ravel(h["cost"]) for h in histories.values()]))
    for i, (label, h) in enumerate(histories.items()):
        mean_std(ax, h["trials"], h["cost"], label=f"{label} ({h['cost'].shape[1]} sessions)", color=f"C{i}", log=log)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("trials")
    ax.set_ylabel(COST_LABEL)
    ax.set_title(title)
    ax.legend(title=band_label(log=log), title_fontsize=8)
    return save(fig, path)


def learning_curve(history: dict[str, Any], path: str, title: str = "", log_y: bool | None = None,
                   log_x: bool | None = None) -> str:
    """Evaluation cost [U, S] of every session (thin), their mean (thick) and 10-90 % band.

    Args:
        history: with ``update`` [U], ``trials`` [U], ``cost`` [U, S].
        log_y: log cost axis with the geometric mean (:func:`band`); None: where the costs
            span more than :data:`LOG_DECADES` decades (:func:`use_log_cost`).
        log_x: symlog update axis; None: where the run has more than :data:`LOG_X_UPDATES`
            updates.
    """
    x, cost = history["update"], np.asarray(history["cost"], float)
    log_y = use_log_cost(cost) if log_y is None else log_y
    log_x = (np.max(x) > LOG_X_UPDATES) if log_x is None else log_x
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, cost, color="0.6", lw=0.7, alpha=0.7)
    mean_std(ax, x, cost, label=band_label(cost.shape[1], log_y), color="C0", log=log_y)
    ax.set_xlabel("update")
    ax.set_ylabel(COST_LABEL)
    if log_y:
        ax.set_yscale("log")
    k = history["trials"][1] if len(history["trials"]) > 1 else 0  # new trials per update
    if log_x:
        ax.set_xscale("symlog", linthresh=1.0)  # update 0 stays on the axis
        ax.set_xlim(0, max(float(np.max(x)), 1.0))
        if k > 0:  # a secondary axis would not follow symlog: the rate goes in the label
            ax.set_xlabel(f"update ({k} trials each)")
    elif k > 0:
        top = ax.secondary_xaxis("top", functions=(lambda u: u * k, lambda t: t / k))
        top.set_xlabel("trials")
    ax.set_title(title)
    ax.legend()
    return save(fig, path)


def cost_components(history: dict[str, Any], path: str, title: str = "", task: Task | Capabilities | None = None) -> str:
    """The total cost and each of its additive terms (:func:`cost_terms`), mean and 10-90 %
    band over sessions (:func:`band`), over updates; terms that are zero throughout are left
    out."""
    x = history["update"]
    fig, ax = plt.subplots(figsize=(6, 4))
    mean_std(ax, x, history["cost"], label="total", color="k")
    terms = [k for k in cost_terms(history, task) if not np.all(np.asarray(history["components"][k]) == 0)]
    for name, color in zip(terms, _colors(len(terms))):
        mean_std(ax, x, history["components"][name], label=name, color=color)
    ax.set_xlabel("update")
    ax.set_ylabel(COST_LABEL)
    ax.set_title(title)
    ax.legend(fontsize=8, title=band_label(np.shape(history["cost"])[1]), title_fontsize=8)
    return save(fig, path)


def metrics(history: dict[str, Any], path: str, title: str = "", task: Task | Capabilities | None = None) -> str | None:
    """Every component that is not a cost term (success, contact fractions, distances, ...),
    one panel each, mean and 10-90 % band over sessions (:func:`band`), its y axis in the
    unit the task declares (``metric_units``). Returns None (writes nothing) if there is none."""
    terms = set(cost_terms(history, task))
    caps = _capabilities(task)
    units = (caps.metric_units if caps is not None else None) or {}
    names = [k for k in history["components"] if k not in terms]
    if not names:
        return None
    x = history["update"]
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.7 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names):
        v = np.asarray(history["components"][name], float)
        ax.plot(x, v, color="0.6", lw=0.6, alpha=0.6)
        mean_std(ax, x, v, color="C0")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("update")
        unit = units.get(name)
        ax.set_ylabel(f"{name} ({unit})" if unit else f"{name} (no unit declared)", fontsize=8)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    n = np.shape(history["cost"])[1]
    fig.suptitle(f"{title} metrics of the noise-free motion (thin: sessions; {band_label(n)})".strip(), fontsize=10)
    return save(fig, path)


def goals(history: dict[str, Any], path: str, title: str = "", groups: Sequence[DimGroup] | None = None) -> str:
    """The goal over updates relative to update 0, mean and band over sessions: one panel per
    primitive (rows) and dimension group (columns), each with its unit.

    Args:
        history: with ``goal`` [U, S, P, D].
        groups: names and units of the groups of D (default: :func:`dim_groups` of no task).
    """
    g = np.asarray(history["goal"], float)  # [U, S, P, D]
    x = history["update"]
    _, _, p, d = g.shape
    groups = list(groups) if groups else dim_groups(None, d)
    if sum(len(gr.dims) for gr in groups) != d:
        raise ValueError(f"dim groups {groups} do not cover the D = {d} goal dimensions")
    fig, axes = plt.subplots(p, len(groups), figsize=(4.2 * len(groups), 3.2 * p), squeeze=False)
    for i in range(p):
        start = 0
        for k, gr in enumerate(groups):
            ax = axes[i, k]
            for j, (name, color) in enumerate(zip(gr.dims, _colors(len(gr.dims)))):
                dj = start + j
                mean_std(ax, x, g[:, :, i, dj] - g[0, :, i, dj], label=name, color=color)
            start += len(gr.dims)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xlabel("update")
            ax.set_ylabel(_axis_label("goal − initial goal", gr.unit))
            prim = f"primitive {i + 1}: " if p > 1 else ""
            ax.set_title(f"{prim}{gr.name}", fontsize=10)
            ax.legend(fontsize=7, ncol=2)
    if title:
        fig.suptitle(f"{title}: goals ({band_label(g.shape[1])})", fontsize=10)
    return save(fig, path)


def goals_plane(history: dict[str, Any], path: str, title: str = "",
                groups: Sequence[DimGroup] | None = None) -> str:
    """Goal trajectories [U, S, P, D] in the plane (x-y; for 3-D also x-z), D in (2, 3);
    axes named after ``groups`` (:func:`dim_groups`; default d0, d1, ...)."""
    g = history["goal"]
    _, s, p, d = g.shape
    labels = _dim_labels(list(groups) if groups else dim_groups(None, d), d)
    planes = [(0, 1)] if d == 2 else [(0, 1), (0, 2)]
    fig, axes = plt.subplots(len(planes), p, figsize=(4.5 * p, 4 * len(planes)), squeeze=False)
    for r, (a, b) in enumerate(planes):
        for i in range(p):
            ax = axes[r, i]
            for k in range(s):
                ax.plot(g[:, k, i, a], g[:, k, i, b], color="0.6", lw=0.7)
            m = g[:, :, i].mean(axis=1)
            ax.plot(m[:, a], m[:, b], "-o", color="C0", ms=3, label="mean")
            ax.plot(m[0, a], m[0, b], "s", color="k", label="update 0")
            ax.plot(g[-1, :, i, a], g[-1, :, i, b], "x", color="C3", label="final")
            ax.set_xlabel(_axis_label(*labels[a]))
            ax.set_ylabel(_axis_label(*labels[b]))
            ax.set_title(f"{title} goal {i + 1}".strip())
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(fontsize=7)
    return save(fig, path)


def trajectories_of(task: Task, theta, goal) -> np.ndarray:
    """DMP positions of a batch of N policies through the task's ``trajectory`` method.

    Args:
        task: a task with ``trajectory(policy) -> dmp.Trajectory`` (fields [P, T, ...], or
            [T, ...] for a single primitive).
        theta: [N, P, D, B]. goal: [N, P, D].

    Returns:
        x: [N, P, T, D].
    """
    import jax  # only where trajectories are drawn
    import jax.numpy as jnp

    trajectory = _capabilities(task).trajectory
    if trajectory is None:
        raise ValueError(f"task {task.name!r} has no trajectory(policy) method: no trajectories to draw")
    fn = jax.jit(jax.vmap(lambda th, g: trajectory(Policy(theta=th, goal=g)).x))
    x = np.asarray(fn(jnp.asarray(theta), jnp.asarray(goal)), dtype=float)
    if x.ndim == 3:  # one primitive, no P axis
        x = x[:, None]
    if x.ndim != 4 or x.shape[-1] != np.shape(goal)[-1]:
        raise ValueError(f"trajectory(policy).x has shape {x.shape[1:]} per policy, expected [P, T, D]")
    return x


def _dim_labels(groups: Sequence[DimGroup], d: int) -> list[tuple[str, str]]:
    """(panel name, unit) of each of the D dims."""
    out = [(f"{g.name}: {name}", g.unit) for g in groups for name in g.dims]
    return out if len(out) == d else [(f"d{j}", "") for j in range(d)]


def _axis_label(name: str, unit: str) -> str:
    """``name (unit)``; a dimensionless quantity (unit "") says "no unit"."""
    return f"{name} ({unit or 'no unit'})"


def position_groups(groups: Sequence[DimGroup]) -> list[tuple[DimGroup, tuple[int, ...]]]:
    """The dim groups that are a position in the plane or in space: 2 or 3 dims and a name
    that says so (its last word is "position", e.g. "palm position"), with their D indices."""
    out, start = [], 0
    for g in groups:
        n = len(g.dims)
        words = g.name.lower().split()
        if n in (2, 3) and words and words[-1] == "position":
            out.append((g, tuple(range(start, start + n))))
        start += n
    return out


def dmp_trajectories(initial, learned, dt: float, path: str, title: str = "",
                     groups: Sequence[DimGroup] | None = None) -> str:
    """Every DMP dimension over time, initial (dashed) vs learned (thin: each session; thick:
    their mean): one panel per primitive and dimension.

    Args:
        initial: [P, T, D] positions of the initial policy.
        learned: [S, P, T, D] positions of each session's learned policy.
        dt: DMP time step (s).
        groups: names and units of the dims (default: numbered).
    """
    initial, learned = np.asarray(initial, float), np.asarray(learned, float)
    p, t, d = initial.shape
    if learned.ndim != 4 or learned.shape[1:] != initial.shape:
        raise ValueError(f"learned positions have shape {learned.shape}, expected [S, P, T, D] = [S, {p}, {t}, {d}]")
    labels = _dim_labels(list(groups) if groups else dim_groups(None, d), d)
    cols = min(d, 4)
    per = -(-d // cols)  # rows per primitive
    fig, axes = plt.subplots(p * per, cols, figsize=(3.3 * cols, 2.5 * p * per), squeeze=False)
    time = np.arange(t) * dt
    for ax in axes.flat:
        ax.set_visible(False)
    for i in range(p):
        for j in range(d):
            ax = axes[i * per + j // cols, j % cols]
            ax.set_visible(True)
            ax.plot(time, learned[:, i, :, j].T, color="C0", lw=0.6, alpha=0.45)
            ax.plot(time, learned[:, i, :, j].mean(axis=0), color="C0", lw=2,
                    label=f"learned (mean of {learned.shape[0]})")
            ax.plot(time, initial[i, :, j], "--", color="k", lw=1.2, label="initial")
            name, unit = labels[j]
            ax.set_title((f"primitive {i + 1}: " if p > 1 else "") + name, fontsize=9)
            ax.set_xlabel("time (s)", fontsize=8)
            ax.set_ylabel(_axis_label(name.split(": ")[-1], unit), fontsize=8)
            ax.tick_params(labelsize=7)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.suptitle(f"{title} DMP trajectories (thin: sessions)".strip(), fontsize=10)
    return save(fig, path)


def dmp_paths(initial, learned, path: str, title: str = "", groups: Sequence[DimGroup] | None = None) -> str | None:
    """The motions of :func:`dmp_trajectories` as paths: for each position group
    (:func:`position_groups`) the x-y plane (and x-z for 3-D), the primitives joined.
    Returns None (writes nothing) when no group is a position."""
    initial, learned = np.asarray(initial, float), np.asarray(learned, float)
    p, t, d = initial.shape
    found = position_groups(list(groups) if groups else [])
    if not found:
        return None
    init = initial.reshape(p * t, d)
    paths = learned.reshape(learned.shape[0], p * t, d)
    n_planes = max(len(idx) - 1 for _, idx in found)
    fig, axes = plt.subplots(len(found), n_planes, figsize=(4.5 * n_planes, 4.2 * len(found)), squeeze=False)
    for r, (g, idx) in enumerate(found):
        planes = [(0, 1)] if len(idx) == 2 else [(0, 1), (0, 2)]
        for c in range(n_planes):
            ax = axes[r, c]
            if c >= len(planes):
                ax.set_visible(False)
                continue
            a, b = (idx[k] for k in planes[c])
            ax.plot(paths[:, :, a].T, paths[:, :, b].T, color="C0", lw=0.6, alpha=0.45)
            mean = paths.mean(axis=0)
            ax.plot(mean[:, a], mean[:, b], color="C0", lw=2, label="learned (mean)")
            ax.plot(init[:, a], init[:, b], "--", color="k", lw=1.2, label="initial")
            ax.plot(init[0, a], init[0, b], "s", color="k", ms=5, label="start")
            ends = learned[:, :, -1]  # [S, P, D] end of each primitive
            ax.plot(ends[..., a].ravel(), ends[..., b].ravel(), "x", color="C3", ms=5, label="learned ends")
            ax.set_xlabel(_axis_label(g.dims[planes[c][0]], g.unit))
            ax.set_ylabel(_axis_label(g.dims[planes[c][1]], g.unit))
            ax.set_title(g.name, fontsize=10)
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(fontsize=7)
    fig.suptitle(f"{title} DMP paths (thin: sessions)".strip(), fontsize=10)
    return save(fig, path)


def _final_policy(run_dir: str, n_values: int) -> tuple[np.ndarray, np.ndarray] | None:
    """theta [S, P, D, B] and goal [S, P, D] of ``final_policy.npz``, or None if it is absent
    (:meth:`pi2jax.run_dir.RunDir.read_final_policy`: never through a link, bounded)."""
    from pi2jax.run_dir import RunDir, RunDirError

    try:
        got = RunDir(run_dir).read_final_policy(max(n_values, 1 << 16))
    except FileNotFoundError:
        return None
    except RunDirError as e:
        raise ValueError(str(e)) from None
    except OSError as e:
        raise ValueError(f"cannot read final_policy.npz: {e.strerror or e}") from None
    return got["theta"], got["goal"]


def _trajectory_jobs(run_dir: str, history: dict[str, Any], task: Task | Capabilities | None, title: str) -> list:
    """The jobs of ``dmp_trajectories.png`` and ``dmp_paths.png``; none for a task without
    ``trajectory`` or a run without ``final_policy.npz``."""
    caps = _capabilities(task)
    if caps is None or caps.trajectory is None:
        return []
    cfg = task.dmp
    s, p = np.shape(history["cost"])[1], int(task.n_primitives)
    final = _final_policy(run_dir, s * p * cfg.n_dims * (cfg.n_basis + 3))
    if final is None:
        return []
    want = ((p, cfg.n_dims, cfg.n_basis), (p, cfg.n_dims))
    if tuple(a.shape[1:] for a in final) != want or final[0].shape[0] != final[1].shape[0]:
        raise ValueError(f"final_policy.npz holds theta {list(final[0].shape)} and goal {list(final[1].shape)}, "
                         f"not [S, P, D, B] = [S, {', '.join(map(str, want[0]))}] and [S, P, D]")
    computed: dict[str, np.ndarray] = {}

    def positions():  # computed once for both plots, by whichever runs first
        if not computed:
            init = task.initial_policy()
            computed["initial"] = trajectories_of(task, np.asarray(init.theta)[None], np.asarray(init.goal)[None])[0]
            computed["learned"] = trajectories_of(task, *final)
        return computed["initial"], computed["learned"]

    groups = dim_groups(task, cfg.n_dims)
    jobs = [("dmp_trajectories.png", lambda path: dmp_trajectories(*positions(), cfg.dt, path, title, groups))]
    if position_groups(groups):
        jobs.append(("dmp_paths.png", lambda path: dmp_paths(*positions(), path, title, groups)))
    return jobs


def write_all(run_dir: str, history: dict[str, Any], task: Task | Capabilities | None = None,
              title: str = "") -> list[str]:
    """Write every plot into ``run_dir``, then the task's own ``task.plot`` hook if it has one.

    A generic figure the task's ``plot`` replaces (its declared ``plot_replaces``) is left out.
    Goal plots are written only when a goal changed (:func:`goals_changed`); the DMP
    trajectory plots where the task has ``trajectory`` and the run its ``final_policy.npz``.
    A plot that cannot be drawn does not fail the run: it is reported in the returned
    messages. One that cannot be written is a failure of the run (as any of its files).

    Returns:
        Messages for the log (one per failure); empty if all went well.

    Raises:
        OSError: a file in ``run_dir`` could not be written (no space, file-size limit,
            ...); its ``filename`` names it.
        TaskError: ``task`` breaks the contract (nothing is written).
    """
    caps = _capabilities(task)
    d = np.shape(history["goal"])[-1]
    jobs = [
        ("learning_curve.png", lambda path: learning_curve(history, path, title)),
        ("cost_components.png", lambda path: cost_components(history, path, title, task)),
        ("metrics.png", lambda path: metrics(history, path, title, task)),
    ]
    if goals_changed(history):
        jobs.append(("goals.png", lambda path: goals(history, path, title, dim_groups(task, d))))
        if d in (2, 3):
            jobs.append(("goals_plane.png", lambda path: goals_plane(history, path, title, dim_groups(task, d))))
    messages = []
    try:
        jobs += _trajectory_jobs(run_dir, history, task, title)
    except Exception as e:  # noqa: BLE001
        messages.append(f"warning: plot dmp_trajectories.png failed: {type(e).__name__}: {e}")
    replaced = set((caps.plot_replaces if caps is not None else None) or ())
    jobs = [(name, fn) for name, fn in jobs if name.removesuffix(".png") not in replaced]
    for name, fn in jobs:
        try:
            fn(os.path.join(run_dir, name))
        except Exception as e:  # noqa: BLE001
            plt.close("all")
            if _unwritten(e, run_dir):
                raise
            messages.append(f"warning: plot {name} failed: {type(e).__name__}: {e}")
    if caps is not None and caps.plot is not None:
        try:
            caps.plot(run_dir, history)
        except Exception as e:  # noqa: BLE001
            plt.close("all")
            if _unwritten(e, run_dir):
                raise
            messages.append(f"warning: {caps.name}.plot failed: {type(e).__name__}: {e}")
    return messages


def _capabilities(task: Task | Capabilities | None) -> Capabilities | None:
    """What the plots read of a task: its checked capabilities
    (:func:`pi2jax.tasks.capabilities`), the :class:`Capabilities` given in its place, or
    None for no task (plotted with the defaults).

    Raises:
        TaskError: ``task`` breaks the contract (:func:`pi2jax.tasks.check`).
    """
    if task is None or isinstance(task, Capabilities):
        return task
    from pi2jax import tasks

    return tasks.capabilities(task)


def _unwritten(e: BaseException, run_dir: str) -> bool:
    """Whether ``e`` is a file of ``run_dir`` that could not be written (:func:`save`)."""
    name = getattr(e, "filename", None) if isinstance(e, OSError) else None
    return isinstance(name, str) and os.path.dirname(os.path.abspath(name)) == os.path.abspath(run_dir)
