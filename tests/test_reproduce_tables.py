"""scripts/reproduce_paper.py and its paper package (scripts/paper/) without simulation:
experiment selection, the config check of resumable runs, the pick-and-place analysis of a
run directory written with the library's writers, the provenance rules of --publish, every
claim's verdict rule (with the Holm correction), records that predate the per-session curves
and the training provenance, and the JSON -> markdown rendering."""

import copy
import importlib.util
import os
import re
import sys
import zlib

import numpy as np
import pytest

from pi2jax import config as config_lib
from pi2jax import stats
from pi2jax.run_dir import RunDir

pytestmark = pytest.mark.medium

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("reproduce_paper", os.path.join(REPO, "scripts", "reproduce_paper.py"))
rp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rp)
paper = rp.paper


def test_only_selects_experiments_and_groups():
    assert paper.select("grasp_x") == ["grasp_x"]
    assert paper.select("grasp") == ["grasp_x", "grasp_y"]
    assert paper.select("pickplace") == ["pickplace_up_sequence", "pickplace_down_sequence"]
    assert set(paper.select("strategies")) == {f"pickplace_up_{s}" for s in paper.STRATEGIES}
    ours = [n for n, e in paper.EXPERIMENTS.items() if e.group in paper.PAPER_GROUPS]
    assert paper.select(None) == ours and len(ours) == 7
    learners = paper.select("learners")
    assert len(learners) == sum(len(b) for _, _, b in paper.LEARNERS.values()) and not set(learners) & set(ours)
    assert "pickplace_up_sequence_no_reuse" in learners and "grasp_x_no_reuse" not in learners
    e = paper.EXPERIMENTS["grasp_y_pibb_cma"]
    assert e.base == "grasp_y" and e.config == paper.EXPERIMENTS["grasp_y"].config
    assert e.overrides[:2] == paper.EXPERIMENTS["grasp_y"].overrides and "learner.covariance=diagonal" in e.overrides
    with pytest.raises(ValueError, match="grasp_z"):
        paper.select("grasp_z")


def test_command_line_options(capsys):
    args = rp.parse_args(["--quick", "--sessions", "3", "--only", "grasp", "--run", "grasp_x=runs/x", "--set", "a.b=1"])
    run_dir, config, overrides, extra = rp.plan(args, "grasp_x")
    assert (run_dir, config, extra) == ("runs/x", "configs/test_grasp.yaml", ["a.b=1"])
    assert overrides == ["env.axis=x", "run.backend=auto", "a.b=1", "run.n_sessions=3", "name=grasp_x"]
    assert rp.plan(args, "grasp_y")[0] == os.path.join("runs/paper", "grasp_y")
    assert args.publish == os.path.join("runs/paper", "results") and not args.strict
    for bad, word in ((["--run", "grasp_z=d"], "grasp_z"), (["--sessions", "0"], "--sessions"), (["--only", "x"], "x"),
                      (["--laptop", "--publish", "docs/results"], "--laptop")):
        with pytest.raises(SystemExit):
            rp.parse_args(bad)
        assert word in capsys.readouterr().err


def test_batch_with_jobs_gives_each_batch_its_own_process(tmp_path):
    """--batch --jobs N: a child per batch of experiments that share their programs, one per
    experiment outside a batch (nothing trained here: the units only)."""
    args = rp.parse_args(["--quick", "--batch", "--jobs", "3", "--out", str(tmp_path), "--set", "run.backend=mjx"])
    units = sorted(sorted(u) for u in rp.units(args))
    assert units == sorted([["grasp_x", "grasp_y"], ["pickplace_down_sequence"],
                            sorted(f"pickplace_up_{s}" for s in paper.STRATEGIES)])
    plain = rp.parse_args(["--quick", "--jobs", "3", "--out", str(tmp_path)])
    assert rp.units(plain) == [[n] for n in plain.names]
    with pytest.raises(SystemExit):
        rp.parse_args(["--batch", "--analyse-only"])


