"""Reproduce the paper's experiments and print its results tables beside ours, with spreads.

    python scripts/reproduce_paper.py                       # everything, the paper's session counts
    python scripts/reproduce_paper.py --sessions 50         # 50 sessions per experiment (GPU)
    python scripts/reproduce_paper.py --quick               # CPU smoke run on the test-mode configs
    python scripts/reproduce_paper.py --only grasp_x,pickplace   # runs or groups (grasp, pickplace, strategies)
    python scripts/reproduce_paper.py --analyse-only        # tables from the finished runs in --out
    python scripts/reproduce_paper.py --native              # also replay the grasps in C MuJoCo (slow)

Runs (each a normal ``train.py`` run directory under ``--out``):
  grasp_x, grasp_y                 Sec. IV, Fig. 9-10: 10 updates, 3 sessions each
  pickplace_up/down_sequence       Sec. V-C1, Fig. 13-14: PI²SEQ, 12 updates, 5 sessions
  pickplace_up_{shape,goal,greedy} Sec. V-C2, Fig. 15 (with pickplace_up_sequence)

Statistics (``pi2jax.stats``), over the S sessions of a run: mean ± sample std (ddof 1) and a
95 % percentile-bootstrap interval of the mean (10 000 resamples, seed 0); counts of sessions
with a Wilson 95 % interval of the proportion.

Grasp analysis, per run, from ``final_policy.npz`` and one jitted, vmapped evaluation
(policies x contexts; the same function for both batches below, so at most two compiles):
  * the trainer's batch composition: learned, learned θ + initial g, initial θ + learned g
    ([3S] policies x the 5 training offsets): costs, per-position success and ``bottle_lift``;
  * robustness: the learned policies in a second batch, the 5 training offsets interleaved
    with the 4 offsets half-way between them ([S] x 9): success at the training offsets
    under a different batch composition, and at the in-between offsets;
  * with ``--native`` and a task with ``native_replay(policy, context)``: the same at the
    training offsets in C MuJoCo.
Pick-and-place analysis from ``metrics.jsonl`` (no rollouts): features F1, F2, F3 and costs.

Writes ``results.json`` and ``results.md`` into ``--out`` and prints the tables.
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
from pi2jax import learner, stats, trainer  # noqa: E402
from pi2jax.learner import Policy  # noqa: E402

STRATEGIES = ("shape", "goal", "greedy", "sequence")
GROUPS = ("grasp", "pickplace", "strategies", "variants")
# The pick-and-place assumptions measured, each against the defaults
# (no reach limit, no (g - x0) factor, no reuse): PI²SEQ up and down and the four strategies up.
VARIANTS = {
    "reach": ["env.reach_limit=true"],
    "amplitude": ["env.amplitude_factor=true"],
    "reuse": ["learner.reuse=best", "learner.n_reuse=5"],
}
SUCCESS_MIN = 0.9  # a position counts as grasped when its success (Eq. 24) is at least this
LIFT_MIN = 0.10  # metres the bottle must rise for "lifted"
PAPER_ABLATION = {"learned_theta_initial_goal": 0.32, "initial_theta_learned_goal": 0.56}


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
    for v, extra in VARIANTS.items():
        out[f"pickplace_down_sequence_{v}"] = (pd, ["env.direction=down", "learner.strategy=sequence", *extra])
        for s in STRATEGIES:
            out[f"pickplace_up_{s}_{v}"] = (p, ["env.direction=up", f"learner.strategy={s}", *extra])
    return out


def groups_of(name: str) -> set[str]:
    if any(name.endswith(f"_{v}") for v in VARIANTS):
        return {"variants"}
    if name.startswith("grasp"):
        return {"grasp"}
    if name == "pickplace_up_sequence":
        return {"pickplace", "strategies"}
    return {"pickplace"} if name == "pickplace_down_sequence" else {"strategies"}


def selected(only: str | None, names) -> list[str]:
    """Run names picked by ``--only`` (comma-separated run names or groups; None = all)."""
    if only is None:  # everything but the assumption variants (--only variants)
        return [n for n in names if "variants" not in groups_of(n)]
    items = [s.strip() for s in only.split(",") if s.strip()]
    bad = [s for s in items if s not in names and s not in GROUPS]
    if bad:
        raise SystemExit(f"--only: unknown {', '.join(bad)} (runs: {', '.join(names)}; groups: {', '.join(GROUPS)})")
    return [n for n in names if n in items or groups_of(n) & set(items)]


def _warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------- grasp analysis


def interleaved_contexts(contexts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The training contexts with the midpoints between neighbours inserted, e.g. offsets
    (-6, -4, 0, 4, 6) cm -> (-6, -5, -4, -2, 0, 2, 4, 5, 6) cm.

    Args:
        contexts: [C, ...] training contexts, in order.

    Returns:
        ([2C-1, ...] contexts, [C] indices of the training ones, [C-1] of the in-between ones).
    """
    c = np.asarray(contexts)
    mids = 0.5 * (c[:-1] + c[1:])
    out = np.empty((2 * len(c) - 1,) + c.shape[1:], c.dtype)
    out[0::2], out[1::2] = c, mids
    idx = np.arange(len(out))
    return out, idx[0::2], idx[1::2]


