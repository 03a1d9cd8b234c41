"""The report of a run: ``report.html``, one self-contained page per run directory.

The page holds the config and its provenance (``meta.json``: every session of work, with
its command, host, devices, versions and git commit), the learning curve as a table (mean
cost over sessions, sample std, 95 % percentile-bootstrap interval of the mean,
:func:`pi2jax.stats.summary`) and the first and last update of every cost component, the
goals, the figures the run wrote (every ``*.png`` of the run directory: :mod:`pi2jax.plots`
and the task's own, embedded as ``data:image/png;base64`` URIs, so the page opens wherever
the directory is copied), the evaluations of ``--evaluate`` (``eval/*.json``: cost and
success per context), the videos of ``--render`` (``render/*.mp4``, linked relatively;
their PNG strips embedded), and where the paper-vs-ours table is made (a run directory
holds no published record, so no verdict is computed here).

The trainer writes it at the end of every session (:func:`write_quietly`, also with
``run.plots=false``: the page then says it has no figures); ``train.py --report RUN``
(:func:`main`) writes it anew for an existing run, under the run's shared lock, and writes
nothing else. Everything read from the run directory, which may come from anyone, is read
through :mod:`pi2jax.safe_io` (never through a link, bounded) and HTML-escaped (the
standard library's :func:`html.escape`); the page has no script. It is written atomically
into the directory held (:meth:`pi2jax.run_dir.RunDir.write_file` for the writer, a directory
descriptor opened before reading for ``--report``).

Axis letters: ``U`` updates recorded, ``S`` sessions, ``P`` primitives, ``D`` DMP dims.
"""

from __future__ import annotations

import base64
import datetime
import errno
import html
import json
import os
import shlex
import stat
import sys
import urllib.parse
from typing import Any, Sequence

import numpy as np

from pi2jax import safe_io, stats
from pi2jax.metrics import history_of_rows, read_metrics, shape_of_rows
from pi2jax.run_dir import CONFIG_FILE, FINAL_POLICY_FILE, META_FILE, METRICS_FILE, RunDir, RunDirError
from pi2jax.run_cli import OneLineParser
from pi2jax.signals import printable

__all__ = ["REPORT_FILE", "PNG_LIMIT", "build", "write", "write_quietly", "main"]

REPORT_FILE = "report.html"
PNG_LIMIT = 16 << 20  # bytes of one figure embedded
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MAX_FIGURES = 64  # figures embedded at most (a run writes about ten)
EVAL_LIMIT = 16 << 20  # bytes of one eval/*.json read
MAX_LISTED = 32  # eval files and videos shown at most
CURVE_ROWS = 21  # rows of the learning-curve table (first, last and evenly spaced between)
GOAL_ROWS = 64  # rows of the goal table at most
TEXT_MAX = 2000  # characters of one value from the run directory shown at most
# the figures in page order and the section they belong to; any other PNG goes to "Other figures"
FIGURES = {
    "learning_curve.png": "curve", "cost_components.png": "curve", "metrics.png": "curve",
    "goals.png": "goals", "goals_plane.png": "goals", "goals_xy.png": "goals",
    "dmp_trajectories.png": "paths", "dmp_paths.png": "paths", "paths.png": "paths", "features.png": "paths",
}
RENDER_DIR = "render"  # as pi2jax.render (not imported: it pulls in MuJoCo)
EVAL_DIR = "eval"  # as pi2jax.eval_report

CSS = """
body { font-family: sans-serif; margin: 2em auto; max-width: 70em; padding: 0 1em; color: #222; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
p.note { color: #555; } code { background: #f2f2f2; padding: 0 0.2em; }
"""


class _Raw(str):
    """Markup made here (escaped already); any other value is escaped when placed."""


def _e(value: Any) -> str:
    """A value as escaped HTML text (markup made here passes as it is)."""
    if isinstance(value, _Raw):
        return value
    return html.escape(_text(value), quote=True)


