"""The metrics of a run: ``metrics.jsonl`` (one JSON row per update) read forgivingly, the
learning history as arrays, and ``metrics.csv`` in long format.

Reading never stops at a damaged line (cut by a kill, or garbage): it is skipped and
reported, and rows are de-duplicated by update (the last copy kept).
"""

from __future__ import annotations

import csv
import json
import os
import warnings
from typing import Any, NamedTuple

import numpy as np

__all__ = ["METRICS_FILE", "RunDirError", "MetricsRead", "read_metrics", "load_history", "write_csv"]

METRICS_FILE = "metrics.jsonl"


class RunDirError(RuntimeError):
    """The run directory cannot be used as asked (missing, not a run, not empty, in use, no metrics)."""


class MetricsRead(NamedTuple):
    """What :func:`read_metrics` found.

    Attributes:
        rows: the good rows, one per update, ascending (the last copy of a repeated update).
        problems: one line per line skipped (``line 4: not JSON``) or update repeated.
        n_lines: lines in the file (the last one counted even without its newline).
    """

    rows: list[dict]
    problems: list[str]
    n_lines: int


def _parse_row(line: str) -> tuple[dict | None, str | None]:
    if not line.endswith("\n"):
        return None, "incomplete last line (cut off while it was written)"
    try:
        row = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None, "not JSON"
    if not isinstance(row, dict) or isinstance(row.get("update"), bool) or not isinstance(row.get("update"), int):
        return None, "not a metrics row (no integer 'update')"
    if not isinstance(row.get("cost"), list):
        return None, "not a metrics row (no 'cost' list)"
    return row, None


def read_metrics(path: str | os.PathLike) -> MetricsRead:
    """Read a metrics file, skipping (and reporting) damaged lines instead of stopping at them."""
    if not os.path.exists(path):
        return MetricsRead([], [], 0)
    by_update: dict[int, dict] = {}
    problems = []
    n = 0
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, start=1):
            if not line.strip():
                problems.append(f"line {n}: empty")
                continue
            row, why = _parse_row(line)
            if why is not None:
                problems.append(f"line {n}: {why}")
                continue
            if row["update"] in by_update:
                problems.append(f"line {n}: update {row['update']} repeated (the last copy is kept)")
            by_update[row["update"]] = row
    return MetricsRead([by_update[u] for u in sorted(by_update)], problems, n)


def load_history(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The learning history of a run, from its ``metrics.jsonl`` (damaged lines skipped).

    Returns:
        dict with ``update`` [U], ``trials`` [U], ``cost`` [U, S], ``components``
        {name: [U, S]}, ``explore_cost`` [U, S] (NaN at update 0), ``goal`` [U, S, P, D],
        ``noise_shape`` / ``noise_goal`` [U, P, D], ``update_time`` [U], ``elapsed`` [U].
    """
    read = read_metrics(os.path.join(run_dir, METRICS_FILE))
    rows = read.rows
    if not rows:
        raise RunDirError(f"{run_dir} has no metrics")
    if read.problems:
        warnings.warn(f"{run_dir}/{METRICS_FILE}: skipped {'; '.join(read.problems)}", stacklevel=2)
    s = len(rows[0]["cost"])
    stack = lambda key: np.asarray([r[key] for r in rows], dtype=float)  # noqa: E731
    return {
        "update": np.asarray([r["update"] for r in rows]),
        "trials": np.asarray([r["trials"] for r in rows]),
        "cost": stack("cost"),
        "components": {k: np.asarray([r["components"][k] for r in rows], float) for k in rows[0]["components"]},
        "explore_cost": np.asarray(
            [r["explore_cost"] if r["explore_cost"] is not None else [np.nan] * s for r in rows], float
        ),
        "goal": stack("goal"),
        "noise_shape": stack("noise_shape"),
        "noise_goal": stack("noise_goal"),
        "update_time": np.asarray([r["update_time"] or 0.0 for r in rows], float),
        "elapsed": np.asarray([r["elapsed"] or 0.0 for r in rows], float),
    }


def write_csv(history: dict[str, Any], path: str | os.PathLike) -> None:
    """Long format, one line per update and session: ``update, trials, session, cost,
    explore_cost`` and one column per cost component (what a data-frame library reads)."""
    names = sorted(history["components"])
    tmp = f"{os.fspath(path)}.tmp-{os.getpid()}"
    with open(tmp, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["update", "trials", "session", "cost", "explore_cost", *names])
        for i, u in enumerate(history["update"]):
            for s in range(history["cost"].shape[1]):
                comps = [repr(float(history["components"][n][i, s])) for n in names]
                out.writerow([int(u), int(history["trials"][i]), s, repr(float(history["cost"][i, s])),
                              repr(float(history["explore_cost"][i, s])), *comps])
    os.replace(tmp, path)
