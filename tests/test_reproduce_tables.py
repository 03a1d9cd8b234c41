"""scripts/reproduce_paper.py and pi2jax.results without simulation: experiment selection, the
config check of resumable runs, the pick-and-place analysis of a run directory written with
the library's writers, every claim's verdict rule, and the JSON -> markdown rendering."""

import copy
import importlib.util
import os

import numpy as np
import pytest

from pi2jax import config as config_lib
from pi2jax import results, stats
from pi2jax.run_dir import RunDir

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("reproduce_paper", os.path.join(REPO, "scripts", "reproduce_paper.py"))
rp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rp)


def test_only_selects_experiments_and_groups():
    assert results.select("grasp_x") == ["grasp_x"]
    assert results.select("grasp") == ["grasp_x", "grasp_y"]
    assert results.select("pickplace") == ["pickplace_up_sequence", "pickplace_down_sequence"]
    assert set(results.select("strategies")) == {f"pickplace_up_{s}" for s in results.STRATEGIES}
    paper = [n for n, e in results.EXPERIMENTS.items() if e.group in results.PAPER_GROUPS]
    assert results.select(None) == paper and len(paper) == 7
    learners = results.select("learners")
    assert len(learners) == sum(len(b) for _, _, b in results.LEARNERS.values()) and not set(learners) & set(paper)
    assert "pickplace_up_sequence_no_reuse" in learners and "grasp_x_no_reuse" not in learners
    e = results.EXPERIMENTS["grasp_y_pibb_cma"]
    assert e.base == "grasp_y" and e.config == results.EXPERIMENTS["grasp_y"].config
    assert e.overrides[:2] == results.EXPERIMENTS["grasp_y"].overrides and "learner.covariance=diagonal" in e.overrides
    with pytest.raises(ValueError, match="grasp_z"):
        results.select("grasp_z")


def test_command_line_options(capsys):
    args = rp.parse_args(["--quick", "--sessions", "3", "--only", "grasp", "--run", "grasp_x=runs/x", "--set", "a.b=1"])
    run_dir, config, overrides, extra = rp.plan(args, "grasp_x")
    assert (run_dir, config, extra) == ("runs/x", "configs/test_grasp.yaml", ["a.b=1"])
    assert overrides == ["env.axis=x", "run.backend=auto", "a.b=1", "run.n_sessions=3", "name=grasp_x"]
    assert rp.plan(args, "grasp_y")[0] == os.path.join("runs/paper", "grasp_y")
    assert args.publish == os.path.join("runs/paper", "results")
    for bad, word in ((["--run", "grasp_z=d"], "grasp_z"), (["--sessions", "0"], "--sessions"), (["--only", "x"], "x")):
        with pytest.raises(SystemExit):
            rp.parse_args(bad)
        assert word in capsys.readouterr().err


def _write_config(run_dir, overrides):
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "config.yaml"), "w") as f:
        f.write(config_lib.dump(config_lib.load(os.path.join(REPO, "configs/test_pickplace.yaml"), overrides)))


def test_config_difference_names_the_fields_that_change_the_numbers(tmp_path):
    d = str(tmp_path / "run")
    _write_config(d, ["learner.strategy=goal", "run.out_dir=elsewhere", "run.plots=false"])
    cfg = os.path.join(REPO, "configs/test_pickplace.yaml")
    assert results.config_difference(d, cfg, ["learner.strategy=goal"]) == []
    diff = results.config_difference(d, cfg, ["learner.strategy=shape", "run.n_sessions=4"])
    assert diff == ["learner.strategy: 'goal' != 'shape'", "run.n_sessions: 2 != 4"]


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
    r = results.pickplace_analysis(d)
    assert (r["sessions"], r["updates"], r["trials"]) == (3, 2, 10)
    assert r["F1"]["values"] == pytest.approx([-0.02, -0.03, -0.01])
    assert r["F2"]["mean"] == pytest.approx(0.02)
    assert r["F3"]["values"] == pytest.approx([-0.05, -0.04, -0.06])
    assert r["final"]["std"] == pytest.approx(np.std(cost[-1], ddof=1))
    assert r["acc_share"]["mean"] == pytest.approx(0.9)
    assert r["curve"]["mean"] == pytest.approx(cost.mean(1))
    assert r["train_elapsed_s"] == 20.0
    # placed: not dropped and the tube's bottom within 2 cm of the shelf when the release starts
    assert r["placed_per_update"] == [0, 2, 2] and (r["placed"]["k"], r["placed"]["n"]) == (2, 3)


