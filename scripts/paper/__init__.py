"""The paper's experiments, their analysis, the claims with their rules, and the published
records and tables: what ``scripts/reproduce_paper.py`` runs. Not part of the library: it
reaches tasks through the registry (:mod:`pi2jax.tasks`) and the library's public functions
(:mod:`pi2jax.evaluate`, :mod:`pi2jax.trainer`, :mod:`pi2jax.stats`, :mod:`pi2jax.run_dir`).

* :mod:`paper.experiments`: the experiments, the deviations from the paper they carry, ``--only``;
* :mod:`paper.analysis`: a finished run's numbers;
* :mod:`paper.provenance`: who published a record and what trained its run;
* :mod:`paper.records`: one JSON per experiment, written and read back;
* :mod:`paper.claims`: the claims of Sec. IV-C and V-C and their verdicts;
* :mod:`paper.render`: ``docs/results.md`` and the README's headline from the records alone.
"""

from .analysis import analyse, grasp_analysis, pickplace_analysis
from .claims import ALPHA, CLAIMS, PICKPLACE_CLAIMS, Claim, verdicts
from .experiments import (ARM_OVERRIDES, ARM_SUFFIX, DEVIATIONS, EXPERIMENTS, GROUPS, LAPTOP, LEARNER_BASES, LEARNERS,
                          PAPER_GROUPS, PICKPLACE_NAMES, STRATEGIES, Experiment, analysis_group, deviations, select)
from .provenance import ALLOW, PROVENANCE_FIELDS, problems, provenance, training
from .records import config_difference, lacks, load_records, record, write_record
from .render import HEADLINE_BEGIN, HEADLINE_END, arm_records, headline, render, render_dir, stated_changes

__all__ = ["analyse", "grasp_analysis", "pickplace_analysis", "ALPHA", "CLAIMS", "PICKPLACE_CLAIMS", "Claim", "verdicts",
           "ARM_OVERRIDES", "ARM_SUFFIX", "DEVIATIONS", "EXPERIMENTS", "GROUPS", "LAPTOP", "LEARNER_BASES", "LEARNERS",
           "PAPER_GROUPS", "PICKPLACE_NAMES", "STRATEGIES", "Experiment", "analysis_group", "deviations", "select",
           "ALLOW", "PROVENANCE_FIELDS", "problems", "provenance", "training", "config_difference", "lacks",
           "load_records", "record", "write_record", "HEADLINE_BEGIN", "HEADLINE_END", "arm_records", "headline",
           "render", "render_dir", "stated_changes"]
