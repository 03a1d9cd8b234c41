"""Plots that don't lie: bands that stay inside the range the values can
take, a label (and for the metrics, a unit) on every axis, one paths figure per run, and a
rendered hand whose palm and fingers stand out, seen from a close camera with its contacts.

The bands are read back from the matplotlib artists (the ``PolyCollection`` of
``fill_between``); the scenes are loaded with ``mujoco`` directly (nothing compiled)."""

import os

import numpy as np
import pytest
import yaml

from pi2jax import plots, tasks, trainer
import toyrun

pytestmark = pytest.mark.medium

REPO = toyrun.REPO


def _band_ys(ax) -> np.ndarray:
    """The y values of every band (fill_between) drawn on ``ax``."""
    ys = [p.vertices[:, 1] for poly in ax.collections for p in poly.get_paths()]
    assert ys, "no band drawn"
    return np.concatenate(ys)


# three sessions, one of which fails: mu - sigma < 0 and mu + sigma > 1 at every update
SKEWED = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.9], [0.0, 0.0, 0.8], [0.0, 0.0, 0.7]])


def _history(cost, components):
    u = cost.shape[0]
    return {"update": np.arange(u), "trials": np.arange(u) * 10, "cost": cost, "components": components,
            "goal": np.zeros((u, cost.shape[1], 1, 2))}


def test_a_cost_band_never_goes_below_zero(tmp_path, figures):
    m, s = SKEWED.mean(axis=1), SKEWED.std(axis=1, ddof=1)
    assert np.all(m - s < 0)  # the premise: a mu - sigma band would leave the costs' range
    h = _history(SKEWED, {"terminal": SKEWED, "acc_cost": SKEWED * 0.01})
    plots.learning_curve(h, str(tmp_path / "lc.png"))
    plots.cost_components(h, str(tmp_path / "cc.png"))
    for _, fig in figures:
        ax = fig.axes[0]
        assert ax.get_yscale() == "linear"
        assert np.min(_band_ys(ax)) >= 0.0
        legend = ax.get_legend()
        texts = [t.get_text() for t in legend.get_texts()] + [legend.get_title().get_text()]
        assert "10–90 % of 3 sessions" in " ".join(texts)  # the legend says what the band is


def test_a_success_band_stays_in_zero_one(tmp_path, figures):
    success = 1.0 - SKEWED  # two sessions succeed, one fails
    assert np.all(success.mean(axis=1) + success.std(axis=1, ddof=1) > 1)
    h = _history(SKEWED, {"terminal": SKEWED, "success": success, "contact_f1": success})
    assert plots.metrics(h, str(tmp_path / "m.png")) is not None
    (_, fig), = figures
    for ax in (a for a in fig.axes if a.get_visible()):
        ys = _band_ys(ax)
        assert np.min(ys) >= 0.0 and np.max(ys) <= 1.0, ax.get_title()


def _toy_run(tmp_path, env="reach_obstacle"):
    cfg = toyrun.config(plots=True, n_sessions=2, n_updates=3, checkpoint_every=3)
    cfg["env"] = {"name": env, "n_basis": 5, "dt": 0.02}
    out = tmp_path / "run"
    trainer.train(cfg, str(out))
    return out


def test_every_axis_of_a_run_is_labelled_and_the_metrics_have_units(tmp_path, figures):
    out = _toy_run(tmp_path)  # the obstacle task: a success metric, so metrics.png is drawn
    names = [n for n, _ in figures]
    assert "metrics.png" in names and "learning_curve.png" in names, names
    for name, fig in figures:
        for ax in (a for a in fig.axes if a.get_visible()):
            assert ax.get_xlabel().strip() and ax.get_ylabel().strip(), (name, ax.get_title())
            if name != "dmp_trajectories.png":  # a time axis, already in s
                assert ax.get_xlabel().startswith("update") or "(" in ax.get_xlabel(), (name, ax.get_xlabel())
    metrics_fig = dict(figures)["metrics.png"]
    units = tasks.capabilities(tasks.make("reach_obstacle")).metric_units
    for ax in (a for a in metrics_fig.axes if a.get_visible()):
        assert ax.get_title() in units
        assert ax.get_ylabel().endswith(f"({units[ax.get_title()]})"), ax.get_ylabel()
    for name in ("learning_curve.png", "cost_components.png"):
        assert dict(figures)[name].axes[0].get_ylabel().startswith("cost ("), name
    assert os.path.exists(out / "metrics.png")


def test_the_tasks_declare_a_unit_for_every_metric():
    import jax

    task = tasks.make("reach_obstacle")
    shapes = jax.eval_shape(task.rollout, task.initial_policy(), task.contexts[0])
    units = tasks.capabilities(task).metric_units
    assert set(shapes.metrics) <= set(units)
    for name in ("grasp", "pickplace"):
        caps = tasks.capabilities(_scene_task(name))
        assert caps.metric_units and all(isinstance(u, str) and u for u in caps.metric_units.values()), name
    assert {"success", "contact_f1", "bottle_lift", "lowest_hand_z"} <= set(tasks.capabilities(_scene_task("grasp")).metric_units)