def _text(value: Any) -> str:
    """Any value (from JSON: str, number, list, dict, None) as one line of at most TEXT_MAX characters."""
    if isinstance(value, str):
        s = value
    elif value is None:
        s = "-"
    elif isinstance(value, (list, dict)):
        s = json.dumps(value, default=str, ensure_ascii=False)
    else:
        s = str(value)
    return s if len(s) <= TEXT_MAX else s[:TEXT_MAX] + "…"


def _tag(name: str, body: Any = "", **attrs) -> _Raw:
    at = "".join(f' {k.rstrip("_").replace("_", "-")}="{html.escape(str(v), quote=True)}"' for k, v in attrs.items())
    return _Raw(f"<{name}{at}>{_e(body)}</{name}>")


def _code(value: Any) -> _Raw:
    return _tag("code", value)


def _join(*parts: Any) -> _Raw:
    return _Raw("".join(_e(p) for p in parts))


def _table(head: Sequence[Any], rows: Sequence[Sequence[Any]], id_: str | None = None, num_from: int = 99) -> _Raw:
    """A table; cells from column ``num_from`` on are right-aligned numbers."""
    out = ["<table" + (f' id="{html.escape(id_)}"' if id_ else "") + ">",
           "<thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    for r in rows:
        out.append("<tr>" + "".join(f'<td class="num">{_e(c)}</td>' if i >= num_from else f"<td>{_e(c)}</td>"
                                    for i, c in enumerate(r)) + "</tr>")
    out.append("</tbody></table>")
    return _Raw("\n".join(out))


def _note(*parts: Any) -> _Raw:
    return _Raw(f'<p class="note">{_join(*parts)}</p>')


def _g(x: Any, digits: int = 4) -> str:
    """A number as ``.4g``; anything else (a damaged file's value) as ``?``."""
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        return "?"
    return f"{float(x):.{digits}g}"


def _summary(x) -> dict | None:
    try:
        return stats.summary(x)
    except ValueError:  # no values, or not finite (a cost component may be NaN)
        return None


def _summary_cells(x) -> list[str]:
    """mean, σ, 95 % interval over sessions of one value per session ``x`` [S]."""
    s = _summary(x)
    if s is None:
        return ["not finite", "-", "-"]
    return [_g(s["mean"]), _g(s["std"], 3), f"[{_g(s['low'])}, {_g(s['high'])}]"]


# ---------------------------------------------------------------------------- reading the run


class _Run:
    """What the report shows, read from the run directory (bounded, never through a link)."""

    def __init__(self, rd: RunDir):
        self.rd = rd
        self.notes: list[str] = []
        self.config, self.config_text = self._config()
        self.meta = self._meta()
        self.history = self._history()
        self.names = self._names()
        self.figures = self._figures()
        self.evals = self._evals()
        self.eval_csv = set(self._listing(EVAL_DIR, ".csv")) if self.evals else set()
        self.render = self._render()

    def _say(self, what: str) -> None:
        self.notes.append(printable(" ".join(str(what).split()), 400))

    def _config(self) -> tuple[dict | None, str | None]:
        from pi2jax import config as config_lib

        try:
            text = safe_io.read_bytes(self.rd.config_path, config_lib.CONFIG_LIMIT).decode("utf-8", errors="replace")
        except OSError as e:
            self._say(f"{CONFIG_FILE} could not be read ({e.strerror or e})")
            return None, None
        try:
            return config_lib.to_dict(self.rd.read_config()), text
        except Exception as e:  # noqa: BLE001  (a damaged config: its text is still shown)
            self._say(f"{CONFIG_FILE} is not a valid config ({e}); its text is shown as it is")
            return None, text

    def _meta(self) -> dict:
        try:
            meta, why = self.rd.read_meta()
        except RunDirError as e:
            meta, why = {"sessions": []}, str(e)
        if why:
            self._say(why.replace(": it is written anew", "").replace(": the sessions before this one are not recorded",
                                                                       ""))
        meta["sessions"] = [s for s in meta["sessions"] if isinstance(s, dict)]
        return meta

    def _history(self) -> dict | None:
        try:
            read = read_metrics(self.rd.metrics_path)
            shape = shape_of_rows(read.rows)
            if shape is not None:
                read = read_metrics(self.rd.metrics_path, shape)
        except RunDirError as e:
            self._say(e)
            return None
        for p in read.problems[:5] + read.invalid[:5]:
            self._say(f"{METRICS_FILE} {p}: left out")
        rows = read.rows
        if shape is None or not rows:
            self._say(f"{METRICS_FILE} holds no rows: no learning curve")
            return None
        names = set(rows[0]["components"])
        kept = [r for r in rows if set(r["components"]) == names]
        if len(kept) < len(rows):
            self._say(f"{len(rows) - len(kept)} rows of {METRICS_FILE} have other cost components: left out")
        try:
            return history_of_rows(kept)
        except (TypeError, ValueError, KeyError) as e:
            self._say(f"{METRICS_FILE} could not be read as a history ({e})")
            return None

    def _names(self) -> list[str]:
        try:
            return sorted(os.listdir(self.rd.path))
        except OSError as e:
            self._say(f"the run directory cannot be listed ({e.strerror})")
            return []

    def _figures(self) -> dict[str, str]:
        """``{name: base64 PNG}`` of every ``*.png`` of the run directory that is a PNG file."""
        out: dict[str, str] = {}
        pngs = [n for n in self.names if n.endswith(".png")]
        order = {n: i for i, n in enumerate(FIGURES)}
        pngs.sort(key=lambda n: (order.get(n, len(order)), n))
        if len(pngs) > MAX_FIGURES:
            self._say(f"{len(pngs)} PNG files; the first {MAX_FIGURES} are shown")
        for name in pngs[:MAX_FIGURES]:
            try:
                data = safe_io.read_bytes(os.path.join(self.rd.path, name), PNG_LIMIT)
            except OSError as e:
                self._say(f"{name} is not shown: {e.strerror or e}")
                continue
            if not data.startswith(PNG_MAGIC):
                self._say(f"{name} is not shown: not a PNG file")
                continue
            out[name] = base64.b64encode(data).decode("ascii")
        return out

    def _listing(self, folder: str, suffix: str) -> list[str]:
        """Names of the regular files ``folder/*suffix`` (``folder`` a real directory)."""
        path = os.path.join(self.rd.path, folder)
        try:
            if not safe_io.check_entry(path, "dir"):
                return []
            names = sorted(os.listdir(path))
        except OSError as e:
            self._say(f"{folder}/ is not shown: {e.strerror or e}")
            return []
        found = []
        for n in names:
            if not n.endswith(suffix):
                continue
            try:
                if stat.S_ISREG(os.lstat(os.path.join(path, n)).st_mode):
                    found.append(n)
            except OSError:
                pass
        if len(found) > MAX_LISTED:
            self._say(f"{folder}/ holds {len(found)} {suffix} files; the first {MAX_LISTED} are shown")
        return found[:MAX_LISTED]

    def _evals(self) -> list[tuple[str, dict | None]]:
        out = []
        for name in self._listing(EVAL_DIR, ".json"):
            try:
                rep = json.loads(safe_io.read_bytes(os.path.join(self.rd.path, EVAL_DIR, name), EVAL_LIMIT))
            except (OSError, ValueError, RecursionError) as e:
                self._say(f"{EVAL_DIR}/{name} could not be read ({getattr(e, 'strerror', None) or e})")
                rep = None
            out.append((name, rep if isinstance(rep, dict) else None))
        return out

    def _render(self) -> tuple[list[str], dict[str, str]]:
        videos = self._listing(RENDER_DIR, ".mp4")
        strips = {}
        for name in self._listing(RENDER_DIR, ".png"):
            try:
                data = safe_io.read_bytes(os.path.join(self.rd.path, RENDER_DIR, name), PNG_LIMIT)
            except OSError as e:
                self._say(f"{RENDER_DIR}/{name} is not shown: {e.strerror or e}")
                continue
            if data.startswith(PNG_MAGIC):
                strips[name] = base64.b64encode(data).decode("ascii")
        return videos, strips

    def get(self, dotted: str, default=None):
        d: Any = self.config or {}
        for k in dotted.split("."):
            if not isinstance(d, dict) or k not in d:
                return default
            d = d[k]
        return d


# ---------------------------------------------------------------------------- sections


def _href(*parts: str) -> str:
    return "/".join(urllib.parse.quote(p) for p in parts)


def _figure(name: str, data: str, caption: str | None = None) -> _Raw:
    return _Raw(f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(name, quote=True)}">'
                f"<figcaption>{_e(caption or name)}</figcaption></figure>")


