#!/usr/bin/env python
"""Run PI² / PI²SEQ learning sessions from a YAML config (thin wrapper on pi2jax.cli).

SIGINT / SIGTERM are handled from the first line (:mod:`pi2jax_cli`): a signal is only
recorded until :func:`pi2jax.cli.main` acts on it at its first safe point, and the command
line is loaded without the package ``pi2jax``, whose ``__init__`` imports JAX (seconds).
"""

import sys

import pi2jax_cli  # the standard library only

if __name__ == "__main__":
    sys.exit(pi2jax_cli.main(prog="train.py"))

from pi2jax.cli import EPILOG, main, parse_args  # noqa: E402,F401  (parse_args, EPILOG: for callers)
