"""Provenance of a published record: who published it where, and what trained its run.

:func:`provenance` is the one place a record's provenance is made: the publishing command,
commit, tree state, machine, date and versions (:func:`pi2jax.run_dir.git_state` and
:func:`pi2jax.run_dir.versions`, what the trainer records too), and the run's training as its
``meta.json`` recorded it when each session of work started (commit, dirty flag, versions,
command, host, simulator). :func:`problems` lists what keeps a record from being published as
made at one clean commit; ``reproduce_paper.py --publish`` refuses them unless told
(``--allow-dirty``, ``--allow-other-commit``), and the record then says what was allowed.
"""

from __future__ import annotations

import datetime
import os
import platform

from pi2jax import run_dir as run_dir_lib
from pi2jax.run_dir import RunDir

__all__ = ["PROVENANCE_FIELDS", "provenance", "training", "problems", "ALLOW"]

PROVENANCE_FIELDS = ("command", "git_commit", "git_dirty", "machine", "date", "versions", "jax_backend")
# what --allow-dirty / --allow-other-commit let through (problems' kinds)
ALLOW = {"dirty": "--allow-dirty", "commit": "--allow-other-commit"}
_SESSION_FIELDS = ("start", "end", "status", "first_update", "last_update", "command", "host", "jax_backend",
                   "simulator", "engine", "devices", "versions", "git")


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def training(run_dir: str) -> dict:
    """The run's training as ``meta.json`` recorded it at the start of each session of work.

    Returns:
        dict with ``known`` (False: no readable ``meta.json`` or no session in it, and
        ``why``), ``sessions`` (their recorded fields), ``commits`` (distinct, in order),
        ``dirty`` (any session trained from a tree with changes, None where unknown).
    """
    meta, note = RunDir(run_dir).read_meta()
    sessions = [{k: s.get(k) for k in _SESSION_FIELDS} for s in meta.get("sessions", []) if isinstance(s, dict)]
    if not sessions:
        return dict(known=False, why=note or f"{run_dir}/meta.json records no session of training", sessions=[],
                    commits=[], dirty=None)
    commits, dirty = [], False
    for s in sessions:
        git = s.get("git") if isinstance(s.get("git"), dict) else None
        commit = git.get("commit") if git else None
        if commit not in commits:
            commits.append(commit)
        dirty = None if (git is None or dirty is None) else (dirty or bool(git.get("dirty")))
    return dict(known=True, sessions=sessions, commits=commits, dirty=dirty)


def provenance(command: str, run_dir: str | None = None) -> dict:
    """What made a record: the publishing command, git commit and whether the tree had
    changes, the machine (CPU model, cores, GPU), UTC date, package versions, JAX's backend,
    and, given ``run_dir``, its training (:func:`training`)."""
    import jax

    git = run_dir_lib.git_state()
    versions = {"python": platform.python_version(), **run_dir_lib.versions(run_dir_lib.PACKAGES + ("scipy",))}
    dev = jax.devices()[0]
    out = dict(command=command, git_commit=git["commit"] if git else None, git_dirty=git["dirty"] if git else None,
               machine=dict(cpu=_cpu_model(), cores=os.cpu_count(),
                            gpu=None if dev.platform == "cpu" else f"{dev.device_kind} x{jax.device_count()}"),
               date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
               versions=versions, jax_backend=jax.default_backend())
    if run_dir is not None:
        out["training"] = training(run_dir)
    return out


def problems(prov: dict) -> list[tuple[str, str]]:
    """What keeps a record from being one of a clean tree at one commit: ``(kind, text)``
    with kind ``dirty`` (the publishing tree or a training session had changes) or
    ``commit`` (the run was trained at another commit than the one publishing, or its
    training commit is unknown)."""
    out = []
    if prov.get("git_dirty") or prov.get("git_commit") is None:
        out.append(("dirty", "the publishing tree has uncommitted changes" if prov.get("git_dirty")
                    else "the publishing tree's commit is unknown (no git checkout)"))
    t = prov.get("training")
    if t is None or not t.get("known"):
        out.append(("commit", f"the run's training commit is unknown ({(t or {}).get('why', 'no meta.json read')})"))
        return out
    if t.get("dirty") or t.get("dirty") is None:
        out.append(("dirty", "the run was trained from a tree with uncommitted changes" if t.get("dirty")
                    else "whether the run's training tree had changes is unknown"))
    others = [c for c in t["commits"] if c != prov.get("git_commit")]
    if others:
        out.append(("commit", f"the run was trained at {', '.join(str(c)[:10] for c in others)}, not at the "
                              f"publishing commit {str(prov.get('git_commit'))[:10]}"))
    return out