def _figures_of(run: _Run, section: str) -> list[_Raw]:
    return [_figure(n, d) for n, d in run.figures.items() if FIGURES.get(n, "other") == section]


def _summary_section(run: _Run) -> list[Any]:
    h = run.history
    sessions = run.meta["sessions"]
    last = sessions[-1] if sessions else {}
    rows = [
        ("task", run.get("env.name")),
        ("learner", f"strategy {run.get('learner.strategy', '-')}, {run.get('learner.n_trials', '-')} trials per update, "
                    f"reuse {run.get('learner.reuse', '-')}"),
        ("sessions", run.get("run.n_sessions")),
        ("updates", (f"{int(h['update'][-1])} recorded of {run.get('run.n_updates', '?')}" if h is not None
                     else f"none recorded of {run.get('run.n_updates', '?')}")),
        ("seed", run.get("run.seed")),
        ("simulator", f"{_text(last.get('simulator'))} (run.backend {_text(run.get('run.backend'))})"),
        ("status", f"{_text(last.get('status'))} (session {len(sessions)} of work, ended {_text(last.get('end'))})"
         if sessions else "not recorded"),
        ("final policy", FINAL_POLICY_FILE if FINAL_POLICY_FILE in run.names else "none (the run has not finished)"),
        ("run directory", run.rd.path),
    ]
    if h is not None:
        rows.append(("wall time", f"{_g(float(h['elapsed'][-1]), 3)} s (last session, to update "
                                  f"{int(h['update'][-1])})"))
    out: list[Any] = [_tag("h2", "Summary"), _table(("", "value"), rows, id_="summary")]
    if h is None:
        return out + [_note(f"No learning history: {METRICS_FILE} holds no usable rows.")]
    i_first, i_last = 0, len(h["update"]) - 1
    quantities = [("cost", h["cost"])] + [(f"component {k}", v) for k, v in sorted(h["components"].items())]
    rows = []
    for q, values in quantities:
        rows.append([q, *_summary_cells(values[i_first]), *_summary_cells(values[i_last])])
    uf, ul = int(h["update"][i_first]), int(h["update"][i_last])
    out += [
        _tag("h3", f"First and last update ({uf} and {ul})"),
        _table(["quantity", f"update {uf}: mean", "σ", "95 % interval", f"update {ul}: mean", "σ", "95 % interval"],
               rows, id_="first-last", num_from=1),
        _note(f"Over the {h['cost'].shape[1]} sessions: mean, sample standard deviation σ (ddof 1) and the 95 % "
              "percentile-bootstrap interval of the mean (10 000 resamples, seed 0; pi2jax.stats.summary), from "
              f"the noise-free evaluation after each update in {METRICS_FILE}."),
    ]
    return out


