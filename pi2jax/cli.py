"""The command line of :func:`pi2jax.trainer.train` (``train.py``, ``pi2jax-train``).

Every refusal is one line on stderr and exit status 2, raised before anything is compiled or
written; ``--verbose`` adds the underlying detail of a checkpoint error.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

EPILOG = """\
overrides:
  Any config field can be set after the config as dotted.key=value; the value is
  parsed as YAML (numbers, true/false, null, [lists]). Unknown keys are errors.
    python train.py configs/viapoint.yaml learner.n_trials=20 run.n_sessions=8
    python train.py configs/viapoint.yaml exploration.shape_noise=[10.0] --out-dir runs/v10

resume:
  python train.py --resume runs/viapoint                    continue from the last checkpoint
  python train.py --resume runs/viapoint run.n_updates=100  extend a finished run
  Fields that shape the learner state (env.name, DMP dims / basis / steps, P,
  learner.n_trials, learner.reuse, learner.n_reuse, run.n_sessions) cannot change, nor
  can run.seed and exploration.* (the checkpoint restores the keys and noise they set).
  Learner and env settings given as overrides apply from the checkpoint on.

outputs (in the run directory):
  config.yaml, metrics.jsonl, metrics.csv, checkpoints/, final_policy.npz, *.png, .lock,
  eval/ (--evaluate), render/ (--render)
  One process at a time writes a run directory (a second one is refused with the PID).

after a run (see --evaluate --help, --render --help):
  python train.py --evaluate runs/grasp_x [env.offsets=[-0.05,0.05] ...]   per-context table
  python train.py --render runs/grasp_x [--session N] [overrides]           MP4 + PNG strip

tasks (env.name), found through the "pi2jax.tasks" entry points:
  {tasks}
  Each task's env fields are the attributes of its config dataclass (e.g. GraspConfig in
  envs/grasp/config.py, PickPlaceConfig in envs/pickplace/config.py); an unknown field
  is an error that names the closest valid one.

exit status:
  0 done; 1 a checkpoint could not be saved or restored; 2 bad config, arguments or
  run directory; 130 / 143 stopped by Ctrl-C / SIGTERM (after saving a checkpoint
  once the first one exists).
"""


def _epilog() -> str:
    try:
        from pi2jax.tasks import names  # reads installed metadata only, imports no task

        listed = ", ".join(names()) or "(none installed: pip install -e .)"
    except Exception as e:  # noqa: BLE001  (help must print whatever the install state)
        listed = f"(could not list: {e})"
    return EPILOG.replace("{tasks}", listed)


def parse_args(argv, prog: str = "train.py"):
    p = argparse.ArgumentParser(
        prog=prog,
        description="Run PI² learning sessions (all S sessions batched) from a YAML config.",
        epilog=_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("args", nargs="*", metavar="CONFIG [key=value ...]",
                   help="config YAML (optional with --resume), then dotted overrides")
    p.add_argument("--resume", metavar="RUNDIR", help="continue the run in RUNDIR from its latest checkpoint")
    p.add_argument("--out-dir", metavar="DIR", help="run directory (default: run.out_dir of the config)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar or log lines")
    p.add_argument("--verbose", action="store_true", help="the full detail of checkpoint errors")
    p.add_argument("--check", action="store_true",
                   help="only validate the config and the run directory (exit 0 or 2); compile and write nothing")
    a = p.parse_intermixed_args(argv)  # options and key=value overrides in any order
    config, overrides = None, list(a.args)
    if overrides and "=" not in overrides[0]:
        config = overrides.pop(0)
    for o in overrides:
        if "=" not in o:
            p.error(f"expected a dotted.key=value override, got {o!r} (only one config file is allowed)")
    for name in ("resume", "out_dir"):
        if getattr(a, name) is not None and not getattr(a, name).strip():
            p.error(f"--{name.replace('_', '-')} must not be empty")
    if config is None and a.resume is None:
        p.error("a config file is needed (or --resume RUNDIR)")
    if a.check and a.resume is not None:
        p.error("--check validates a new run; it does not take --resume")
    if a.resume is not None and a.overwrite:
        p.error("--resume and --overwrite exclude each other (--resume continues a run, --overwrite replaces it)")
    if a.resume is not None and a.out_dir is not None and os.path.abspath(a.resume) != os.path.abspath(a.out_dir):
        p.error("--resume RUNDIR and --out-dir disagree")
    return a, config, overrides


class _Stopped(Exception):
    def __init__(self, signum: int):
        super().__init__(f"stopped by {signal.Signals(signum).name} before the run started (nothing written)")
        self.signum = signum


def _stop(signum, frame):
    raise _Stopped(signum)


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def main(argv=None, prog: str = "train.py") -> int:
    """Run the command line; returns the exit status (see ``--help``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    for flag, module in (("--evaluate", "pi2jax.evaluate"), ("--render", "pi2jax.render")):
        if flag in argv:  # a finished run's evaluation / rendering: their own argument parsers
            import importlib

            argv.remove(flag)
            return importlib.import_module(module).main(argv, prog=f"{prog} {flag}")
    a, config, overrides = parse_args(argv, prog)
    # until the trainer takes over the signals (imports take seconds): stop with a message
    old = signal.getsignal(signal.SIGTERM)
    if old is not signal.SIG_IGN:
        signal.signal(signal.SIGTERM, _stop)
    try:
        return _run(a, config, overrides, prog)
    finally:
        signal.signal(signal.SIGTERM, old)


def _run(a, config, overrides, prog: str) -> int:
    try:
        from pi2jax.checkpoint import CheckpointError
        from pi2jax.strict import ConfigError
        from pi2jax.trainer import Interrupted, RunDirError, train, validate

        log = None if a.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
        try:
            if a.check:
                validate(config, a.out_dir, overrides=overrides, overwrite=a.overwrite)
                return 0
            train(
                config,
                out_dir=a.resume if a.resume is not None else a.out_dir,
                resume=a.resume is not None,
                overrides=overrides,
                overwrite=a.overwrite,
                progress=not a.quiet and sys.stdout.isatty(),
                log=log,
                handle_signals=True,
            )
        except (ConfigError, RunDirError) as e:
            print(f"{prog}: error: {_one_line(e)}", file=sys.stderr)
            return 2
        except CheckpointError as e:
            detail = f"\n{e.detail}" if a.verbose and getattr(e, "detail", None) else ""
            hint = " (--verbose for the detail)" if not a.verbose and getattr(e, "detail", None) else ""
            print(f"{prog}: checkpoint error: {_one_line(e)}{hint}{detail}", file=sys.stderr)
            return 1
        except Interrupted as e:
            print(f"{prog}: {e}", file=sys.stderr)
            return 128 + e.signum
    except _Stopped as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 128 + e.signum
    except KeyboardInterrupt:
        print(f"{prog}: stopped by SIGINT before the run started (nothing written)", file=sys.stderr)
        return 128 + signal.SIGINT
    return 0


def console_main() -> None:
    """Entry point of the ``pi2jax-train`` console script."""
    sys.exit(main(prog="pi2jax-train"))
