"""The claims of the paper's Sec. IV-C and V-C, each with the rule that decides it.

A claim is one of three kinds:

* ``test`` (evidence): a one-sided test of a statistic over sessions against a stated
  minimum effect (:mod:`pi2jax.stats`: the bootstrap, paired where the claim compares the same
  sessions, the exact binomial test for fractions of sessions); a claim of several parts holds
  when every part does (its p is the largest part's, the intersection-union test). The p-values
  of one table's tests are Holm-adjusted together (:func:`pi2jax.stats.holm`), and a claim is
  *reproduced* when its adjusted p is at most :data:`ALPHA`.
* ``check`` (of the setup): a property the scene or the learner has by construction (the
  initial cost, shape-only learning leaving the goal alone): it says whether the setup is the
  paper's, and is no evidence for the method.
* ``out of scope``: it needs what a simulation does not have (the real robot, human subjects)
  or is a description of one of the paper's sessions; the reason is given.

Claims about typical behaviour are judged on the fraction of sessions or the median, not on
the mean curve (one session blowing up moves a mean). Every rule's thresholds are module
constants, printed with the rule.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from pi2jax import stats

from .experiments import STRATEGIES

__all__ = ["Claim", "CLAIMS", "PICKPLACE_CLAIMS", "ALPHA", "verdicts", "VERDICTS"]

ALPHA = 0.05  # family-wise error rate of one table's tests (Holm)
REL_TOL = 0.25  # "a cost of 0.04": the mean within ±25 % of the paper's value (equivalence, two one-sided tests)
MIN_GOAL_M = 0.005  # a goal or path feature "decreases / increases": by at least 5 mm
MIN_GRASP_COST = 0.05  # a grasp ablation "costs more": by at least 0.05 (5 % of a failed grasp)
MIN_COST = 0.01  # a pick-and-place strategy "costs more": by at least 0.01 (5-10 % of the final costs)
MIN_SIGMA_RATIO = 1.25  # "a lower variance": the other σ at least 1.25 x PI²SEQ's
MIN_SPREAD_RATIO = 1.5  # "variation large in the beginning": early σ at least 1.5 x the final σ
MIN_ANGLE_DEG = 30.0  # "goals adapted in different directions": mean shifts at least 30° apart
MIN_CORR = 0.3  # "offset by": a correlation over sessions of at least 0.3
FRACTION_ALL = 0.8  # "all sessions": more than 80 % of them (the paper saw 6 of 6)
FRACTION_TYPICAL = 0.5  # "greedy jumps / stays": more than half of the sessions
CV_MAX = 0.10  # "the variance is very low": σ / μ below 0.10
ACC_SHARE_MIN = 0.90  # "all due to acceleration": acceleration above 90 % of the final cost
G_SHARE_MAX = 0.05  # footnote 5, "G(t) plays no role": below 5 % of the final cost
SAME_GOAL_M = 1e-6  # "the goal is not changed": no session's g1 / g2 moved more than this
SOON_UPDATES = 3  # "soon": by this update (the paper plots greedy's first two values only)
LIFT_UPDATE = 7  # "after 7 updates all lift"
EARLY_UPDATES = (1, 2, 3)  # "in the beginning"
N_BOOT = 10000

NEEDS = {"curves": "per-session learning curves", "closer": "the goal's distance to the bottle"}
VERDICTS = ("reproduced", "reproduced with a stated change", "not reproduced", "not measured", "check passed",
            "check failed", "out of scope")


class Claim(NamedTuple):
    """A claim of the paper and the rule that decides it.

    Attributes:
        id, section, text: the claim as the paper states it.
        experiments: the records it rests on (all are needed).
        rule: the rule in words, with its minimum effect.
        check: ``check(results) -> (p or holds, measurement)``: p for a test, a bool for a check.
        kind: ``test``, ``check`` or ``out of scope`` (then ``rule`` is the reason).
        same_setup: it compares its records, which must share config file, stated changes,
            sessions and updates.
        needs: keys of :data:`NEEDS` the records must hold.
    """

    id: str
    section: str
    text: str
    experiments: tuple[str, ...]
    rule: str
    check: Callable[[dict], tuple] | None
    kind: str = "test"
    same_setup: bool = False
    needs: tuple[str, ...] = ()


def _v(s: dict) -> np.ndarray:
    return np.asarray(s["values"], float)


def _t(t: dict, unit: str = "", signed: bool = True, digits: int = 3) -> str:
    f = f"{{:{'+' if signed else ''}.{digits}f}}"
    return f"{f.format(t['estimate'])} [{f.format(t['low'])}, {f.format(t['high'])}]{unit}, p {t['p']:.2g}"


def _mean_diff(a, b):
    return (a - b).mean(axis=1)


def _direction(values, sign: int, delta: float) -> dict:
    """Is the mean of ``values`` beyond ``sign * delta`` (below it for sign -1)?"""
    return stats.bootstrap_test(values, sign * delta, "greater" if sign > 0 else "less", n_boot=N_BOOT)


def _within(values, centre: float, half: float) -> dict:
    """Equivalence: the mean within ``centre ± half`` (two one-sided tests; p the larger)."""
    lo = stats.bootstrap_test(values, centre - half, "greater", n_boot=N_BOOT)
    hi = stats.bootstrap_test(values, centre + half, "less", n_boot=N_BOOT)
    return dict(lo, p=max(lo["p"], hi["p"]))


def _parts(tests: list[tuple[str, dict]], unit: str = "", signed: bool = True) -> tuple[float, str]:
    """Intersection-union: every part must hold; p the largest."""
    return max(t["p"] for _, t in tests), "; ".join(f"{label}: {_t(t, unit, signed)}" for label, t in tests)


_G = ("grasp_x", "grasp_y")
_PP = ("pickplace_up_sequence", "pickplace_down_sequence")
_ST = tuple(f"pickplace_up_{s}" for s in STRATEGIES)
_UP, _DOWN, _GOAL, _GREEDY, _SHAPE = (_PP[0], _PP[1], "pickplace_up_goal", "pickplace_up_greedy",
                                      "pickplace_up_shape")


def _pooled(res: dict, key: str) -> np.ndarray:
    return np.concatenate([_v(res[a]["cost"][key]) for a in _G])


def _initial_cost(res):
    x = _pooled(res, "initial")
    return bool(abs(x.mean() - 0.42) <= REL_TOL * 0.42), f"{stats.fmt(stats.summary(x))} (x and y pooled, {x.size})"


def _cost_near(key: str, paper: float):
    def check(res):
        x = _pooled(res, key)
        return _parts([(f"x and y pooled ({x.size})", _within(x, paper, REL_TOL * paper))], signed=False)
    return check


def _both_needed(res):
    tests = []
    for a in _G:
        c = res[a]["cost"]
        both = _v(c["learned"])
        for key, label in (("learned_theta_initial_goal", "θ alone"), ("initial_theta_learned_goal", "g alone")):
            tests.append((f"{a[-1]}: {label} − both", stats.paired_bootstrap([_v(c[key]), both], _mean_diff,
                                                                              MIN_GRASP_COST, n_boot=N_BOOT)))
    return _parts(tests)


def _lifting(res):
    tests = []
    for a in _G:
        r = res[a]
        u = min(LIFT_UPDATE, len(r["lifted_all_per_update"]) - 1)
        tests.append((f"{a[-1]} after update {u}", stats.binomial_test(r["lifted_all_per_update"][u], r["sessions"],
                                                                      FRACTION_ALL)))
        tests.append((f"{a[-1]} at the end", stats.binomial_test(r["lifted_all"]["k"], r["lifted_all"]["n"],
                                                                FRACTION_ALL)))
    return _parts(tests, signed=False)


def _angle(gx1, gy1, gx2, gy2):
    a1, a2 = np.arctan2(gy1.mean(axis=1), gx1.mean(axis=1)), np.arctan2(gy2.mean(axis=1), gx2.mean(axis=1))
    d = np.abs(np.degrees(a1 - a2)) % 360.0
    return np.minimum(d, 360.0 - d)


def _goal_directions(res):
    s = [_v(res[a]["goal_shift_m"][i]) for a in _G for i in "xy"]
    t = stats.paired_bootstrap(s, _angle, MIN_ANGLE_DEG, n_boot=N_BOOT)
    shifts = "; ".join(f"{a[-1]} run: ({res[a]['goal_shift_m']['x']['mean'] * 100:+.1f}, "
                       f"{res[a]['goal_shift_m']['y']['mean'] * 100:+.1f}) cm" for a in _G)
    return t["p"], f"angle between the mean shifts {_t(t, '°', signed=False, digits=1)} ({shifts})"


def _goal_closer(res):
    return _parts([(a[-1], _direction(_v(res[a]["goal_closer_m"]), +1, MIN_GOAL_M)) for a in _G], " m")


def _early_spread(res):
    tests = []
    for a in _G:
        cost = np.asarray(res[a]["trainer_cost"]["curve"]["sessions"], float)  # [S, U]
        early = [u for u in EARLY_UPDATES if u < cost.shape[1] - 1]

        def ratio(*cols):
            c = np.stack(cols, axis=-1)  # [B, S, U]
            sd = c.std(axis=1, ddof=1)
            return sd[:, early].max(axis=1) / np.maximum(sd[:, -1], 1e-12)
        tests.append((f"{a[-1]}: max σ of updates {early[0]}-{early[-1]} / final σ",
                      stats.paired_bootstrap(list(cost.T), ratio, MIN_SPREAD_RATIO, n_boot=N_BOOT)))
    return _parts(tests, signed=False)


def _feature(name: str, feature: str, sign: int):
    def check(res):
        return _parts([(feature, _direction(_v(res[name][feature]), sign, MIN_GOAL_M))], " m")
    return check


def _low_variance(res):
    cv = lambda v: v.std(axis=1, ddof=1) / np.abs(v.mean(axis=1))  # noqa: E731
    return _parts([(a.split("_")[1], stats.bootstrap_test(_v(res[a]["final"]), CV_MAX, "less", statistic=cv,
                                                         n_boot=N_BOOT)) for a in _PP], signed=False)


def _acc_share(res):
    return _parts([(a.split("_")[1], stats.bootstrap_test(_v(res[a]["acc_share"]), ACC_SHARE_MIN, n_boot=N_BOOT))
                   for a in _PP], signed=False)


def _f3_needs_shape(res):
    return _parts([("goal only: F3", _within(_v(res[_GOAL]["F3"]), 0.0, MIN_GOAL_M)),
                   ("PI²SEQ: F3", _direction(_v(res[_UP]["F3"]), -1, MIN_GOAL_M))], " m")


def _g_no_role(res):
    share = lambda g, f: g.mean(axis=1) / np.maximum(f.mean(axis=1), 1e-12)  # noqa: E731
    return _parts([(a.split("_")[1], stats.paired_bootstrap([_v(res[a]["final_parts"]["cost_G"]), _v(res[a]["final"])],
                                                           share, G_SHARE_MAX, "less", n_boot=N_BOOT)) for a in _PP],
                  signed=False)


def _corr(a, b):
    a, b = a - a.mean(axis=1, keepdims=True), b - b.mean(axis=1, keepdims=True)
    return (a * b).sum(axis=1) / np.maximum(np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1)), 1e-300)


def _f2_offsets_f1(res):
    t = stats.paired_bootstrap([_v(res[_UP]["F1"]), _v(res[_UP]["F2"])], _corr, MIN_CORR, n_boot=N_BOOT)
    return t["p"], f"correlation of F1 and F2 over sessions {_t(t, signed=True)}"


def _strategy_final(res):
    seq = _v(res[_UP]["final"])
    return _parts([(f"{s} − PI²SEQ", stats.paired_bootstrap([_v(res[f"pickplace_up_{s}"]["final"]), seq], _mean_diff,
                                                           MIN_COST, n_boot=N_BOOT)) for s in STRATEGIES[:3]])


def _strategy_sigma(res):
    seq = _v(res[_UP]["final"])
    ratio = lambda a, b: a.std(axis=1, ddof=1) / np.maximum(b.std(axis=1, ddof=1), 1e-12)  # noqa: E731
    return _parts([(f"σ {s} / σ PI²SEQ", stats.paired_bootstrap([_v(res[f"pickplace_up_{s}"]["final"]), seq], ratio,
                                                               MIN_SIGMA_RATIO, n_boot=N_BOOT))
                   for s in STRATEGIES[:3]], signed=False)


def _area(rec: dict) -> np.ndarray:
    return np.asarray(rec["curve"]["sessions"], float).mean(axis=1)  # [S] mean over updates of each curve


def _strategy_speed(res):
    seq = _area(res[_UP])
    return _parts([(f"{s} − PI²SEQ", stats.paired_bootstrap([_area(res[f"pickplace_up_{s}"]), seq], _mean_diff,
                                                           MIN_COST, n_boot=N_BOOT)) for s in STRATEGIES[:3]])


def _shape_keeps_goal(res):
    r = res[_SHAPE]
    moved = max(max(abs(x) for x in r[f]["values"]) for f in ("F1", "F2"))
    return bool(moved <= SAME_GOAL_M), f"largest |change| of g1 z, g2 z over sessions: {moved:.2g} m"


def _lower_grasp(res):
    return _parts([(f"{s}: F1", _direction(_v(res[f"pickplace_up_{s}"]["F1"]), -1, MIN_GOAL_M))
                   for s in ("goal", "sequence")], " m")


def _greedy_curves(res) -> np.ndarray:
    return np.asarray(res[_GREEDY]["curve"]["sessions"], float)  # [S, U]


def _greedy_jump(res):
    c = _greedy_curves(res)
    k = int(np.sum(c[:, 1:SOON_UPDATES + 1].max(axis=1) > 1.0))
    t = stats.binomial_test(k, c.shape[0], FRACTION_TYPICAL)
    med = stats.median_summary(c[:, 1:SOON_UPDATES + 1].max(axis=1))
    return t["p"], (f"{k} / {c.shape[0]} sessions above 1.0 by update {SOON_UPDATES} [{100 * t['low']:.0f}–"
                    f"{100 * t['high']:.0f} %], p {t['p']:.2g}; median of their highest cost then {med['median']:.3f}")


def _greedy_stays(res):
    c = _greedy_curves(res)
    stays = 0
    for row in c:
        above = np.flatnonzero(row[1:SOON_UPDATES + 1] > 1.0)
        stays += bool(above.size and np.min(row[1 + above[0]:]) >= 1.0)
    t = stats.binomial_test(stays, c.shape[0], FRACTION_TYPICAL)
    med = stats.median_summary(c[:, -1])
    return t["p"], (f"{stays} / {c.shape[0]} sessions jump and stay at or above 1.0 [{100 * t['low']:.0f}–"
                    f"{100 * t['high']:.0f} %], p {t['p']:.2g}; median final cost {med['median']:.3f}")


def _greedy_avoid(res):
    part = lambda n: _v(res[n]["final_parts"]["cost_avoid"])  # noqa: E731
    return _parts([("greedy − PI²SEQ", stats.paired_bootstrap([part(_GREEDY), part(_UP)], _mean_diff, MIN_COST,
                                                             n_boot=N_BOOT))])


_TOST = f"mean within ±{REL_TOL:.0%} of the paper's value (two one-sided tests)"
CLAIMS: tuple[Claim, ...] = (
    Claim("G1", "IV-C", "initial cost 0.42 (both axes)", _G, f"pooled mean within ±{REL_TOL:.0%} of 0.42",
          _initial_cost, kind="check"),
    Claim("G2", "IV-C", "cost 0.04 after learning (both axes)", _G, f"pooled {_TOST}", _cost_near("learned", 0.04)),
    Claim("G3", "IV-C", "learned θ with the initial g: 0.32", _G, f"pooled {_TOST}",
          _cost_near("learned_theta_initial_goal", 0.32)),
    Claim("G4", "IV-C", "initial θ with the learned g: 0.56", _G, f"pooled {_TOST}",
          _cost_near("initial_theta_learned_goal", 0.56)),
    Claim("G5", "IV-C", "learning both goal and shape is essential", _G,
          f"per axis, each part alone costs more than both by at least {MIN_GRASP_COST} (paired bootstrap of the "
          "same sessions' policies)", _both_needed),
    Claim("G6", "IV-C", "after 7 updates all sessions lift the object at all positions", _G,
          f"per axis, more than {FRACTION_ALL:.0%} of the sessions lift at every position after update "
          f"{LIFT_UPDATE} (trainer) and at the end (analysis); exact binomial test", _lifting),
    Claim("G7", "IV-C, Fig. 10", "the goals adapt in different directions depending on the uncertainty's axis", _G,
          f"the mean goal shifts (x-y plane) of the x and y runs at least {MIN_ANGLE_DEG:.0f}° apart (bootstrap)",
          _goal_directions),
    Claim("G8", "IV-C, Fig. 10", "in both cases the goals move closer to the object", _G,
          f"per axis, the palm's goal ends nearer the bottle by at least {MIN_GOAL_M * 1000:.0f} mm", _goal_closer,
          needs=("closer",)),
    Claim("G9", "IV-C, Fig. 9", "the variation between sessions is rather large in the beginning", _G,
          f"per axis, the largest σ over sessions of updates {EARLY_UPDATES[0]}-{EARLY_UPDATES[-1]} at least "
          f"{MIN_SPREAD_RATIO} x the final σ (sessions resampled together)", _early_spread, needs=("curves",)),
    Claim("G10", "IV-C", "one session ends lifting the object precariously with two fingers", (),
          "a description of one of the paper's six sessions on the robot, not a property of the method", None,
          kind="out of scope"),
    Claim("G11", "IV-C, Fig. 11", "after learning the hand pivots around a point near the left finger (one session)",
          (), "a qualitative description of one session's postures; the paper defines no measure of it "
          "(`train.py --render RUN` shows a learned grasp)", None, kind="out of scope"),
    Claim("P1", "V-C1", "moving up, F1 (z of g1) decreases", (_UP,), f"mean change below −{MIN_GOAL_M * 1000:.0f} mm",
          _feature(_UP, "F1", -1)),
    Claim("P2", "V-C1", "moving up, F2 (z of g2) decreases", (_UP,), f"mean change below −{MIN_GOAL_M * 1000:.0f} mm",
          _feature(_UP, "F2", -1)),
    Claim("P3", "V-C1", "moving down, F1 increases", (_DOWN,), f"mean change above +{MIN_GOAL_M * 1000:.0f} mm",
          _feature(_DOWN, "F1", +1)),
    Claim("P4", "V-C1", "moving down, F2 increases", (_DOWN,), f"mean change above +{MIN_GOAL_M * 1000:.0f} mm",
          _feature(_DOWN, "F2", +1)),
    Claim("P5", "V-C1", "moving up, F3 (min y of DMP 2) decreases", (_UP,),
          f"mean change below −{MIN_GOAL_M * 1000:.0f} mm", _feature(_UP, "F3", -1)),
    Claim("P6", "V-C1", "moving down, F3 decreases", (_DOWN,), f"mean change below −{MIN_GOAL_M * 1000:.0f} mm",
          _feature(_DOWN, "F3", -1)),
    Claim("P7", "V-C1", "costs converge to the same value in all sessions (very low variance)", _PP,
          f"final σ / μ below {CV_MAX:.2f}, up and down (bootstrap)", _low_variance),
    Claim("P8", "V-C1", "the residual cost is all end-effector acceleration", _PP,
          f"mean acceleration share of the final cost above {ACC_SHARE_MIN:.0%}, up and down", _acc_share),
    Claim("P9", "V-C1", "F3's decrease depends on changing the shape θ of the second DMP", (_UP, _GOAL),
          f"learning the goal only, F3 stays within ±{MIN_GOAL_M * 1000:.0f} mm (two one-sided tests), while "
          f"PI²SEQ lowers it by more", _f3_needs_shape, same_setup=True),
    Claim("P10", "V-C1, footnote 5", "G(t) (not grasping) plays no role in the end result", _PP,
          f"final cost_G below {G_SHARE_MAX:.0%} of the final cost, up and down", _g_no_role),
    Claim("P11", "V-C1", "moving up, the lower grasp's higher terminal cost is offset by lowering F2", (_UP,),
          f"F1 and F2 correlated over sessions, r above {MIN_CORR} (sessions that grasp lower place lower)",
          _f2_offsets_f1),
    Claim("P12", "V-C1, Fig. 13-14", "on the real robot the learning curve and features follow the simulation's", (),
          "needs the Barrett WAM and the real cupboard; the simulation is all this project has", None,
          kind="out of scope"),
    Claim("P13", "V-C1", "the learned motion has the features humans show (grasp height adapted to the next action)",
          (), "a comparison with human subjects' data [20], which a simulation cannot give", None,
          kind="out of scope"),
    Claim("S1", "V-C2", "PI²SEQ reaches the lowest final cost", _ST,
          f"each other strategy's final cost above PI²SEQ's by at least {MIN_COST} (paired by session)",
          _strategy_final, same_setup=True),
    Claim("S2", "V-C2", "PI²SEQ has the lowest variance over sessions", _ST,
          f"each other strategy's final σ at least {MIN_SIGMA_RATIO} x PI²SEQ's (paired by session)",
          _strategy_sigma, same_setup=True),
    Claim("S3", "V-C2", "PI²SEQ converges fastest", _ST,
          f"each other strategy's mean cost over the updates (per session) above PI²SEQ's by at least {MIN_COST} "
          "(paired by session)", _strategy_speed, same_setup=True, needs=("curves",)),
    Claim("S4", "V-C2", "learning only shape leaves the goal unchanged", (_SHAPE,),
          f"no session's g1 or g2 z moved more than {SAME_GOAL_M:g} m", _shape_keeps_goal, kind="check"),
    Claim("S5", "V-C2", "learning the goal or PI²SEQ grasps lower", (_GOAL, _UP),
          f"F1 below −{MIN_GOAL_M * 1000:.0f} mm for both", _lower_grasp, same_setup=True),
    Claim("S6", "V-C2", "greedy grasps higher", (_GREEDY,), f"F1 above +{MIN_GOAL_M * 1000:.0f} mm",
          _feature(_GREEDY, "F1", +1)),
    Claim("S7", "V-C2", "greedy soon jumps to a cost over 1.0", (_GREEDY,),
          f"more than {FRACTION_TYPICAL:.0%} of the sessions above 1.0 by update {SOON_UPDATES} (binomial)",
          _greedy_jump, needs=("curves",)),
    Claim("S8", "V-C2", "greedy does not come lower afterwards", (_GREEDY,),
          f"more than {FRACTION_TYPICAL:.0%} of the sessions jump above 1.0 and stay at or above it (binomial)",
          _greedy_stays, needs=("curves",)),
    Claim("S9", "V-C2", "greedy's second DMP has a very high obstacle-avoidance cost", (_GREEDY, _UP),
          f"greedy's final cost_avoid above PI²SEQ's by at least {MIN_COST} (paired by session)", _greedy_avoid,
          same_setup=True),
)


# the claims judged again on the runs with the hand on the arm (pick-and-place only)
PICKPLACE_CLAIMS = tuple(c for c in CLAIMS if c.id[0] in "PS" and c.kind != "out of scope")


def _setup(rec: dict) -> tuple:
    r = rec["result"]
    return rec["config_file"], tuple(rec["changes"]), r["sessions"], r["updates"]


def verdicts(records: dict[str, dict], claims: tuple[Claim, ...] = CLAIMS) -> list[dict]:
    """The verdict of every claim (one table: its tests are one Holm family).

    ``out of scope`` (the reason in ``measurement``); ``not measured`` when a record it
    rests on is missing, lacks what it needs, or (comparing records) differs in setup;
    a check: ``check passed`` / ``check failed``; a test: ``not reproduced`` when its
    Holm-adjusted p exceeds :data:`ALPHA`, else ``reproduced with a stated change`` when a
    record it rests on states a change (listed in ``changes``), else ``reproduced``.
    """
    res = {k: r["result"] for k, r in records.items()}
    out = []
    for c in claims:
        row = dict(id=c.id, section=c.section, claim=c.text, rule=c.rule, experiments=list(c.experiments), kind=c.kind,
                   p=None, p_holm=None, changes=[])
        if c.kind == "out of scope":
            out.append(dict(row, verdict="out of scope", measurement=c.rule))
            continue
        missing = [e for e in c.experiments if e not in records]
        lacking = sorted({f"{e} lacks {NEEDS[n]}" for e in c.experiments if e in records for n in c.needs
                          if NEEDS[n] in " ".join(records[e].get("lacks", ()))})
        setups = {e: _setup(records[e]) for e in c.experiments if e in records}
        if missing:
            out.append(dict(row, verdict="not measured", measurement=f"no record of {', '.join(missing)}"))
            continue
        if lacking:
            out.append(dict(row, verdict="not measured", measurement="; ".join(lacking) + " (re-publish)"))
            continue
        if c.same_setup and len(set(setups.values())) > 1:
            what = "; ".join(f"{e}: {s[0]}, {s[2]} x {s[3]}" for e, s in setups.items())
            out.append(dict(row, verdict="not measured", measurement=f"records of different setups ({what})"))
            continue
        try:
            value, measured = c.check(res)
        except ValueError as e:
            out.append(dict(row, verdict="not measured", measurement=f"cannot be computed: {e}"))
            continue
        changes = sorted({ch for e in c.experiments for ch in records[e]["changes"]})
        if c.kind == "check":
            out.append(dict(row, verdict="check passed" if value else "check failed", measurement=measured,
                            changes=changes))
        else:
            out.append(dict(row, verdict=None, measurement=measured, changes=changes, p=float(value)))
    tested = [r for r in out if r["kind"] == "test" and r["p"] is not None]
    for r, adj in zip(tested, stats.holm([r["p"] for r in tested])):
        r["p_holm"] = adj
        r["verdict"] = ("not reproduced" if adj > ALPHA else
                        "reproduced with a stated change" if r["changes"] else "reproduced")
    return out