def _curve_section(run: _Run) -> list[Any]:
    out: list[Any] = [_tag("h2", "Learning curve"), *_figures_of(run, "curve")]
    h = run.history
    if h is None:
        return out + [_note("No learning history to show.")]
    n = len(h["update"])
    idx = sorted(set(np.linspace(0, n - 1, min(n, CURVE_ROWS)).round().astype(int).tolist()))
    rows = [[int(h["update"][i]), int(h["trials"][i]), *_summary_cells(h["cost"][i]),
             _g(float(np.nanmean(h["explore_cost"][i]))) if np.isfinite(h["explore_cost"][i]).any() else "-"]
            for i in idx]
    out.append(_table(["update", "trials", "mean cost", "σ", "95 % interval", "exploration cost (mean)"], rows,
                      id_="curve", num_from=0))
    if len(idx) < n:
        out.append(_note(f"{len(idx)} of the {n} updates recorded (evenly spaced, the first and the last "
                         f"included); every one is in {METRICS_FILE} and metrics.csv."))
    return out


def _goals_section(run: _Run) -> list[Any]:
    out: list[Any] = [_tag("h2", "Goals"), *_figures_of(run, "goals")]
    h = run.history
    if h is None:
        return out
    goal = np.asarray(h["goal"], float)  # [U, S, P, D]
    if goal.ndim != 4 or not np.isfinite(goal).all():
        return out + [_note("The goals recorded are not finite: no table.")]
    if np.all(goal == goal[0]):
        return out + [_note("The goal never changed (shape-only learning).")]
    rows = []
    _, _, p_, d_ = goal.shape
    for p in range(p_):
        for d in range(d_):
            change = goal[-1, :, p, d] - goal[0, :, p, d]
            rows.append([f"primitive {p}, dim {d}", _g(float(goal[0, :, p, d].mean())),
                         *_summary_cells(goal[-1, :, p, d]), *_summary_cells(change)[::2]])
    out.append(_table(["goal", f"update {int(h['update'][0])}: mean", f"update {int(h['update'][-1])}: mean", "σ",
                       "95 % interval", "change: mean", "95 % interval"], rows[:GOAL_ROWS], id_="goals", num_from=1))
    if len(rows) > GOAL_ROWS:
        out.append(_note(f"{GOAL_ROWS} of {len(rows)} goal dimensions shown."))
    return out


