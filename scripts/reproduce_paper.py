"""Train the paper's experiments, analyse the runs and publish every number with its provenance.

    python3 scripts/reproduce_paper.py --publish docs/results              # everything, the paper's sessions
    python3 scripts/reproduce_paper.py --sessions 50 --publish docs/results
    python3 scripts/reproduce_paper.py --laptop                            # a small sample on a CPU, publishes nothing
    python3 scripts/reproduce_paper.py --quick --only pickplace,strategies  # CPU test-mode configs
    python3 scripts/reproduce_paper.py --batch --sessions 50 --publish docs/results  # GPU: shared programs, one batch
    python3 scripts/reproduce_paper.py --batch --jobs 3                    # GPU: each batch in its own process, side by side
    python3 scripts/reproduce_paper.py --analyse-only --only grasp \\
        --run grasp_x=runs/native_x50 --run grasp_y=runs/native_y50 --publish docs/results
    python3 scripts/reproduce_paper.py --render-only docs/results          # docs/results.md from the JSON

The experiments are the table ``paper.EXPERIMENTS`` (``scripts/paper/``: name -> config,
test-mode config, overrides): grasp_x / grasp_y (Sec. IV-C), pickplace_up / down_sequence
(Sec. V-C1) and pickplace_up_{shape,goal,greedy} with pickplace_up_sequence (Sec. V-C2);
``--only`` takes names or the groups grasp, pickplace, strategies, and learners (the grasp
axes and pick-and-place up trained again with PI^BB, PI^BB-CMA and CMA-ES at the same
rollouts, and pick-and-place without the reuse of trials, ``paper.LEARNERS``; run only when
named), and arm (the pick-and-place experiments with the hand on the WAM-like arm,
``paper.ARM_OVERRIDES``; run only when named). Each is a ``train.py`` run in ``--out/<name>``
(or the directory of ``--run NAME=DIR``). Resumable: a finished run of the same config is not
trained again, an unfinished one with a checkpoint is resumed, a finished run of another
config is refused (naming the fields). Every experiment is analysed (``paper.analyse``) and
written as ``<name>.json`` into ``--publish DIR`` (default ``--out/results``); then ``DIR.md``
is rendered from all the JSON files in ``DIR`` with the claims table (``paper.CLAIMS``).

``--publish DIR`` refuses a tree with uncommitted changes and a run trained at another commit
than the one publishing, or at an unknown one (its ``meta.json``), unless told
(``--allow-dirty``, ``--allow-other-commit``); the record then lists what was let through.
Without ``--publish`` the records in ``--out/results`` list the same as not checked.

``--laptop``: both grasp axes and pick-and-place moving up at the configs' settings, a few
sessions (``paper.LAPTOP``), on C MuJoCo (``run.backend=native``), in ``--out`` (default
``runs/laptop``); prints the claims it can judge, labelled as a small sample, and writes
nothing into ``docs/``.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # scripts/paper/

from pi2jax import xla_flags  # noqa: E402  (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import paper  # noqa: E402  (scripts/paper/, beside this script)
from pi2jax.run_dir import CHECKPOINT_DIR, CONFIG_FILE, FINAL_POLICY_FILE  # noqa: E402


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=None, help="folder of the run directories (default runs/paper; --laptop: runs/laptop)")
    ap.add_argument("--laptop", action="store_true",
                    help="both grasp axes and pick-and-place up, a few sessions, C MuJoCo; prints the claims it can "
                         "judge as a small sample, writes nothing into docs/")
    ap.add_argument("--allow-dirty", action="store_true",
                    help="--publish even from a tree with uncommitted changes or runs trained from one (recorded)")
    ap.add_argument("--allow-other-commit", action="store_true",
                    help="--publish runs trained at another or an unknown commit (recorded)")
    ap.add_argument("--quick", action="store_true", help="the test-mode configs (a CPU smoke run)")
    ap.add_argument("--sessions", type=int, default=None, help="sessions per experiment (default: the config's)")
    ap.add_argument("--only", default=None, help="comma-separated experiments or groups (grasp, pickplace, strategies, learners, arm)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="experiments at once, each in its own process (with --batch: batches at once, each "
                         "batch in its own process)")
    ap.add_argument("--batch", action="store_true",
                    help="train the experiments that share their programs (the grasp axes, the pick-and-place "
                         "strategies) as one batch in one process (MJX: a GPU); the others one after another, "
                         "or side by side with --jobs")
    ap.add_argument("--analyse-only", "--analyze-only", dest="analyse_only", action="store_true",
                    help="no training: analyse the finished runs")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="overrides for every run (recorded as stated changes)")
    ap.add_argument("--run", action="append", default=[], metavar="NAME=DIR",
                    help="the run directory of one experiment (default --out/NAME)")
    ap.add_argument("--publish", default=None, metavar="DIR", help="write <name>.json here and DIR.md (default --out/results)")
    ap.add_argument("--render-only", default=None, metavar="DIR", help="only regenerate DIR.md from the JSON in DIR")
    ap.add_argument("--cache-dir", default="runs/jax_cache", help="JAX's persistent compilation cache ('' = off)")
    args = ap.parse_args(argv)
    if args.sessions is not None and args.sessions < 1:
        ap.error(f"--sessions must be at least 1, got {args.sessions}")
    if args.jobs < 1:
        ap.error(f"--jobs must be at least 1, got {args.jobs}")
    if args.batch and args.analyse_only:
        ap.error("--batch trains: it takes no --analyse-only")
    args.strict = args.publish is not None  # --publish given: the provenance rules apply
    args.batched = {}  # name -> (seconds of its batch, the batch's names), filled by --batch
    if args.laptop:
        if args.publish or args.render_only or args.quick:
            ap.error("--laptop publishes nothing and uses the full configs: leave out --publish, --render-only, --quick")
        if args.sessions is None:
            args.sessions = paper.LAPTOP["sessions"]
        args.only = args.only or ",".join(paper.LAPTOP["names"])
        args.set = [*paper.LAPTOP["overrides"], *args.set]
    args.out = args.out or ("runs/laptop" if args.laptop else "runs/paper")
    try:
        args.names = paper.select(args.only)
    except ValueError as e:
        ap.error(str(e))
    args.runs = {}
    for item in args.run:
        name, sep, path = item.partition("=")
        if not sep or name not in paper.EXPERIMENTS or not path:
            ap.error(f"--run: expected NAME=DIR with NAME one of {', '.join(paper.EXPERIMENTS)}, got {item!r}")
        args.runs[name] = path
    args.publish = args.publish or os.path.join(args.out, "results")
    return args


def plan(args, name: str) -> tuple[str, str, list[str], list[str]]:
    """(run directory, config, overrides, extra overrides) of experiment ``name``."""
    e = paper.EXPERIMENTS[name]
    extra = [*args.set, *([f"run.n_sessions={args.sessions}"] if args.sessions else [])]
    run_dir = args.runs.get(name, os.path.join(args.out, name))
    return run_dir, e.quick_config if args.quick else e.config, [*e.overrides, *extra, f"name={name}"], list(args.set)


def train(name: str, run_dir: str, config: str, overrides: list[str]) -> str:
    """Train (or resume, or skip) one experiment; returns what was done."""
    import pi2jax

    finished = os.path.isfile(os.path.join(run_dir, FINAL_POLICY_FILE))
    if os.path.isfile(os.path.join(run_dir, CONFIG_FILE)):
        diff = paper.config_difference(run_dir, config, overrides)
        if diff:
            raise RuntimeError(f"{run_dir} holds a run of another config ({'; '.join(diff)}); "
                               "move it away or choose another --out")
        if finished:
            return "finished before, not trained again"
        if os.path.isdir(os.path.join(run_dir, CHECKPOINT_DIR)) and os.listdir(os.path.join(run_dir, CHECKPOINT_DIR)):
            pi2jax.train(None, out_dir=run_dir, resume=True, log=lambda m: print(f"   {name}: {m}", flush=True))
            return "resumed"
    pi2jax.train(config, out_dir=run_dir, overrides=overrides, overwrite=True,
                 log=lambda m: print(f"   {name}: {m}", flush=True))
    return "trained"


def batches(args) -> list[list[str]]:
    """The selected experiments that have no run yet, in batches whose members share their
    programs (``pi2jax.trainer.check_group``: same config up to the strategy or the
    contexts, an engine that runs inside the program); an experiment that shares with none
    is a batch of one."""
    from pi2jax.trainer import check_group

    out: list[list[str]] = []
    for name in args.names:
        run_dir, config, overrides, _ = plan(args, name)
        if os.path.isfile(os.path.join(run_dir, CONFIG_FILE)):
            continue  # finished, resumable or another config's: train() decides
        for b in out:
            members = [plan(args, n) for n in (*b, name)]
            if not check_group([(c, d, o) for d, c, o, _ in members]):
                b.append(name)
                break
        else:
            out.append([name])
    return out


def train_batches(args) -> None:
    """``--batch``: every batch of :func:`batches` with more than one member trained as one
    (``pi2jax.train_group``); the analysis then finds their runs finished."""
    from pi2jax import train_group

    for b in batches(args):
        if len(b) < 2:
            continue
        print(f"== one batch: {', '.join(b)}", flush=True)
        t0 = time.perf_counter()
        runs = [(c, d, o) for d, c, o, _ in (plan(args, n) for n in b)]
        train_group(runs, overwrite=True, log=lambda m: print(f"   {m}", flush=True))
        seconds = time.perf_counter() - t0
        for name in b:  # each record states the batch's time, and that it was a batch
            args.batched[name] = (seconds, b)
        print(f"== batch of {len(b)} trained in {seconds:.0f} s", flush=True)


COMMAND_ENV = "REPRODUCE_PAPER_COMMAND"  # a --jobs child records its parent's command


def command_line(argv) -> str:
    return os.environ.get(COMMAND_ENV) or "python3 scripts/reproduce_paper.py " + " ".join(shlex.quote(a) for a in argv)


def one(args, argv, name: str) -> float:
    """Train, analyse and publish one experiment in this process; returns its seconds."""
    run_dir, config, overrides, extra = plan(args, name)
    t0 = time.perf_counter()
    done = "analysed only" if args.analyse_only else train(name, run_dir, config, overrides)
    t_train = time.perf_counter() - t0
    if name in args.batched:
        t_train, members = args.batched[name]
        done = f"trained in one batch with {', '.join(n for n in members if n != name)}"
    if not os.path.isfile(os.path.join(run_dir, FINAL_POLICY_FILE)):
        print(f"== {name}: no finished run in {run_dir}, skipped", flush=True)
        return time.perf_counter() - t0
    from pi2jax import run_dir as run_dir_lib

    git = run_dir_lib.git_state()  # refused before the analysis is spent
    allowed(args, dict(git_commit=git and git["commit"], git_dirty=git and git["dirty"],
                       training=paper.training(run_dir)))
    t1 = time.perf_counter()
    res = paper.analyse(name, run_dir)
    t_analysis = time.perf_counter() - t1
    seconds = {"analysis": t_analysis,
               **({"train": t_train} if done in ("trained", "resumed") or name in args.batched else {})}
    # a run analysed as found may have been made otherwise than this command says: a stated change
    extra = [*extra, *(f"the run differs: {d}" for d in paper.config_difference(run_dir, config, overrides))]
    rec = paper.record(name, run_dir, res, command=command_line(argv), config=config,
                       overrides=[o for o in overrides if not o.startswith("name=")], extra=extra,
                       quick=args.quick, seconds=seconds)
    rec["provenance"]["allowed"] = allowed(args, rec["provenance"])
    path = paper.write_record(args.publish, rec)
    print(f"== {name}: {done} ({t_train:.0f} s), analysed ({t_analysis:.0f} s), "
          f"{res['sessions']} sessions x {res['updates']} updates -> {path}", flush=True)
    return time.perf_counter() - t0


def allowed(args, prov: dict) -> list[str]:
    """The provenance problems (:func:`paper.problems`) this command lets through, as the
    record states them.

    Raises:
        RuntimeError: with ``--publish``, a problem its flag does not allow, naming it and the flag.
    """
    found = paper.problems(prov)
    if not args.strict:
        return [f"not checked (no --publish): {text}" for _, text in found]
    refused = [(kind, text) for kind, text in found
               if not (args.allow_dirty if kind == "dirty" else args.allow_other_commit)]
    if refused:
        raise RuntimeError("refusing to publish: " + "; ".join(f"{text} (allow it with {paper.ALLOW[kind]})"
                                                               for kind, text in refused))
    return [f"{text} ({paper.ALLOW[kind]})" for kind, text in found]


def units(args) -> list[list[str]]:
    """What each ``--jobs`` child trains: one experiment each, or with ``--batch`` each batch of
    :func:`batches` (the experiments that share their programs), every other experiment on
    its own."""
    if not args.batch:
        return [[n] for n in args.names]
    out = batches(args)
    batched = {n for b in out for n in b}
    return out + [[n] for n in args.names if n not in batched]


def jobs(args, argv) -> list[str]:
    """Run every unit of :func:`units` as a child process of this script, ``--jobs`` at a
    time (on a GPU, where the paper's batches leave the card latency-bound, side by side
    they share it); returns the names that failed (their logs: ``--out/<first name>.log``)."""
    rest, skip = [], False
    for a in argv:  # the same options, minus --jobs / --only
        if skip:
            skip = False
        elif a in ("--jobs", "--only"):
            skip = True
        elif not a.startswith(("--jobs=", "--only=")):
            rest.append(a)
    os.makedirs(args.out, exist_ok=True)
    env = dict(os.environ, **{COMMAND_ENV: command_line(argv)})
    pending, running, failed = units(args), {}, []
    while pending or running:
        while pending and len(running) < args.jobs:
            unit = pending.pop(0)
            name = unit[0]
            log = open(os.path.join(args.out, f"{name}.log"), "w")
            cmd = [sys.executable, os.path.abspath(__file__), *rest, "--only", ",".join(unit), "--no-render"]
            running[name] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log,
                             time.perf_counter(), unit)
        time.sleep(1.0)
        for name, (proc, log, t, unit) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                del running[name]
                print(f"== {', '.join(unit)}: exit {proc.returncode} after {time.perf_counter() - t:.0f} s "
                      f"(log {args.out}/{name}.log)", flush=True)
                if proc.returncode:
                    failed.extend(unit)
    return failed


REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def render(directory: str) -> None:
    """``DIR.md`` from the records in ``DIR``; for the repository's ``docs/results``, the
    README's headline block as well (:func:`paper.headline`, between its markers)."""
    from pi2jax import safe_io

    path = paper.render_dir(directory)
    records = paper.load_records(directory)
    counts = {}
    for v in paper.verdicts(records):
        counts[v["verdict"]] = counts.get(v["verdict"], 0) + 1
    print(f"rendered {path}: " + ", ".join(f"{k} {n}" for k, n in counts.items()), flush=True)
    readme = os.path.join(REPO, "README.md")
    if os.path.realpath(directory) == os.path.realpath(os.path.join(REPO, "docs", "results")) and os.path.isfile(readme):
        with open(readme) as f:
            text = f.read()
        i, j = text.find(paper.HEADLINE_BEGIN), text.find(paper.HEADLINE_END)
        if 0 <= i < j:
            safe_io.write_atomic(readme, text[:i] + paper.headline(records) + text[j + len(paper.HEADLINE_END):])
            print(f"rewrote the headline of {readme}", flush=True)