def _per_context_program(task, cfg):
    """jit(vmap over policies of vmap over contexts): total cost [N, C] and metrics {k: [N, C]}."""

    def one(policy, contexts):
        r = jax.vmap(task.rollout, in_axes=(None, 0))(policy, contexts)
        total = jnp.sum(r.immediate, axis=(1, 2)) + jnp.sum(r.terminal, axis=1)  # [C]
        control = jnp.sum(learner.policy_control_cost(policy, cfg))
        return total + control, dict(r.metrics, terminal0=r.terminal[:, 0])

    return jax.jit(jax.vmap(one, in_axes=(0, None)))


def _success_and_lift(metrics: dict, where: str):
    """Per-context success and lift [N, C] from rollout metrics, read defensively."""
    if "success" in metrics:
        success = np.asarray(metrics["success"])
    else:
        _warn(f"{where}: no 'success' metric; using 1 - terminal cost (Eq. 24)")
        success = 1.0 - np.asarray(metrics["terminal0"])
    lift = None
    for key in ("bottle_lift", "lift"):
        if key in metrics:
            lift = np.asarray(metrics[key])
            break
    if lift is None:
        _warn(f"{where}: no 'bottle_lift' metric (have: {', '.join(sorted(metrics))}); lift counts are left out")
    return success, lift


def _native(task, policies: Policy, contexts: np.ndarray, where: str):
    """Success and lift [S, C] of the policies replayed in C MuJoCo, or None."""
    replay = getattr(task, "native_replay", None)
    if replay is None:
        _warn(f"{where}: task {task.name!r} has no native_replay(policy, context); --native skipped")
        return None
    succ, lift = [], []
    for s in range(policies.theta.shape[0]):
        p = jax.tree.map(lambda x: np.asarray(x[s]), policies)
        row_s, row_l = [], []
        for c in contexts:
            out = replay(p, np.asarray(c))
            m = getattr(out, "metrics", out)
            row_s.append(float(m["success"]) if "success" in m else 1.0 - float(np.ravel(out.terminal)[0]))
            row_l.append(float(m["bottle_lift"]) if "bottle_lift" in m else np.nan)
        succ.append(row_s)
        lift.append(row_l)
    return np.asarray(succ), np.asarray(lift)


def _position_counts(success, lift) -> dict:
    out = dict(success_all=stats.count(np.all(success >= SUCCESS_MIN, axis=1)),
               success_per_position=success.mean(0).tolist())
    if lift is not None and np.all(np.isfinite(lift)):
        out["lifted_all"] = stats.count(np.all(lift >= LIFT_MIN, axis=1))
        out["lift_per_position"] = lift.mean(0).tolist()
    return out


def grasp_partial_analysis(run_dir: str) -> dict:
    """What ``metrics.jsonl`` says of a grasp run: costs, the learning curve and the trainer's
    own success; no rollouts. All there is for a run cut before its last update (``--partial``)
    and the part of ``grasp_analysis`` that needs no final policy."""
    hist = trainer.load_history(run_dir)
    trainer_success = hist["components"].get("success")
    return dict(sessions=int(hist["cost"].shape[1]), initial=stats.summary(hist["cost"][0]),
                final=stats.summary(hist["cost"][-1]), curve_mean=hist["cost"].mean(1).tolist(),
                goal_xy=hist["goal"][:, :, 0, :2].mean(1).tolist(),
                trainer_final_success=None if trainer_success is None else stats.summary(trainer_success[-1]))