def _paths_section(run: _Run) -> list[Any]:
    figs = _figures_of(run, "paths")
    out: list[Any] = [_tag("h2", "Paths and DMP trajectories"), *figs]
    if not figs and run.figures:
        out.append(_note("No trajectory or path figure: the task has no trajectory method, or the run has no "
                         f"{FINAL_POLICY_FILE}."))
    other = _figures_of(run, "other")
    if other:
        out += [_tag("h2", "Other figures"), *other]
    return out


def _eval_rows(rep: dict) -> list[list[Any]]:
    rows = []
    contexts = rep.get("contexts") if isinstance(rep.get("contexts"), list) else []
    entries = [(c.get("index"), c.get("label"), c) for c in contexts if isinstance(c, dict)]
    success = rep.get("success_metric")
    if isinstance(rep.get("all_contexts"), dict):
        entries.append(("all", "mean over contexts" + (" (success counted at every context)" if isinstance(
            success, str) else ""), rep["all_contexts"]))
    for idx, label, c in entries:
        init, learned = c.get("initial"), c.get("learned")
        if not isinstance(init, dict) or not isinstance(learned, dict):
            continue

        def stat(kind: dict, q: str | None, key: str):
            m = kind.get("metrics") if isinstance(kind.get("metrics"), dict) else {}
            s = kind.get("cost") if q is None else m.get(q)
            return s.get(key) if isinstance(s, dict) else None

        lc = f"{_g(stat(learned, None, 'mean'))} ± {_g(stat(learned, None, 'std'), 2)}"
        rng = f"[{_g(stat(learned, None, 'min'))}, {_g(stat(learned, None, 'max'))}]"
        row = [idx, label, _g(stat(init, None, "mean")), lc, rng]
        if isinstance(success, str):
            n_s, n = learned.get("n_success"), learned.get("n_sessions")
            row += [_g(stat(init, success, "mean"), 3), _g(stat(learned, success, "mean"), 3),
                    f"{_text(n_s)} / {_text(n)}" if n_s is not None else "-"]
        rows.append(row)
    return rows