# ---------------------------------------------------------------------------- claims


def _s(values):
    return stats.summary(np.asarray(values, float))


def _grasp(initial=0.42, learned=0.04, theta=0.32, goal=0.56, n=6, lifted_all=True):
    rng = np.random.default_rng(0)
    cost = {k: _s(v + 0.005 * rng.standard_normal(n)) for k, v in (("initial", initial), ("learned", learned),
                                                                    ("learned_theta_initial_goal", theta),
                                                                    ("initial_theta_learned_goal", goal))}
    lifted = np.ones(n, bool)
    lifted[0] = lifted_all
    return dict(sessions=n, updates=10, backend="native", cost=cost, success_all=stats.count(lifted),
                lifted_all=stats.count(lifted), initial_success_all=stats.count(np.zeros(n, bool)),
                failing_per_context=[0, 0, 0, 0, int(not lifted_all)],
                lifted_all_per_update=[0, 1, 2, 3, 4, 5, 6, n - (not lifted_all), n, n, n],
                trainer_cost=dict(final=cost["learned"]), goal_shift_m={i: _s([0.01, 0.02]) for i in "xyz"},
                train_elapsed_s=123.4)


def _pp(final=0.1, spread=0.001, f1=-0.02, f2=-0.02, f3=-0.05, acc=0.95, curve=(0.3, 0.2, 0.1), n=5):
    rng = np.random.default_rng(1)
    around = lambda v, sd=0.002: _s(v + sd * rng.standard_normal(n))  # noqa: E731
    return dict(sessions=n, updates=len(curve) - 1, initial=around(curve[0]), final=around(final, spread),
                curve=dict(mean=list(curve), std=[0.0] * len(curve)), F1=around(f1), F2=around(f2), F3=around(f3),
                acc_share=around(acc, 0.001), final_parts={"cost_acc": around(acc * final)})


def _rec(name, result, changes=()):
    prov = dict(command="python3 scripts/reproduce_paper.py", git_commit="0123456789abcdef", git_dirty=False,
                machine=dict(cpu="a CPU", cores=2, gpu=None), date="2026-01-01T00:00:00Z",
                versions=dict(jax="0.0", numpy="0.0"), jax_backend="cpu")
    return dict(experiment=name, group=results.EXPERIMENTS[name].group, paper="", config_file="c.yaml", overrides=[],
                changes=list(changes), run_dir="runs/x", run_config={}, provenance=prov, seconds={"analysis": 1.0},
                result=result)


def _paper_like():
    return {"grasp_x": _rec("grasp_x", _grasp()), "grasp_y": _rec("grasp_y", _grasp()),
            "pickplace_up_sequence": _rec("pickplace_up_sequence", _pp()),
            "pickplace_down_sequence": _rec("pickplace_down_sequence", _pp(f1=0.02, f2=0.02)),
            "pickplace_up_shape": _rec("pickplace_up_shape", dict(_pp(final=0.15, curve=(0.3, 0.25, 0.15)),
                                                                  F1=_s([0.0] * 5), F2=_s([0.0] * 5))),
            "pickplace_up_goal": _rec("pickplace_up_goal", _pp(final=0.2, spread=0.01, curve=(0.3, 0.28, 0.2))),
            "pickplace_up_greedy": _rec("pickplace_up_greedy", _pp(final=1.5, spread=0.5, f1=0.02,
                                                                   curve=(0.3, 1.2, 1.4)))}


def _verdicts(records):
    return {v["id"]: v for v in results.verdicts(records)}