def grasp_analysis(run_dir: str, native: bool = False) -> dict:
    """Costs, per-position success / lift, the ablation and robustness of a finished grasp run."""
    if not os.path.exists(os.path.join(run_dir, "final_policy.npz")):
        return grasp_partial_analysis(run_dir)
    exp = config_lib.build(config_lib.load(os.path.join(run_dir, "config.yaml")))
    task, cfg = exp.task, exp.learner
    final = np.load(os.path.join(run_dir, "final_policy.npz"))
    learned = Policy(theta=jnp.asarray(final["theta"]), goal=jnp.asarray(final["goal"]))
    n = learned.theta.shape[0]
    init = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), exp.policy)
    evaluate = _per_context_program(task, cfg)

    # the trainer's composition: [3S] policies x the training contexts
    batch = jax.tree.map(lambda *xs: jnp.concatenate(xs), learned, Policy(learned.theta, init.goal),
                         Policy(init.theta, learned.goal))
    t0 = time.perf_counter()
    total, metrics = jax.device_get(evaluate(batch, task.contexts))
    t_train = time.perf_counter() - t0
    cost = np.asarray(total).mean(1)  # [3S]
    success, lift = _success_and_lift({k: np.asarray(v)[:n] for k, v in metrics.items()}, run_dir)

    # second evaluation: learned policies x (training offsets interleaved with in-between ones)
    ctx9, i_train, i_mid = interleaved_contexts(np.asarray(task.contexts))
    t0 = time.perf_counter()
    _, metrics9 = jax.device_get(evaluate(learned, jnp.asarray(ctx9)))
    t_robust = time.perf_counter() - t0
    success9, lift9 = _success_and_lift({k: np.asarray(v) for k, v in metrics9.items()}, run_dir)
    res = dict(
        grasp_partial_analysis(run_dir),
        final_eval=stats.summary(cost[:n]),
        learned_theta_initial_goal=stats.summary(cost[n:2 * n]),
        initial_theta_learned_goal=stats.summary(cost[2 * n:]),
        trainer=_position_counts(success, lift),
        second=_position_counts(success9[:, i_train], None if lift9 is None else lift9[:, i_train]),
        between=_position_counts(success9[:, i_mid], None if lift9 is None else lift9[:, i_mid]),
        contexts=np.asarray(task.contexts).tolist(),
        contexts_between=ctx9[i_mid].tolist(),
        success_per_session=success.tolist(),
        success_second_per_session=success9.tolist(),
        lift_per_session=None if lift is None else lift.tolist(),
        eval_seconds=dict(training_batch=t_train, robustness_batch=t_robust),
    )
    # flip between the two evaluations, per session and training position
    res["flips"] = int(np.sum((success >= SUCCESS_MIN) != (success9[:, i_train] >= SUCCESS_MIN)))
    if native:
        nat = _native(task, learned, np.asarray(task.contexts), run_dir)
        if nat is not None:
            res["native"] = _position_counts(*nat)
    return res


# ---------------------------------------------------------------------------- pick-and-place


FEATURES = {"F1": ("F1",), "F2": ("F2",), "F3": ("min_y2", "F3")}


