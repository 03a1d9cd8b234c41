"""The report of an evaluation (:mod:`pi2jax.evaluate`): the printed table, the JSON and CSV
files written to ``RUN_DIR/eval/<name>.{json,csv}`` and the ``<name>`` derived from the
overrides. :mod:`pi2jax.evaluate` re-exports the public names; the report dict itself is
described at :func:`pi2jax.evaluate.evaluate_run`.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import re
from typing import Sequence

from pi2jax import safe_io
from pi2jax.signals import printable

__all__ = ["EVAL_DIR", "eval_name", "format_report", "report_paths", "write_report"]

EVAL_DIR = "eval"


def eval_name(overrides: Sequence[str]) -> str:
    """File-name stem for an evaluation with these overrides.

    ``[]`` -> ``run_config``; ``["env.offsets=[-0.05,-0.03]", "env.axis=y"]`` ->
    ``env.offsets=-0.05,-0.03__env.axis=y``: spaces and brackets dropped, ``],[`` between
    pairs becomes ``_``, any other character outside ``[A-Za-z0-9._,=+-]`` becomes ``-``.
    Long names are cut and end in a hash of the full overrides, so they stay distinct.
    """
    if not overrides:
        return "run_config"
    parts = []
    for o in overrides:
        s = o.replace(" ", "").replace("],[", "_").replace("[", "").replace("]", "")
        parts.append(re.sub(r"[^A-Za-z0-9._,=+\-]", "-", s))
    name = "__".join(parts).lstrip(".-") or "overrides"
    if len(name) > 120:
        digest = hashlib.sha1("\0".join(overrides).encode()).hexdigest()[:10]
        name = f"{name[:100]}__{digest}"
    return name


def _fmt(s: dict, spread: bool) -> str:
    if not spread:
        return f"{s['mean']:.4g}"
    return f"{s['mean']:.4g} ± {s['std']:.2g}  [{s['min']:.4g}, {s['max']:.4g}]"


def _block(title: str, entry: dict, report: dict) -> list[str]:
    s = report["n_sessions"]
    rows = [("quantity", "initial", f"learned, {s} session{'s' * (s != 1)}: mean ± std  [min, max]")]
    rows.append(("cost", _fmt(entry["initial"]["cost"], False), _fmt(entry["learned"]["cost"], True)))
    for k in report["quantities"][1:]:
        rows.append((k, _fmt(entry["initial"]["metrics"][k], False), _fmt(entry["learned"]["metrics"][k], True)))
    w0, w1 = max(len(r[0]) for r in rows), max(len(r[1]) for r in rows)
    lines = [title] + [f"  {a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows]
    if "n_success" in entry["learned"]:
        t = report["success_threshold"]
        lines.append(
            f"  sessions with {report.get('success_metric') or 'success'} >= {t:g}: learned {entry['learned']['n_success']}/{s}, "
            f"initial {'yes' if entry['initial']['n_success'] else 'no'}"
        )
    return lines


def format_report(report: dict) -> str:
    """The printed table: one block per context, then the mean over all contexts."""
    lines = [
        f"evaluation of {printable(report['run_dir'])} ({report['task']}, {report['n_sessions']} sessions, "
        + (f"{report['backend']} physics, " if "backend" in report else "") +
        f"final updates {sorted(set(report['final_updates']))})"
        + (f" with {' '.join(report['overrides'])}" if report["overrides"] else " with the run's config"),
    ]
    for c in report["contexts"]:
        lines += [""] + _block(f"context {c['index']}  {c['label']}", c, report)
    lines += [""] + _block("all contexts (mean over C; success count: at every context)", report["all_contexts"], report)
    return "\n".join(lines)


def _csv_text(report: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["context", "label", "policy", "quantity", "mean", "std", "min", "max", "n_sessions", "n_success"])
    entries = [(str(c["index"]), c["label"], c) for c in report["contexts"]]
    entries.append(("all", "mean over contexts", report["all_contexts"]))
    for idx, label, e in entries:
        for kind in ("initial", "learned"):
            k = e[kind]
            for q in report["quantities"]:
                s = k["cost"] if q == "cost" else k["metrics"][q]
                w.writerow([idx, label, kind, q, repr(s["mean"]), repr(s["std"]), repr(s["min"]), repr(s["max"]),
                            len(s["values"]), k.get("n_success", "")])
    return buf.getvalue()


def report_paths(run_dir: str, overrides: Sequence[str]) -> tuple[str, str]:
    """``RUN_DIR/eval/<name>.json`` and ``.csv`` of an evaluation with ``overrides``."""
    stem = os.path.join(run_dir, EVAL_DIR, eval_name(overrides))
    return stem + ".json", stem + ".csv"


def write_report(report: dict) -> tuple[str, str]:
    """Write ``RUN_DIR/eval/<name>.json`` and ``.csv`` (both or neither: a failure leaves
    the files as they were); returns both paths.

    Raises:
        UnsafePath: ``eval/`` or a file is a link or of another kind.
        OSError: a file could not be written (its ``filename``).
    """
    safe_io.ensure_dir(os.path.join(report["run_dir"], EVAL_DIR))  # never through a link
    json_path, csv_path = report_paths(report["run_dir"], report["overrides"])
    safe_io.write_atomic_all([(json_path, json.dumps(report, indent=1, default=float) + "\n"),
                              (csv_path, _csv_text(report))])
    return json_path, csv_path
