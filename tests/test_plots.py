"""Plots of a run (pi2jax.plots, envs/grasp/plot.py): what each figure draws, from synthetic
histories (the plots are functions of the history only) and the grasp task's DMP paths (no
physics)."""

import os

import matplotlib.colors as mcolors
import numpy as np
import pytest

from pi2jax import plots
from pi2jax.dmp import DmpConfig
from pi2jax.plots import DimGroup
from pi2jax.tasks import TaskError
from pi2jax.types import Capabilities

U, S = 4, 3


def history(p=1, d=11, moving_goal=True, components=None, seed=0):
    rng = np.random.default_rng(seed)
    goal = np.broadcast_to(rng.normal(size=(1, 1, p, d)), (U, S, p, d)).copy()
    if moving_goal:
        goal += np.cumsum(rng.normal(scale=0.01, size=(U, S, p, d)), axis=0) * (np.arange(U) > 0)[:, None, None, None]
    comp = components or {
        "success": rng.uniform(size=(U, S)),
        "terminal": rng.uniform(size=(U, S)),
        "acc_cost": rng.uniform(size=(U, S)) * 0.01,
        "contact_f1": rng.uniform(size=(U, S)),
        "bottle_lift": rng.uniform(size=(U, S)) * 0.1,
        "control_cost": np.full((U, S), 1e-3),
    }
    cost = sum(v for k, v in comp.items() if k in ("terminal", "acc_cost", "control_cost"))
    return {"update": np.arange(U), "trials": np.arange(U) * 10, "cost": cost, "components": comp, "goal": goal,
            "explore_cost": np.zeros((U, S))}


@pytest.fixture
def figures(monkeypatch):
    """Every figure passed to plots.save (which still writes it)."""
    seen = []
    real = plots.save

    def save(fig, path, dpi=100):
        seen.append(fig)
        return real(fig, path, dpi)

    monkeypatch.setattr(plots, "save", save)
    return seen


class StandIn:
    """A task keeping the contract with nothing but the Task protocol and the capabilities
    given (the plots read no physics: it is never rolled out)."""

    name = "fake"
    n_primitives = 1
    contexts = np.zeros((1, 1))

    def __init__(self, noise_groups, **capabilities):
        self.noise_groups = noise_groups
        self.dmp = DmpConfig(n_dims=sum(noise_groups), n_basis=3)
        for attr, value in capabilities.items():
            setattr(self, attr, value)

    def initial_policy(self):
        raise AssertionError("a stand-in is not rolled out")

    def rollout(self, policy, context):
        raise AssertionError("a stand-in is not rolled out")


def grasp_like():
    return StandIn((3, 4, 4), dim_groups=(
        DimGroup("palm position", "m", ("x", "y", "z")), DimGroup("palm quaternion", "", ("w", "x", "y", "z")),
        DimGroup("hand joints", "rad", ("spread", "finger 1", "finger 2", "thumb"))))


def test_goals_one_panel_per_group_with_units_and_distinct_colours(tmp_path, figures):
    h = history(p=2)
    plots.goals(h, str(tmp_path / "goals.png"), "t", plots.dim_groups(grasp_like(), 11))
    (fig,) = figures
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 2 * 3  # P x groups
    assert [ax.get_title() for ax in axes[:3]] == ["primitive 1: palm position", "primitive 1: palm quaternion",
                                                  "primitive 1: hand joints"]
    assert axes[0].get_ylabel().endswith("(m)") and axes[2].get_ylabel().endswith("(rad)")
    assert axes[1].get_ylabel().endswith("(no unit)")  # quaternion components have no unit
    for ax in axes:
        lines = [ln for ln in ax.get_lines() if ln.get_label() and not ln.get_label().startswith("_")]
        colors = {mcolors.to_hex(ln.get_color()) for ln in lines}
        assert len(colors) == len(lines) > 0, ax.get_title()
    assert os.path.getsize(tmp_path / "goals.png") > 1000


def test_dim_groups_fallback_and_many_dims_get_distinct_colours(tmp_path, figures):
    groups = plots.dim_groups(StandIn((3, 4, 4)), 11)  # a task without dim_groups: one group per noise group
    assert [len(g.dims) for g in groups] == [3, 4, 4] and groups[1].dims[0] == "d3"
    assert [len(g.dims) for g in plots.dim_groups(None, 12)] == [12]
    assert [len(g.dims) for g in plots.dim_groups(Capabilities(name="caps"), 12)] == [12]  # no noise groups known
    plots.goals(history(d=12), str(tmp_path / "g.png"), "t", plots.dim_groups(None, 12))
    lines = [ln for ln in figures[0].axes[0].get_lines() if not ln.get_label().startswith("_")]
    assert len({mcolors.to_hex(ln.get_color()) for ln in lines}) == 12