def pickplace_analysis(run_dir: str) -> dict:
    """Costs and the change of the features F1-F3 over learning, from ``metrics.jsonl``."""
    hist = trainer.load_history(run_dir)
    c = hist["components"]
    out = dict(sessions=int(hist["cost"].shape[1]), initial=stats.summary(hist["cost"][0]),
               final=stats.summary(hist["cost"][-1]), curve_mean=hist["cost"].mean(1).tolist())
    for f, keys in FEATURES.items():
        key = next((k for k in keys if k in c), None)
        if key is None:
            _warn(f"{run_dir}: no metric for {f} (looked for {', '.join(keys)}; have {', '.join(sorted(c))})")
            out[f] = None
            continue
        delta = c[key][-1] - c[key][0]
        # F1 / F2 are logged relative to the initial goal: their first value is 0 -> std 0 is real
        out[f] = stats.summary(delta)
    if all(k in c for k in ("terminal", "dropped_frac", "blowup")):
        # the tube placed (the native twin's test): held throughout the transport, no
        # blow-up, its bottom within PLACED_TOL of the target shelf when the release starts
        from pi2jax_envs.pickplace.env import PLACED_TOL

        placed = (np.asarray(c["terminal"]) < PLACED_TOL) & (np.asarray(c["dropped_frac"]) == 0) \
            & (np.asarray(c["blowup"]) == 0)  # [U + 1, S]
        out["placed_initial"], out["placed_final"] = stats.count(placed[0]), stats.count(placed[-1])
    return out


# ---------------------------------------------------------------------------- tables


def _f(r, key, **kw) -> str:
    return stats.fmt(r.get(key) if r else None, **kw)


def _counts(r, part, key) -> str:
    return stats.fmt_count(((r or {}).get(part) or {}).get(key))


def grasp_diagnosis(run_dir: str, g: dict) -> dict:
    """Why sessions fail, from the run's files (no rollouts): per update, how many sessions
    the trainer's evaluation saw succeed everywhere (mean success >= 0.98); the final goal's
    shift from the initial one (x, y, z; m) of the sessions that succeed at every training
    offset in the analysis batch and of those that fail somewhere."""
    hist = trainer.load_history(run_dir)
    succ_hist = hist["components"].get("success")
    out = dict(converged_per_update=None if succ_hist is None else
               [int(v) for v in np.sum(np.asarray(succ_hist) >= 0.98, axis=1)])
    succ = np.asarray(g.get("success_per_session") or [])
    if succ.ndim == 2:
        fail = np.any(succ < SUCCESS_MIN, axis=1)
        shift = np.asarray(hist["goal"][-1][:, 0, :3] - hist["goal"][0][:, 0, :3])  # [S, 3] primitive 0
        for key, m in (("goal_shift_ok", ~fail), ("goal_shift_fail", fail)):
            out[key] = dict(n=int(m.sum()), mean=shift[m].mean(0).tolist() if m.any() else None,
                            std=shift[m].std(0, ddof=1).tolist() if m.sum() > 1 else None)
    return out


def _cut(r) -> str:
    """The column mark of a run analysed before its last update (``--partial``)."""
    return f"; unfinished: after {r['unfinished_after']} updates" if r and "unfinished_after" in r else ""


def _per_position(g, part) -> str:
    per = (g.get(part) or {}).get("success_per_position")
    return " ".join(f"{v:.2f}" for v in per) if per else "-"


def _goal_shift(g, key) -> str:
    d = (g.get("diagnosis") or {}).get(key)
    if not d or d["mean"] is None:
        return "-"
    if not d["std"]:  # one session: no spread to show
        return f"{d['n']} session: " + ", ".join(f"{a}: {100 * m:+.1f}" for a, m in zip("xyz", d["mean"]))
    return f"{d['n']} sessions: " + ", ".join(f"{a}: {100 * m:+.1f} ± {100 * e:.1f}" for a, m, e in zip("xyz", d["mean"], d["std"]))


def _fails_per_offset(g) -> str:
    succ = np.asarray(g.get("success_per_session") or [])
    if succ.ndim != 2:
        return "-"
    return " ".join(str(int(v)) for v in np.sum(succ < SUCCESS_MIN, axis=0))


def _knife_edge(g) -> str:
    """How many sessions that fail somewhere in the analysis batch had a final learning-curve
    point (the trainer's batch) with success at every offset: a knife-edge grasp that batch
    rounding flips, rather than a grasp that was never learned."""
    succ = np.asarray(g.get("success_per_session") or [])
    trainer = (g.get("trainer_final_success") or {}).get("values")
    if succ.ndim != 2 or trainer is None:
        return "-"
    fail = np.any(succ < SUCCESS_MIN, axis=1)
    edge = fail & (np.asarray(trainer) >= 0.98)
    return f"{int(edge.sum())} of {int(fail.sum())}"