def test_every_claim_is_reproduced_by_paper_like_results():
    v = _verdicts(_paper_like())
    assert set(v) == {c.id for c in results.CLAIMS}
    assert {k: x["verdict"] for k, x in v.items() if x["verdict"] != "reproduced"} == {}


@pytest.mark.parametrize("name, change, claims", [
    ("grasp_x", dict(learned=0.12), {"G2"}),  # 0.08 pooled: more than 25 % off 0.04
    ("grasp_y", dict(theta=0.05), {"G3", "G5"}),  # the learned shape alone does what both do
    ("grasp_x", dict(lifted_all=False), {"G6"}),
    ("pickplace_up_sequence", dict(f1=0.01), {"P1", "S5"}),
    ("pickplace_down_sequence", dict(f1=0.02, f2=-0.01), {"P4"}),
    ("pickplace_down_sequence", dict(f1=0.02, f2=0.02, f3=0.01), {"P6"}),
    ("pickplace_up_sequence", dict(spread=0.05), {"P7", "S2"}),
    ("pickplace_down_sequence", dict(f1=0.02, f2=0.02, acc=0.5), {"P8"}),
    ("pickplace_up_sequence", dict(final=0.3, spread=0.0002, curve=(0.3, 0.3, 0.3)), {"S1", "S3"}),
    ("pickplace_up_greedy", dict(final=0.9, spread=0.5, f1=-0.01, curve=(0.3, 1.2, 0.9)), {"S6", "S8"}),
    ("pickplace_up_greedy", dict(final=0.9, spread=0.5, f1=0.02, curve=(0.3, 0.6, 0.9)), {"S7", "S8"}),
    ("pickplace_up_greedy", dict(final=1.5, spread=0.5, f1=0.02, curve=(0.3, 0.6, 0.7, 0.8, 1.2, 1.5)), {"S7"}),
])
def test_a_claim_fails_by_its_rule(name, change, claims):
    records = _paper_like()
    make = _grasp if name.startswith("grasp") else _pp
    records[name] = _rec(name, make(**change))
    failed = {k for k, x in _verdicts(records).items() if x["verdict"] == "not reproduced"}
    assert failed == claims


def test_shape_only_moving_its_goal_is_not_reproduced():
    records = _paper_like()
    records["pickplace_up_shape"]["result"]["F2"] = _s([0.0, 0.0, 0.001, 0.0, 0.0])
    assert _verdicts(records)["S4"]["verdict"] == "not reproduced"


def test_stated_changes_and_missing_records():
    records = _paper_like()
    records["grasp_y"]["changes"] = ["K = 5"]
    del records["pickplace_up_goal"]
    v = _verdicts(records)
    assert v["G1"]["verdict"] == "reproduced with a stated change" and v["G1"]["changes"] == ["K = 5"]
    assert v["P1"]["verdict"] == "reproduced"
    assert {k for k, x in v.items() if x["verdict"] == "not measured"} == {"S1", "S2", "S3", "S5"}
    assert "pickplace_up_goal" in v["S5"]["measurement"]


def test_compared_records_must_share_their_setup():
    records = _paper_like()
    records["pickplace_up_goal"]["config_file"] = "configs/test_pickplace.yaml"
    v = _verdicts(records)
    assert {k for k, x in v.items() if x["verdict"] == "not measured"} == {"S1", "S2", "S3", "S5"}
    assert "different setups" in v["S1"]["measurement"] and v["S4"]["verdict"] == "reproduced"


def test_rendering_is_a_function_of_the_json_alone(tmp_path):
    d = str(tmp_path / "results")
    for rec in _paper_like().values():
        results.write_record(d, rec)
    md = results.render_dir(d)
    assert md == d + ".md"
    with open(md) as f:
        text = f.read()
    assert text == results.render(results.load_records(d)) == results.render(copy.deepcopy(results.load_records(d)))
    g = results.load_records(d)["grasp_x"]["result"]
    for piece in (stats.fmt(g["cost"]["initial"]), stats.fmt_count(g["lifted_all"]), "| G6 | IV-C |",
                  "**reproduced**", "`python3 scripts/reproduce_paper.py`", "0123456789", "a CPU (2 cores)", "training 123 s (its metrics), analysis 1 s",
                  "scripts/grasp_landscape.py", "scripts/drift_study.py"):
        assert piece in text, piece
    assert text.count("| S") >= 8 and "**not measured**" not in text
    rec = results.load_records(d)["grasp_x"]
    del rec["provenance"]["machine"]
    results.write_record(d, rec)
    with pytest.raises(ValueError, match="grasp_x.json.*machine"):
        results.load_records(d)


