"""``bench/bench_targets.py``'s arithmetic on real run directories (its GPU rows read them), and
``bench/bench_trace.py`` on the toy task.

The training throughput of a run is the physics steps of one update's trials, S (K + 1) C
of them, over the median update time with the first (compiling) update left out; the
verdicts say met or by how much a target is missed.
"""

import importlib.util
import json
import os
import statistics

import pytest

from pi2jax import config as config_lib

from toyrun import REPO

_spec = importlib.util.spec_from_file_location("bench_targets", os.path.join(REPO, "bench", "bench_targets.py"))
targets = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(targets)


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory):
    from pi2jax.trainer import train

    out = tmp_path_factory.mktemp("bt") / "run"
    train(f"{REPO}/configs/test_grasp.yaml", out_dir=out,
          overrides=["run.backend=native", "run.plots=false", "run.n_updates=3", "run.n_sessions=2"])
    return out


@pytest.mark.medium  # a short C MuJoCo training run
def test_training_throughput_counts_one_update_s_trials_over_its_median_time(grasp_run):
    sps, med = targets.train_throughput(str(grasp_run), 2)
    rows = [json.loads(line) for line in open(grasp_run / "metrics.jsonl") if line.strip()]
    times = [r["update_time"] for r in rows if r.get("update_time") is not None][1:]
    assert med == pytest.approx(statistics.median(times))
    cfg = config_lib.load(str(grasp_run / "config.yaml"))
    exp = config_lib.build(cfg)
    c = exp.task.config
    per_trial = (exp.task.dmp.n_steps + c.n_lift) * c.substeps  # the DMP, then the lift
    trials = 2 * (exp.learner.n_trials + 1) * int(exp.task.contexts.shape[0])
    assert sps == pytest.approx(trials * per_trial / med)


def test_a_pick_and_place_trial_is_its_two_primitives_physics_steps():
    cfg = config_lib.load(f"{REPO}/configs/test_pickplace.yaml")
    task = config_lib.build(cfg).task
    assert targets.steps_per_trial(cfg, task) == 2 * task.scene.dmp.n_steps * task.config.substeps


def test_verdicts_say_met_or_by_how_much_a_target_is_missed():
    assert targets.row("a", 147.8, 60.0)[3] == "missed by 2.46x"
    assert targets.row("a", 50.0, 60.0)[3] == "met"
    assert targets.row("a", 19.98, 20.0, unit="x", higher_is_better=True)[3] == "missed by 0.1 %"
    assert targets.row("a", None, 60.0)[1] == "not measured"


def test_bench_trace_times_one_experiment_and_a_batch_of_them(capsys):
    spec = importlib.util.spec_from_file_location("bench_trace", os.path.join(REPO, "bench", "bench_trace.py"))
    trace = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(trace)
    assert trace.main([f"{REPO}/configs/test_viapoint.yaml", "--group", "run.seed=0,1"]) == 0
    table = capsys.readouterr().out.split("| config |")[1].strip().splitlines()[2:]
    assert [row.split(" | ")[1:3] for row in table] == [["evaluate", "1"], ["update", "1"], ["evaluate", "2"],
                                                        ["update", "2"]]


def test_the_whole_paper_rows_run_the_batches_side_by_side_by_default():
    """The paper rows' reproduce_paper.py options: --batch, its batches --jobs at a time."""
    assert targets.paper_args(3) == ["--batch", "--jobs", "3"]
    assert targets.paper_args(1) == ["--batch"]
    assert targets.paper_args(4, batch=False) == ["--jobs", "4"]


def test_the_whole_paper_rows_say_where_the_time_went():
    """paper_breakdown reads reproduce_paper.py's own log lines (one process, then --jobs)."""
    one = "\n".join([
        "== one batch: grasp_x, grasp_y", "   grasp_x: update 0/10  cost 0.42 (initial policy, 58.4 s)",
        "== batch of 2 trained in 88 s",
        "== grasp_x: trained in one batch with grasp_y (88 s), analysed (11 s), 3 sessions x 10 updates -> r/grasp_x.json",
        "== grasp_y: trained in one batch with grasp_x (88 s), analysed (10 s), 3 sessions x 10 updates -> r/grasp_y.json",
        "== pickplace_down_sequence: trained (107 s), analysed (1 s), 5 sessions x 12 updates -> r/p.json",
        "total 406 s for 7 experiments"])
    assert targets.paper_breakdown(one) == "grasp_x+grasp_y 88 s; pickplace_down_sequence 107 s; analyses 22 s"
    jobs = "\n".join(["== pickplace_down_sequence: exit 0 after 82 s (log o/pickplace_down_sequence.log)",
                      "== grasp_x, grasp_y: exit 0 after 155 s (log o/grasp_x.log)"])
    assert targets.paper_breakdown(jobs) == ("pickplace_down_sequence 82 s (a process); "
                                             "grasp_x+grasp_y 155 s (a process)")