def _eval_section(run: _Run) -> list[Any]:
    out: list[Any] = [_tag("h2", "Evaluation per context")]
    if not run.evals:
        return out + [_note("No evaluation yet (", _code(f"{EVAL_DIR}/*.json"), "): ",
                            _code(f"python train.py --evaluate {run.rd.path}"),
                            " evaluates the initial and the final policies in every context and writes one.")]
    for name, rep in run.evals:
        link = _tag("a", f"{EVAL_DIR}/{name}", href=_href(EVAL_DIR, name))
        out.append(_Raw(f"<h3>{_e(name)}</h3>"))
        if rep is None:
            out.append(_note("Not an evaluation report: ", link))
            continue
        overrides = rep.get("overrides")
        with_ = " ".join(_text(o) for o in overrides) if isinstance(overrides, list) and overrides else "the run's config"
        csv_name = name[: -len(".json")] + ".csv"
        csv_link = ([", ", _tag("a", f"{EVAL_DIR}/{csv_name}", href=_href(EVAL_DIR, csv_name))]
                    if csv_name in run.eval_csv else [])
        updates = rep.get("final_updates")
        if isinstance(updates, list) and all(isinstance(u, int) and not isinstance(u, bool) for u in updates):
            updates = sorted(set(updates))
        out.append(_note(f"With {with_}; {_text(rep.get('n_sessions'))} sessions, {_text(rep.get('backend'))} "
                         f"physics, final updates {_text(updates)}. File: ", link, *csv_link, "."))
        success = rep.get("success_metric")
        head = ["context", "label", "initial cost", "learned cost: mean ± σ", "[min, max]"]
        if isinstance(success, str):
            t = rep.get("success_threshold")
            head += [f"initial {success}", f"learned {success} (mean)", f"sessions with {success} ≥ {_g(t, 3)}"]
        try:
            out.append(_table(head, _eval_rows(rep), num_from=2))
        except Exception as e:  # noqa: BLE001  (a damaged report from anyone: the page is still made)
            out.append(_note(f"Its table could not be read ({type(e).__name__}: {e})."))
    return out


def _video_section(run: _Run) -> list[Any]:
    videos, strips = run.render
    out: list[Any] = [_tag("h2", "Video")]
    if not videos and not strips:
        return out + [_note("No rendering yet (", _code(f"{RENDER_DIR}/*.mp4"), "): ",
                            _code(f"python train.py --render {run.rd.path}"), " writes one.")]
    for name in videos:
        src = html.escape(_href(RENDER_DIR, name), quote=True)
        out.append(_Raw(f'<figure><video controls preload="metadata" width="640" src="{src}"></video>'
                        f'<figcaption><a href="{src}">{_e(RENDER_DIR + "/" + name)}</a> (linked: the video is '
                        "not embedded, keep it beside this page)</figcaption></figure>"))
    for name, data in strips.items():
        out.append(_figure(name, data, f"{RENDER_DIR}/{name}"))
    return out


def _paper_section(run: _Run) -> list[Any]:
    name = run.get("name")
    shown = name if isinstance(name, str) else "NAME"
    return [_tag("h2", "Beside the paper"), _note(
        "A run directory holds no published record, so no verdict is computed here. For a run of one of the paper's "
        "experiments (by its config name, e.g. grasp_x), ",
        _code(f"python3 scripts/reproduce_paper.py --analyse-only --run {shown}={run.rd.path} --only {shown} "
              "--publish docs/results"),
        " (a checkout's scripts/, not part of the library) analyses it into a record, and docs/results.md, made from "
        "those records alone, sets each of the paper's claims beside what was measured, with its rule and verdict.")]


def _session_rows(sessions: list[dict]) -> list[list[Any]]:
    rows = []
    for i, s in enumerate(sessions, 1):
        cmd = s.get("command")
        cmd = shlex.join(str(c) for c in cmd) if isinstance(cmd, list) else cmd
        git = s.get("git")
        if isinstance(git, dict):
            git = f"{_text(git.get('commit'))}{' (dirty)' if git.get('dirty') else ''}"
        devices = s.get("devices")
        devices = ", ".join(_text(d) for d in devices) if isinstance(devices, list) else devices
        rows.append([i, s.get("start"), s.get("end"), s.get("status"),
                     f"{_text(s.get('first_update'))} → {_text(s.get('last_update'))}", s.get("host"),
                     f"{_text(s.get('jax_backend'))}: {_text(devices)}", s.get("simulator"), git, _code(cmd)])
    return rows