def test_learners_section_and_updates_to_converge(tmp_path):
    assert results._updates_to([0.3, 0.2, 0.1]) == 2
    assert results._updates_to([0.3, 0.11, 0.1, 0.1]) == 1  # within 10 % of the way from 0.3 to 0.1
    assert results._updates_to([0.3, 0.3]) == 0
    records = _paper_like()
    cfg = {"learner": {"n_trials": 2}}
    for rec in records.values():
        rec["run_config"] = cfg
    records["grasp_x"]["result"]["contexts"] = [[0.0]] * 5
    records["grasp_x"]["result"]["trainer_cost"]["curve"] = dict(mean=[0.4, 0.08, 0.05], std=[0.0] * 3)
    g = copy.deepcopy(records["grasp_x"]["result"])
    g["cost"]["learned"] = _s([0.2] * 6)
    records["grasp_x_cma_es"] = dict(_rec("grasp_x_cma_es", g, changes=["learner CMA-ES (evosax) instead of PI²"]),
                                     run_config=cfg)
    pp = _pp()
    pp["placed"] = stats.count([True, True, False, True, True])
    records["pickplace_up_sequence_pibb"] = dict(_rec("pickplace_up_sequence_pibb", pp), run_config=cfg)
    small = dict(_grasp(n=3), contexts=[[0.0]] * 5)  # another session count: not beside the baseline
    records["grasp_x_pibb"] = dict(_rec("grasp_x_pibb", small), run_config=cfg)
    text = results.render(records)
    section = text[text.index("## Learners beyond the paper"):text.index("## Claims of the paper")]
    assert "| grasp_x | CMA-ES (evosax) | 6 | 0.200" in section and "| 1 (10) |" in section
    assert "| pickplace_up_sequence | PI^BB | 5 |" in section and "placed 4 / 5" in section
    assert "PI^BB |" not in section.split("pickplace_up_sequence")[0]  # grasp_x_pibb left out
    v = {c["id"]: c["verdict"] for c in results.verdicts(records)}
    assert set(v.values()) == {"reproduced"}  # the learners' records take no part in the claims


def test_the_arm_records_are_tabled_and_judged_as_the_free_hand_s():
    records = _paper_like()
    assert results.select("arm") == [n + results.ARM_SUFFIX for n in results.PICKPLACE_NAMES]
    e = results.EXPERIMENTS["pickplace_up_goal_wam"]
    assert e.base == "pickplace_up_goal" and "env.arm=wam" in e.overrides and e.group == "arm"
    plain = results.render(records)
    assert "## Claims of pick-and-place — on the WAM arm" not in plain
    for n in results.PICKPLACE_NAMES:  # the arm's records: the same, except moving down keeps F1 at 0
        r = copy.deepcopy(records[n]["result"])
        if n == "pickplace_down_sequence":
            r["F1"] = _s([0.0] * 5)
        records[n + results.ARM_SUFFIX] = _rec(n + results.ARM_SUFFIX, r)
    text = results.render(records)
    section = text[text.index("## Claims of pick-and-place — on the WAM arm"):text.index("## Claims of the paper")]
    assert "| P3 | moving down, F1 increases | **not reproduced** |" in section and "| G1 |" not in section
    assert section.count("**reproduced**") == 15
    assert {c["verdict"] for c in results.verdicts(records)} == {"reproduced"}  # the paper's claims: free hand
    head = results.headline(records)
    assert "the same on the WAM arm (`env.arm=wam`), up" in head and "16 pick-and-place claims: 15 reproduced" in head
