"""``meta.json``: one record per session of work on a run (versions, git commit, command,
devices, host, start and end), written atomically, never through a link."""

import json
import os
import re
import subprocess

import pytest

from pi2jax import cli
from pi2jax.trainer import train

from toyrun import OVERRIDES, REPO, TEST_CONFIG, config

N = 3


def meta(run):
    with open(run / "meta.json") as f:
        return json.load(f)


def start(out, n=N, **kw):
    return train(config(n_updates=n), out_dir=out, overrides=OVERRIDES, **kw)


def assert_complete(session, first, last, status="done"):
    assert session["status"] == status and session["first_update"] == first and session["last_update"] == last
    assert {"pi2jax", "jax", "jaxlib", "mujoco", "mujoco-mjx"} <= set(session["versions"])
    assert all(session["versions"][k] for k in ("pi2jax", "jax", "jaxlib"))
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", session["start"]) and session["end"] >= session["start"]
    assert session["python"].count(".") == 2 and session["host"] and session["pid"] == os.getpid()
    assert isinstance(session["command"], list) and session["cwd"] == os.getcwd()
    assert session["jax_backend"] == "cpu" and session["devices"] and session["simulator"] == "mjx"


def test_meta_json_is_complete_and_a_resume_adds_a_session(tmp_path):
    out = tmp_path / "run"
    start(out)
    m = meta(out)
    assert len(m["sessions"]) == 1
    assert_complete(m["sessions"][0], 0, N)
    git = m["sessions"][0]["git"]
    if os.path.isdir(os.path.join(REPO, ".git")):  # the code runs from a git checkout
        assert re.fullmatch(r"[0-9a-f]{40}", git["commit"]) and isinstance(git["dirty"], bool)
        # HEAD then, or an ancestor of HEAD now (a commit may have come meanwhile)
        res = subprocess.run(["git", "-C", REPO, "merge-base", "--is-ancestor", git["commit"], "HEAD"])
        assert res.returncode == 0, git
    messages = []
    train(None, out_dir=out, resume=True, overrides=[f"run.n_updates={N + 2}"], log=messages.append)
    m = meta(out)
    assert len(m["sessions"]) == 2
    assert_complete(m["sessions"][0], 0, N)
    assert_complete(m["sessions"][1], N, N + 2)
    assert not any(".tmp-" in n for n in os.listdir(out))  # written atomically


def test_a_finished_run_says_so_and_how_to_continue(tmp_path):
    out = tmp_path / "run"
    start(out)
    messages = []
    train(None, out_dir=out, resume=True, log=messages.append)
    hint = [m for m in messages if "is finished" in m]
    assert len(hint) == 1 and f"run.n_updates={2 * N}" in hint[0] and "--resume" in hint[0], messages
    assert meta(out)["sessions"][-1]["first_update"] == N


def test_a_stopped_session_is_recorded(tmp_path):
    out = tmp_path / "run"

    def stop(u, row):
        if u == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        start(out, n=10, progress_fn=stop)
    session = meta(out)["sessions"][-1]
    assert session["status"] == "interrupted" and session["end"] is not None and session["last_update"] == 2

    def stop_at_once(u, row):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):  # before checkpoint 0
        start(tmp_path / "run0", n=10, progress_fn=stop_at_once)
    session = meta(tmp_path / "run0")["sessions"][-1]
    assert session["status"] == "interrupted" and session["last_update"] is None


def test_a_run_without_meta_json_resumes_and_gets_one(tmp_path):
    out = tmp_path / "run"
    start(out)
    os.unlink(out / "meta.json")
    messages = []
    train(None, out_dir=out, resume=True, overrides=[f"run.n_updates={N + 1}"], log=messages.append)
    assert any("meta.json was missing" in m for m in messages)
    assert [s["first_update"] for s in meta(out)["sessions"]] == [N]


def test_a_linked_meta_json_is_refused_and_its_target_unchanged(tmp_path, capsys):
    out, target = tmp_path / "run", tmp_path / "outside.json"
    start(out)
    target.write_text("IMPORTANT DATA\n")
    os.unlink(out / "meta.json")
    (out / "meta.json").symlink_to(target)
    for argv in (["--resume", out, f"run.n_updates={N + 1}"],
                 [TEST_CONFIG, *OVERRIDES, "--out-dir", out, "--overwrite"]):
        assert cli.main([str(a) for a in argv] + ["--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "meta.json" in err and "symbolic link" in err, err
    assert target.read_text() == "IMPORTANT DATA\n"


def test_git_state_outside_a_checkout(tmp_path, monkeypatch):
    from pi2jax import run_dir

    monkeypatch.delenv("PI2JAX_GIT_COMMIT", raising=False)
    assert run_dir.git_state(str(tmp_path)) is None  # no checkout: no commit claimed
    monkeypatch.setenv("PI2JAX_GIT_COMMIT", "0123abc")
    monkeypatch.setenv("PI2JAX_GIT_DIRTY", "0")
    assert run_dir.git_state(str(tmp_path)) == {"commit": "0123abc", "dirty": False, "from": "PI2JAX_GIT_COMMIT"}


def test_git_state_is_dirty_for_code_but_not_for_documentation(tmp_path):
    """Publishing records into docs/ (or editing a README) leaves a checkout clean; a changed
    source file or config makes it dirty. A real repository, made here."""
    import subprocess

    from pi2jax import run_dir

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True,
                       env={**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
                            "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"})

    for rel in ("pi2jax/dmp.py", "configs/a.yaml", "docs/results/a.json", "docs/results.md", "README.md"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("v1\n")
    git("init", "-q")
    git("add", "-A")
    git("commit", "-qm", "v1")
    assert run_dir.git_state(str(tmp_path))["dirty"] is False
    for rel in ("docs/results/a.json", "docs/results.md", "README.md"):
        (tmp_path / rel).write_text("v2\n")
    assert run_dir.git_state(str(tmp_path))["dirty"] is False
    for rel in ("pi2jax/dmp.py", "configs/a.yaml"):
        (tmp_path / rel).write_text("v2\n")
        assert run_dir.git_state(str(tmp_path))["dirty"] is True
        git("checkout", "-q", "--", rel)
    (tmp_path / "new.py").write_text("untracked\n")  # untracked files do not count, as before
    assert run_dir.git_state(str(tmp_path))["dirty"] is False
