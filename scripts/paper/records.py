"""Published records: one JSON per experiment, what it rests on, and reading them back.

A record holds the analysis (:mod:`paper.analysis`), the config file, overrides and the run's
saved config, the stated changes (every deviation of ``docs/formulation.md`` that applies,
:func:`paper.experiments.deviations`, and the experiment's own), and the provenance
(:func:`paper.provenance.provenance`: publishing and training). Records written before the
training provenance and the per-session curves were recorded still load
(:func:`load_records`): their ``lacks`` lists what they do not hold, and the claims that need
it are not judged on them.
"""

from __future__ import annotations

import json
import os
from typing import Sequence

from pi2jax import safe_io

from .experiments import EXPERIMENTS, QUICK_CHANGE, analysis_group, deviations
from .provenance import PROVENANCE_FIELDS, provenance

__all__ = ["IRRELEVANT", "config_difference", "record", "write_record", "load_records", "lacks"]

# configuration fields that do not change the numbers (where files go, logging, devices)
IRRELEVANT = ("name", "run.out_dir", "run.cache_dir", "run.plots", "run.log_every", "run.checkpoint_every",
              "run.keep_checkpoints", "run.devices", "run.distributed", "run.loggers")


def config_difference(run_dir: str, config: str, overrides: Sequence[str]) -> list[str]:
    """Fields where the run in ``run_dir`` differs from ``config`` with ``overrides``
    (``key: run value != wanted value``, :func:`pi2jax.resume.diff`), those that do not
    change the numbers left out; ``run.backend=auto`` matches the backend the run resolved;
    an env field that only one of the two configs spells out is the task's default in the other."""
    from pi2jax import config as config_lib
    from pi2jax import resume

    want = config_lib.to_dict(config_lib.load(config, list(overrides)))
    have = config_lib.to_dict(config_lib.load(os.path.join(run_dir, "config.yaml"), recorded=True))
    out = []
    for key, (mine, wanted) in resume.diff(have, want).items():
        if key in IRRELEVANT or (key == "run.backend" and wanted == "auto") or (key.startswith("env.") and None in (mine, wanted)):
            continue
        out.append(f"{key}: {mine!r} != {wanted!r}")
    return out


def record(name: str, run_dir: str, result: dict, *, command: str, config: str, overrides: Sequence[str],
           extra: Sequence[str] = (), quick: bool = False, seconds: dict | None = None,
           allowed: Sequence[str] = ()) -> dict:
    """The published record of one experiment.

    Args:
        extra: further stated changes (overrides beyond the experiment's, a run that differs).
        quick: the run used the test-mode config.
        allowed: provenance problems publishing was told to let through (stated in the record).
    """
    from pi2jax import config as config_lib

    e = EXPERIMENTS[name]
    group = analysis_group(name)
    changes = [*deviations(group, arm="env.arm=wam" in e.overrides), *((QUICK_CHANGE[group],) if quick else ()),
               *e.changes, *(o if o.startswith("the run differs") else f"override {o}" for o in extra
                             if o.partition("=")[0] not in IRRELEVANT)]
    saved = config_lib.to_dict(config_lib.load(os.path.join(run_dir, "config.yaml"), recorded=True))
    saved["run"].pop("out_dir", None)
    prov = provenance(command, run_dir)
    prov["allowed"] = list(allowed)
    return dict(experiment=name, group=e.group, paper=e.paper, config_file=config, overrides=list(overrides),
                changes=changes, run_dir=os.path.relpath(run_dir), run_config=saved, provenance=prov,
                seconds=seconds or {}, result=result)


def write_record(directory: str, rec: dict) -> str:
    """Write ``directory/<experiment>.json`` (atomically); returns its path."""
    parent = os.path.dirname(os.path.normpath(directory))
    if parent:
        os.makedirs(parent, exist_ok=True)
    safe_io.ensure_dir(directory)
    path = os.path.join(directory, f"{rec['experiment']}.json")
    safe_io.write_atomic(path, json.dumps({k: v for k, v in rec.items() if k != "lacks"}, indent=1) + "\n")
    return path


def lacks(rec: dict) -> list[str]:
    """What a record does not hold that the claims and the provenance table need."""
    r, out = rec["result"], []
    curve = r.get("trainer_cost", {}).get("curve") if "cost" in r else r.get("curve")
    if not (curve and "sessions" in curve):
        out.append("per-session learning curves")
    if "training" not in rec["provenance"]:
        out.append("training provenance (the commit was read when the record was written)")
    if "cost" in r and "goal_closer_m" not in r:
        out.append("the goal's distance to the bottle")
    if "cost" in r and r.get("evaluation") != "per policy":
        out.append("an evaluation policy by policy (scores of a vectorised batch)")
    return out


def load_records(directory: str) -> dict[str, dict]:
    """Every ``<experiment>.json`` of :data:`EXPERIMENTS` in ``directory``, in table order;
    each with ``lacks`` (:func:`lacks`) and, for a record that predates them, the stated
    deviations of its experiment added to its changes.

    Raises:
        ValueError: a record without a provenance field, naming the file and the field.
    """
    out = {}
    for name in EXPERIMENTS:
        path = os.path.join(directory, f"{name}.json")
        if os.path.isfile(path):
            with open(path) as f:
                rec = json.load(f)
            missing = [k for k in PROVENANCE_FIELDS if k not in rec.get("provenance", {})]
            if missing or rec.get("experiment") != name:
                raise ValueError(f"{path}: not a published record (missing {', '.join(missing) or 'experiment'})")
            rec["lacks"] = lacks(rec)
            if "training" not in rec["provenance"]:  # written before records stated the deviations
                e = EXPERIMENTS[name]
                known = deviations(analysis_group(name), arm="env.arm=wam" in e.overrides)
                rec["changes"] = [*known, *(c for c in rec["changes"] if c not in known)]
            out[name] = rec
    return out
