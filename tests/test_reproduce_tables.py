"""scripts/reproduce_paper.py without simulation: run selection, the robustness contexts and
the tables from synthetic per-session results (the rollouts are covered by its --quick run)."""

import importlib.util
import os

import numpy as np
import pytest

from pi2jax import stats

_spec = importlib.util.spec_from_file_location(
    "reproduce_paper", os.path.join(os.path.dirname(__file__), "..", "scripts", "reproduce_paper.py"))
rp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rp)


def test_only_selects_runs_and_groups():
    names = list(rp.runs(True))
    assert rp.selected("grasp_x", names) == ["grasp_x"]
    assert rp.selected("grasp", names) == ["grasp_x", "grasp_y"]
    assert set(rp.selected("pickplace", names)) == {"pickplace_up_sequence", "pickplace_down_sequence"}
    assert len(rp.selected("strategies", names)) == 4
    with pytest.raises(SystemExit, match="grasp_z"):
        rp.selected("grasp_z", names)


def test_interleaved_contexts():
    c = np.zeros((5, 3))
    c[:, 1] = [-0.06, -0.04, 0.0, 0.04, 0.06]
    out, i_train, i_mid = rp.interleaved_contexts(c)
    np.testing.assert_allclose(out[:, 1], [-0.06, -0.05, -0.04, -0.02, 0.0, 0.02, 0.04, 0.05, 0.06])
    np.testing.assert_array_equal(out[i_train], c)
    np.testing.assert_allclose(out[i_mid, 1], [-0.05, -0.02, 0.02, 0.05])


def _grasp_result(rng, n=50):
    success = (rng.uniform(size=(n, 5)) > 0.05).astype(float)
    lift = rng.uniform(0.05, 0.2, size=(n, 5))
    return dict(
        sessions=n, initial=stats.summary(rng.normal(0.42, 0.01, n)), final=stats.summary(rng.normal(0.04, 0.01, n)),
        final_eval=stats.summary(rng.normal(0.04, 0.01, n)),
        learned_theta_initial_goal=stats.summary(rng.normal(0.3, 0.05, n)),
        initial_theta_learned_goal=stats.summary(rng.normal(0.5, 0.05, n)),
        trainer=rp._position_counts(success, lift), second=rp._position_counts(success, lift),
        between=rp._position_counts(success[:, :4], lift[:, :4]), flips=3,
    ), lift


def test_tables_show_every_number_with_its_spread():
    rng = np.random.default_rng(0)
    pp = lambda: dict(initial=stats.summary(rng.normal(0.5, 0.01, 50)), final=stats.summary(rng.normal(0.2, 0.05, 50)),  # noqa: E731
                      F1=stats.summary(rng.normal(-0.04, 0.02, 50)), F2=stats.summary(rng.normal(-0.01, 0.02, 50)),
                      F3=None, placed_initial=stats.count(np.ones(50, bool)),
                      placed_final=stats.count(rng.uniform(size=50) > 0.4))
    (gx, lift_x), (gy, _) = _grasp_result(rng), _grasp_result(rng)
    res = {"grasp_x": gx, "grasp_y": gy, "pickplace_up_sequence": pp(),
           "pickplace_down_sequence": pp(), "pickplace_up_goal": pp()}
    md = rp.tables(res)
    for text in ("0.32", "0.56", "paper 0.32", "in a second batch", "in-between", "/ 50 [", "F3: min y of DMP 2 (m) | decreases | - |"):
        assert text in md, text
    # header 1 + grasp 4 rows x 2 axes + ablation 3 x 2 + F1, F2 up / down (F3 missing) + initial
    # and final cost up / down + 2 strategies x 3
    assert md.count("±") == 1 + 8 + 6 + 4 + 4 + 6
    up = res["pickplace_up_sequence"]
    assert f"| sessions placing the tube, final | | {stats.fmt_count(up['placed_final'])} |" in md
    assert "| sessions placing the tube, initial | | 50 / 50 [" in md
    assert gx["trainer"]["lifted_all"]["k"] == int(np.sum(np.all(lift_x >= rp.LIFT_MIN, axis=1)))
    assert f"| sessions lifting the bottle ≥ 0.10 m at all 5 positions | 6 / 6 | {stats.fmt_count(gx['trainer']['lifted_all'])}" in md