def test_laptop_trains_both_grasp_axes_and_pick_and_place_up_in_c_mujoco_outside_docs():
    args = rp.parse_args(["--laptop"])
    assert args.names == ["grasp_x", "grasp_y", "pickplace_up_sequence"]
    assert args.sessions == paper.LAPTOP["sessions"] and args.out == "runs/laptop"
    assert not args.publish.startswith("docs") and not args.strict
    run_dir, config, overrides, _ = rp.plan(args, "pickplace_up_sequence")
    assert config == "configs/pickplace_up.yaml" and "run.backend=native" in overrides
    assert overrides.index("run.backend=native") > overrides.index("run.backend=auto")  # the later one counts


def _write_config(run_dir, overrides):
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "config.yaml"), "w") as f:
        f.write(config_lib.dump(config_lib.load(os.path.join(REPO, "configs/test_pickplace.yaml"), overrides)))


def test_config_difference_names_the_fields_that_change_the_numbers(tmp_path):
    d = str(tmp_path / "run")
    _write_config(d, ["learner.strategy=goal", "run.out_dir=elsewhere", "run.plots=false"])
    cfg = os.path.join(REPO, "configs/test_pickplace.yaml")
    assert paper.config_difference(d, cfg, ["learner.strategy=goal"]) == []
    diff = paper.config_difference(d, cfg, ["learner.strategy=shape", "run.n_sessions=4"])
    assert diff == ["learner.strategy: 'goal' != 'shape'", "run.n_sessions: 2 != 4"]
    _write_config(d, ["env.acc_cap=100.0"])  # an env field the run spells out at its default, the config leaves out
    assert paper.config_difference(d, cfg, []) == []


def _synthetic_pickplace_run(path, cost, comps):
    """A run directory written by RunDir: config.yaml and one metrics row per update."""
    cfg = config_lib.load(os.path.join(REPO, "configs/test_pickplace.yaml"), [f"run.n_updates={len(cost) - 1}"])
    u1, s = len(cost), len(cost[0])
    with RunDir(path) as rd:
        rd.create(cfg)
        for u in range(u1):
            rd.append_metrics(dict(update=u, trials=5 * u, cost=list(cost[u]), explore_cost=None if u == 0 else [0.0] * s,
                                   components={k: list(v[u]) for k, v in comps.items()},
                                   goal=np.zeros((s, 2, 7)).tolist(), noise_shape=np.zeros((2, 7)).tolist(),
                                   noise_goal=np.zeros((2, 7)).tolist(), update_time=1.0, elapsed=10.0 * u))


def test_pickplace_analysis_of_a_run_directory(tmp_path):
    cost = np.array([[0.3, 0.3, 0.3], [0.2, 0.25, 0.22], [0.1, 0.12, 0.11]])
    f1 = np.array([[0.0] * 3, [-0.01, -0.02, 0.0], [-0.02, -0.03, -0.01]])
    y2 = np.array([[0.5] * 3, [0.48] * 3, [0.45, 0.46, 0.44]])
    terminal = np.array([[0.05] * 3, [0.01, 0.03, 0.01], [0.01, 0.01, 0.01]])
    dropped = np.array([[0.0] * 3, [0.0] * 3, [0.0, 0.0, 0.5]])
    comps = dict(F1=f1, F2=-f1, min_y2=y2, cost_acc=0.9 * cost, cost_avoid=0.1 * cost, cost_G=0 * cost, terminal=terminal,
                 blowup=0 * cost, dropped_frac=dropped)
    d = str(tmp_path / "pp")
    _synthetic_pickplace_run(d, cost, comps)
    r = paper.pickplace_analysis(d)
    assert (r["sessions"], r["updates"], r["trials"]) == (3, 2, 10)
    assert r["F1"]["values"] == pytest.approx([-0.02, -0.03, -0.01])
    assert r["F2"]["mean"] == pytest.approx(0.02)
    assert r["F3"]["values"] == pytest.approx([-0.05, -0.04, -0.06])
    assert r["final"]["std"] == pytest.approx(np.std(cost[-1], ddof=1))
    assert r["acc_share"]["mean"] == pytest.approx(0.9)
    assert r["curve"]["mean"] == pytest.approx(cost.mean(1))
    assert np.asarray(r["curve"]["sessions"]) == pytest.approx(cost.T)  # every session's learning curve
    assert r["train_elapsed_s"] == 20.0
    # placed: not dropped and the tube's bottom within 2 cm of the shelf when the release starts
    assert r["placed_per_update"] == [0, 2, 2] and (r["placed"]["k"], r["placed"]["n"]) == (2, 3)