def _scene_task(name):
    """The worktree's scene task (``envs``), not the installed one."""
    if name == "grasp":
        from envs.grasp import GraspConfig, GraspTask

        return GraspTask(GraspConfig(dmp_dt=0.02))
    from envs.pickplace import env as pp

    return pp.make({})


def test_a_task_that_plots_its_own_paths_gets_no_generic_path_plot(tmp_path):
    """The scenes draw their paths with the scene (``paths.png``): the generic
    ``dmp_paths.png`` is left out, through the declared ``plot_replaces``."""
    grasp = _scene_task("grasp")
    caps = tasks.capabilities(grasp)
    assert "dmp_paths" in caps.plot_replaces
    assert "dmp_paths" in tasks.capabilities(_scene_task("pickplace")).plot_replaces
    init = grasp.initial_policy()
    theta = np.stack([np.asarray(init.theta)] * 2)
    goal = np.stack([np.asarray(init.goal), np.asarray(init.goal) + 0.02])
    np.savez(tmp_path / "final_policy.npz", theta=theta, goal=goal)
    u, s = 3, 2
    comp = {"success": np.ones((u, s)), "terminal": np.zeros((u, s)), "acc_cost": np.full((u, s), 0.1)}
    g = np.broadcast_to(np.asarray(init.goal)[None, None], (u, s, 1, 11)).copy()
    h = {"update": np.arange(u), "trials": np.arange(u) * 4, "cost": np.full((u, s), 0.1), "components": comp,
         "goal": g}
    assert plots.write_all(str(tmp_path), h, grasp) == []
    assert (tmp_path / "paths.png").exists() and (tmp_path / "dmp_trajectories.png").exists()
    assert not (tmp_path / "dmp_paths.png").exists()


def test_a_toy_run_without_its_own_paths_keeps_the_generic_one(tmp_path):
    out = _toy_run(tmp_path, "viapoint")
    assert (out / "dmp_paths.png").exists() and not (out / "paths.png").exists()


# ---------------------------------------------------------------------------- the rendered scene

SCENES = {"grasp": os.path.join(REPO, "envs", "grasp", "grasp.xml"),
          "pickplace": os.path.join(REPO, "envs", "pickplace", "pickplace.xml")}


def _subtree(m, root: int) -> set[int]:
    out = {root}
    for b in range(m.nbody):
        anc = b
        while anc > 0 and anc not in out:
            anc = m.body_parentid[anc]
        if anc in out:
            out.add(b)
    return out


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_the_hand_stands_out_in_the_rendered_scene(scene):
    import mujoco

    from pi2jax import render_frames

    m = mujoco.MjModel.from_xml_path(SCENES[scene])
    opt = render_frames.scene_option()
    hand = _subtree(m, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand"))
    drawn = [g for g in range(m.ngeom) if m.geom_bodyid[g] in hand and opt.geomgroup[m.geom_group[g]]]
    for body in ("hand", "f1_prox", "f2_prox", "th_prox"):  # the palm and each finger's links are drawn
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        assert any(m.geom_bodyid[g] == b for g in drawn), body
    for g in drawn:
        rgba = m.geom_rgba[g]
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        assert rgba[3] > 0.5 and float(np.mean(rgba[:3])) > 0.4, (name, rgba)
    # the fingers' colour differs from the palm's, and both from the object's
    palm = m.geom_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "palm_vis")][:3]
    finger = m.geom_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "f1_dist_col")][:3]
    obj = m.geom_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "bottle" if scene == "grasp" else "tube")][:3]
    assert np.abs(palm - finger).max() > 0.3 and np.abs(finger - obj).max() > 0.3 and np.abs(palm - obj).max() > 0.3
    assert opt.flags[mujoco.mjtVisFlag.mjVIS_CONTACTPOINT] and opt.flags[mujoco.mjtVisFlag.mjVIS_CONTACTFORCE]


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_the_scenes_have_a_close_camera_and_render_uses_it(scene):
    import mujoco

    from pi2jax import render_frames

    m = mujoco.MjModel.from_xml_path(SCENES[scene])
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
    assert "closeup" in names and "overview" in names
    assert render_frames._camera(m, mujoco.MjData(m), None) == "closeup"
    assert render_frames._camera(m, mujoco.MjData(m), "overview") == "overview"
    # closer than the overview: to the object at rest
    obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "bottle" if scene == "grasp" else "tube")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    dist = {n: np.linalg.norm(d.cam_xpos[names.index(n)] - d.xpos[obj]) for n in ("closeup", "overview")}
    assert dist["closeup"] < 0.75 * dist["overview"], dist


def test_the_readme_shows_the_quick_start_learning_curve():
    with open(os.path.join(REPO, "README.md")) as f:
        readme = f.read()
    assert "](docs/quickstart_learning_curve.png)" in readme
    with open(os.path.join(REPO, "docs", "quickstart_learning_curve.png"), "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    with open(os.path.join(REPO, "configs", "grasp_x.yaml")) as f:
        assert yaml.safe_load(f)["name"] == "grasp_x"  # the quick start's config, which made it
