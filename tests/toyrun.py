"""What the run-directory tests share: the toy via-point config, its CLI overrides, paths."""

import os

import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(REPO, "train.py")
TEST_CONFIG = os.path.join(REPO, "configs", "test_viapoint.yaml")
# reuse of the best trials, so the checkpointed state has a non-empty trial buffer
OVERRIDES = ["learner.reuse=best", "learner.n_reuse=2", "run.n_sessions=3", "run.plots=false"]


def config(**run):
    """The toy config as a dict, with ``run`` fields replaced."""
    with open(TEST_CONFIG) as f:
        d = yaml.safe_load(f)
    d["run"].update(run)
    return d
