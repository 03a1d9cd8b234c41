"""The analysis of a finished run of one of the paper's experiments.

A grasp run is loaded with :func:`pi2jax.evaluate.load_run` and its initial policy, learned
policies and the two ablations go through :func:`pi2jax.evaluate.evaluate_policies` (one
compiled program, each policy scored on its own: :func:`pi2jax.evaluate.per_policy`) on the
run's backend at the training contexts. Learning curves (per session), lifting counts and the
pick-and-place features come from the run's ``metrics.jsonl``
(:func:`pi2jax.trainer.load_history`, the trainer's noise-free evaluation after every update).
Statistics: :mod:`pi2jax.stats` over sessions.

Axis letters: ``S`` sessions, ``C`` contexts, ``U`` updates + 1.
"""

from __future__ import annotations

import os

import numpy as np

from pi2jax import stats

from .experiments import analysis_group

__all__ = ["grasp_analysis", "pickplace_analysis", "analyse"]


def _change(component: np.ndarray) -> dict:
    """Summary over sessions of the change of a [U, S] quantity from the first to the last update."""
    return stats.summary(component[-1] - component[0])


def _curves(cost: np.ndarray) -> dict:
    """The learning curve: mean and σ over sessions per update, and every session's [S][U]."""
    return dict(mean=cost.mean(1).tolist(), std=stats.sample_std(cost, axis=1).tolist(), sessions=cost.T.tolist())


def grasp_analysis(run_dir: str) -> dict:
    """Costs, the ablation, per-position success / lifting, goal shifts of a finished grasp run.

    Success counts use :data:`pi2jax.evaluate.SUCCESS_THRESHOLD`; "lifted" is the task's
    ``lifted`` metric (its ``lifted_height`` and tilt test). ``goal_closer_m``: how much
    nearer the bottle's perceived position the palm's goal ends (in the table's plane).
    """
    from pi2jax import batch, evaluate, trainer
    from pi2jax.learner import Policy

    run = evaluate.load_run(run_dir)
    exp, learned = run.experiment, run.learned
    init = evaluate.initial_policies(run)
    ev = evaluate.evaluate_policies(run, {
        "initial": init, "learned": learned, "learned_theta_initial_goal": Policy(learned.theta, init.goal),
        "initial_theta_learned_goal": Policy(init.theta, learned.goal)})
    thr = evaluate.SUCCESS_THRESHOLD
    success = np.asarray(ev["learned"].metrics["success"], float)  # [S, C]
    lifted = np.asarray(ev["learned"].metrics["lifted"], float) > 0.5  # [S, C]
    hist = trainer.load_history(run_dir)
    lifted_hist = hist["components"]["lifted"]  # [U, S], mean over C: 1 = lifted at every position
    goal = hist["goal"][:, :, 0, :3]  # [U, S, 3] the palm's goal
    bottle = np.asarray(exp.task.scene.bottle_rest, float)
    closer = (np.linalg.norm(goal[0, :, :2] - bottle[:2], axis=1) - np.linalg.norm(goal[-1, :, :2] - bottle[:2], axis=1))
    return dict(
        sessions=int(learned.theta.shape[0]), updates=int(hist["update"][-1]), trials=int(hist["trials"][-1]),
        backend=batch.resolve_backend(exp.task, exp.config.run.backend), evaluation="per policy",
        contexts=np.asarray(exp.task.contexts).tolist(), success_threshold=thr,
        cost={k: stats.summary(np.asarray(e.cost, float).mean(1)) for k, e in ev.items()},
        success_all=stats.count(np.all(success >= thr, axis=1)),
        lifted_all=stats.count(np.all(lifted, axis=1)),
        initial_success_all=stats.count(np.all(np.asarray(ev["initial"].metrics["success"]) >= thr, axis=1)),
        failing_per_context=np.sum(success < thr, axis=0).astype(int).tolist(),
        success_per_session=success.tolist(),
        lifted_all_per_update=[int(v) for v in np.sum(lifted_hist >= 1.0 - 1e-6, axis=1)],
        trainer_cost=dict(initial=stats.summary(hist["cost"][0]), final=stats.summary(hist["cost"][-1]),
                          curve=_curves(hist["cost"])),
        goal_shift_m={axis: stats.summary(goal[-1, :, i] - goal[0, :, i]) for i, axis in enumerate("xyz")},
        goal_initial=goal[0, 0].tolist(), bottle=bottle.tolist(), goal_closer_m=stats.summary(closer),
        train_elapsed_s=float(hist["elapsed"][-1]),
    )


def pickplace_analysis(run_dir: str) -> dict:
    """Costs, the learning curves, the features F1-F3 and the final cost's parts, from the
    run's ``metrics.jsonl``.

    F1 / F2: change of the z of g1 / g2; F3: change of the minimum y of DMP 2 (``min_y2``);
    ``placed``: the task's own test (:meth:`scene.placed`, through the task registry).
    """
    from pi2jax import config as config_lib
    from pi2jax import tasks, trainer

    hist = trainer.load_history(run_dir)
    c, cost = hist["components"], hist["cost"]
    cfg = config_lib.load(os.path.join(run_dir, "config.yaml"), recorded=True)
    parts = {k: stats.summary(c[k][-1]) for k in ("cost_acc", "cost_avoid", "cost_G", "terminal") if k in c}
    placed = None
    if all(k in c for k in ("blowup", "dropped_frac", "terminal")):
        env = {k: v for k, v in cfg.env.items() if k != "name"}
        scene = tasks.make(cfg.env["name"], env).scene
        placed = [np.asarray(scene.placed(np, {k: v[u] for k, v in c.items()})) > 0.5 for u in range(len(cost))]
    return dict(
        sessions=int(cost.shape[1]), updates=int(hist["update"][-1]), trials=int(hist["trials"][-1]),
        backend=cfg.run.backend, initial=stats.summary(cost[0]), final=stats.summary(cost[-1]), curve=_curves(cost),
        F1=_change(c["F1"]), F2=_change(c["F2"]), F3=_change(c["min_y2"]),
        final_parts=parts, acc_share=stats.summary(c["cost_acc"][-1] / np.maximum(cost[-1], 1e-12)),
        **(dict(placed=stats.count(placed[-1]), placed_per_update=[int(p.sum()) for p in placed],
                placed_initial=stats.count(placed[0])) if placed else {}),
        train_elapsed_s=float(hist["elapsed"][-1]),
    )


def analyse(name: str, run_dir: str) -> dict:
    """The analysis of experiment ``name`` (its group's) on a finished run directory."""
    return grasp_analysis(run_dir) if analysis_group(name) == "grasp" else pickplace_analysis(run_dir)
