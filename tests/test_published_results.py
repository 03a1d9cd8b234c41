"""The committed results: docs/results.md is exactly what the committed docs/results/*.json
regenerate (``python3 scripts/reproduce_paper.py --render-only docs/results``), and every
record says what made it (or, for a record written before training provenance was recorded,
that it lacks it)."""

import glob
import importlib.util
import json
import os

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("reproduce_paper", os.path.join(REPO, "scripts", "reproduce_paper.py"))
_rp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_rp)
results = _rp.paper  # scripts/paper/: the paper's experiments, claims and tables

DIR = os.path.join(REPO, "docs", "results")
FILES = sorted(glob.glob(os.path.join(DIR, "*.json")))


def test_there_are_published_records_of_known_experiments():
    assert FILES, f"no published records in {DIR}"
    assert {os.path.basename(f)[:-5] for f in FILES} <= set(results.EXPERIMENTS)


@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_every_record_has_its_provenance(path):
    with open(path) as f:
        rec = json.load(f)
    p = rec["provenance"]
    assert set(results.PROVENANCE_FIELDS) <= set(p)
    assert p["command"].startswith("python3 scripts/reproduce_paper.py ")
    assert len(p["git_commit"]) == 40 and isinstance(p["git_dirty"], bool)
    if "training" in p:  # the run's training, from its meta.json
        t = p["training"]
        assert not t["known"] or (t["commits"] and t["sessions"])
    else:
        assert any("training provenance" in x for x in results.load_records(DIR)[rec["experiment"]]["lacks"])
    assert p["machine"]["cpu"] and p["machine"]["cores"] >= 1 and "gpu" in p["machine"]
    assert p["date"].endswith("Z") and p["jax_backend"]
    assert all(p["versions"][k] for k in ("python", "pi2jax", "jax", "jaxlib", "numpy", "mujoco"))
    for key in ("config_file", "overrides", "changes", "run_config", "run_dir", "result"):
        assert key in rec, key
    r = rec["result"]
    assert r["sessions"] >= 1 and r["updates"] >= 1
    final = r["cost"]["learned"] if "cost" in r else r["final"]  # grasp analysis, else pick-and-place
    assert len(final["values"]) == r["sessions"] and final["method"] == "bootstrap"


def test_results_md_is_what_the_json_regenerates():
    with open(os.path.join(REPO, "docs", "results.md")) as f:
        committed = f.read()
    assert committed == results.render(results.load_records(DIR)), \
        "docs/results.md is stale: python3 scripts/reproduce_paper.py --render-only docs/results"


def test_readme_headline_is_what_the_json_regenerates():
    with open(os.path.join(REPO, "README.md")) as f:
        readme = f.read()
    block = results.headline(results.load_records(DIR))
    assert block in readme, ("README.md's results table is stale: python3 scripts/reproduce_paper.py "
                             "--render-only docs/results rewrites it between its headline markers")
