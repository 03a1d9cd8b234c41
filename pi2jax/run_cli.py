"""The command line shared by the tools that read a finished run (:mod:`pi2jax.evaluate`,
:mod:`pi2jax.render`): ``RUN_DIR [dotted.key=value ...]`` plus each tool's own options.

Imports only the standard library: :mod:`pi2jax.render` parses its arguments with it before
MuJoCo is imported (the OpenGL backend must be chosen first).
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

__all__ = ["OneLineParser", "run_parser", "parse_run_args"]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose refusals are one line on stderr (exit 2), not the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")


def run_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser with the positionals ``RUN_DIR`` and ``key=value ...``; add the options."""
    p = OneLineParser(prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    return p


def parse_run_args(p: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse ``argv`` (None: ``sys.argv[1:]``), options and overrides intermixed; exits with
    status 2 (``p.error``) on an override without ``=``."""
    a = p.parse_intermixed_args(sys.argv[1:] if argv is None else argv)
    for o in a.overrides:
        if "=" not in o:
            p.error(f"expected a dotted.key=value override, got {o!r}")
    return a
