#!/usr/bin/env python
"""Run PI² / PI²SEQ learning sessions from a YAML config (thin CLI on pi2jax.trainer.train)."""

from __future__ import annotations

import argparse
import os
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
  learner.n_trials, learner.reuse, learner.n_reuse, run.n_sessions) cannot change.

outputs (in the run directory):
  config.yaml, metrics.jsonl, checkpoints/, final_policy.npz, *.png

exit status:
  0 done; 1 a checkpoint could not be saved or restored; 2 bad config, arguments or
  run directory; 130 / 143 stopped by Ctrl-C / SIGTERM after saving a checkpoint.
"""


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="train.py",
        description="Run PI² learning sessions (all S sessions batched) from a YAML config.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("args", nargs="*", metavar="CONFIG [key=value ...]",
                   help="config YAML (optional with --resume), then dotted overrides")
    p.add_argument("--resume", metavar="RUNDIR", help="continue the run in RUNDIR from its latest checkpoint")
    p.add_argument("--out-dir", metavar="DIR", help="run directory (default: run.out_dir of the config)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar or log lines")
    a = p.parse_intermixed_args(argv)  # options and key=value overrides in any order
    config, overrides = None, list(a.args)
    if overrides and "=" not in overrides[0]:
        config = overrides.pop(0)
    for o in overrides:
        if "=" not in o:
            p.error(f"expected a dotted.key=value override, got {o!r} (only one config file is allowed)")
    if config is None and a.resume is None:
        p.error("a config file is needed (or --resume RUNDIR)")
    if a.resume is not None and a.out_dir is not None and os.path.abspath(a.resume) != os.path.abspath(a.out_dir):
        p.error("--resume RUNDIR and --out-dir disagree")
    return a, config, overrides


def main(argv=None) -> int:
    a, config, overrides = parse_args(sys.argv[1:] if argv is None else argv)

    from pi2jax.checkpoint import CheckpointError
    from pi2jax.strict import ConfigError
    from pi2jax.trainer import Interrupted, RunDirError, train

    log = None if a.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    try:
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
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    except CheckpointError as e:
        print(f"train.py: checkpoint error: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:
        print(f"train.py: {e}", file=sys.stderr)
        return 128 + e.signum
    return 0


if __name__ == "__main__":
    sys.exit(main())