# ---------------------------------------------------------------------------- deviations and provenance


def test_the_stated_deviations_are_every_deviation_formulation_md_documents():
    with open(os.path.join(REPO, "docs", "formulation.md")) as f:
        text = f.read()
    section = text[text.index("## Documented deviations from the paper"):]
    section = section[:section.index("\n## ", 4)]
    titles = re.findall(r"^- \*\*(.+?)\*\*", section, flags=re.M)
    assert titles and set(titles) == {d.source for d in paper.DEVIATIONS}
    assert paper.deviations("grasp") and not set(paper.deviations("grasp")) & set(paper.deviations("pickplace"))
    free, arm = paper.deviations("pickplace"), paper.deviations("pickplace", arm=True)
    assert any("free body" in d for d in free) and not any("free body" in d for d in arm)
    assert any("WAM" in d for d in arm) and not any("WAM" in d for d in free)


def _prov(commit="c" * 40, dirty=False, trained=("c" * 40,), trained_dirty=False, known=True):
    t = dict(known=known, why="no meta.json", sessions=[{}] * len(trained), commits=list(trained), dirty=trained_dirty)
    return dict(git_commit=commit, git_dirty=dirty, training=t)


def test_publish_refuses_a_dirty_tree_or_another_commit_unless_told():
    assert paper.problems(_prov()) == []
    kinds = lambda p: sorted(k for k, _ in paper.problems(p))  # noqa: E731
    assert kinds(_prov(dirty=True)) == ["dirty"] and kinds(_prov(trained_dirty=True)) == ["dirty"]
    assert kinds(_prov(trained=("d" * 40,))) == ["commit"] and kinds(_prov(known=False)) == ["commit"]
    assert kinds(_prov(trained=("c" * 40, "d" * 40))) == ["commit"]  # resumed at another commit
    strict = rp.parse_args(["--publish", "x"])
    with pytest.raises(RuntimeError, match="trained at dddddddddd.*--allow-other-commit"):
        rp.allowed(strict, _prov(trained=("d" * 40,)))
    with pytest.raises(RuntimeError, match="uncommitted.*--allow-dirty"):
        rp.allowed(strict, _prov(dirty=True))
    told = rp.parse_args(["--publish", "x", "--allow-dirty", "--allow-other-commit"])
    said = rp.allowed(told, _prov(dirty=True, trained=("d" * 40,)))
    assert len(said) == 2 and any("--allow-dirty" in s for s in said) and any("--allow-other-commit" in s for s in said)
    loose = rp.allowed(rp.parse_args([]), _prov(dirty=True))
    assert loose and loose[0].startswith("not checked (no --publish)")


def test_training_provenance_comes_from_meta_json_written_when_training_starts(tmp_path):
    from pi2jax import run_dir as run_dir_lib

    cfg = config_lib.load(os.path.join(REPO, "configs/test_pickplace.yaml"))
    d = str(tmp_path / "run")
    session = run_dir_lib.session_record(0, "native", ["cpu:0"], "cpu")
    session["git"] = {"commit": "a" * 40, "dirty": False}
    with RunDir(d) as rd:
        rd.create(cfg, meta={"sessions": [session]})
    t = paper.training(d)
    assert t["known"] and t["commits"] == ["a" * 40] and t["dirty"] is False
    assert t["sessions"][0]["versions"]["numpy"] and t["sessions"][0]["start"].endswith("Z")
    none = str(tmp_path / "none")
    os.makedirs(none)
    assert not paper.training(none)["known"]