def _provenance_section(run: _Run) -> list[Any]:
    sessions = run.meta["sessions"]
    out: list[Any] = [_tag("h2", "Provenance")]
    if not sessions:
        return out + [_note(f"No session of work is recorded ({META_FILE} missing or empty).")]
    out.append(_table(["session", "start (UTC)", "end (UTC)", "status", "updates", "host", "devices", "simulator",
                       "git commit", "command"], _session_rows(sessions), id_="sessions"))
    last = sessions[-1]
    versions = last.get("versions") if isinstance(last.get("versions"), dict) else {}
    differ = any(isinstance(s.get("versions"), dict) and s["versions"] != versions for s in sessions)
    rows = [(k, v if v is not None else "not installed") for k, v in versions.items()]
    rows += [(k, last.get(k)) for k in ("python", "platform", "executable", "cwd", "pid", "xla_flags")]
    out += [_tag("h3", f"Software of session {len(sessions)}"), _table(("", "version / value"), rows, id_="versions")]
    if differ:
        out.append(_note("Earlier sessions ran other versions: see ", _code(META_FILE), "."))
    return out


def _config_section(run: _Run) -> list[Any]:
    out: list[Any] = [_tag("h2", "Config")]
    if run.config_text is None:
        return out + [_note(f"No readable {CONFIG_FILE}.")]
    return out + [_note("The resolved config that ran (", _code(CONFIG_FILE), "):"), _Raw(f"<pre>{html.escape(run.config_text, quote=True)}</pre>")]


def _figures_note(run: _Run) -> _Raw:
    n = len(run.figures)
    if n:
        return _note(f"{n} figure{'s' * (n != 1)} of the run directory embedded; the page holds them, so it opens "
                     "wherever it is copied (the videos are linked).")
    if run.get("run.plots") is False:
        return _note("No figures: this run was made with ", _code("run.plots=false"),
                     ", so it wrote none; the tables come from ", _code(METRICS_FILE), ".")
    return _note("No figures: the run directory holds no PNG file (the run has not finished, or its plots "
                 "failed); the tables come from ", _code(METRICS_FILE), ".")


def build(rd: RunDir) -> str:
    """The page of the run in ``rd`` (read, never written).

    Returns:
        The HTML text.
    """
    run = _Run(rd)
    title = run.get("name") or os.path.basename(rd.path)
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    body: list[Any] = [
        _tag("h1", f"pi2jax run: {_text(title)}"),
        _note(f"{rd.path}; report written {when} by pi2jax (", _code(f"train.py --report {rd.path}"),
              " writes it anew)."),
        _figures_note(run),
    ]
    for section in (_summary_section, _curve_section, _goals_section, _paths_section, _eval_section,
                    _video_section, _paper_section, _provenance_section, _config_section):
        body += section(run)
    if run.notes:
        body += [_tag("h2", "Notes"), _Raw("<ul>" + "".join(f"<li>{_e(n)}</li>" for n in run.notes) + "</ul>")]
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{_e(f'pi2jax run: {_text(title)}')}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
            + "\n".join(_e(b) for b in body) + "\n</body>\n</html>\n")


def write(rd: RunDir, dir_fd: int | None = None) -> str:
    """Build the page and write ``report.html`` atomically: relative to ``dir_fd`` when
    given, else into the directory ``rd`` holds (its writer), else by its path.

    Returns:
        The path written.
    """
    text = build(rd)
    if dir_fd is not None:
        safe_io.write_atomic(REPORT_FILE, text, dir_fd=dir_fd)
    else:
        rd.write_file(REPORT_FILE, text)
    return os.path.join(rd.path, REPORT_FILE)


