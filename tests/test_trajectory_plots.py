"""The DMP trajectory and path plots (pi2jax.plots) for tasks with ``trajectory``: written by
``write_all`` for a toy run, one panel per primitive and DMP dimension, paths only where a dim
group is a position; the learning curve's log axes and band."""

import os

import numpy as np
import pytest

from pi2jax import plots, tasks, trainer
from pi2jax.plots import DimGroup
from pi2jax.tasks import toy
from pi2jax.types import Capabilities

pytestmark = pytest.mark.medium

PNG = b"\x89PNG\r\n\x1a\n"


def _visible(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def _is_png(path):
    with open(path, "rb") as f:
        head = f.read(8)
    return head == PNG and os.path.getsize(path) > 1000


def _train(tmp_path, env, n_updates=4, sessions=2):
    cfg = {"name": "t", "env": env, "learner": {"n_trials": 5, "strategy": "shape"},
           "exploration": {"shape_noise": [20.0]},
           "run": {"n_updates": n_updates, "n_sessions": sessions, "checkpoint_every": n_updates, "plots": True}}
    out = tmp_path / "run"
    _, history = trainer.train(cfg, str(out))
    return out, history


@pytest.mark.slow  # a toy run and its figures
def test_a_toy_run_writes_trajectories_and_paths_with_one_panel_per_dimension(tmp_path, figures):
    out, history = _train(tmp_path, {"name": "two_primitives", "n_basis": 5, "dt": 0.02})
    for name in ("dmp_trajectories.png", "dmp_paths.png", "learning_curve.png"):
        assert _is_png(out / name), name
    figs = dict(figures)
    task = toy.make("two_primitives", {"n_basis": 5, "dt": 0.02})
    p, d = task.n_primitives, task.dmp.n_dims
    panels = _visible(figs["dmp_trajectories.png"])
    assert len(panels) == p * d == 4
    assert [ax.get_title() for ax in panels] == ["primitive 1: point position: x", "primitive 1: point position: y",
                                                 "primitive 2: point position: x", "primitive 2: point position: y"]
    # every panel: S session lines, their mean and the initial motion, T samples each
    s, t = history["cost"].shape[1], task.dmp.n_steps
    for ax in panels:
        lines = ax.get_lines()
        assert len(lines) == s + 2 and all(len(ln.get_xdata()) == t for ln in lines)
    # the dashed initial line of primitive 1, y is the initial policy's motion
    init = np.asarray(task.trajectory(task.initial_policy()).x)  # [P, T, D]
    dashed = [ln for ln in panels[1].get_lines() if ln.get_linestyle() == "--"]
    np.testing.assert_allclose(dashed[0].get_ydata(), init[0, :, 1], rtol=1e-6, atol=1e-7)
    # the learned mean is the mean of the sessions of final_policy.npz
    with np.load(out / "final_policy.npz") as z:
        learned = plots.trajectories_of(task, z["theta"], z["goal"])
    assert learned.shape == (s, p, t, d)
    mean = [ln for ln in panels[2].get_lines() if ln.get_label().startswith("learned")][0]
    np.testing.assert_allclose(mean.get_ydata(), learned[:, 1, :, 0].mean(axis=0), rtol=1e-5, atol=1e-6)
    assert len(_visible(figs["dmp_paths.png"])) == 1  # one 2-D position group: the x-y plane


def test_many_dimensions_and_no_position_group(tmp_path, figures):
    """11 dims in 3 groups (a grasp-like DMP) lay out on a grid; a 3-D position gets x-y and
    x-z; groups that are no position get no path plot."""
    rng = np.random.default_rng(0)
    init, learned = rng.normal(size=(1, 30, 11)), rng.normal(size=(3, 1, 30, 11))
    groups = (DimGroup("palm position", "m", ("x", "y", "z")), DimGroup("palm quaternion", "", ("w", "x", "y", "z")),
              DimGroup("hand joints", "rad", ("spread", "f1", "f2", "thumb")))
    plots.dmp_trajectories(init, learned, 0.01, str(tmp_path / "tr.png"), "t", groups)
    assert plots.dmp_paths(init, learned, str(tmp_path / "paths.png"), "t", groups) == str(tmp_path / "paths.png")
    tr, paths = figures[0][1], figures[1][1]
    assert len(_visible(tr)) == 11 and _visible(tr)[10].get_ylabel() == "thumb (rad)"
    assert [ax.get_xlabel() + " " + ax.get_ylabel() for ax in _visible(paths)] == ["x (m) y (m)", "x (m) z (m)"]
    assert plots.position_groups(groups) == [(groups[0], (0, 1, 2))]
    assert plots.position_groups(groups[1:]) == []
    assert plots.position_groups((DimGroup("position", "", ("a", "b", "c", "d")),)) == []  # 4-D is no path
    assert plots.dmp_paths(init, learned, str(tmp_path / "none.png"), "t", groups[1:]) is None
    assert not (tmp_path / "none.png").exists()
    with pytest.raises(ValueError, match=r"expected \[S, P, T, D\]"):
        plots.dmp_trajectories(init, learned[:, :, :10], 0.01, str(tmp_path / "bad.png"))


def test_write_all_without_trajectory_or_final_policy_draws_no_trajectories(tmp_path):
    tasks.register("test_trajectory_plots_point", lambda o: toy.make("viapoint", o))
    task = tasks.make("test_trajectory_plots_point", {"n_basis": 5, "dt": 0.05})
    s = 2
    history = {"update": np.arange(3), "trials": np.arange(3) * 5, "cost": np.ones((3, s)),
               "components": {"acc": np.ones((3, s))}, "goal": np.zeros((3, s, 1, 2))}
    assert plots.write_all(str(tmp_path), history, task) == []  # no final_policy.npz yet
    assert not (tmp_path / "dmp_trajectories.png").exists()
    init = task.initial_policy()
    np.savez(tmp_path / "final_policy.npz", theta=np.stack([np.asarray(init.theta)] * s),
             goal=np.stack([np.asarray(init.goal)] * s))
    assert plots.write_all(str(tmp_path), history, task) == []
    assert _is_png(tmp_path / "dmp_trajectories.png") and _is_png(tmp_path / "dmp_paths.png")

    other = tmp_path / "other"
    other.mkdir()
    (other / "final_policy.npz").write_bytes((tmp_path / "final_policy.npz").read_bytes())
    assert plots.write_all(str(other), history, Capabilities(name="plain")) == []  # no trajectory: no plot, no message
    assert not (other / "dmp_trajectories.png").exists()
    # a damaged final policy is a message, never a failed run
    (tmp_path / "final_policy.npz").write_bytes(b"not a zip file")
    msgs = plots.write_all(str(tmp_path), history, task)
    assert len(msgs) == 1 and msgs[0].startswith("warning: plot dmp_trajectories.png failed") and "damaged" in msgs[0]


# ------------------------------------------------------------------------- learning curve


def _history(cost):
    u = cost.shape[0]
    return {"update": np.arange(u), "trials": np.arange(u) * 10, "cost": cost}


def test_log_band_is_positive_and_finite_where_mu_minus_sigma_is_negative(tmp_path, figures):
    cost = np.array([[100.0, 90.0, 110.0], [10.0, 0.2, 30.0], [1.0, 0.01, 3.0], [0.5, 0.002, 2.0]])
    assert np.any(cost.mean(axis=1) - cost.std(axis=1, ddof=1) < 0)  # mu - sigma would leave a log axis
    g, glo, ghi = plots.band(cost, log=True)
    assert np.all(np.isfinite([g, glo, ghi])) and np.all(glo > 0) and np.all(glo <= g) and np.all(g <= ghi)
    logs = np.log(cost)
    np.testing.assert_allclose(np.log(g), logs.mean(axis=1))
    np.testing.assert_allclose(np.c_[glo, ghi], np.quantile(cost, plots.BAND, axis=1).T)  # 10-90 % of sessions
    plots.learning_curve(_history(cost), str(tmp_path / "lc.png"))
    ax = figures[0][1].axes[0]
    assert ax.get_yscale() == "log" and ax.get_xscale() == "linear"
    (poly,) = ax.collections
    ys = np.concatenate([p.vertices[:, 1] for p in poly.get_paths()])
    assert np.all(np.isfinite(ys)) and np.all(ys > 0)
    np.testing.assert_allclose(np.sort(np.unique(np.round(ys, 9))), np.sort(np.unique(np.round(np.r_[glo, ghi], 9))))


def test_log_axes_only_where_the_data_call_for_them(tmp_path, figures):
    flat = np.array([[2.0, 3.0], [1.0, 1.5], [0.5, 0.4]])  # 0.9 decades: linear
    assert not plots.use_log_cost(flat) and plots.use_log_cost(flat * [[1.0], [1.0], [0.1]])
    assert not plots.use_log_cost(np.array([[5.0, -1.0], [1e-3, 1e-4]]))  # a cost <= 0: never log
    plots.learning_curve(_history(flat), str(tmp_path / "a.png"))
    long = np.exp(-np.linspace(0, 8, 301))[:, None] * [1.0, 2.0]  # 300 updates over 3.5 decades
    plots.learning_curve(_history(long), str(tmp_path / "b.png"))
    plots.learning_curve(_history(long), str(tmp_path / "c.png"), log_y=False, log_x=False)
    (a, b, c) = (f[1].axes[0] for f in figures)
    assert (a.get_yscale(), a.get_xscale()) == ("linear", "linear")
    assert (b.get_yscale(), b.get_xscale()) == ("log", "symlog")
    assert (c.get_yscale(), c.get_xscale()) == ("linear", "linear")
    assert all(_is_png(tmp_path / n) for n in ("a.png", "b.png", "c.png"))
    # a row of non-positive costs gives no band there (NaN), not an error
    g, lo, hi = plots.band(np.array([[1.0, 2.0], [0.0, -1.0]]), log=True)
    assert np.isfinite(g[0]) and np.isnan(g[1])
