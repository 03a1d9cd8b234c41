"""The metrics of a run: ``metrics.jsonl`` (one JSON row per update) read forgivingly, the
learning history as arrays, and ``metrics.csv`` in long format.

Reading never stops at a damaged line (cut by a kill, or garbage): it is skipped and
reported. Rows that parse are checked against the run's shape (:class:`MetricsShape`) and
reported with their line when they do not fit; an update held by several lines is kept
once if the copies agree and reported as a conflict if they differ. The file is opened
without following symlinks and read with a bound on its size (:mod:`pi2jax.safe_io`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from typing import Any, NamedTuple

import numpy as np

from pi2jax.errors import RunDirError
from pi2jax.safe_io import read_bytes, write_atomic

__all__ = ["METRICS_FILE", "RunDirError", "MetricsShape", "MetricsRead", "row_problem", "read_metrics", "load_history",
           "history_of_rows", "write_csv"]

METRICS_FILE = "metrics.jsonl"


class MetricsShape(NamedTuple):
    """What every row of a run's metrics must look like (from its config).

    Attributes:
        n_sessions: S, the length of ``cost``, each component, ``explore_cost``, ``goal``.
        n_primitives: P; n_dims: D (``noise_shape`` / ``noise_goal`` are [P, D], ``goal``
            [S, P, D]).
        max_update: the largest update the run can have recorded (bounds the file's size).
    """

    n_sessions: int
    n_primitives: int
    n_dims: int
    max_update: int

    def max_bytes(self) -> int:
        """A generous bound on the size of a metrics file of this shape."""
        s, pd = self.n_sessions, self.n_primitives * self.n_dims
        numbers = s * (2 + MAX_COMPONENTS) + pd * (2 + s) + 8
        return (self.max_update + 1) * (ROW_OVERHEAD + NUMBER_BYTES * numbers) + ROW_OVERHEAD


# bounds of a metrics row: a JSON float takes at most ~24 characters and its separator
NUMBER_BYTES = 40
ROW_OVERHEAD = 4096  # key names, component names
MAX_COMPONENTS = 32
UNBOUNDED_MAX_BYTES = 256 << 20  # reading without a known shape (plots of any run)


class MetricsRead(NamedTuple):
    """What :func:`read_metrics` found.

    Attributes:
        rows: the good rows, one per update, ascending (the last copy of a repeated update).
        problems: one line per line skipped (``line 4: not JSON``) or update repeated.
        n_lines: lines in the file (the last one counted even without its newline).
        invalid: one line per row that parses but does not fit the run (``line 7: cost
            has 3 values, the run has 4 sessions``; ``line 9: cost[2] is NaN``); such rows
            are not in ``rows``.
        conflicts: ``{update: [(line, row), ...]}`` for updates held by several lines that
            differ (``rows`` holds the last copy; :meth:`resolve` picks by a checkpoint).
        n_bytes: the file's size.
    """

    rows: list[dict]
    problems: list[str]
    n_lines: int
    invalid: list[str] = []
    conflicts: dict = {}
    n_bytes: int = 0

    def invalid_at_or_below(self, update: int) -> list[str]:
        return [m for m in self.invalid if _update_of(m) <= update]


def _update_of(message: str) -> int:
    # invalid messages read "line N (update U): ..."
    head = message.split("): ", 1)[0]
    return int(head.rsplit("update ", 1)[1]) if "(update " in head else -1


def _parse_row(line: str) -> tuple[dict | None, str | None]:
    if not line.endswith("\n"):
        return None, "incomplete last line (cut off while it was written)"
    try:
        row = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
        return None, "not JSON"
    except ValueError:  # an integer of more digits than Python converts (sys.get_int_max_str_digits)
        return None, "a number too long to be a metric"
    if not isinstance(row, dict) or isinstance(row.get("update"), bool) or not isinstance(row.get("update"), int):
        return None, "not a metrics row (no integer 'update')"
    if not isinstance(row.get("cost"), list):
        return None, "not a metrics row (no 'cost' list)"
    return row, None


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _vector(row: dict, key: str, n: int, what: str, finite: bool = True) -> str | None:
    v = row.get(key) if "." not in key else row.get("components", {}).get(key.split(".", 1)[1])
    if not isinstance(v, list) or len(v) != n:
        got = f"{len(v)} values" if isinstance(v, list) else repr(v)[:40]
        return f"{key} has {got}, the run has {n} {what}"
    for i, x in enumerate(v):
        if not _is_number(x):
            return f"{key}[{i}] is {x!r:.40}, not a number"
        if finite and not math.isfinite(x):
            return f"{key}[{i}] is {x} (a cost must be finite)"
    return None


def _nested(v, shape: tuple[int, ...]) -> bool:
    if not shape:
        return _is_number(v)
    return isinstance(v, list) and len(v) == shape[0] and all(_nested(x, shape[1:]) for x in v)


def row_problem(row: dict, shape: MetricsShape) -> str | None:
    """Why a parsed metrics row does not fit a run of ``shape`` (None if it does)."""
    s, p, d = shape.n_sessions, shape.n_primitives, shape.n_dims
    if row["update"] < 0 or row["update"] > shape.max_update:
        return f"update {row['update']} is outside 0..{shape.max_update}"
    for key in ("trials",):
        if not isinstance(row.get(key), int) or isinstance(row.get(key), bool):
            return f"{key!r} is missing or not an integer"
        if not 0 <= row[key] < 2**53:  # a count of trials, exact as a float
            return f"{key!r} is {str(row[key])[:40]}, outside 0..2**53"
    why = _vector(row, "cost", s, "sessions")
    if why:
        return why
    for key in ("cost_mean", "cost_std"):
        if key in row and not (_is_number(row[key]) and math.isfinite(row[key])):
            return f"{key} is {row[key]!r:.40}, not a finite number"
    comps = row.get("components")
    if not isinstance(comps, dict):
        return "'components' is missing or not a mapping"
    for name in comps:
        why = _vector(row, f"components.{name}", s, "sessions", finite=False)
        if why:
            return why
    if row.get("explore_cost") is not None:
        why = _vector(row, "explore_cost", s, "sessions", finite=False)
        if why:
            return why
    elif row["update"] > 0 and "explore_cost" not in row:
        return "'explore_cost' is missing"
    for key, want in (("noise_shape", (p, d)), ("noise_goal", (p, d)), ("goal", (s, p, d))):
        if not _nested(row.get(key), want):
            return f"{key!r} is missing or not of shape {list(want)}"
    for key in ("update_time", "elapsed"):
        if row.get(key) is not None and not _is_number(row[key]):
            return f"{key!r} is {row[key]!r:.40}, not a number"
    return None


def shape_of_rows(rows: list[dict]) -> MetricsShape | None:
    """The shape the first complete row implies (for reading a run without its config)."""
    for r in rows:
        ns = r.get("noise_shape")
        if isinstance(ns, list) and ns and isinstance(ns[0], list):
            return MetricsShape(len(r["cost"]), len(ns), len(ns[0]), max(x["update"] for x in rows))
    return None


def read_metrics(path: str | os.PathLike, shape: MetricsShape | None = None) -> MetricsRead:
    """Read a metrics file, skipping (and reporting) damaged lines instead of stopping at them.

    The file is opened without following a symlink and must be a regular file of at most
    ``shape.max_bytes()`` bytes (256 MiB without a shape). With ``shape`` every row is
    also checked against the run (lengths, required fields, finite costs).

    Raises:
        RunDirError: the file is a link, not a regular file, larger than the run can
            hold, or unreadable.
    """
    limit = shape.max_bytes() if shape is not None else UNBOUNDED_MAX_BYTES
    try:
        data = read_bytes(path, limit)
    except FileNotFoundError:
        return MetricsRead([], [], 0)
    except OSError as e:
        raise RunDirError(f"cannot read {os.fspath(path)}: {e.strerror or e}") from None
    copies: dict[int, list[tuple[int, dict]]] = {}
    problems, invalid = [], []
    lines = data.decode("utf-8", errors="replace").splitlines(keepends=True)
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            problems.append(f"line {n}: empty")
            continue
        row, why = _parse_row(line)
        if why is not None:
            problems.append(f"line {n}: {why}")
            continue
        if shape is not None:
            bad = row_problem(row, shape)
            if bad is not None:
                invalid.append(f"line {n} (update {row['update']}): {bad}")
                continue
        copies.setdefault(row["update"], []).append((n, row))
    rows, conflicts = [], {}
    for u in sorted(copies):
        held = copies[u]
        rows.append(held[-1][1])
        if len(held) == 1:
            continue
        lines_of = ", ".join(str(n) for n, _ in held)
        if all(r == held[0][1] for _, r in held):
            problems.append(f"update {u} repeated on lines {lines_of} (identical copies; one kept)")
        else:
            conflicts[u] = held
            problems.append(f"update {u} repeated on lines {lines_of} with different values")
    return MetricsRead(rows, problems, len(lines), invalid, conflicts, len(data))


def load_history(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The learning history of a run, from its ``metrics.jsonl`` (damaged lines skipped).

    Rows that do not fit the others (another number of sessions, a missing field, a NaN
    cost) are refused, naming the line, instead of failing somewhere later.

    Returns:
        dict with ``update`` [U], ``trials`` [U], ``cost`` [U, S], ``components``
        {name: [U, S]}, ``explore_cost`` [U, S] (NaN at update 0), ``goal`` [U, S, P, D],
        ``noise_shape`` / ``noise_goal`` [U, P, D], ``update_time`` [U], ``elapsed`` [U].

    Raises:
        RunDirError: no metrics, or a row that does not fit (named by its line).
    """
    path = os.path.join(run_dir, METRICS_FILE)
    read = read_metrics(path)
    shape = shape_of_rows(read.rows)
    if shape is not None:
        read = read_metrics(path, shape)
    rows = read.rows
    if not rows:
        raise RunDirError(f"{run_dir} has no metrics")
    if read.invalid:
        raise RunDirError(f"{path}: {read.invalid[0]}" + (f" (and {len(read.invalid) - 1} more)" if len(read.invalid) > 1 else ""))
    names = set(rows[0]["components"])
    for r in rows:
        if set(r["components"]) != names:
            raise RunDirError(f"{path}: update {r['update']} has components {sorted(r['components'])}, "
                              f"update {rows[0]['update']} has {sorted(names)}")
    if read.problems:
        warnings.warn(f"{run_dir}/{METRICS_FILE}: skipped {'; '.join(read.problems)}", stacklevel=2)
    return history_of_rows(rows)


def history_of_rows(rows: list[dict]) -> dict[str, Any]:
    """The learning history (as :func:`load_history`) of metrics rows held in memory, one
    per update in order, all with the same components (the in-memory run's)."""
    s = len(rows[0]["cost"])
    stack = lambda key: np.asarray([r[key] for r in rows], dtype=float)  # noqa: E731
    return {
        "update": np.asarray([r["update"] for r in rows]),
        "trials": np.asarray([r["trials"] for r in rows]),
        "cost": stack("cost"),
        "components": {k: np.asarray([r["components"][k] for r in rows], float) for k in rows[0]["components"]},
        "explore_cost": np.asarray(
            [r.get("explore_cost") if r.get("explore_cost") is not None else [np.nan] * s for r in rows], float
        ),
        "goal": stack("goal"),
        "noise_shape": stack("noise_shape"),
        "noise_goal": stack("noise_goal"),
        "update_time": np.asarray([r.get("update_time") or 0.0 for r in rows], float),
        "elapsed": np.asarray([r.get("elapsed") or 0.0 for r in rows], float),
    }


def write_csv(history: dict[str, Any], path: str | os.PathLike) -> None:
    """Long format, one line per update and session: ``update, trials, session, cost,
    explore_cost`` and one column per cost component (what a data-frame library reads)."""
    names = sorted(history["components"])
    buf = io.StringIO(newline="")
    out = csv.writer(buf)
    out.writerow(["update", "trials", "session", "cost", "explore_cost", *names])
    for i, u in enumerate(history["update"]):
        for s in range(history["cost"].shape[1]):
            comps = [repr(float(history["components"][n][i, s])) for n in names]
            out.writerow([int(u), int(history["trials"][i]), s, repr(float(history["cost"][i, s])),
                          repr(float(history["explore_cost"][i, s])), *comps])
    write_atomic(path, buf.getvalue())