def write_quietly(rd: RunDir) -> list[str]:
    """:func:`write` for the trainer: a report that cannot be made does not fail the run
    (as a plot); the directory replaced meanwhile (:class:`RunDirError`) still stops it.

    Returns:
        Messages for the log (one on failure); empty if it was written.
    """
    try:
        write(rd)
    except RunDirError:
        raise
    except Exception as e:  # noqa: BLE001
        return [f"warning: {REPORT_FILE} not written: {type(e).__name__}: {printable(' '.join(str(e).split()), 200)}"]
    return []


HELP = """\
Write RUN_DIR/report.html anew: one self-contained page with the config and provenance,
the learning curve with 95 % intervals, goals, figures (embedded), evaluations (eval/),
videos (render/, linked) and, for the paper's experiments, where the paper-vs-ours table is
made. Nothing else in the run directory changes. Refused while a run writes it.
Exit status: 0 written; 1 it could not be written; 2 not a run directory.
"""


def main(argv: Sequence[str] | None = None, prog: str = "pi2jax.report", signals=None) -> int:
    """CLI: ``RUN_DIR``; returns the exit status (one line on stderr for a refusal).

    ``signals``: the command line's regime (:class:`pi2jax.signals.Signals`): a stop while
    the page is made ends the command at once with its line (nothing is written until the
    page is complete, then atomically)."""
    if signals is not None:
        signals.note(f"while the report of {printable(argv[0] if argv else '', 200)} was made ({REPORT_FILE} left "
                     "as it was); run the same command again")
        with signals.at_once():
            return _main(argv, prog)
    return _main(argv, prog)


def _main(argv: Sequence[str] | None, prog: str) -> int:
    p = OneLineParser(prog=prog, description=HELP)
    p.add_argument("run_dir", metavar="RUN_DIR")
    a = p.parse_args(sys.argv[1:] if argv is None else argv)

    def fail(what: str, status: int) -> int:
        print(f"{prog}: error: {printable(' '.join(what.split()), 400)}", file=sys.stderr)
        return status

    path = a.run_dir
    if not path.strip() or "\0" in path:
        return fail("RUN_DIR must be a run directory path", 2)
    if os.path.isfile(path):
        return fail(f"cannot report on {path}: it is a config file, not a run directory; train it first "
                    f"(train.py {path}), then report on the run it writes (train.py --report RUN_DIR)", 2)
    try:
        with RunDir(path) as rd:
            if not os.path.isdir(rd.path):
                return fail(f"cannot report on {rd.path}: {'no such directory' if not os.path.exists(rd.path) else 'not a directory'}", 2)
            if not rd.is_run():
                return fail(f"cannot report on {rd.path}: not a run directory (no {CONFIG_FILE} and checkpoints/)", 2)
            rd.check_entries()
            rd.lock_shared()  # no run writes it meanwhile (nor starts to)
            fd = safe_io.open_dir(rd.path, follow=True)
            try:
                text = build(rd)
                now = safe_io.replaced(fd, rd.path)
                if now is not None:
                    return fail(f"{rd.path} was replaced while its report was made (now {now}); nothing written", 1)
                safe_io.write_atomic(REPORT_FILE, text, dir_fd=fd)
            finally:
                os.close(fd)
    except (RunDirError, safe_io.UnsafePath) as e:
        return fail(f"cannot report on {path}: {getattr(e, 'strerror', None) or e}", 2)
    except OSError as e:
        extra = " (the file-size limit: ulimit -f)" if e.errno == errno.EFBIG else ""
        return fail(f"{REPORT_FILE} not written: {e.strerror or e}{extra} ({os.path.join(path, REPORT_FILE)})", 1)
    except KeyboardInterrupt:
        return fail(f"stopped; {REPORT_FILE} was left as it was", 130)
    print(os.path.join(rd.path, REPORT_FILE))
    return 0


if __name__ == "__main__":
    from pi2jax import xla_flags

    xla_flags.apply()  # the flags the command line uses; JAX has not started a backend yet
    sys.exit(main())
