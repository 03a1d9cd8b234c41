"""``report.html``: written at the end of a run (with and without plots), well-formed, its
figures embedded PNGs, its relative links inside the run, its numbers those of
``metrics.jsonl``, values from the run directory escaped; ``train.py --report RUN`` writes
it anew and refuses what is not a run. Toy via-point task, in-process runs."""

import base64
import html.parser
import json
import os
import shutil
import urllib.parse

import numpy as np
import pytest

from pi2jax import cli, report, stats
from pi2jax.metrics import read_metrics
from pi2jax.run_dir import RunDir
from pi2jax.trainer import train

from toyrun import OVERRIDES, config

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")

VOID = {"meta", "img", "br", "hr", "link", "input", "source"}


class Page(html.parser.HTMLParser):
    """Tags, headings, ``src`` / ``href`` and table cells of a page, checking that every
    element opened is closed in order."""

    def __init__(self, text):
        super().__init__(convert_charrefs=True)
        self.stack, self.headings, self.srcs, self.hrefs, self.tags = [], [], [], [], []
        self.tables, self._heading, self._cell = {}, None, None
        self._table = None
        self.feed(text)
        self.close()
        assert not self.stack, f"not closed: {self.stack}"

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        if tag == "img":
            self.srcs.append(a["src"])
        if tag in ("video", "source") and "src" in a:
            self.srcs.append(a["src"])
        if tag == "a":
            self.hrefs.append(a["href"])
        if tag == "table":
            self._table = a.get("id") or ""
            self.tables.setdefault(self._table, [])
        if tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        if tag in ("td", "th"):
            self._cell = ""
        if tag in ("h1", "h2", "h3"):
            self._heading = ""
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()
        if tag in ("td", "th") and self._table is not None:
            self.tables[self._table][-1].append(self._cell)
            self._cell = None
        if tag in ("h1", "h2", "h3"):
            self.headings.append(self._heading)
            self._heading = None
        if tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data
        if self._heading is not None:
            self._heading += data


def start(out, plots=True):
    train(config(n_updates=6, checkpoint_every=3), out_dir=out,
          overrides=OVERRIDES + [f"run.plots={'true' if plots else 'false'}"])
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    return start(tmp_path_factory.mktemp("report") / "run")


