"""Published results: the paper's experiments as data, the analysis of their finished runs,
provenance, the paper's claims with verdicts computed by stated rules, and the markdown.

``scripts/reproduce_paper.py`` trains the experiments of :data:`EXPERIMENTS` and calls
:func:`analyse` on each run directory; :func:`record` adds what made the numbers
(:func:`provenance`) and :func:`write_record` stores one JSON per experiment. :func:`render`
turns a folder of such JSON files into ``results.md`` (the tables and the claims table of
:data:`CLAIMS`) and reads nothing else, so the committed markdown is exactly what the
committed JSON regenerates (:func:`render_dir`).

The analysis reuses the library's programs: a grasp run is loaded with
:func:`pi2jax.evaluate.load_run` and its policies go through one
:func:`pi2jax.evaluate.batched_per_context` program on the run's backend
(:func:`pi2jax.batch.backend_task`); learning curves and pick-and-place features come from
the run's ``metrics.jsonl`` (:func:`pi2jax.metrics.load_history`). Statistics are
:mod:`pi2jax.stats` over sessions: mean, sample std (ddof 1), 95 % percentile-bootstrap
interval of the mean (10 000 resamples, seed 0), counts with Wilson 95 % intervals.

Axis letters: ``S`` sessions, ``C`` contexts, ``U`` updates + 1, ``P`` primitives, ``D`` DMP
dims.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import os
import platform
import subprocess
from typing import Callable, NamedTuple, Sequence

import numpy as np

from pi2jax import stats

__all__ = ["Experiment", "EXPERIMENTS", "GROUPS", "PROVENANCE_FIELDS", "Claim", "CLAIMS", "select",
           "config_difference", "analyse", "grasp_analysis", "pickplace_analysis", "provenance",
           "record", "write_record", "load_records", "verdicts", "render", "render_dir"]


class Experiment(NamedTuple):
    """One experiment of the paper.

    Attributes:
        group: ``grasp``, ``pickplace`` (PI²SEQ up / down) or ``strategies`` (moving up).
        paper: where the paper reports it.
        config / quick_config: YAML of the full run and of the CPU test-mode run.
        overrides: applied to either config.
        changes: settings that differ from what the paper states (the rescalings of
            docs/formulation.md are unit conversions and not counted), for the full config.
        base: for the group ``learners``, the paper's experiment whose task and rollouts it
            repeats with another learner (analysed as that experiment is).
    """

    group: str
    paper: str
    config: str
    quick_config: str
    overrides: tuple[str, ...]
    changes: tuple[str, ...] = ()
    base: str | None = None


_QUICK_GRASP = "test-mode config configs/test_grasp.yaml (50 Hz DMP)"
_QUICK_PP = "test-mode config configs/test_pickplace.yaml (1 s primitives at 50 Hz, 10 kernels)"
_UP, _DOWN = "configs/pickplace_up.yaml", "configs/pickplace_down.yaml"
EXPERIMENTS: dict[str, Experiment] = {
    "grasp_x": Experiment("grasp", "Sec. IV-C, Fig. 9-10", "configs/grasp_x.yaml", "configs/test_grasp.yaml",
                          ("env.axis=x", "run.backend=auto")),
    "grasp_y": Experiment("grasp", "Sec. IV-C, Fig. 9-10", "configs/grasp_y.yaml", "configs/test_grasp.yaml",
                          ("env.axis=y", "run.backend=auto")),
    "pickplace_up_sequence": Experiment("pickplace", "Sec. V-C1, Fig. 13-14", _UP, "configs/test_pickplace.yaml",
                                        ("env.direction=up", "learner.strategy=sequence", "run.backend=auto")),
    "pickplace_down_sequence": Experiment("pickplace", "Sec. V-C1, Fig. 13-14", _DOWN, "configs/test_pickplace.yaml",
                                          ("env.direction=down", "learner.strategy=sequence", "run.backend=auto")),
    **{f"pickplace_up_{s}": Experiment("strategies", "Sec. V-C2, Fig. 15", _UP, "configs/test_pickplace.yaml",
                                       ("env.direction=up", f"learner.strategy={s}", "run.backend=auto"))
       for s in ("shape", "goal", "greedy")},
}
# learners beyond the paper on the paper's tasks, at the same rollouts (and the paper's PI²
# without its reuse of trials, Sec. IV-D a): name -> (label, overrides, base experiments)
LEARNER_BASES = ("grasp_x", "grasp_y", "pickplace_up_sequence")
LEARNERS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "pibb": ("PI^BB", ("learner.weighting=pibb",), LEARNER_BASES),
    "pibb_cma": ("PI^BB-CMA (diagonal)", ("learner.weighting=pibb", "learner.covariance=diagonal",
                                          "learner.covariance_rate=0.3"), LEARNER_BASES),
    "cma_es": ("CMA-ES (evosax)", ("learner.optimizer=cma_es", "learner.reuse=none", "learner.n_reuse=0"),
               LEARNER_BASES),
    "no_reuse": ("PI², no reuse of trials", ("learner.reuse=none", "learner.n_reuse=0"), ("pickplace_up_sequence",)),
}
EXPERIMENTS.update({
    f"{b}_{name}": EXPERIMENTS[b]._replace(group="learners", paper=f"{EXPERIMENTS[b].paper}, learner {label}",
                                         overrides=(*EXPERIMENTS[b].overrides, *ov), base=b,
                                         changes=(f"learner {label} instead of PI²",))
    for name, (label, ov, bases) in LEARNERS.items() for b in bases})
# the pick-and-place experiments again with the hand on the WAM-like arm (envs/assets/wam.xml),
# whose joint limits give the workspace the paper's cupboard sits at the edge of; the bound
# on the palm force is raised from the free hand's 40 N so that the arm's joint torque limits
# bound its effort (at 40 N the arm's own inertia makes the palm lag 13-20 cm in the lift)
ARM_SUFFIX = "_wam"
ARM_OVERRIDES = ("env.arm=wam", "env.arm_max_force=150")
PICKPLACE_NAMES = tuple(n for n, e in EXPERIMENTS.items() if e.group in ("pickplace", "strategies"))
EXPERIMENTS.update({
    f"{n}{ARM_SUFFIX}": EXPERIMENTS[n]._replace(group="arm", paper=f"{EXPERIMENTS[n].paper}, on the WAM arm",
                                              overrides=(*EXPERIMENTS[n].overrides, *ARM_OVERRIDES), base=n)
    for n in PICKPLACE_NAMES})
GROUPS = ("grasp", "pickplace", "strategies", "learners", "arm")
PAPER_GROUPS = ("grasp", "pickplace", "strategies")  # what runs when no --only is given
STRATEGIES = ("shape", "goal", "greedy", "sequence")
PROVENANCE_FIELDS = ("command", "git_commit", "git_dirty", "machine", "date", "versions", "jax_backend")
# configuration fields that do not change the numbers (where files go, logging, devices)
_IRRELEVANT = ("name", "run.out_dir", "run.cache_dir", "run.plots", "run.log_every", "run.checkpoint_every",
               "run.keep_checkpoints", "run.devices", "run.distributed")


def select(only: str | None) -> list[str]:
    """Experiment names picked by ``--only`` (comma-separated names or groups; None: the
    paper's experiments, :data:`PAPER_GROUPS`; the group ``learners`` runs when named).

    Raises:
        ValueError: an unknown name, naming it and the known ones.
    """
    if only is None:
        return [n for n, e in EXPERIMENTS.items() if e.group in PAPER_GROUPS]
    items = [s.strip() for s in only.split(",") if s.strip()]
    bad = [s for s in items if s not in EXPERIMENTS and s not in GROUPS]
    if bad or not items:
        raise ValueError(f"--only: unknown {', '.join(bad) or repr(only)} (experiments: {', '.join(EXPERIMENTS)}; "
                         f"groups: {', '.join(GROUPS)})")
    groups = {"pickplace_up_sequence": {"pickplace", "strategies"}}
    return [n for n, e in EXPERIMENTS.items() if n in items or groups.get(n, {e.group}) & set(items)]


# ---------------------------------------------------------------------------- run directories


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


def config_difference(run_dir: str, config: str, overrides: Sequence[str]) -> list[str]:
    """Fields where the run in ``run_dir`` differs from ``config`` with ``overrides``
    (``key: run value != wanted value``), those that do not change the numbers left out;
    ``run.backend=auto`` matches the backend the run resolved.
    """
    from pi2jax import config as config_lib

    want = _flat(config_lib.to_dict(config_lib.load(config, list(overrides))))
    have = _flat(config_lib.to_dict(config_lib.load(os.path.join(run_dir, "config.yaml"), recorded=True)))
    out = []
    for key, value in want.items():
        if key in _IRRELEVANT or (key == "run.backend" and value == "auto"):
            continue
        if have.get(key, value) != value:  # env fields the YAML leaves out are the task's defaults
            out.append(f"{key}: {have.get(key)!r} != {value!r}")
    return out


# ---------------------------------------------------------------------------- analysis


def _change(component: np.ndarray) -> dict:
    """Summary over sessions of the change of a [U, S] quantity from the first to the last update."""
    return stats.summary(component[-1] - component[0])


def _curve(cost: np.ndarray) -> dict:
    return dict(mean=cost.mean(1).tolist(), std=stats.sample_std(cost, axis=1).tolist())


def grasp_analysis(run_dir: str) -> dict:
    """Costs, the ablation, per-position success / lifting of a finished grasp run.

    The initial policy, the learned ones, learned θ with the initial goal and the initial θ
    with the learned goals go through one :func:`pi2jax.evaluate.batched_per_context`
    program, each as a batch of ``S`` (the trainer's evaluation shape), at the training
    contexts, on the run's backend. Success counts use
    :data:`pi2jax.evaluate.SUCCESS_THRESHOLD`; "lifted" is the task's ``lifted`` metric
    (its ``lifted_height`` and tilt test).
    """
    import jax
    import jax.numpy as jnp

    from pi2jax import batch, evaluate
    from pi2jax.metrics import load_history
    from pi2jax.learner import Policy

    run = evaluate.load_run(run_dir)
    exp, learned = run.experiment, run.learned
    n = int(learned.theta.shape[0])
    fn = evaluate.batched_per_context(batch.backend_task(exp.task, exp.config.run.backend), exp.learner)
    init = jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a), (n, *np.shape(a))), exp.policy)
    batches = {"initial": init, "learned": learned, "learned_theta_initial_goal": Policy(learned.theta, init.goal),
               "initial_theta_learned_goal": Policy(init.theta, learned.goal)}
    ev = {k: jax.device_get(fn(p)) for k, p in batches.items()}
    thr = evaluate.SUCCESS_THRESHOLD
    success = np.asarray(ev["learned"].metrics["success"], float)  # [S, C]
    lifted = np.asarray(ev["learned"].metrics["lifted"], float) > 0.5  # [S, C]
    hist = load_history(run_dir)
    lifted_hist = hist["components"]["lifted"]  # [U, S], mean over C: 1 = lifted at every position
    goal_shift = hist["goal"][-1, :, 0, :3] - hist["goal"][0, :, 0, :3]  # [S, 3] primitive 0
    return dict(
        sessions=n, updates=int(hist["update"][-1]), trials=int(hist["trials"][-1]),
        backend=batch.resolve_backend(exp.task, exp.config.run.backend),
        contexts=np.asarray(exp.task.contexts).tolist(), success_threshold=thr,
        cost={k: stats.summary(np.asarray(e.cost, float).mean(1)) for k, e in ev.items()},
        success_all=stats.count(np.all(success >= thr, axis=1)),
        lifted_all=stats.count(np.all(lifted, axis=1)),
        initial_success_all=stats.count(np.all(np.asarray(ev["initial"].metrics["success"]) >= thr, axis=1)),
        failing_per_context=np.sum(success < thr, axis=0).astype(int).tolist(),
        success_per_session=success.tolist(),
        lifted_all_per_update=[int(v) for v in np.sum(lifted_hist >= 1.0 - 1e-6, axis=1)],
        trainer_cost=dict(initial=stats.summary(hist["cost"][0]), final=stats.summary(hist["cost"][-1]),
                          curve=_curve(hist["cost"])),
        goal_shift_m={axis: stats.summary(goal_shift[:, i]) for i, axis in enumerate("xyz")},
        train_elapsed_s=float(hist["elapsed"][-1]),
    )


def pickplace_analysis(run_dir: str) -> dict:
    """Costs, the learning curve, the features F1-F3 and the final cost's parts, from the
    run's ``metrics.jsonl`` (the trainer's noise-free evaluation after every update).

    F1 / F2: change of the z of g1 / g2; F3: change of the minimum y of DMP 2 (``min_y2``).
    """
    from pi2jax import config as config_lib
    from pi2jax import tasks
    from pi2jax.metrics import load_history

    hist = load_history(run_dir)
    c, cost = hist["components"], hist["cost"]
    cfg = config_lib.load(os.path.join(run_dir, "config.yaml"), recorded=True)
    backend = cfg.run.backend  # as the run resolved it
    parts = {k: stats.summary(c[k][-1]) for k in ("cost_acc", "cost_avoid", "cost_G", "terminal") if k in c}
    placed = None
    if all(k in c for k in ("blowup", "dropped_frac", "terminal")):
        env = {k: v for k, v in cfg.env.items() if k != "name"}
        scene = tasks.make(cfg.env["name"], env).scene  # through the registry: the task's own "placed" test
        placed = [np.asarray(scene.placed(np, {k: v[u] for k, v in c.items()})) > 0.5 for u in range(len(cost))]
    return dict(
        sessions=int(cost.shape[1]), updates=int(hist["update"][-1]), trials=int(hist["trials"][-1]), backend=backend,
        initial=stats.summary(cost[0]), final=stats.summary(cost[-1]), curve=_curve(cost),
        F1=_change(c["F1"]), F2=_change(c["F2"]), F3=_change(c["min_y2"]),
        final_parts=parts, acc_share=stats.summary(c["cost_acc"][-1] / np.maximum(cost[-1], 1e-12)),
        **(dict(placed=stats.count(placed[-1]), placed_per_update=[int(p.sum()) for p in placed]) if placed else {}),
        train_elapsed_s=float(hist["elapsed"][-1]),
    )


def analyse(name: str, run_dir: str) -> dict:
    """The analysis of experiment ``name`` (its group's) on a finished run directory."""
    e = EXPERIMENTS[name]
    group = EXPERIMENTS[e.base].group if e.base else e.group
    return grasp_analysis(run_dir) if group == "grasp" else pickplace_analysis(run_dir)


# ---------------------------------------------------------------------------- provenance


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                             cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(command: str) -> dict:
    """What made a result: the command, git commit (and whether the tree had changes), the
    machine (CPU model, cores, GPU name), UTC date, package versions and JAX's backend.

    Outside a git checkout (a copy of one on another machine) the commit is read from
    ``PI2JAX_GIT_COMMIT`` and the changes flag from ``PI2JAX_GIT_DIRTY`` (``0``: none)."""
    import jax

    versions = {"python": platform.python_version()}
    for pkg in ("pi2jax", "jax", "jaxlib", "numpy", "scipy", "mujoco", "mujoco-mjx"):
        try:
            versions[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            versions[pkg] = None
    dev = jax.devices()[0]
    commit, status = _git("rev-parse", "HEAD"), _git("status", "--porcelain", "--untracked-files=no")
    dirty = None if status is None else bool(status)
    if commit is None and os.environ.get("PI2JAX_GIT_COMMIT"):  # a copy of a checkout, without .git
        commit, dirty = os.environ["PI2JAX_GIT_COMMIT"], os.environ.get("PI2JAX_GIT_DIRTY", "1") != "0"
    return dict(command=command, git_commit=commit, git_dirty=dirty,
                machine=dict(cpu=_cpu_model(), cores=os.cpu_count(),
                             gpu=None if dev.platform == "cpu" else f"{dev.device_kind} x{jax.device_count()}"),
                date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                versions=versions, jax_backend=jax.default_backend())


def record(name: str, run_dir: str, result: dict, *, command: str, config: str, overrides: Sequence[str],
           extra: Sequence[str] = (), quick: bool = False, seconds: dict | None = None) -> dict:
    """The published record of one experiment: its result, the config and overrides, the
    stated changes (the experiment's, the test-mode config's, every extra override), the run's
    saved config and :func:`provenance`."""
    from pi2jax import config as config_lib

    e = EXPERIMENTS[name]
    group = EXPERIMENTS[e.base].group if e.base else e.group
    changes = [*((_QUICK_GRASP if group == "grasp" else _QUICK_PP,) if quick else e.changes),
               *(o if o.startswith("the run differs") else f"override {o}" for o in extra)]
    saved = config_lib.to_dict(config_lib.load(os.path.join(run_dir, "config.yaml"), recorded=True))
    saved["run"].pop("out_dir", None)
    return dict(experiment=name, group=e.group, paper=e.paper, config_file=config, overrides=list(overrides),
                changes=changes, run_dir=os.path.relpath(run_dir), run_config=saved,
                provenance=provenance(command), seconds=seconds or {}, result=result)


def write_record(directory: str, rec: dict) -> str:
    """Write ``directory/<experiment>.json`` (atomically); returns its path."""
    os.makedirs(directory, exist_ok=True)
    path = os.path.join(directory, f"{rec['experiment']}.json")
    with open(path + ".tmp", "w") as f:
        json.dump(rec, f, indent=1)
        f.write("\n")
    os.replace(path + ".tmp", path)
    return path


def load_records(directory: str) -> dict[str, dict]:
    """Every ``<experiment>.json`` of :data:`EXPERIMENTS` in ``directory``, in table order.

    Raises:
        ValueError: a record without a provenance field, naming the file and the field.
    """
    out = {}
    for name in EXPERIMENTS:
        path = os.path.join(directory, f"{name}.json")
        if os.path.isfile(path):
            with open(path) as f:
                rec = json.load(f)
            missing = [k for k in PROVENANCE_FIELDS if k not in rec.get("provenance", {})]
            if missing or rec.get("experiment") != name:
                raise ValueError(f"{path}: not a published record (missing {', '.join(missing) or 'experiment'})")
            out[name] = rec
    return out


# ---------------------------------------------------------------------------- claims

REL_TOL = 0.25  # a cost "as in the paper": mean within 25 % of the paper's value
CV_MAX = 0.10  # "the variance is very low": std over sessions at most 10 % of the mean
ACC_SHARE_MIN = 0.90  # "all due to acceleration": acceleration at least 90 % of the final cost
SAME_GOAL_M = 1e-6  # "the goal is not changed": no session's g1 / g2 moved more than this
SOON_UPDATES = 3  # "soon jumps over 1.0": by this update (the paper plots greedy's first two values only)


class Claim(NamedTuple):
    """A claim of the paper and the rule that decides it from the published results.

    Attributes:
        id, section, text: the claim as the paper states it.
        experiments: the records it rests on (all are needed).
        rule: the rule in words (printed in the table).
        check: ``check(results) -> (holds, measurement)``, ``results`` {name: result}.
        same_setup: the claim compares its records, which must then share the config file,
            the stated changes, the sessions and the updates.
    """

    id: str
    section: str
    text: str
    experiments: tuple[str, ...]
    rule: str
    check: Callable[[dict], tuple[bool, str]]
    same_setup: bool = False


def _pooled(res: dict, key: str) -> dict:
    return stats.summary(np.concatenate([res[a]["cost"][key]["values"] for a in ("grasp_x", "grasp_y")]))


def _near(value: float, paper: float) -> bool:
    return abs(value - paper) <= REL_TOL * abs(paper)


def _cost_claim(key: str, paper: float) -> Callable[[dict], tuple[bool, str]]:
    def check(res):
        s = _pooled(res, key)
        return _near(s["mean"], paper), f"{stats.fmt(s)} (x and y pooled, {s['n']} sessions)"
    return check


def _both_needed(res):
    parts = []
    ok = True
    for a in ("grasp_x", "grasp_y"):
        c = res[a]["cost"]
        both = c["learned"]["high"]
        ok &= c["learned_theta_initial_goal"]["low"] > both and c["initial_theta_learned_goal"]["low"] > both
        parts.append(f"{a[-1]}: θ alone {c['learned_theta_initial_goal']['mean']:.3f}, g alone "
                     f"{c['initial_theta_learned_goal']['mean']:.3f}, both {c['learned']['mean']:.3f}")
    return ok, "; ".join(parts)


def _lifting(res):
    ok, parts = True, []
    for a in ("grasp_x", "grasp_y"):
        r = res[a]
        u = min(7, len(r["lifted_all_per_update"]) - 1)
        k7, k = r["lifted_all_per_update"][u], r["lifted_all"]
        ok &= k7 == r["sessions"] and k["k"] == k["n"]
        parts.append(f"{a[-1]}: {k7} / {r['sessions']} after update {u}, {stats.fmt_count(k)} at the end")
    return ok, "; ".join(parts)


def _feature(name: str, feature: str, sign: int) -> Callable[[dict], tuple[bool, str]]:
    def check(res):
        s = res[name][feature]
        return (s["high"] < 0) if sign < 0 else (s["low"] > 0), f"{stats.fmt(s, signed=True)} m"
    return check


def _low_variance(res):
    ok, parts = True, []
    for a in ("pickplace_up_sequence", "pickplace_down_sequence"):
        f = res[a]["final"]
        cv = f["std"] / max(abs(f["mean"]), 1e-12)
        ok &= cv <= CV_MAX
        parts.append(f"{a.split('_')[1]}: σ / μ = {f['std']:.3f} / {f['mean']:.3f} = {cv:.2f}")
    return ok, "; ".join(parts)


def _acc_share(res):
    ok, parts = True, []
    for a in ("pickplace_up_sequence", "pickplace_down_sequence"):
        s = res[a]["acc_share"]
        ok &= s["mean"] >= ACC_SHARE_MIN
        parts.append(f"{a.split('_')[1]}: {stats.fmt(s)}")
    return ok, "; ".join(parts)


def _strategy(res, s):
    return res[f"pickplace_up_{s}"]


def _ranking(key: str, what: str) -> Callable[[dict], tuple[bool, str]]:
    def check(res):
        v = {s: (float(np.mean(_strategy(res, s)["curve"]["mean"])) if key == "area" else _strategy(res, s)["final"][key])
             for s in STRATEGIES}
        order = sorted(v, key=v.get)
        return order[0] == "sequence", " < ".join(f"{s} {v[s]:.3f}" for s in order) + f" ({what})"
    return check


def _shape_keeps_goal(res):
    r = _strategy(res, "shape")
    moved = max(max(abs(x) for x in r[f]["values"]) for f in ("F1", "F2"))
    return moved <= SAME_GOAL_M, f"largest |change| of g1 z, g2 z over sessions: {moved:.2g} m"


def _lower_grasp(res):
    parts = [(s, _strategy(res, s)["F1"]) for s in ("goal", "sequence")]
    return all(f["high"] < 0 for _, f in parts), "; ".join(f"{s}: F1 {stats.fmt(f, signed=True)} m" for s, f in parts)


def _greedy_jump(res):
    c = np.asarray(_strategy(res, "greedy")["curve"]["mean"])
    above = np.flatnonzero(c > 1.0)
    first = f"first above 1.0 after update {above[0]}" if above.size else "never above 1.0"
    return bool(above.size and above[0] <= SOON_UPDATES), f"mean curve max {np.max(c):.3f}, {first}"


def _greedy_stays(res):
    c = np.asarray(_strategy(res, "greedy")["curve"]["mean"])
    above = np.flatnonzero(c > 1.0)
    if above.size == 0:
        return False, "the mean curve never exceeds 1.0"
    after = c[above[0]:]
    return bool(np.min(after) >= 1.0), f"after update {above[0]}: min {np.min(after):.3f}, last {c[-1]:.3f}"


_G = ("grasp_x", "grasp_y")
_PP = ("pickplace_up_sequence", "pickplace_down_sequence")
_ST = tuple(f"pickplace_up_{s}" for s in STRATEGIES)
CLAIMS: tuple[Claim, ...] = (
    Claim("G1", "IV-C", "initial cost 0.42 (both axes)", _G, f"pooled mean within {REL_TOL:.0%} of 0.42",
          _cost_claim("initial", 0.42)),
    Claim("G2", "IV-C", "cost 0.04 after learning (both axes)", _G, f"pooled mean within {REL_TOL:.0%} of 0.04",
          _cost_claim("learned", 0.04)),
    Claim("G3", "IV-C", "learned θ with the initial g: 0.32", _G, f"pooled mean within {REL_TOL:.0%} of 0.32",
          _cost_claim("learned_theta_initial_goal", 0.32)),
    Claim("G4", "IV-C", "initial θ with the learned g: 0.56", _G, f"pooled mean within {REL_TOL:.0%} of 0.56",
          _cost_claim("initial_theta_learned_goal", 0.56)),
    Claim("G5", "IV-C", "learning both goal and shape is essential", _G,
          "per axis, each part alone: interval low above the both-learned interval high", _both_needed),
    Claim("G6", "IV-C", "after 7 updates all sessions lift the object at all positions", _G,
          "per axis, every session lifted at every position after update 7 (trainer's evaluation; the last "
          "update if fewer) and in the analysis", _lifting),
    Claim("P1", "V-C1", "moving up, F1 (z of g1) decreases", _PP, "interval of the change below 0",
          _feature("pickplace_up_sequence", "F1", -1)),
    Claim("P2", "V-C1", "moving up, F2 (z of g2) decreases", _PP, "interval of the change below 0",
          _feature("pickplace_up_sequence", "F2", -1)),
    Claim("P3", "V-C1", "moving down, F1 increases", _PP, "interval of the change above 0",
          _feature("pickplace_down_sequence", "F1", +1)),
    Claim("P4", "V-C1", "moving down, F2 increases", _PP, "interval of the change above 0",
          _feature("pickplace_down_sequence", "F2", +1)),
    Claim("P5", "V-C1", "moving up, F3 (min y of DMP 2) decreases", _PP, "interval of the change below 0",
          _feature("pickplace_up_sequence", "F3", -1)),
    Claim("P6", "V-C1", "moving down, F3 decreases", _PP, "interval of the change below 0",
          _feature("pickplace_down_sequence", "F3", -1)),
    Claim("P7", "V-C1", "costs converge to the same value in all sessions (very low variance)", _PP,
          f"final σ / μ at most {CV_MAX:.2f}, up and down", _low_variance),
    Claim("P8", "V-C1", "the residual cost is all end-effector acceleration", _PP,
          f"acceleration share of the final cost, mean over sessions, at least {ACC_SHARE_MIN:.0%}, up and down",
          _acc_share),
    Claim("S1", "V-C2", "PI²SEQ reaches the lowest final cost", _ST, "lowest final mean of the four",
          _ranking("mean", "final mean"), True),
    Claim("S2", "V-C2", "PI²SEQ has the lowest variance over sessions", _ST, "lowest final σ of the four",
          _ranking("std", "final σ"), True),
    Claim("S3", "V-C2", "PI²SEQ converges fastest", _ST, "lowest mean over updates of the mean learning curve",
          _ranking("area", "mean of the learning curve"), True),
    Claim("S4", "V-C2", "learning only shape leaves the goal unchanged", ("pickplace_up_shape",),
          f"no session's g1 or g2 z moved more than {SAME_GOAL_M:g} m", _shape_keeps_goal),
    Claim("S5", "V-C2", "learning the goal or PI²SEQ grasps lower", ("pickplace_up_goal", "pickplace_up_sequence"),
          "F1 interval below 0 for both", _lower_grasp, True),
    Claim("S6", "V-C2", "greedy grasps higher", ("pickplace_up_greedy",), "F1 interval above 0",
          _feature("pickplace_up_greedy", "F1", +1)),
    Claim("S7", "V-C2", "greedy soon jumps to a cost over 1.0", ("pickplace_up_greedy",),
          f"mean learning curve above 1.0 by update {SOON_UPDATES}", _greedy_jump),
    Claim("S8", "V-C2", "greedy does not come lower afterwards", ("pickplace_up_greedy",),
          "mean learning curve at least 1.0 at every update after it first exceeds 1.0", _greedy_stays),
)


def _setup(rec: dict) -> tuple:
    r = rec["result"]
    return rec["config_file"], tuple(rec["changes"]), r["sessions"], r["updates"]


def verdicts(records: dict[str, dict]) -> list[dict]:
    """The verdict of every claim: ``not measured`` when a record it rests on is missing (or,
    for a claim that compares its records, when they differ in setup); else ``not reproduced`` when its rule fails; else ``reproduced with a stated change`` when
    a record it rests on states a change (listed), else ``reproduced``."""
    res = {k: r["result"] for k, r in records.items()}
    out = []
    for c in CLAIMS:
        missing = [e for e in c.experiments if e not in records]
        row = dict(id=c.id, section=c.section, claim=c.text, rule=c.rule, experiments=list(c.experiments))
        if missing:
            out.append(dict(row, verdict="not measured", measurement=f"no record of {', '.join(missing)}", changes=[]))
            continue
        setups = {e: _setup(records[e]) for e in c.experiments}
        if c.same_setup and len(set(setups.values())) > 1:
            what = "; ".join(f"{e}: {s[0]}, {s[2]} x {s[3]}, changes {list(s[1]) or 'none'}" for e, s in setups.items())
            out.append(dict(row, verdict="not measured", measurement=f"records of different setups ({what})", changes=[]))
            continue
        holds, measured = c.check(res)
        changes = sorted({ch for e in c.experiments for ch in records[e]["changes"]})
        verdict = "not reproduced" if not holds else "reproduced with a stated change" if changes else "reproduced"
        out.append(dict(row, verdict=verdict, measurement=measured, changes=changes))
    return out


# ---------------------------------------------------------------------------- markdown

PREAMBLE = """\
# Results beside the paper

This file is generated: `python3 scripts/reproduce_paper.py --render-only docs/results` writes
it from the JSON files in [results/](results/) alone (one per experiment, each with every
number, per-session values, the config and overrides, the command, git commit, machine, date
and package versions), and `tests/test_published_results.py` checks that it is exactly what
they regenerate. `scripts/reproduce_paper.py --publish docs/results` trains what is missing,
analyses every run and rewrites both.

**Methods.** Each experiment is a normal `train.py` run. Grasp runs are re-evaluated from
their final policies with `pi2jax.evaluate` (one compiled program for the initial policy, the
learned ones and the two ablations, each a batch of S, on the run's backend, at the five
training offsets); "success" is Eq. 24 at or above `pi2jax.evaluate.SUCCESS_THRESHOLD` at a
position, "lifted" the task's `lifted` metric (the bottle rose by its `lifted_height` and
stayed upright). Learning curves, the per-update lifting counts and the pick-and-place
features come from the runs' `metrics.jsonl` (the trainer's noise-free evaluation after each
update): F1 / F2 the change of the z of g1 / g2, F3 the change of the minimum y of DMP 2.
The PI² settings are the paper's with the rescalings of
[formulation.md](formulation.md#documented-deviations-from-the-paper) (unit conversions for
our DMPs, not counted as changes); other differences are listed per experiment.

**Notation.** μ ± σ (sample std over sessions, ddof 1) [95 % percentile-bootstrap interval of
the mean, 10 000 resamples, seed 0]; counts k / n sessions [95 % Wilson interval].

**Verdicts.** A claim is *not measured* when a record it needs is missing, *not reproduced*
when its rule (claims table) fails, *reproduced with a stated change* when the rule holds and
a record it rests on states a change (a setting the paper states differently, a test-mode
config, an override), else *reproduced*. Thresholds: a cost is as in the paper when the mean
is within {rel:.0%} of the paper's value; "very low variance" is σ / μ ≤ {cv:.2f};
"all acceleration" is an acceleration share of at least {acc:.0%}.
"""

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


def _f(s: dict | None, **kw) -> str:
    return stats.fmt(s, **kw)


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *("| " + " | ".join(r) + " |" for r in rows), ""]


def _provenance_rows(records: dict[str, dict]) -> list[str]:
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
        secs = ", ".join(secs)
        rows.append([name, f"{res['sessions']} × {res['updates']}", res.get("backend", "-"), f"`{p['command']}`",
                     commit, machine, p["date"], versions, secs or "-", "; ".join(r["changes"]) or "none"])
    return _table(["experiment", "sessions × updates", "physics", "command", "commit", "machine", "date",
                   "versions", "time", "stated changes"], rows)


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


def _arm_sections(records: dict[str, dict]) -> list[str]:
    arm = arm_records(records)
    if not arm:
        return []
    title = " — on the WAM arm (`env.arm=wam`)"
    lines = [*_pickplace_section(arm, title), *_strategies_section(arm, title),
             f"## Claims of pick-and-place{title}", "",
             "The claims of Sec. V-C, their rules applied to the runs on the arm (whose joint limits make the "
             "workspace the paper's cupboard sits at the edge of; [physics.md](physics.md#the-wam-arm-envarmwam)).", ""]
    rows = [[c["id"], c["claim"], f"**{c['verdict']}**", c["measurement"]]
            for c in verdicts(arm) if c["id"][0] in "PS"]
    return lines + _table(["", "claim", "verdict on the arm", "measurement"], rows)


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


def _commands() -> list[str]:
    rows = [[name, e.paper, f"`python3 train.py {e.config} {' '.join(e.overrides)}`", "; ".join(e.changes) or "none"]
            for name, e in EXPERIMENTS.items()]
    return ["## Commands", "",
            "Everything, trained where missing (resumable), analysed and published: `python3 scripts/reproduce_paper.py "
            "--publish docs/results` (the configs' session counts; `--sessions 50` for more, `--jobs N` for N "
            "experiments at once, `--only NAME,GROUP` for a part, `--quick` for the CPU test-mode configs, "
            "`--analyse-only --run NAME=DIR` for runs made elsewhere, `--render-only docs/results` for this file). "
            "One experiment alone:", "",
            *_table(["experiment", "paper", "command", "stated changes"], rows)]


HEADLINE_BEGIN, HEADLINE_END = "<!-- headline: generated from docs/results/*.json -->", "<!-- headline end -->"


def headline(records: dict[str, dict]) -> str:
    """The README's one table "paper vs ours" from the published records: the grasp costs and
    lifting counts per axis, F1-F3 up and down, the strategies' final costs and the claims'
    verdicts counted. ``tests/test_published_results.py`` checks the README carries exactly
    this block between :data:`HEADLINE_BEGIN` and :data:`HEADLINE_END`."""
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
    counts: dict[str, int] = {}
    for c in verdicts(records):
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    sizes = sorted({f"{r['result']['sessions']}" for r in records.values()})
    lines = [HEADLINE_BEGIN, *_table(["experiment", "measure", "paper", "ours"], rows),
             f"Sessions per experiment: {', '.join(sizes)}; μ ± σ over sessions [95 % bootstrap interval]; counts "
             "[95 % Wilson interval]. Claims of the paper: "
             + ", ".join(f"{n} {v}" for v, n in sorted(counts.items(), key=lambda kv: -kv[1])) + "."
             + (f" On the arm, the {sum(_arm_counts(arm).values())} pick-and-place claims: " + ", ".join(
                 f"{n} {v}" for v, n in sorted(_arm_counts(arm).items(), key=lambda kv: -kv[1])) + "." if arm else ""),
             HEADLINE_END]
    return "\n".join(lines)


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


def _arm_counts(arm: dict[str, dict]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for c in verdicts(arm):
        if c["id"][0] in "PS":
            counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    return counts


def render(records: dict[str, dict]) -> str:
    """``results.md`` from the published records (:func:`load_records`) alone."""
    lines = [PREAMBLE.format(rel=REL_TOL, cv=CV_MAX, acc=ACC_SHARE_MIN), *_commands(), "## What made each record", "",
             *_provenance_rows(records), *_grasp_section(records), *_pickplace_section(records),
             *_strategies_section(records), *_arm_sections(records), *_learners_section(records),
             "## Claims of the paper (Sec. IV-C and V-C)", ""]
    stated = "reproduced with a stated change"
    rows = [[c["id"], c["section"], c["claim"],
             f"**{c['verdict']}**" + (f" ({'; '.join(c['changes'])})" if c["verdict"] == stated else ""),
             c["measurement"], c["rule"], ", ".join(c["experiments"])] for c in verdicts(records)]
    lines += _table(["", "sec.", "claim", "verdict", "measurement", "rule", "records"], rows)
    lines += [STUDIES]
    return "\n".join(lines).rstrip("\n") + "\n"


def render_dir(directory: str, md_path: str | None = None) -> str:
    """Render the records in ``directory`` into ``md_path`` (default ``directory + '.md'``);
    returns the path."""
    md_path = md_path or os.path.normpath(directory) + ".md"
    text = render(load_records(directory))
    with open(md_path + ".tmp", "w") as f:
        f.write(text)
    os.replace(md_path + ".tmp", md_path)
    return md_path
