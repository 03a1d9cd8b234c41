"""``docs/results.md`` and the README's headline from the published records alone.

:func:`render` reads nothing but the records (:func:`paper.records.load_records`), so the
committed markdown is exactly what the committed JSON regenerates (``tests/test_published_results.py``);
:func:`headline` is the README's block between :data:`HEADLINE_BEGIN` and :data:`HEADLINE_END`:
the paper-vs-ours table and, generated from the verdicts, what is reproduced, what with a
stated change, what not, and why.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from pi2jax import safe_io, stats

from . import claims as claims_lib
from .claims import PICKPLACE_CLAIMS, verdicts
from .experiments import ARM_SUFFIX, DEVIATIONS, EXPERIMENTS, LEARNER_BASES, LEARNERS, PICKPLACE_NAMES, STRATEGIES
from .records import load_records

__all__ = ["render", "render_dir", "headline", "arm_records", "HEADLINE_BEGIN", "HEADLINE_END", "stated_changes"]

PREAMBLE = """\
# Results beside the paper

This file is generated: `python3 scripts/reproduce_paper.py --render-only docs/results` writes
it from the JSON files in [results/](results/) alone (one per experiment, each with every
number, per-session values, the config and overrides, the command, the publishing and the
training commits, machine, date and package versions), and `tests/test_published_results.py`
checks that it is exactly what they regenerate. `scripts/reproduce_paper.py --publish
docs/results` trains what is missing, analyses every run and rewrites both.

**Methods.** Each experiment is a normal `train.py` run. Grasp runs are re-evaluated from
their final policies with `pi2jax.evaluate` (the initial policy, the learned ones and the two
ablations through one compiled program on the run's backend at the five training offsets, each
policy scored on its own, so that the same policy always gets the same score:
`pi2jax.evaluate.per_policy`); "success" is Eq. 24 at or above
`pi2jax.evaluate.SUCCESS_THRESHOLD` at a position, "lifted" the task's `lifted` metric.
Learning curves (every session's), the per-update lifting counts and the pick-and-place
features come from the runs' `metrics.jsonl` (the trainer's noise-free evaluation after each
update): F1 / F2 the change of the z of g1 / g2, F3 the change of the minimum y of DMP 2.

**Notation.** μ ± σ (sample std over sessions, ddof 1) [95 % percentile-bootstrap interval of
the mean, 10 000 resamples, seed 0]; counts k / n sessions [95 % Wilson interval].