def test_the_physics_column_names_the_mjx_implementation_training_recorded(tmp_path):
    from pi2jax import run_dir as run_dir_lib
    render = sys.modules[f"{paper.__name__}.render"]  # the module (the package exports its function render)

    cfg = config_lib.load(os.path.join(REPO, "configs/test_pickplace.yaml"))
    d = str(tmp_path / "run")
    engine = run_dir_lib.engine_record("mjx", {"impl": "warp"}, "gpu")
    session = run_dir_lib.session_record(0, "mjx", ["cuda:0"], "gpu", engine=engine)
    with RunDir(d) as rd:
        rd.create(cfg, meta={"sessions": [session]})
    t = paper.training(d)
    assert t["sessions"][0]["engine"] == engine
    assert render._physics({"training": t}, {"backend": "mjx"}) == "mjx (warp on gpu)"
    assert render._physics({}, {"backend": "native"}) == "native"  # records that predate it


# ---------------------------------------------------------------------------- claims

N, U = 40, 11


def _s(values):
    return stats.summary(np.asarray(values, float))


def _rng(tag):
    return np.random.default_rng(zlib.crc32(tag.encode()))


def _curve_dict(c):
    return dict(mean=c.mean(0).tolist(), std=stats.sample_std(c, axis=0).tolist(), sessions=c.tolist())


def _curves(rng, start, finals, early_sd=0.1):
    """[S, U] curves from start to each session's final value, spread wide in updates 1-3."""
    u = np.arange(U)
    c = start + (finals[:, None] - start) * u[None] / (U - 1)
    c[:, 1:4] += early_sd * rng.standard_normal((N, 3))
    return c