@pytest.fixture
def copy(finished, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    return out


def page_of(run):
    with open(os.path.join(run, report.REPORT_FILE), encoding="utf-8") as f:
        text = f.read()
    return text, Page(text)


def test_report_written_well_formed_self_contained(finished):
    text, page = page_of(finished)
    for h in ("Summary", "Learning curve", "Goals", "Paths and DMP trajectories", "Evaluation per context", "Video",
              "Beside the paper", "Provenance", "Config"):
        assert h in page.headings, (h, page.headings)
    assert "script" not in page.tags
    assert len(page.srcs) >= 3  # learning curve, cost components, DMP trajectories
    for src in page.srcs:
        assert src.startswith("data:image/png;base64,"), src[:60]
        assert base64.b64decode(src.split(",", 1)[1]).startswith(b"\x89PNG\r\n\x1a\n")
    pngs = sorted(n for n in os.listdir(finished) if n.endswith(".png"))
    assert {"learning_curve.png", "dmp_trajectories.png"} <= set(pngs)
    assert len(page.srcs) == len(pngs)


def test_first_last_numbers_are_those_of_metrics(finished):
    _, page = page_of(finished)
    rows = read_metrics(os.path.join(finished, "metrics.jsonl")).rows
    table = {r[0]: r for r in page.tables["first-last"][1:]}
    want = {"cost": [rows[0]["cost"], rows[-1]["cost"]]}
    want.update({f"component {k}": [rows[0]["components"][k], rows[-1]["components"][k]]
                 for k in rows[0]["components"]})
    assert set(table) == set(want)
    for q, (first, last) in want.items():
        cells = []
        for x in (first, last):
            s = stats.summary(np.asarray(x, float))
            cells += [f"{s['mean']:.4g}", f"{s['std']:.3g}", f"[{s['low']:.4g}, {s['high']:.4g}]"]
        assert table[q][1:] == cells, q
    curve = page.tables["curve"]
    assert [int(r[0]) for r in curve[1:]] == [r["update"] for r in rows]  # 7 rows: all shown
    assert curve[-1][2] == f"{np.mean(rows[-1]['cost']):.4g}"


def test_report_command_rewrites_with_eval_and_video_links(copy, capsys):
    (copy / "report.html").unlink()
    (copy / "eval").mkdir()
    ev = {"overrides": [], "n_sessions": 3, "backend": "mjx", "final_updates": [6, 6, 6], "success_metric": "success",
          "success_threshold": 0.9,
          "contexts": [{"index": 0, "label": "[+0.050]",
                        "initial": {"cost": {"mean": 0.5}, "metrics": {"success": {"mean": 0.0}}, "n_success": 0},
                        "learned": {"cost": {"mean": 0.125, "std": 0.01, "min": 0.11, "max": 0.14},
                                    "metrics": {"success": {"mean": 1.0}}, "n_success": 3, "n_sessions": 3}}]}
    (copy / "eval" / "run_config.json").write_text(json.dumps(ev))
    (copy / "eval" / "run_config.csv").write_text("context\n")
    (copy / "render").mkdir()
    (copy / "render" / "run_config__session0 #1.mp4").write_bytes(b"\0\0\0\x18ftypmp42")
    before = {p: os.stat(p).st_mtime_ns for p in map(str, copy.rglob("*"))}
    assert cli.main(["--report", str(copy)]) == 0
    text, page = page_of(copy)
    links = [u for u in page.srcs + page.hrefs if not u.startswith("data:")]
    assert {"eval/run_config.json", "eval/run_config.csv"} <= set(links)
    assert any(u.startswith("render/") for u in links)
    for u in links:
        assert os.path.isfile(os.path.join(copy, urllib.parse.unquote(u))), u
    assert "video" in page.tags
    row = [r for r in page.tables[""] if r and r[0] == "0"][0]
    assert row[1:4] == ["[+0.050]", "0.5", "0.125 ± 0.01"] and row[-1] == "3 / 3"
    after = {p: os.stat(p).st_mtime_ns for p in map(str, copy.rglob("*"))}
    assert set(after) - set(before) == {str(copy / "report.html")}  # it writes report.html only
    assert all(after[p] == t for p, t in before.items())


def test_report_refuses_what_is_not_a_run(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine\n")
    assert cli.main(["--report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a run directory" in err
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]
    assert cli.main(["--report", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_values_from_the_run_are_escaped(copy):
    rd = RunDir(copy)
    meta, _ = rd.read_meta()
    bad = "<script>alert(1)</script>"
    meta["sessions"][0]["host"] = bad
    meta["sessions"][0]["command"] = [bad, "x"]
    meta["sessions"].append({"status": bad, "versions": {bad: bad}, "git": {"commit": bad}})
    (copy / "meta.json").write_text(json.dumps(meta))
    (copy / "eval").mkdir()
    (copy / "eval" / "<img src=x onerror=alert(1)>.json").write_text(json.dumps({"overrides": [bad], "contexts": [{"label": bad}]}))
    (copy / "eval" / "broken.json").write_text(json.dumps({"contexts": 3, "all_contexts": {"initial": 1}}))
    assert cli.main(["--report", str(copy)]) == 0
    text, page = page_of(copy)
    assert "<script" not in text and "script" not in page.tags and "<img src=x" not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text


def test_a_run_without_plots_gets_a_report_without_figures(tmp_path):
    run = start(tmp_path / "run", plots=False)
    assert not [n for n in os.listdir(run) if n.endswith(".png")]
    text, page = page_of(run)
    assert not page.srcs
    assert "No figures" in text and "run.plots=false" in text
    assert "Summary" in page.headings and page.tables["first-last"]
    assert RunDir(run).why_not_a_run() is None  # report.html is a file a run writes (--overwrite accepts it)


def test_report_of_a_config_file_says_it_is_one(capsys):
    from toyrun import TEST_CONFIG

    assert cli.main(["--report", TEST_CONFIG]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "it is a config file, not a run directory" in err