def small_sample(directory: str) -> None:
    """Print the claims the records in ``directory`` can judge, labelled as a small sample."""
    records = paper.load_records(directory)
    sizes = ", ".join(f"{n} {r['result']['sessions']}" for n, r in records.items())
    print(f"\nSMALL SAMPLE ({sizes} sessions; the paper's verdicts rest on docs/results.md, not on these):",
          flush=True)
    for v in paper.verdicts(records):
        if v["verdict"] in ("not measured", "out of scope"):
            continue
        p = "" if v["p_holm"] is None else f" (Holm p {v['p_holm']:.2g})"
        print(f"  {v['id']:>4} {v['claim']}: {v['verdict']}{p}\n       {v['measurement']}", flush=True)
    skipped = [v["id"] for v in paper.verdicts(records) if v["verdict"] in ("not measured", "out of scope")]
    print(f"  not judged here (no record in this sample, or out of scope): {', '.join(skipped)}", flush=True)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    no_render = "--no-render" in argv  # a --jobs child: the parent renders
    argv = [a for a in argv if a != "--no-render"]
    args = parse_args(argv)
    if args.render_only:
        render(args.render_only)
        return 0
    t0 = time.perf_counter()
    failed = []
    if args.strict and not no_render:  # before any training: the publishing tree itself
        from pi2jax import run_dir as run_dir_lib

        git = run_dir_lib.git_state()
        if (git is None or git["dirty"]) and not args.allow_dirty:
            print("reproduce_paper.py: refusing to publish: the tree "
                  + ("is no git checkout (its commit is unknown)" if git is None else "has uncommitted changes")
                  + " (commit them, or allow it with --allow-dirty, which the records then state)", file=sys.stderr)
            return 2
    if args.jobs > 1 and len(args.names) > 1:
        failed = jobs(args, argv)
    else:
        from pi2jax import compile_cache

        compile_cache.enable(args.cache_dir or None)
        if args.batch:
            try:
                train_batches(args)
            except Exception as e:  # noqa: BLE001  (one line; each experiment then trains alone)
                print(f"== --batch failed: {type(e).__name__}: {e}", flush=True)
        for name in args.names:
            try:
                one(args, argv, name)
            except Exception as e:  # noqa: BLE001  (one line, then the other experiments)
                print(f"== {name}: failed: {type(e).__name__}: {e}", flush=True)
                failed.append(name)
    if args.laptop and not no_render and os.path.isdir(args.publish):
        small_sample(args.publish)
    elif not no_render and os.path.isdir(args.publish):
        render(args.publish)
    print(f"total {time.perf_counter() - t0:.0f} s for {len(args.names)} experiments"
          + (f"; failed: {', '.join(failed)}" if failed else ""), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