**Verdicts.** Each claim of Sec. IV-C and V-C is a *test*, a *check of the setup* or *out of
scope* (claims table). A test is one-sided against a stated minimum effect (the rule column):
a bootstrap over sessions (paired, sessions resampled together, where it compares the same
sessions: an ablation of the same policies, strategies run with the same seeds), the exact
binomial test for fractions of sessions, two one-sided tests for "a cost of 0.04"; a claim of
several parts holds when all do. The p-values of one table's tests are Holm-adjusted together;
a claim is *reproduced* when its adjusted p is at most {alpha}, *reproduced with a stated change*
when also a record it rests on states a change (the numbered list below: every deviation of
[formulation.md](formulation.md#documented-deviations-from-the-paper) that applies, another
learner, a test-mode config, an override), *not reproduced* otherwise, and *not measured* when a
record it needs is missing or lacks what the rule needs. A check (G1, S4) says whether the
setup behaves as the paper's by construction; it is no evidence and takes no part in the
correction. Claims about typical behaviour (S7, S8) count sessions, not a mean curve.
"""

HEADLINE_BEGIN, HEADLINE_END = "<!-- headline: generated from docs/results/*.json -->", "<!-- headline end -->"


def _f(s: dict | None, **kw) -> str:
    return stats.fmt(s, **kw)


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *("| " + " | ".join(r) + " |" for r in rows), ""]


def stated_changes(records: dict[str, dict]) -> list[str]:
    """Every stated change of the records, numbered in this order in the tables."""
    out: list[str] = [d.text for d in DEVIATIONS]
    for r in records.values():
        out += [c for c in r["changes"] if c not in out]
    return out


def _numbers(changes: Sequence[str], numbered: list[str]) -> str:
    return ", ".join(str(i) for i in sorted(numbered.index(c) + 1 for c in changes)) if changes else "none"


def _training(p: dict) -> str:
    t = p.get("training")
    if t is None:
        return "unknown (record predates it)"
    if not t.get("known"):
        return f"unknown ({t.get('why')})"
    commits = ", ".join((c or "?")[:10] for c in t["commits"])
    return commits + (" (modified)" if t.get("dirty") else "" if t.get("dirty") is False else " (tree state unknown)")


def _physics(p: dict, res: dict) -> str:
    """The record's physics: the run's backend and, where its training recorded them
    (``meta.json``'s ``engine``), the MJX implementations, e.g. ``mjx (warp on gpu)``."""
    sessions = (p.get("training") or {}).get("sessions") or ()
    engines = [s["engine"] for s in sessions if isinstance(s.get("engine"), dict) and s["engine"].get("impl")]
    impls = sorted({e["impl"] + (f" on {e['warp_device']}" if e.get("warp_device") else "") for e in engines})
    return res.get("backend", "-") + (f" ({', '.join(impls)})" if impls else "")


def _provenance_rows(records: dict[str, dict], numbered: list[str]) -> list[str]:
    rows = []
    for name, r in records.items():
        p, res = r["provenance"], r["result"]
        m = p["machine"]
        machine = f"{m['cpu']} ({m['cores']} cores)" + (f", {m['gpu']}" if m.get("gpu") else "")
        v = p["versions"]
        versions = ", ".join(f"{k} {v[k]}" for k in ("jax", "mujoco", "mujoco-mjx", "numpy") if v.get(k))
        commit = (p["git_commit"] or "?")[:10] + (" (modified)" if p.get("git_dirty") else "")
        secs = ([f"training {res['train_elapsed_s']:.0f} s (its metrics)"] if "train_elapsed_s" in res else []) \
            + [f"{k} {v:.0f} s" for k, v in r.get("seconds", {}).items() if k != "train"]
        allowed = "; ".join(p.get("allowed", ())) or "-"
        rows.append([name, f"{res['sessions']} × {res['updates']}", _physics(p, res), f"`{p['command']}`",
                     _training(p), commit, allowed, machine, p["date"], versions, ", ".join(secs) or "-",
                     _numbers(r["changes"], numbered), "; ".join(r.get("lacks", ())) or "-"])
    return _table(["experiment", "sessions × updates", "physics", "command", "trained at", "published at",
                   "published although", "machine", "date", "versions", "time", "stated changes", "the record lacks"],
                  rows)


def _grasp_section(records: dict[str, dict]) -> list[str]:
    g = {a: records[a]["result"] for a in ("grasp_x", "grasp_y") if a in records}
    if not g:
        return []
    cols = list(g)
    rows = []
    for label, paper, key in (("initial policy", "0.42", "initial"), ("learned", "0.04", "learned"),
                              ("learned θ with the initial g", "0.32", "learned_theta_initial_goal"),
                              ("initial θ with the learned g", "0.56", "initial_theta_learned_goal")):
        rows.append([f"cost: {label}", paper, *(_f(g[a]["cost"][key]) for a in cols)])
    rows.append(["sessions with success at all 5 positions", "6 / 6", *(stats.fmt_count(g[a]["success_all"]) for a in cols)])
    rows.append(["sessions lifting at all 5 positions", "6 / 6", *(stats.fmt_count(g[a]["lifted_all"]) for a in cols)])
    rows.append(["initial policy: success at all 5", "", *(stats.fmt_count(g[a]["initial_success_all"]) for a in cols)])
    rows.append(["sessions failing at each offset", "", *(" ".join(map(str, g[a]["failing_per_context"])) for a in cols)])
    rows.append(["lifting at all 5 after each update (trainer)", "all after 7",
                 *(" ".join(map(str, g[a]["lifted_all_per_update"])) for a in cols)])
    rows.append(["trainer's final cost", "", *(_f(g[a]["trainer_cost"]["final"]) for a in cols)])
    rows.append(["palm goal nearer the bottle (m)", "closer", *(_f(g[a].get("goal_closer_m"), signed=True) for a in cols)])
    for i in "xyz":
        rows.append([f"grasp goal shift, {i} (m)", "", *(_f(g[a]["goal_shift_m"][i], signed=True) for a in cols)])
    head = ["quantity", "paper (3 sessions per axis)", *(f"{a} ({g[a]['sessions']} sessions)" for a in cols)]
    return ["## Grasping under uncertainty (Sec. IV-C, Fig. 9-10)", "", *_table(head, rows)]


def arm_records(records: dict[str, dict]) -> dict[str, dict]:
    """The records of the ``arm`` group under their base experiments' names, so that the
    tables and claims of the paper's pick-and-place read them as they read the free hand's."""
    return {n: records[n + ARM_SUFFIX] for n in PICKPLACE_NAMES if n + ARM_SUFFIX in records}


def _pickplace_section(records: dict[str, dict], title: str = "") -> list[str]:
    pp = {a: records[a]["result"] for a in ("pickplace_up_sequence", "pickplace_down_sequence") if a in records}
    if not pp:
        return []
    paper = {"pickplace_up_sequence": ("decreases", "decreases", "decreases"),
             "pickplace_down_sequence": ("increases", "increases", "decreases")}
    head, rows = ["quantity"], []
    for a in pp:
        head += [f"paper ({a.split('_')[1]})", f"ours ({a.split('_')[1]}, {pp[a]['sessions']} sessions)"]
    for i, (f, label) in enumerate((("F1", "F1: z of g1 (m)"), ("F2", "F2: z of g2 (m)"), ("F3", "F3: min y of DMP 2 (m)"))):
        rows.append([label, *(x for a in pp for x in (paper[a][i], _f(pp[a][f], signed=True)))])
    for label, key in (("initial cost", "initial"), ("final cost", "final"), ("acceleration share of the final cost", "acc_share")):
        rows.append([label, *(x for a in pp for x in ("", _f(pp[a][key])))])
    for part in ("cost_acc", "cost_avoid", "cost_G", "terminal"):
        rows.append([f"final cost part {part}", *(x for a in pp for x in ("", _f(pp[a]["final_parts"].get(part))))])
    if all("placed" in pp[a] for a in pp):
        rows.append(["sessions placing the tube", *(x for a in pp for x in ("", stats.fmt_count(pp[a]["placed"])))])
    return [f"## Pick-and-place with PI²SEQ (Sec. V-C1, Fig. 13-14){title}", "", *_table(head, rows)]


def _strategies_section(records: dict[str, dict], title: str = "") -> list[str]:
    st = {s: records[f"pickplace_up_{s}"]["result"] for s in STRATEGIES if f"pickplace_up_{s}" in records}
    if not st:
        return []
    paper = {"shape": "goal unchanged", "goal": "grasps lower", "greedy": "jumps over 1.0, grasps higher",
             "sequence": "lowest mean and variance"}
    rows = [[s, paper[s], str(r["sessions"]), _f(r["initial"]), _f(r["final"]), _f(r["F1"], signed=True),
             stats.fmt_count(r["placed"]) if "placed" in r else "-",
             " ".join(f"{v:.3f}" for v in r["curve"]["mean"])] for s, r in st.items()]
    return [f"## Learning strategies, moving up (Sec. V-C2, Fig. 15){title}", "",
            *_table(["strategy", "paper", "sessions", "initial cost", "final cost", "F1 (m)", "placed",
                     "mean learning curve"], rows)]


def _claims_rows(vs: list[dict], numbered: list[str], with_records: bool = True) -> list[list[str]]:
    rows = []
    for c in vs:
        verdict = f"**{c['verdict']}**"
        if c["verdict"] == "reproduced with a stated change":
            verdict += f" (changes {_numbers(c['changes'], numbered)})"
        p = "-" if c["p"] is None else f"{c['p']:.2g} → {c['p_holm']:.2g}"
        rule = "-" if c["kind"] == "out of scope" else c["rule"]  # the reason is the measurement column's
        row = [c["id"], c["section"], c["claim"], c["kind"], verdict, c["measurement"], p, rule]
        rows.append(row + ([", ".join(c["experiments"]) or "-"] if with_records else []))
    return rows


_CLAIM_HEAD = ["", "sec.", "claim", "kind", "verdict", "measurement [95 % interval], p", "p → Holm", "rule"]


def _arm_sections(records: dict[str, dict], numbered: list[str]) -> list[str]:
    arm = arm_records(records)
    if not arm:
        return []
    title = " — on the WAM arm (`env.arm=wam`)"
    lines = [*_pickplace_section(arm, title), *_strategies_section(arm, title),
             f"## Claims of pick-and-place{title}", "",
             "The claims of Sec. V-C, their rules applied to the runs on the arm (one Holm family of its own; "
             "[physics.md](physics.md#the-wam-arm-envarmwam)).", ""]
    return lines + _table(_CLAIM_HEAD, _claims_rows(verdicts(arm, PICKPLACE_CLAIMS), numbered, with_records=False))


def _updates_to(curve: Sequence[float], frac: float = 0.1) -> int:
    """The first update from which the mean learning curve stays within ``frac`` of the way
    from its final value to its initial one (0: the initial policy already is)."""
    c = np.asarray(curve, float)
    tol = frac * abs(c[0] - c[-1])
    inside = np.abs(c - c[-1]) <= tol
    outside = np.flatnonzero(~inside)
    return 0 if outside.size == 0 else int(outside[-1] + 1)


def _learners_section(records: dict[str, dict]) -> list[str]:
    rows = []
    for b in LEARNER_BASES:
        names = [b, *(f"{b}_{n}" for n, (_, _, bases) in LEARNERS.items() if b in bases)]
        if not any(n in records for n in names[1:]):
            continue
        for name in names:
            if name not in records or (name != b and b in records and _setup_size(records[b]) != _setup_size(records[name])):
                continue
            rec, r = records[name], records[name]["result"]
            learner = "PI² (the paper's, the config)" if name == b else LEARNERS[name[len(b) + 1:]][0]
            per_update = rec["run_config"].get("learner", {}).get("n_trials", 0) * len(r.get("contexts", [None]))
            if "cost" in r:  # grasp
                final, curve = r["cost"]["learned"], r["trainer_cost"]["curve"]["mean"]
                success = (f"success {stats.fmt_count(r['success_all'])}; lifting {stats.fmt_count(r['lifted_all'])}"
                           " (at all 5 positions)")
            else:
                final, curve = r["final"], r["curve"]["mean"]
                success = f"placed {stats.fmt_count(r['placed'])}" if "placed" in r else "-"
            u = _updates_to(curve)
            rows.append([b, learner, str(r["sessions"]), _f(final), success, f"{u} ({u * per_update})",
                         f"{r['train_elapsed_s']:.0f}" if "train_elapsed_s" in r else "-"])
    if not rows:
        return []
    return ["## Learners beyond the paper, on its tasks at the same rollouts", "",
            "Each of the paper's tasks trained again with another learner (`--only learners`; the overrides are in "
            "the commands below), the same new trials per update, updates and sessions. Final cost: the noise-free "
            "cost after the last update (grasp: the analysis' evaluation at the 5 positions; pick-and-place: the "
            "trainer's). Updates to 90 %: the first update from which the mean learning curve stays within 10 % of "
            "its final value (of the way from its initial one), with the new rollouts it took.", "",
            *_table(["task", "learner", "sessions", "final cost", "sessions succeeding", "updates (rollouts) to 90 %",
                     "training s"], rows)]


def _setup_size(rec: dict) -> tuple:
    r = rec["result"]
    return r["sessions"], r["updates"], tuple(c for c in rec["changes"] if not c.startswith("learner "))


def _commands(numbered: list[str]) -> list[str]:
    rows = [[name, e.paper, f"`python3 train.py {e.config} {' '.join(e.overrides)}`"] for name, e in EXPERIMENTS.items()]
    return ["## Commands", "",
            "Everything, trained where missing (resumable), analysed and published: `python3 scripts/reproduce_paper.py "
            "--publish docs/results` (the configs' session counts; `--sessions 50` for more, `--jobs N` for N "
            "experiments at once, `--only NAME,GROUP` for a part, `--quick` for the CPU test-mode configs, "
            "`--analyse-only --run NAME=DIR` for runs made elsewhere, `--render-only docs/results` for this file; "
            "`--laptop` for a small sample on a CPU that publishes nothing). Publishing refuses a tree with "
            "uncommitted changes and a run trained at another commit unless told (`--allow-dirty`, "
            "`--allow-other-commit`; the record then says so). Every committed record again, at the 50 sessions "
            "they were published with, each with its per-session curves and the training commit (one command, from a "
            "clean checkout; on a GPU the runs use MJX, `run.backend=auto`): `python3 scripts/reproduce_paper.py "
            "--sessions 50 --only grasp,pickplace,strategies,learners,arm --out runs/paper50 --publish docs/results`. "
            "One experiment alone:", "",
            *_table(["experiment", "paper", "command"], rows),
            "## Stated changes", "",
            "Numbered as the tables cite them: every deviation of "
            "[formulation.md](formulation.md#documented-deviations-from-the-paper), then what records state beyond "
            "them.", "", *(f"{i}. {c}" for i, c in enumerate(numbered, 1)), ""]


def _count(vs: list[dict]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for c in vs:
        out.setdefault(c["verdict"], []).append(c["id"])
    return out


def _why(c: dict) -> str:
    return f"{c['id']} ({c['claim']}: {c['measurement']})"


def summary(vs: list[dict], numbered: list[str]) -> list[str]:
    """What is reproduced, what with a stated change, what not and why, what is not
    measured or out of scope: one line each, from the verdicts."""
    by = {v: [c for c in vs if c["verdict"] == v] for v in claims_lib.VERDICTS}
    lines = []
    if by["reproduced"]:
        lines.append("- **Reproduced** as the paper states: " + ", ".join(f"{c['id']} ({c['claim']})"
                                                                       for c in by["reproduced"]) + ".")
    if by["reproduced with a stated change"]:
        lines.append("- **Reproduced with a stated change**: " + "; ".join(
            f"{c['id']} ({c['claim']}; changes {_numbers(c['changes'], numbered)})"
            for c in by["reproduced with a stated change"]) + ".")
    if by["not reproduced"]:
        lines.append("- **Not reproduced**, with what was measured: " + "; ".join(_why(c) for c in by["not reproduced"])
                     + ".")
    if by["not measured"]:
        lines.append("- **Not measured**: " + "; ".join(f"{c['id']} ({c['measurement']})" for c in by["not measured"])
                     + ".")
    checks = by["check passed"] + by["check failed"]
    if checks:
        lines.append("- **Checks of the setup**, no evidence: " + "; ".join(f"{c['id']} {c['verdict']} ({c['claim']})"
                                                                          for c in checks) + ".")
    if by["out of scope"]:
        lines.append("- **Out of scope**: " + "; ".join(f"{c['id']} ({c['claim']}: {c['measurement']})"
                                                       for c in by["out of scope"]) + ".")
    return lines


def headline(records: dict[str, dict]) -> str:
    """The README's block: the paper-vs-ours table and what the verdicts say, from the
    records alone. ``tests/test_published_results.py`` checks the README carries exactly it."""
    rows = []
    for a, axis in (("grasp_x", "x"), ("grasp_y", "y")):
        if a in records:
            r = records[a]["result"]
            rows.append([f"grasp, uncertainty along {axis} (Sec. IV-C)", "cost initial → learned; sessions lifting at all 5",
                         "0.42 → 0.04; 6 / 6",
                         f"{r['cost']['initial']['mean']:.3f} → {_f(r['cost']['learned'])}; {stats.fmt_count(r['lifted_all'])}"])
    arm = arm_records(records)
    rows += _pickplace_headline(records, "pick-and-place {d}, PI²SEQ (Sec. V-C1)", "strategies, moving up (Sec. V-C2)")
    rows += _pickplace_headline(arm, "the same on the WAM arm (`env.arm=wam`), {d}", "strategies on the WAM arm, moving up")
    numbered = stated_changes(records)
    vs = verdicts(records)
    counts = _count(vs)
    sizes = sorted({f"{r['result']['sessions']}" for r in records.values()})
    lacking = sorted({x for r in records.values() for x in r.get("lacks", ())})
    lines = [HEADLINE_BEGIN, *_table(["experiment", "measure", "paper", "ours"], rows),
             f"Sessions per experiment: {', '.join(sizes)}; μ ± σ over sessions [95 % bootstrap interval]; counts "
             f"[95 % Wilson interval]. The {len(vs)} claims of Sec. IV-C and V-C: "
             + ", ".join(f"{len(ids)} {v}" for v, ids in _in_order(counts)) + "."
             + (f" The committed records lack {'; '.join(lacking)}: the claims that need them are not measured until "
                "they are published again." if lacking else ""), "",
             " ".join(f"**{v[0].upper() + v[1:]}**: {', '.join(ids)}." for v, ids in _in_order(counts))]
    if arm:
        av = verdicts(arm, PICKPLACE_CLAIMS)
        lines += ["", f"On the WAM arm, the {len(av)} pick-and-place claims: " + ", ".join(
            f"{len(ids)} {v} ({', '.join(ids)})" for v, ids in _in_order(_count(av))) + "."]
    lines += ["", f"Each claim with what was measured, its rule and the {len(numbered)} stated changes: "
              "[docs/results.md](docs/results.md).", HEADLINE_END]
    return "\n".join(lines)


def _in_order(counts: dict[str, list[str]]) -> list[tuple[str, list[str]]]:
    """Verdicts with their claim ids, the most frequent first."""
    return sorted(counts.items(), key=lambda kv: -len(kv[1]))


def _pickplace_headline(records: dict[str, dict], label: str, strategies: str) -> list[list[str]]:
    """The headline's pick-and-place rows (F1-F3 up and down, the strategies' ranking)."""
    paper = {"up": "all three decrease", "down": "increase, increase, decrease"}
    rows = []
    for d in ("up", "down"):
        a = f"pickplace_{d}_sequence"
        if a in records:
            r = records[a]["result"]
            placed = f"; placed {stats.fmt_count(r['placed'])}" if "placed" in r else ""
            rows.append([label.format(d=d), "F1, F2, F3 (m)", paper[d],
                         ", ".join(f"{r[f]['mean']:+.3f} ± {r[f]['std']:.3f}" for f in ("F1", "F2", "F3")) + placed])
    st = {s: records[f"pickplace_up_{s}"]["result"] for s in STRATEGIES if f"pickplace_up_{s}" in records}
    if st:
        ranked = sorted(st, key=lambda s: st[s]["final"]["mean"])
        rows.append([strategies, "final cost, lowest first", "PI²SEQ lowest mean and variance",
                     " < ".join(f"{s} {st[s]['final']['mean']:.3f} ± {st[s]['final']['std']:.3f}" for s in ranked)])
    return rows


STUDIES = """\
## Studies

Two documented studies on public library functions; their output is printed, not published here.

- `python3 scripts/grasp_landscape.py RUN_DIR --dim 0` (a finished grasp run): every failing
  session's final policy with its grasp goal moved along one coordinate, in one
  `pi2jax.evaluate.batched_per_context` batch: whether a pure goal move would have fixed it,
  and whether the expected cost falls all the way there.
- `python3 scripts/drift_study.py` (the physics-free toys): why shape-only PI² drifts back up
  after an early minimum, per eliteness, temperature and number of trials
  ([formulation.md](formulation.md)).
"""


def render(records: dict[str, dict]) -> str:
    """``results.md`` from the published records (:func:`paper.records.load_records`) alone."""
    numbered = stated_changes(records)
    vs = verdicts(records)
    lines = [PREAMBLE.format(alpha=claims_lib.ALPHA), *_commands(numbered), "## What made each record", "",
             *_provenance_rows(records, numbered), *_grasp_section(records), *_pickplace_section(records),
             *_strategies_section(records), *_arm_sections(records, numbered), *_learners_section(records),
             "## Claims of the paper (Sec. IV-C and V-C)", "", *summary(vs, numbered), "",
             *_table([*_CLAIM_HEAD, "records"], _claims_rows(vs, numbered)), STUDIES]
    return "\n".join(lines).rstrip("\n") + "\n"


def render_dir(directory: str, md_path: str | None = None) -> str:
    """Render the records in ``directory`` into ``md_path`` (default ``directory + '.md'``,
    atomically); returns the path."""
    md_path = md_path or os.path.normpath(directory) + ".md"
    safe_io.write_atomic(md_path, render(load_records(directory)))
    return md_path