def tables(res: dict) -> str:
    lines = ["μ ± σ (sample std over sessions) [95 % percentile-bootstrap interval of the mean]; "
             "counts: k / n sessions [95 % Wilson interval].", ""]
    gx, gy = res.get("grasp_x"), res.get("grasp_y")
    if gx or gy:
        lines += [
            "### Grasping under uncertainty (Sec. IV)",
            "",
            f"| | paper | x axis (ours{_cut(gx)}) | y axis (ours{_cut(gy)}) |",
            "|---|---|---|---|",
        ]

        def row(label, paper, cell):
            lines.append(f"| {label} | {paper} | " + " | ".join(cell(g) if g else "-" for g in (gx, gy)) + " |")

        row("initial expected cost", "0.42", lambda g: _f(g, "initial"))
        row("after the last update", "0.04", lambda g: _f(g, "final"))
        row("learned θ, initial g", "0.32", lambda g: _f(g, "learned_theta_initial_goal"))
        row("initial θ, learned g", "0.56", lambda g: _f(g, "initial_theta_learned_goal"))
        row(f"sessions with success ≥ {SUCCESS_MIN} at all 5 positions", "6 / 6",
            lambda g: _counts(g, "trainer", "success_all"))
        row(f"sessions lifting the bottle ≥ {LIFT_MIN:.2f} m at all 5 positions", "6 / 6",
            lambda g: _counts(g, "trainer", "lifted_all"))
        lines += ["", "#### Robustness of the learned grasps (per axis)", "",
                  "| | x axis | y axis |", "|---|---|---|"]

        def rrow(label, cell):
            lines.append(f"| {label} | " + " | ".join(cell(g) if g else "-" for g in (gx, gy)) + " |")

        rrow(f"success ≥ {SUCCESS_MIN} at all training offsets, trainer's batch", lambda g: _counts(g, "trainer", "success_all"))
        rrow("... in a second batch (9 offsets)", lambda g: _counts(g, "second", "success_all"))
        rrow(f"success ≥ {SUCCESS_MIN} at all 4 in-between offsets", lambda g: _counts(g, "between", "success_all"))
        rrow(f"lift ≥ {LIFT_MIN:.2f} m at all in-between offsets", lambda g: _counts(g, "between", "lifted_all"))
        rrow("(session, offset) pairs whose success flips between the two batches", lambda g: str(g.get("flips", "-")))
        rrow("mean success per training offset, trainer's batch", lambda g: _per_position(g, "trainer"))
        rrow("... second batch", lambda g: _per_position(g, "second"))
        rrow("mean success per in-between offset", lambda g: _per_position(g, "between"))
        rrow(f"sessions with success < {SUCCESS_MIN} at each training offset", lambda g: _fails_per_offset(g))
        rrow("failing sessions: of them, the trainer's own final evaluation saw success everywhere",
             lambda g: _knife_edge(g))
        rrow("sessions succeeding everywhere in the trainer's evaluation, per update 0, 1, ...",
             lambda g: " ".join(str(v) for v in ((g.get("diagnosis") or {}).get("converged_per_update") or [])) or "-")
        rrow("final goal shift (cm), sessions succeeding at every training offset", lambda g: _goal_shift(g, "goal_shift_ok"))
        rrow("... sessions failing somewhere", lambda g: _goal_shift(g, "goal_shift_fail"))
        if any(g and "native" in g for g in (gx, gy)):
            rrow(f"success ≥ {SUCCESS_MIN} at all training offsets, C MuJoCo", lambda g: _counts(g, "native", "success_all"))
            rrow(f"lift ≥ {LIFT_MIN:.2f} m at all training offsets, C MuJoCo", lambda g: _counts(g, "native", "lifted_all"))
        lines += ["", "#### Ablation per axis (paper: learned θ + initial g 0.32, initial θ + learned g 0.56)", ""]
        for axis, g in (("x", gx), ("y", gy)):
            if g and "learned_theta_initial_goal" in g:
                a, b = g["learned_theta_initial_goal"], g["initial_theta_learned_goal"]
                lines.append(f"- {axis}: learned θ + initial g {stats.fmt(a)} (paper 0.32); "
                             f"initial θ + learned g {stats.fmt(b)} (paper 0.56); both learned {_f(g, 'final_eval')}.")
        lines.append("")
    up, down = res.get("pickplace_up_sequence"), res.get("pickplace_down_sequence")
    if up or down:
        lines += [
            "### Pick-and-place with PI²SEQ (Sec. V-C1, Fig. 14): change after learning",
            "",
            "| feature | paper (up) | ours (up) | paper (down) | ours (down) |",
            "|---|---|---|---|---|",
        ]
        for f, name, pu, pd in (("F1", "F1: z of g1 (m)", "decreases", "increases"),
                                ("F2", "F2: z of g2 (m)", "decreases", "increases"),
                                ("F3", "F3: min y of DMP 2 (m)", "decreases", "decreases")):
            lines.append(f"| {name} | {pu} | {_f(up, f, signed=True)} | {pd} | {_f(down, f, signed=True)} |")
        for name, key in (("initial cost", "initial"), ("final cost", "final")):
            lines.append(f"| {name} | | {_f(up, key)} | | {_f(down, key)} |")
        for name, key in (("sessions placing the tube, initial", "placed_initial"),
                          ("sessions placing the tube, final", "placed_final")):
            lines.append(f"| {name} | | {stats.fmt_count((up or {}).get(key))} | | {stats.fmt_count((down or {}).get(key))} |")
        lines.append("")
    strat = {s: res.get(f"pickplace_up_{s}") for s in STRATEGIES}
    if any(strat.values()):
        lines += [
            "### Learning strategies, moving up (Sec. V-C2, Fig. 15)",
            "",
            "| strategy | paper | ours: initial | ours: final | ours: F1 (m) | sessions placing the tube | rank (final mean) |",
            "|---|---|---|---|---|---|---|",
        ]
        paper = {"shape": "higher than PI²SEQ", "goal": "higher than PI²SEQ",
                 "greedy": "> 1.0 (grasps higher)", "sequence": "lowest mean and variance"}
        done = {s: r for s, r in strat.items() if r}
        order = sorted(done, key=lambda s: done[s]["final"]["mean"])
        for s, r in done.items():
            lines.append(f"| {s} | {paper[s]} | {_f(r, 'initial')} | {_f(r, 'final')} | "
                         f"{_f(r, 'F1', signed=True)} | {stats.fmt_count(r.get('placed_final'))} | {order.index(s) + 1} |")
        lines.append("")
    lines += _variant_table(res)
    return "\n".join(lines)


