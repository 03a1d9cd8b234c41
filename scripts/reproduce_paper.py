"""Reproduce the paper's experiments and print its results tables beside ours.

    python scripts/reproduce_paper.py                 # everything, the paper's session counts
    python scripts/reproduce_paper.py --sessions 20   # more sessions per experiment (GPU)
    python scripts/reproduce_paper.py --quick         # CPU smoke run on the test-mode configs
    python scripts/reproduce_paper.py --only grasp    # a subset (grasp, pickplace, strategies)

Runs (each a normal ``train.py`` run directory under ``--out``):
  grasp_x, grasp_y                 Sec. IV, Fig. 9-10: 10 updates, 3 sessions each
  pickplace_up/down_sequence       Sec. V-C1, Fig. 13-14: PI²SEQ, 12 updates, 5 sessions
  pickplace_up_{shape,goal,greedy} Sec. V-C2, Fig. 15 (with pickplace_up_sequence)
It writes ``results.json`` and ``results.md`` into ``--out`` and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import pi2jax  # noqa: E402
from pi2jax import config as config_lib  # noqa: E402
from pi2jax import trainer  # noqa: E402
from pi2jax.learner import Policy  # noqa: E402

STRATEGIES = ("shape", "goal", "greedy", "sequence")


def runs(quick: bool) -> dict[str, tuple[str, list[str]]]:
    if quick:
        gx, gy, p, pd = ("configs/test_grasp.yaml",) * 2 + ("configs/test_pickplace.yaml",) * 2
    else:
        gx, gy, p, pd = "configs/grasp_x.yaml", "configs/grasp_y.yaml", "configs/pickplace_up.yaml", "configs/pickplace_down.yaml"
    out = {
        "grasp_x": (gx, ["env.axis=x"]),
        "grasp_y": (gy, ["env.axis=y"]),
        "pickplace_down_sequence": (pd, ["env.direction=down", "learner.strategy=sequence"]),
    }
    for s in STRATEGIES:
        out[f"pickplace_up_{s}"] = (p, ["env.direction=up", f"learner.strategy={s}"])
    return out


def _ms(x) -> str:
    x = np.asarray(x, float)
    return f"{x.mean():.3f} ± {x.std():.3f}"


def grasp_analysis(run_dir: str) -> dict:
    """Initial / final expected cost, success at every position, and the paper's ablation
    (learned theta with the initial goal, and the initial theta with the learned goal),
    from a finished run directory (its ``final_policy.npz``)."""
    exp = config_lib.build(config_lib.load(os.path.join(run_dir, "config.yaml")))
    task, cfg = exp.task, exp.learner
    hist = trainer.load_history(run_dir)
    final = np.load(os.path.join(run_dir, "final_policy.npz"))
    learned = Policy(theta=jnp.asarray(final["theta"]), goal=jnp.asarray(final["goal"]))
    init = jax.tree.map(lambda x: jnp.broadcast_to(x, (learned.theta.shape[0],) + x.shape), exp.policy)
    evaluate = jax.jit(jax.vmap(lambda p: trainer.evaluate_policy(task, cfg, p).cost))
    per_ctx = jax.jit(jax.vmap(lambda p: jax.vmap(task.rollout, (None, 0))(p, task.contexts).terminal[:, 0]))
    success = 1.0 - np.asarray(per_ctx(learned))  # [S, C]; terminal = 1 - success (Eq. 24)
    return dict(
        initial=hist["cost"][0].tolist(),
        final=hist["cost"][-1].tolist(),
        curve_mean=hist["cost"].mean(1).tolist(),
        success_per_position=success.tolist(),
        all_positions_lifted=int(np.sum(np.all(success > 0.99, axis=1))),
        learned_theta_initial_goal=np.asarray(evaluate(Policy(learned.theta, init.goal))).tolist(),
        initial_theta_learned_goal=np.asarray(evaluate(Policy(init.theta, learned.goal))).tolist(),
        goal_xy=hist["goal"][:, :, 0, :2].mean(1).tolist(),
    )


def pickplace_analysis(run_dir: str) -> dict:
    hist = trainer.load_history(run_dir)
    c = hist["components"]
    return dict(
        initial=hist["cost"][0].tolist(),
        final=hist["cost"][-1].tolist(),
        curve_mean=hist["cost"].mean(1).tolist(),
        F1=(c["F1"][-1] - c["F1"][0]).tolist(),
        F2=(c["F2"][-1] - c["F2"][0]).tolist(),
        F3=(c["min_y2"][-1] - c["min_y2"][0]).tolist(),
    )


def tables(res: dict) -> str:
    lines = []
    if "grasp_x" in res or "grasp_y" in res:
        lines += [
            "### Grasping under uncertainty (Sec. IV)",
            "",
            "| | paper | x axis (ours) | y axis (ours) |",
            "|---|---|---|---|",
        ]
        gx, gy = res.get("grasp_x"), res.get("grasp_y")
        row = lambda label, paper, key: lines.append(  # noqa: E731
            f"| {label} | {paper} | " + " | ".join(_ms(g[key]) if g else "-" for g in (gx, gy)) + " |")
        row("initial expected cost", "0.42", "initial")
        row("after 10 updates", "0.04", "final")
        row("learned θ, initial g", "0.32", "learned_theta_initial_goal")
        row("initial θ, learned g", "0.56", "initial_theta_learned_goal")
        lines.append(
            "| sessions lifting at all 5 positions | 6 / 6 | "
            + " | ".join(f"{g['all_positions_lifted']} / {len(g['final'])}" if g else "-" for g in (gx, gy)) + " |")
        lines.append("")
    pp = {k: v for k, v in res.items() if k.startswith("pickplace")}
    if "pickplace_up_sequence" in pp or "pickplace_down_sequence" in pp:
        lines += [
            "### Pick-and-place with PI²SEQ (Sec. V-C1, Fig. 14): change after learning",
            "",
            "| feature | paper (up) | ours (up) | paper (down) | ours (down) |",
            "|---|---|---|---|---|",
        ]
        up, down = pp.get("pickplace_up_sequence"), pp.get("pickplace_down_sequence")
        for f, name, pu, pd in (("F1", "F1: z of g1 (m)", "decreases", "increases"),
                                ("F2", "F2: z of g2 (m)", "decreases", "increases"),
                                ("F3", "F3: min y of DMP 2 (m)", "decreases", "decreases")):
            lines.append(f"| {name} | {pu} | {_ms(up[f]) if up else '-'} | {pd} | {_ms(down[f]) if down else '-'} |")
        lines.append("")
    if any(f"pickplace_up_{s}" in pp for s in STRATEGIES):
        lines += [
            "### Learning strategies, moving up (Sec. V-C2, Fig. 15): final cost",
            "",
            "| strategy | paper | ours: initial | ours: final | ours: F1 (m) |",
            "|---|---|---|---|---|",
        ]
        paper = {"shape": "higher than PI²SEQ", "goal": "higher than PI²SEQ",
                 "greedy": "> 1.0 (grasps higher)", "sequence": "lowest mean and variance"}
        for s in STRATEGIES:
            r = pp.get(f"pickplace_up_{s}")
            if r:
                lines.append(f"| {s} | {paper[s]} | {_ms(r['initial'])} | {_ms(r['final'])} | {_ms(r['F1'])} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/paper")
    ap.add_argument("--quick", action="store_true", help="test-mode configs (CPU smoke run)")
    ap.add_argument("--sessions", type=int, default=None, help="sessions per experiment (default: the paper's)")
    ap.add_argument("--only", choices=("grasp", "pickplace", "strategies"), nargs="*", default=None)
    ap.add_argument("--runs", nargs="*", default=None, help="run only these (e.g. grasp_y pickplace_up_greedy)")
    ap.add_argument("--analyze", action="store_true", help="only analyse finished runs found in --out")
    ap.add_argument("--devices", type=int, default=1, help="shard sessions over this many devices (0 = all)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    res, timing = {}, {}
    for name, (cfg, overrides) in runs(args.quick).items():
        group = "grasp" if name.startswith("grasp") else (
            "pickplace" if name in ("pickplace_up_sequence", "pickplace_down_sequence") else "strategies")
        if args.only and group not in args.only and not (name == "pickplace_up_sequence" and "strategies" in args.only):
            continue
        if args.runs is not None and name not in args.runs:
            continue
        run_dir = os.path.join(args.out, name)
        if args.analyze:
            if os.path.exists(os.path.join(run_dir, "final_policy.npz")):
                res[name] = grasp_analysis(run_dir) if name.startswith("grasp") else pickplace_analysis(run_dir)
                with open(os.path.join(run_dir, "analysis.json"), "w") as f:
                    json.dump(dict(result=res[name], seconds=None), f)
            continue
        ov = list(overrides) + [f"run.devices={args.devices}", f"name={name}"]
        if args.sessions:
            ov.append(f"run.n_sessions={args.sessions}")
        t = time.perf_counter()
        print(f"== {name}: {cfg} {' '.join(ov)}", flush=True)
        pi2jax.train(cfg, out_dir=run_dir, overrides=ov, overwrite=True, log=print)
        res[name] = grasp_analysis(run_dir) if name.startswith("grasp") else pickplace_analysis(run_dir)
        timing[name] = time.perf_counter() - t
        with open(os.path.join(run_dir, "analysis.json"), "w") as f:
            json.dump(dict(result=res[name], seconds=timing[name]), f)
        print(f"   {name}: {timing[name]:.1f} s", flush=True)
    total = time.perf_counter() - t0
    for name in runs(args.quick):  # runs of earlier invocations into the same --out
        path = os.path.join(args.out, name, "analysis.json")
        if name not in res and os.path.exists(path):
            with open(path) as f:
                res[name] = json.load(f)["result"]
    if "grasp_x" in res and "grasp_y" in res:
        from pi2jax_envs.grasp.plot import plot_goals_xy

        plot_goals_xy({"along x": trainer.load_history(os.path.join(args.out, "grasp_x")),
                       "along y": trainer.load_history(os.path.join(args.out, "grasp_y"))},
                      os.path.join(args.out, "grasp_goals_xy.png"))
    strategies = {s: os.path.join(args.out, f"pickplace_up_{s}") for s in STRATEGIES}
    strategies = {s: d for s, d in strategies.items() if os.path.exists(os.path.join(d, "metrics.jsonl"))}
    if len(strategies) > 1:
        from pi2jax import plots

        plots.compare_learning_curves({s: trainer.load_history(d) for s, d in strategies.items()},
                                      os.path.join(args.out, "pickplace_strategies.png"),
                                      "pick-and-place, moving up (Fig. 15)")
    md = tables(res)
    device = f"{jax.devices()[0].device_kind} x{len(jax.devices())}"
    md += f"\nWall time {total:.0f} s on {device} (compilation included): " + ", ".join(
        f"{k} {v:.0f} s" for k, v in timing.items()) + "\n"
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(dict(results=res, timing=timing, total_s=total, device=device), f, indent=1)
    with open(os.path.join(args.out, "results.md"), "w") as f:
        f.write(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
