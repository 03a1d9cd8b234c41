"""The command line shared by the tools that read a finished run (:mod:`pi2jax.evaluate`,
:mod:`pi2jax.render`): ``RUN_DIR [dotted.key=value ...]`` plus each tool's own options.

Imports only the standard library: :mod:`pi2jax.render` parses its arguments with it before
MuJoCo is imported (the OpenGL backend must be chosen first).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Callable, Sequence

__all__ = ["OneLineParser", "run_parser", "parse_run_args", "finite_number"]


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


def finite_number(above: float | None = None) -> Callable[[str], float]:
    """An argparse ``type``: a finite number (``above``: greater than it), else a one-line
    refusal naming the text given."""
    want = "a finite number" + (f" above {above:g}" if above is not None else "")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or (above is not None and value <= above):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return value

    return parse
