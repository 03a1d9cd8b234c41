#!/usr/bin/env python
"""Run PI² / PI²SEQ learning sessions from a YAML config (thin wrapper on pi2jax.cli)."""

import os
import signal
import sys


def _stopped_while_importing(signum, frame):
    print(f"train.py: stopped by {signal.Signals(signum).name} before the run started (nothing written)",
          file=sys.stderr, flush=True)
    os._exit(128 + signum)


if __name__ == "__main__" and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
    signal.signal(signal.SIGTERM, _stopped_while_importing)  # importing JAX takes seconds

from pi2jax.cli import EPILOG, main, parse_args  # noqa: E402,F401  (parse_args, EPILOG: for callers)

if __name__ == "__main__":
    sys.exit(main())