def _grasp(initial=0.42, learned=0.04, theta=0.32, goal=0.56, lifted_all=True, shift=(0.03, 0.0), closer=0.02,
           early_sd=0.1, tag="g"):
    rng = _rng(tag)
    around = lambda v, sd=0.005: v + sd * rng.standard_normal(N)  # noqa: E731
    vals = {k: around(v) for k, v in (("initial", initial), ("learned", learned), ("learned_theta_initial_goal", theta),
                                      ("initial_theta_learned_goal", goal))}
    lifted = np.ones(N, bool)
    if not lifted_all:
        lifted[: N // 2] = False
    k = int(lifted.sum())
    return dict(sessions=N, updates=U - 1, backend="native", evaluation="per policy",
                cost={key: _s(v) for key, v in vals.items()}, success_all=stats.count(lifted),
                lifted_all=stats.count(lifted), initial_success_all=stats.count(np.zeros(N, bool)),
                failing_per_context=[0, 0, 0, 0, N - k], lifted_all_per_update=[0, 5, 10, 20, 30, 35, 38, k, k, k, k],
                trainer_cost=dict(final=_s(vals["learned"]), curve=_curve_dict(_curves(rng, initial, vals["learned"],
                                                                                       early_sd))),
                goal_shift_m={"x": _s(around(shift[0], 0.003)), "y": _s(around(shift[1], 0.003)), "z": _s(around(0.0))},
                goal_closer_m=_s(around(closer, 0.003)), train_elapsed_s=123.4)


def _pp(final=0.1, spread=0.001, f1=-0.02, f2=-0.02, f3=-0.05, acc=0.95, start=0.3, jump=False, down_again=False,
        avoid=0.001, cost_g=0.0, correlated=True, tag="p"):
    rng = _rng(tag)
    around = lambda v, sd=0.002: v + sd * rng.standard_normal(N)  # noqa: E731
    finals = around(final, spread)
    c = _curves(rng, start, finals, early_sd=0.0)
    if jump:
        c[:, 1:] = np.maximum(c[:, 1:], 1.2 + 0.01 * rng.random((N, U - 1)))
        c[:, -1] = finals
        if down_again:
            c[:, 5:] = 0.5
    f1v = around(f1)
    f2v = f2 + (f1v - f1 if correlated else 0.002 * rng.standard_normal(N)) + 0.0005 * rng.standard_normal(N)
    return dict(sessions=N, updates=U - 1, initial=_s(c[:, 0]), final=_s(finals), curve=_curve_dict(c), F1=_s(f1v),
                F2=_s(f2v), F3=_s(around(f3)), acc_share=_s(around(acc, 0.001)),
                final_parts={"cost_acc": _s(acc * finals), "cost_avoid": _s(around(avoid, 0.0005)),
                             "cost_G": _s(cost_g * finals)})


def _rec(name, result, changes=()):
    prov = dict(command="python3 scripts/reproduce_paper.py", git_commit="0123456789abcdef", git_dirty=False,
                machine=dict(cpu="a CPU", cores=2, gpu=None), date="2026-01-01T00:00:00Z",
                versions=dict(jax="0.0", numpy="0.0"), jax_backend="cpu",
                training=dict(known=True, sessions=[{}], commits=["0123456789abcdef"], dirty=False), allowed=[])
    return dict(experiment=name, group=paper.EXPERIMENTS[name].group, paper="", config_file="c.yaml", overrides=[],
                changes=list(changes), run_dir="runs/x", run_config={}, provenance=prov, seconds={"analysis": 1.0},
                result=result, lacks=[])


def _paper_like():
    zero = _s([0.0] * N)
    return {"grasp_x": _rec("grasp_x", _grasp(tag="gx")),
            "grasp_y": _rec("grasp_y", _grasp(shift=(0.0, 0.03), tag="gy")),
            "pickplace_up_sequence": _rec("pickplace_up_sequence", _pp(tag="up")),
            "pickplace_down_sequence": _rec("pickplace_down_sequence", _pp(f1=0.02, f2=0.02, tag="down")),
            "pickplace_up_shape": _rec("pickplace_up_shape", dict(_pp(final=0.15, spread=0.005, tag="shape"), F1=zero,
                                                                  F2=zero)),
            "pickplace_up_goal": _rec("pickplace_up_goal", _pp(final=0.2, spread=0.01, f3=0.0, tag="goal")),
            "pickplace_up_greedy": _rec("pickplace_up_greedy", _pp(final=1.5, spread=0.5, f1=0.02, jump=True,
                                                                   avoid=0.5, tag="greedy"))}


def _verdicts(records):
    return {v["id"]: v for v in paper.verdicts(records)}


def test_every_claim_is_judged_by_paper_like_results():
    v = _verdicts(_paper_like())
    assert set(v) == {c.id for c in paper.CLAIMS}
    scope = {k for k, x in v.items() if x["verdict"] == "out of scope"}
    assert scope == {"G10", "G11", "P12", "P13"} and all(v[k]["measurement"] for k in scope)
    assert {k: x["verdict"] for k, x in v.items() if x["kind"] == "check"} == {"G1": "check passed",
                                                                               "S4": "check passed"}
    tests = {k: x for k, x in v.items() if x["kind"] == "test"}
    assert {k: x["verdict"] for k, x in tests.items() if x["verdict"] != "reproduced"} == {}
    assert all(x["p"] <= x["p_holm"] <= 0.05 for x in tests.values())
    assert all(x["p_holm"] is None for x in v.values() if x["kind"] != "test")


@pytest.mark.parametrize("name, change, claims", [
    ("grasp_x", dict(learned=0.12), {"G2"}),  # 0.08 pooled: more than 25 % off 0.04
    ("grasp_y", dict(theta=0.05, shift=(0.0, 0.03)), {"G3", "G5"}),  # the learned shape alone does what both do
    ("grasp_x", dict(lifted_all=False), {"G6"}),
    ("grasp_y", dict(shift=(0.03, 0.0)), {"G7"}),  # both axes move the goal the same way
    ("grasp_x", dict(closer=0.0), {"G8"}),
    ("grasp_x", dict(early_sd=0.0), {"G9"}),
    ("pickplace_up_sequence", dict(f1=0.01), {"P1", "S5"}),
    ("pickplace_down_sequence", dict(f1=0.02, f2=-0.01), {"P4"}),
    ("pickplace_down_sequence", dict(f1=0.02, f2=0.02, f3=0.01), {"P6"}),
    ("pickplace_up_sequence", dict(spread=0.05), {"P7", "S2"}),
    ("pickplace_down_sequence", dict(f1=0.02, f2=0.02, acc=0.5), {"P8"}),
    ("pickplace_up_goal", dict(final=0.2, spread=0.01, f3=-0.03), {"P9"}),  # F3 falls without shape learning
    ("pickplace_up_sequence", dict(cost_g=0.2), {"P10"}),
    ("pickplace_up_sequence", dict(correlated=False), {"P11"}),
    ("pickplace_up_sequence", dict(final=0.3, start=0.3, spread=0.0002), {"S1", "S3"}),
    ("pickplace_up_greedy", dict(final=1.5, spread=0.5, f1=-0.01, jump=True, avoid=0.5), {"S6"}),
    ("pickplace_up_greedy", dict(final=1.5, spread=0.5, f1=0.02, jump=False, avoid=0.5), {"S7", "S8"}),
    ("pickplace_up_greedy", dict(final=1.5, spread=0.5, f1=0.02, jump=True, down_again=True, avoid=0.5), {"S8"}),
    ("pickplace_up_greedy", dict(final=1.5, spread=0.5, f1=0.02, jump=True, avoid=0.001), {"S9"}),
])
def test_a_claim_fails_by_its_rule(name, change, claims):
    records = _paper_like()
    make = _grasp if name.startswith("grasp") else _pp
    records[name] = _rec(name, make(**change, tag=name + "x"))
    failed = {k for k, x in _verdicts(records).items() if x["verdict"] == "not reproduced"}
    assert failed == claims


def test_holm_correction_across_the_claims():
    """Claims whose own p would pass are not reproduced once the family's correction raises them."""
    greedy = _rec("pickplace_up_greedy", _pp(final=1.5, spread=0.5, f1=0.0054, jump=True, avoid=0.5, tag="holm"))
    up = _rec("pickplace_up_sequence", _pp(f1=-0.0058, tag="holmup"))  # P1 and S5 rest on this F1
    alone = _paper_like()
    alone["pickplace_up_greedy"] = greedy
    s6 = _verdicts(alone)["S6"]
    assert s6["p"] == s6["p_holm"] <= 0.05 and s6["verdict"] == "reproduced"  # the only borderline claim
    both = _paper_like()
    both["pickplace_up_greedy"], both["pickplace_up_sequence"] = greedy, up
    v = _verdicts(both)
    for k in ("S6", "P1", "S5"):
        assert v[k]["p"] <= 0.05 < v[k]["p_holm"] and v[k]["verdict"] == "not reproduced", v[k]
    assert v["S6"]["p_holm"] == pytest.approx(3 * max(v["S6"]["p"], v["P1"]["p"], v["S5"]["p"]) if
                                              v["S6"]["p"] <= v["P1"]["p"] else v["S6"]["p_holm"])


def test_shape_only_moving_its_goal_fails_the_check():
    records = _paper_like()
    records["pickplace_up_shape"]["result"]["F2"] = _s([0.0] * (N - 1) + [0.001])
    assert _verdicts(records)["S4"]["verdict"] == "check failed"


def test_stated_changes_and_missing_records():
    records = _paper_like()
    records["grasp_y"]["changes"] = ["K = 5"]
    del records["pickplace_up_goal"]
    v = _verdicts(records)
    assert v["G2"]["verdict"] == "reproduced with a stated change" and v["G2"]["changes"] == ["K = 5"]
    assert v["G1"]["verdict"] == "check passed" and v["P1"]["verdict"] == "reproduced"
    assert {k for k, x in v.items() if x["verdict"] == "not measured"} == {"P9", "S1", "S2", "S3", "S5"}
    assert "pickplace_up_goal" in v["S5"]["measurement"]


def test_compared_records_must_share_their_setup():
    records = _paper_like()
    records["pickplace_up_goal"]["config_file"] = "configs/test_pickplace.yaml"
    v = _verdicts(records)
    assert {k for k, x in v.items() if x["verdict"] == "not measured"} == {"P9", "S1", "S2", "S3", "S5"}
    assert "different setups" in v["S1"]["measurement"] and v["S4"]["verdict"] == "check passed"


def _legacy(rec):
    """A record as written before per-session curves, the goal's distance and training provenance."""
    rec = copy.deepcopy(rec)
    for key in ("lacks",):
        rec.pop(key)
    del rec["provenance"]["training"], rec["provenance"]["allowed"]
    r = rec["result"]
    curve = r["trainer_cost"]["curve"] if "cost" in r else r["curve"]
    del curve["sessions"]
    r.pop("goal_closer_m", None)
    r.pop("evaluation", None)
    return rec


def test_records_that_predate_curves_and_training_provenance_still_load(tmp_path):
    d = str(tmp_path / "results")
    for rec in _paper_like().values():
        paper.write_record(d, _legacy(rec))
    records = paper.load_records(d)
    g = records["grasp_x"]
    assert "per-session learning curves" in g["lacks"] and any("training provenance" in x for x in g["lacks"])
    assert g["changes"] == paper.deviations("grasp")  # the deviations of its experiment, stated
    v = _verdicts(records)
    assert {k for k, x in v.items() if x["verdict"] == "not measured"} == {"G8", "G9", "S3", "S7", "S8"}
    assert "lacks per-session learning curves" in v["S7"]["measurement"]
    assert v["P1"]["verdict"] == "reproduced with a stated change"
    text = paper.render(records)
    assert "unknown (record predates it)" in text and "per-session learning curves" in text
    head = paper.headline(records)
    assert "lack" in head and "**Not measured**" in head and "**Out of scope**" in head


def test_rendering_is_a_function_of_the_json_alone(tmp_path):
    d = str(tmp_path / "results")
    for rec in _paper_like().values():
        paper.write_record(d, rec)
    md = paper.render_dir(d)
    assert md == d + ".md"
    with open(md) as f:
        text = f.read()
    assert text == paper.render(paper.load_records(d)) == paper.render(copy.deepcopy(paper.load_records(d)))
    g = paper.load_records(d)["grasp_x"]["result"]
    for piece in (stats.fmt(g["cost"]["initial"]), stats.fmt_count(g["lifted_all"]), "| G6 | IV-C |",
                  "**reproduced**", "**check passed**", "**out of scope**", "`python3 scripts/reproduce_paper.py`",
                  "0123456789", "a CPU (2 cores)", "training 123 s (its metrics), analysis 1 s", "## Stated changes",
                  "scripts/grasp_landscape.py", "scripts/drift_study.py", "→"):
        assert piece in text, piece
    assert text.count("| S") >= 9 and "**not measured**" not in text
    rec = paper.load_records(d)["grasp_x"]
    del rec["provenance"]["machine"]
    paper.write_record(d, rec)
    with pytest.raises(ValueError, match="grasp_x.json.*machine"):
        paper.load_records(d)


def test_learners_section_and_updates_to_converge():
    import sys

    render_lib = sys.modules["paper.render"]

    assert render_lib._updates_to([0.3, 0.2, 0.1]) == 2
    assert render_lib._updates_to([0.3, 0.11, 0.1, 0.1]) == 1  # within 10 % of the way from 0.3 to 0.1
    assert render_lib._updates_to([0.3, 0.3]) == 0
    records = _paper_like()
    cfg = {"learner": {"n_trials": 2}}
    for rec in records.values():
        rec["run_config"] = cfg
    records["grasp_x"]["result"]["contexts"] = [[0.0]] * 5
    records["grasp_x"]["result"]["trainer_cost"]["curve"]["mean"] = [0.4, 0.08, 0.05]
    g = copy.deepcopy(records["grasp_x"]["result"])
    g["cost"]["learned"] = _s([0.2] * N)
    records["grasp_x_cma_es"] = dict(_rec("grasp_x_cma_es", g, changes=["learner CMA-ES (evosax) instead of PI²"]),
                                     run_config=cfg)
    pp = _pp()
    pp["placed"] = stats.count([True] * (N - 1) + [False])
    records["pickplace_up_sequence_pibb"] = dict(_rec("pickplace_up_sequence_pibb", pp), run_config=cfg)
    small = dict(_grasp(), sessions=3, contexts=[[0.0]] * 5)  # another session count: not beside the baseline
    records["grasp_x_pibb"] = dict(_rec("grasp_x_pibb", small), run_config=cfg)
    text = paper.render(records)
    section = text[text.index("## Learners beyond the paper"):text.index("## Claims of the paper")]
    assert f"| grasp_x | CMA-ES (evosax) | {N} | 0.200" in section and "| 1 (10) |" in section
    assert f"| pickplace_up_sequence | PI^BB | {N} |" in section and f"placed {N - 1} / {N}" in section
    assert "PI^BB |" not in section.split("pickplace_up_sequence")[0]  # grasp_x_pibb left out
    v = {c["id"]: c["verdict"] for c in paper.verdicts(records) if c["kind"] == "test"}
    assert set(v.values()) == {"reproduced"}  # the learners' records take no part in the claims


def test_the_arm_records_are_tabled_and_judged_as_the_free_hand_s():
    records = _paper_like()
    assert paper.select("arm") == [n + paper.ARM_SUFFIX for n in paper.PICKPLACE_NAMES]
    e = paper.EXPERIMENTS["pickplace_up_goal_wam"]
    assert e.base == "pickplace_up_goal" and "env.arm=wam" in e.overrides and e.group == "arm"
    plain = paper.render(records)
    assert "## Claims of pick-and-place — on the WAM arm" not in plain
    for n in paper.PICKPLACE_NAMES:  # the arm's records: the same, except moving down keeps F1 at 0
        r = copy.deepcopy(records[n]["result"])
        if n == "pickplace_down_sequence":
            r["F1"] = _s([0.0] * N)
        records[n + paper.ARM_SUFFIX] = _rec(n + paper.ARM_SUFFIX, r)
    text = paper.render(records)
    section = text[text.index("## Claims of pick-and-place — on the WAM arm"):text.index("## Claims of the paper")]
    assert "| P3 | V-C1 | moving down, F1 increases | test | **not reproduced** |" in section
    assert "| G1 |" not in section and "| P12 |" not in section
    judged = [c for c in paper.verdicts(paper.arm_records(records), paper.PICKPLACE_CLAIMS)]
    assert sum(c["verdict"] == "reproduced" for c in judged) == len(judged) - 2  # P3 fails, S4 is a check
    head = paper.headline(records)
    assert "the same on the WAM arm (`env.arm=wam`), up" in head and "pick-and-place claims" in head


@pytest.mark.slow  # two short trainings in C MuJoCo and their analysis
def test_publishing_records_the_training_commit_and_scores_identical_policies_alike(tmp_path):
    out, pub = tmp_path / "runs", tmp_path / "results"
    argv = ["--quick", "--only", "grasp_x,pickplace_up_sequence", "--sessions", "3", "--set", "run.n_updates=1",
            "run.backend=native", "--out", str(out), "--publish", str(pub), "--allow-dirty", "--allow-other-commit",
            "--cache-dir", str(tmp_path / "cache")]
    assert rp.main(argv) == 0
    records = paper.load_records(str(pub))
    assert set(records) == {"grasp_x", "pickplace_up_sequence"} and os.path.isfile(str(pub) + ".md")
    for rec in records.values():
        p = rec["provenance"]
        assert p["training"]["known"] and p["training"]["commits"] == [p["git_commit"]]  # trained here, now
        assert rec["lacks"] == [] and "override run.backend=native" in rec["changes"]
        assert any(c.startswith("test-mode config") for c in rec["changes"])
    g = records["grasp_x"]["result"]
    assert g["evaluation"] == "per policy" and len(g["trainer_cost"]["curve"]["sessions"]) == 3
    assert len(set(g["cost"]["initial"]["values"])) == 1  # the one initial policy scores the same in every session
    assert len(records["pickplace_up_sequence"]["result"]["curve"]["sessions"][0]) == 2  # updates 0 and 1


def test_the_paper_package_reaches_tasks_through_the_registry_only():
    """scripts/paper/ imports no scene by its source folder (envs / pi2jax_envs): what an
    installed wheel does not have."""
    import ast

    bad = []
    for path in sorted((os.path.join(REPO, "scripts", "paper", f) for f in os.listdir(
            os.path.join(REPO, "scripts", "paper")) if f.endswith(".py"))):
        with open(path) as f:
            tree = ast.parse(f.read())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            bad += [f"{os.path.basename(path)}: {n}" for n in names if n.split(".")[0] in ("envs", "pi2jax_envs")]
    assert bad == []