def test_goal_shift_of_one_session_shows_no_spread():
    one = dict(diagnosis=dict(goal_shift_fail=dict(n=1, mean=[0.051, -0.02, 0.004], std=None)))
    assert rp._goal_shift(one, "goal_shift_fail") == "1 session: x: +5.1, y: -2.0, z: +0.4"
    two = dict(diagnosis=dict(goal_shift_ok=dict(n=2, mean=[0.06, 0.0, 0.0], std=[0.01, 0.02, 0.0])))
    assert rp._goal_shift(two, "goal_shift_ok") == "2 sessions: x: +6.0 ± 1.0, y: +0.0 ± 2.0, z: +0.0 ± 0.0"
    assert rp._goal_shift({}, "goal_shift_ok") == "-"


def test_variant_table_marks_unfinished_runs():
    rng = np.random.default_rng(3)

    def pp(cut=None):
        r = dict(sessions=50, initial=stats.summary(rng.normal(0.25, 0.01, 50)),
                 final=stats.summary(rng.normal(0.15, 0.02, 50)), curve_mean=[0.25, 0.2, 0.15],
                 **{f: stats.summary(rng.normal(0.0, 0.02, 50)) for f in ("F1", "F2", "F3")})
        if cut is not None:
            r["unfinished_after"] = cut
        return r

    res = {"pickplace_up_sequence": pp(), "pickplace_down_sequence": pp(),
           "pickplace_up_sequence_reach": pp(10), "pickplace_down_sequence_reach": pp(10)}
    placed = stats.count(np.arange(50) < 18)
    res["pickplace_up_sequence"]["placed_final"] = placed
    res["pickplace_up_shape"] = dict(pp(), placed_final=stats.count(np.ones(50, bool)))
    rows = [r for r in rp._variant_table(res) if r.startswith("| ")]
    assert any(r.startswith("| defaults") and "unfinished" not in r for r in rows)
    assert any(r.startswith("| reach limit") and "(unfinished: after 10 updates)" in r for r in rows)
    default = next(r for r in rows if r.startswith("| defaults")).split(" | ")
    assert default[9] == stats.fmt_count(placed) == "18 / 50 [24–50 %]"  # placing, up (Wilson: 0.241, 0.499)
    assert default[10] == "-"  # the down run has no count
    assert "shape " in default[11] and "(50/50)" in default[11] and "(18/50)" in default[11]


def test_partial_grasp_run_is_analysed_from_its_metrics(tmp_path):
    """``--analyse-only --partial`` on a grasp run cut before its last update: the costs and the
    trainer's per-update success counts come from metrics.jsonl, the column says where it was
    cut, and the cells that need the final policy stay '-'."""
    import json

    rng = np.random.default_rng(5)
    s = 6
    run = tmp_path / "grasp_y"
    run.mkdir()
    success = [np.zeros(s), (rng.uniform(size=s) > 0.5).astype(float), np.r_[np.ones(s - 1), 0.5]]
    with open(run / "metrics.jsonl", "w") as f:
        for u, succ in enumerate(success):
            f.write(json.dumps(dict(
                update=u, trials=10 * u, cost=rng.uniform(0.0, 0.4, s).tolist(), components=dict(success=succ.tolist()),
                explore_cost=None if u == 0 else rng.uniform(size=s).tolist(), goal=rng.normal(size=(s, 1, 3)).tolist(),
                noise_shape=[[1.0, 1.0, 1.0]], noise_goal=[[0.1, 0.1, 0.1]], update_time=None, elapsed=None)) + "\n")
    assert rp.main(["--out", str(tmp_path), "--only", "grasp_y", "--analyse-only"]) == 0
    assert "grasp_y" not in (json.load(open(tmp_path / "results.json"))["results"])  # skipped without --partial
    assert rp.main(["--out", str(tmp_path), "--only", "grasp_y", "--analyse-only", "--partial"]) == 0
    md = open(tmp_path / "results.md").read()
    g = json.load(open(tmp_path / "results.json"))["results"]["grasp_y"]
    assert g["unfinished_after"] == 2 and g["diagnosis"]["converged_per_update"] == [0, int(success[1].sum()), s - 1]
    assert "y axis (ours; unfinished: after 2 updates)" in md
    assert f"per update 0, 1, ... | - | 0 {int(success[1].sum())} {s - 1} |" in md
    assert f"| after the last update | 0.04 | - | {stats.fmt(g['final'])} |" in md
    assert "mean success per training offset, trainer's batch | - | - |" in md