def _variant_table(res: dict) -> list[str]:
    """Features and strategy ranking of each pick-and-place assumption beside the defaults."""
    rows = []
    for v in ("", *VARIANTS):
        tag = f"_{v}" if v else ""
        up, down = res.get(f"pickplace_up_sequence{tag}"), res.get(f"pickplace_down_sequence{tag}")
        done = {s: res[f"pickplace_up_{s}{tag}"] for s in STRATEGIES if res.get(f"pickplace_up_{s}{tag}")}
        if not (up or down) or (v and not any(res.get(k) for k in res if k.endswith(tag))):
            continue
        order = sorted(done, key=lambda s: done[s]["final"]["mean"])
        rank = " < ".join(f"{s} {done[s]['final']['mean']:.3f}{_placed_k(done[s])}" for s in order)
        name = {"": "defaults (no reach limit, no (g - x0), no reuse)", "reach": "reach limit [1.01, 2.01] m",
                "amplitude": "with the (g - x0) factor of Eq. 2", "reuse": "reuse of the 5 best trials"}[v]
        cut = sorted({r["unfinished_after"] for r in (up, down, *done.values()) if r and "unfinished_after" in r})
        if cut:
            name += f" (unfinished: after {' / '.join(map(str, cut))} updates)"
        rows.append(f"| {name} | {_f(up, 'F1', signed=True)} | {_f(up, 'F2', signed=True)} | "
                    f"{_f(up, 'F3', signed=True)} | {_f(down, 'F1', signed=True)} | {_f(down, 'F2', signed=True)} | "
                    f"{_f(down, 'F3', signed=True)} | {_f(up, 'final')} | {_f(down, 'final')} | "
                    f"{stats.fmt_count((up or {}).get('placed_final'))} | "
                    f"{stats.fmt_count((down or {}).get('placed_final'))} | {rank or '-'} |")
    if len(rows) < 2:
        return []
    return ["", "### Pick-and-place assumptions (PI²SEQ features; strategies moving up, by final mean cost, "
            "(k/n): sessions whose final policy places the tube)", "",
            "| variant | F1 up | F2 up | F3 up | F1 down | F2 down | F3 down | final cost up | final cost down "
            "| placing, up | placing, down | strategies up (best first) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|", *rows, ""]