def test_cost_terms_are_split_from_other_metrics(tmp_path, figures):
    h = history()
    assert plots.cost_terms(h) == ["terminal", "acc_cost", "control_cost"]
    plots.cost_components(h, str(tmp_path / "c.png"), "t")
    plots.metrics(h, str(tmp_path / "m.png"), "t")
    cost_fig, metric_fig = figures
    labels = [t.get_text() for t in cost_fig.axes[0].get_legend().get_texts()]
    assert labels == ["total", "terminal", "acc_cost", "control_cost"]
    titles = [ax.get_title() for ax in metric_fig.axes if ax.get_visible()]
    assert titles == ["success", "contact_f1", "bottle_lift"]
    # the task may say which are cost terms (a task, or its capabilities)
    assert plots.cost_terms(h, StandIn((11,), cost_terms=("terminal",))) == ["terminal", "control_cost"]
    assert plots.cost_terms(h, Capabilities(name="t", cost_terms=("terminal",))) == ["terminal", "control_cost"]
    assert plots.cost_terms(h, StandIn((11,))) == ["terminal", "acc_cost", "control_cost"]  # undeclared: by name
    # what is not a task is refused by the contract, not read attribute by attribute
    class NotATask:
        cost_terms = ("terminal",)

    with pytest.raises(TaskError, match="has no attribute 'name'"):
        plots.cost_terms(h, NotATask())


def test_cost_terms_found_by_their_sum():
    rng = np.random.default_rng(1)
    comp = {"acc": rng.uniform(size=(U, S)), "via": rng.uniform(size=(U, S)), "control_cost": np.zeros((U, S))}
    h = history(components=comp)
    h["cost"] = comp["acc"] + comp["via"]
    assert plots.cost_terms(h) == ["acc", "via", "control_cost"]
    h["cost"] = comp["acc"]  # via is not part of the cost: only the named ones
    assert plots.cost_terms(h) == ["control_cost"]


@pytest.mark.parametrize("moving", [True, False])
def test_write_all_skips_goal_plots_when_the_goal_never_moved(tmp_path, moving):
    h = history(d=2, moving_goal=moving)
    assert plots.goals_changed(h) is moving
    assert plots.write_all(str(tmp_path), h, None, "t") == []
    written = sorted(os.listdir(tmp_path))
    expect = ["cost_components.png", "learning_curve.png", "metrics.png"]
    assert written == sorted(expect + (["goals.png", "goals_plane.png"] if moving else []))


# ------------------------------------------------------------------------------ grasp


@pytest.fixture(scope="module")
def grasp_task():
    from envs.grasp import GraspConfig, GraspTask

    return GraspTask(GraspConfig(dmp_dt=0.02))


@pytest.mark.slow  # builds the MJX grasp task
def test_grasp_palm_paths_start_reach_the_goal_and_lift(grasp_task):
    from envs.grasp.plot import palm_paths

    init = grasp_task.initial_policy()
    moved = init._replace(goal=init.goal.at[0, 0].add(0.03))
    p = palm_paths(grasp_task, [init, moved])
    t = grasp_task.dmp.n_steps
    assert p.shape == (2, t + grasp_task.config.n_lift, 3)
    np.testing.assert_allclose(p[:, 0], np.tile(np.asarray(grasp_task.x0[:3]), (2, 1)), atol=2e-3)
    np.testing.assert_allclose(p[0, t - 1], np.asarray(init.goal[0, :3]), atol=3e-3)  # the DMP converges
    np.testing.assert_allclose(p[1, t - 1, 0] - p[0, t - 1, 0], 0.03, atol=3e-3)
    np.testing.assert_allclose(p[:, -1, 2] - p[:, t - 1, 2], grasp_task.config.lift_height, atol=1e-6)


@pytest.mark.slow  # builds the MJX grasp task
def test_grasp_plot_hook(grasp_task, tmp_path):
    from envs.grasp.plot import plot_run

    init = grasp_task.initial_policy()
    theta = np.stack([np.asarray(init.theta)] * 2)
    goal = np.stack([np.asarray(init.goal), np.asarray(init.goal) + 0.02])
    np.savez(tmp_path / "final_policy.npz", theta=theta, goal=goal)
    out = plot_run(grasp_task, str(tmp_path), history())
    assert sorted(os.path.basename(f) for f in out) == ["goals_xy.png", "paths.png"]
    assert all(os.path.getsize(f) > 1000 for f in out)
    os.remove(tmp_path / "goals_xy.png")
    out = plot_run(grasp_task, str(tmp_path), history(moving_goal=False))
    assert [os.path.basename(f) for f in out] == ["paths.png"] and not (tmp_path / "goals_xy.png").exists()


def test_compared_learning_curves_use_the_positive_log_band(tmp_path, figures):
    cost = np.array([[50.0, 40.0, 60.0], [5.0, 0.05, 20.0], [0.5, 0.001, 2.0]])
    runs = {"a": {"trials": np.arange(3) * 10, "cost": cost}, "b": {"trials": np.arange(3) * 10, "cost": cost * 2}}
    assert np.any(cost.mean(axis=1) - cost.std(axis=1, ddof=1) < 0)  # mu - sigma would leave a log axis
    plots.compare_learning_curves(runs, str(tmp_path / "cmp.png"), "t")
    ax = figures[0].axes[0]
    assert ax.get_yscale() == "log"
    for poly in ax.collections:
        ys = np.concatenate([p.vertices[:, 1] for p in poly.get_paths()])
        assert np.all(np.isfinite(ys)) and np.all(ys > 0)