def _placed_k(r: dict) -> str:
    """`` (k/n)`` sessions placing the tube at the end of a run, or nothing without the count."""
    c = r.get("placed_final")
    return f" ({c['k']}/{c['n']})" if c else ""


# ---------------------------------------------------------------------------- main


def enable_cache(cache_dir: str | None) -> None:
    """JAX's persistent compilation cache in ``cache_dir`` (None or '' = off)."""
    if not cache_dir:
        return
    os.makedirs(cache_dir, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", os.path.abspath(cache_dir))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/paper")
    ap.add_argument("--quick", action="store_true", help="test-mode configs (CPU smoke run)")
    ap.add_argument("--sessions", type=int, default=None, help="sessions per experiment (default: the paper's)")
    ap.add_argument("--only", default=None, help="comma-separated runs or groups (grasp, pickplace, strategies)")
    ap.add_argument("--analyse-only", "--analyze", dest="analyse_only", action="store_true",
                    help="no training: analyse the finished runs found in --out")
    ap.add_argument("--tables-only", action="store_true",
                    help="no training, no rollouts: the tables from the analysis.json files in --out")
    ap.add_argument("--partial", action="store_true",
                    help="with --analyse-only: also analyse runs cut before their last update (from "
                         "metrics.jsonl, no rollouts; the tables say after how many updates)")
    ap.add_argument("--native", action="store_true", help="also replay the learned grasps in C MuJoCo (native_replay)")
    ap.add_argument("--cache-dir", default="runs/jax_cache", help="persistent compilation cache ('' = off)")
    ap.add_argument("--devices", type=int, default=1, help="shard sessions over this many devices (0 = all)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="train and analyse this many runs at once, each in its own process (compilation "
                         "runs on the host's cores in parallel; the processes share the GPU)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="overrides for every run")
    args = ap.parse_args(argv)
    if args.tables_only:
        return _collect(args, None, {}, {})
    if args.jobs > 1 and not args.analyse_only:
        t0 = time.perf_counter()
        _run_jobs(args, argv)  # each child trains and analyses one run into --out
        return _collect(args, t0, {}, {})
    enable_cache(args.cache_dir)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    res, timing = {}, {}
    all_runs = runs(args.quick)
    for name in selected(args.only, list(all_runs)):
        cfg, overrides = all_runs[name]
        run_dir = os.path.join(args.out, name)
        if not args.analyse_only:
            # MJX unless asked otherwise: the analysis below rolls the policies out in MJX, and
            # the published tables were made so (run.backend=native for C MuJoCo training)
            ov = (["run.backend=mjx"] + list(overrides) + list(args.set)
                  + [f"run.devices={args.devices}", f"name={name}"])
            if args.sessions:
                ov.append(f"run.n_sessions={args.sessions}")
            print(f"== {name}: {cfg} {' '.join(ov)}", flush=True)
            t = time.perf_counter()
            pi2jax.train(cfg, out_dir=run_dir, overrides=ov, overwrite=True, log=print)
            timing[f"{name} (train)"] = time.perf_counter() - t
        elif not os.path.exists(os.path.join(run_dir, "final_policy.npz")):
            if not (args.partial and os.path.exists(os.path.join(run_dir, "metrics.jsonl"))):
                _warn(f"{run_dir}: no finished run (final_policy.npz), skipped")
                continue
            _warn(f"{run_dir}: unfinished (no final_policy.npz); analysed as far as it got (--partial)")
        t = time.perf_counter()
        res[name] = grasp_analysis(run_dir, args.native) if name.startswith("grasp") else pickplace_analysis(run_dir)
        if not os.path.exists(os.path.join(run_dir, "final_policy.npz")):
            res[name]["unfinished_after"] = len(res[name]["curve_mean"]) - 1
        timing[f"{name} (analysis)"] = time.perf_counter() - t
        seconds = {k: v for k, v in timing.items() if k.startswith(name)}
        old = os.path.join(run_dir, "analysis.json")
        if args.analyse_only and os.path.exists(old):  # keep the training time the run recorded
            with open(old) as f:
                seconds = {**json.load(f).get("seconds", {}), **seconds}
            timing.update(seconds)
        with open(old, "w") as f:
            json.dump(dict(result=res[name], seconds=seconds), f)
        print(f"   {name}: " + ", ".join(f"{k} {v:.1f} s" for k, v in timing.items() if k.startswith(name)), flush=True)
    return _collect(args, t0, res, timing)


def _run_jobs(args, argv) -> None:
    """Run every selected experiment as a child process of this script, ``--jobs`` at a time."""
    import subprocess

    names = selected(args.only, list(runs(args.quick)))
    rest, skip = [], False
    for a in list(sys.argv[1:] if argv is None else argv):  # the same options, minus --jobs / --only
        if skip:
            skip = False
            continue
        if a in ("--jobs", "--only"):
            skip = True
            continue
        if not a.startswith(("--jobs=", "--only=")):
            rest.append(a)
    os.makedirs(args.out, exist_ok=True)
    pending, running, failed = list(names), {}, []
    while pending or running:
        while pending and len(running) < args.jobs:
            name = pending.pop(0)
            log = open(os.path.join(args.out, f"{name}.log"), "w")
            cmd = [sys.executable, os.path.abspath(__file__), *rest, "--only", name]
            running[name] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log, time.perf_counter())
            print(f"started {name}", flush=True)
        time.sleep(1.0)
        for name, (proc, log, t) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                del running[name]
                print(f"finished {name} (exit {proc.returncode}, {time.perf_counter() - t:.0f} s)", flush=True)
                if proc.returncode:
                    failed.append(name)
    if failed:
        _warn("failed: " + ", ".join(failed) + f" (logs in {args.out}/<name>.log)")


def _collect(args, t0: float, res: dict, timing: dict) -> int:
    """Tables and figures from every ``analysis.json`` in ``--out``; results.md / results.json."""
    all_runs = runs(args.quick)
    total = None if t0 is None else time.perf_counter() - t0  # None: --tables-only
    for name in all_runs:  # analyses of earlier invocations (or of --jobs children) in --out
        path = os.path.join(args.out, name, "analysis.json")
        if name not in res and os.path.exists(path):
            with open(path) as f:
                saved = json.load(f)
            res[name] = saved["result"]
            for k, v in saved.get("seconds", {}).items():
                timing.setdefault(k, v)
    for name in ("grasp_x", "grasp_y"):
        if name in res and os.path.exists(os.path.join(args.out, name, "metrics.jsonl")):
            res[name]["diagnosis"] = grasp_diagnosis(os.path.join(args.out, name), res[name])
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
    old = os.path.join(args.out, "results.json")
    if total is None and os.path.exists(old):  # --tables-only: keep what the training invocation recorded
        with open(old) as f:
            prev = json.load(f)
        total, device = prev.get("total_s"), prev.get("device", device)
    par = f", {args.jobs} runs at a time" if args.jobs > 1 and not args.analyse_only else ""
    per_run = ", ".join(f"{k} {v:.0f} s" for k, v in timing.items())
    if total is None:
        md += f"\nTimes per run (from the runs' analysis.json): {per_run}\n"
    else:
        md += f"\nWall time {total:.0f} s on {device}{par} (compilation included); per run: {per_run}\n"
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(dict(results=res, timing=timing, total_s=total, device=device,
                       statistics=dict(interval="95 % percentile bootstrap of the mean over sessions, "
                                                "10000 resamples, seed 0", std="sample std, ddof 1",
                                       counts="Wilson 95 % interval", success_min=SUCCESS_MIN,
                                       lift_min_m=LIFT_MIN)), f, indent=1)
    with open(os.path.join(args.out, "results.md"), "w") as f:
        f.write(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
