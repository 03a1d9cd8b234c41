"""The paper's experiments as data, the deviations from the paper they carry, and ``--only``.

An experiment is a ``train.py`` run of one config with overrides; its record states every
deviation of ``docs/formulation.md`` that applies to it (:data:`DEVIATIONS`, checked against
that section by ``tests/test_reproduce_tables.py``) and the experiment's own changes (another
learner), so that "reproduced with a stated change" names what differs from the paper.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["Experiment", "EXPERIMENTS", "LEARNERS", "LEARNER_BASES", "ARM_SUFFIX", "ARM_OVERRIDES",
           "PICKPLACE_NAMES", "GROUPS", "PAPER_GROUPS", "STRATEGIES", "Deviation", "DEVIATIONS", "deviations",
           "analysis_group", "select", "QUICK_CHANGE", "LAPTOP"]


class Experiment(NamedTuple):
    """One experiment of the paper.

    Attributes:
        group: ``grasp``, ``pickplace`` (PI²SEQ up / down), ``strategies`` (moving up),
            ``learners`` (another learner on a paper's task) or ``arm`` (pick-and-place on the arm).
        paper: where the paper reports it.
        config / quick_config: YAML of the full run and of the CPU test-mode run.
        overrides: applied to either config.
        changes: what the experiment itself changes beyond :data:`DEVIATIONS` (another learner).
        base: for the groups ``learners`` and ``arm``, the paper's experiment it repeats
            (analysed as that experiment is).
    """

    group: str
    paper: str
    config: str
    quick_config: str
    overrides: tuple[str, ...]
    changes: tuple[str, ...] = ()
    base: str | None = None


class Deviation(NamedTuple):
    """A documented deviation from the paper.

    Attributes:
        source: the bold title of its bullet in ``docs/formulation.md``'s "Documented
            deviations from the paper" (the test checks every bullet has one entry).
        text: the deviation as a record states it.
        applies: the analysis groups (``grasp``, ``pickplace``) it concerns; ``arm``: only
            pick-and-place on the arm; ``free``: only pick-and-place with the free hand.
    """

    source: str
    text: str
    applies: tuple[str, ...]


DEVIATIONS: tuple[Deviation, ...] = (
    Deviation("Eq. 2's `(g − x0)` factor is off in pick-and-place.",
              "Eq. 2's (g - x0) factor dropped in pick-and-place (env.dmp_scaling=none)", ("pickplace",)),
    Deviation("Grasp cost rescalings",
              "grasp cost rescaled for our DMP (acceleration 7e-5 dt, R = 1e-13 I) and shape noise x10 / x3 / x3 "
              "(position / quaternion / fingers)", ("grasp",)),
    Deviation("Reuse of trials",
              "pick-and-place reuses its 5 best trials per update (the paper does not say how many)", ("pickplace",)),
    Deviation("Pick-and-place, unstated in the paper and chosen here",
              "pick-and-place: synthetic demonstration, 2.5 s primitives, Eq. 26 as a mean over T, |x''| capped at "
              "100 m/s², terminal cost capped at 1 m", ("pickplace",)),
    Deviation("Pick-and-place, unstated in the paper and chosen here",
              "pick-and-place: the hand is a free body driven by a bounded wrench (no arm, no workspace limits)",
              ("free",)),
    Deviation("Pick-and-place shape noise is 10",
              "pick-and-place shape noise 10 (the paper's 1.0)", ("pickplace",)),
    Deviation("No reach limit by default.",
              "no reach limit (env.reach_limit off), an assumption the paper does not make either way",
              ("pickplace",)),
    Deviation("The arm (`env.arm=wam`)",
              "the hand on a WAM-like arm model (link lengths and masses from Barrett's documents; joint damping, "
              "armature and torque limits assumed; docs/physics.md) driven by the paper's control law at 200 Hz (the paper's: 300 Hz)", ("arm",)),
)


def deviations(group: str, arm: bool = False) -> list[str]:
    """The texts of :data:`DEVIATIONS` for an experiment analysed as ``group`` (``grasp`` or
    ``pickplace``), with the hand on the arm or free."""
    tags = {group} | ({("arm" if arm else "free")} if group == "pickplace" else set())
    return [d.text for d in DEVIATIONS if tags & set(d.applies)]


QUICK_CHANGE = {"grasp": "test-mode config configs/test_grasp.yaml (50 Hz DMP)",
                "pickplace": "test-mode config configs/test_pickplace.yaml (1 s primitives at 50 Hz, 10 kernels)"}
_UP, _DOWN = "configs/pickplace_up.yaml", "configs/pickplace_down.yaml"
EXPERIMENTS: dict[str, Experiment] = {
    "grasp_x": Experiment("grasp", "Sec. IV-C, Fig. 9-10", "configs/grasp_x.yaml", "configs/test_grasp.yaml",
                          ("env.axis=x", "run.backend=auto")),
    "grasp_y": Experiment("grasp", "Sec. IV-C, Fig. 9-10", "configs/grasp_y.yaml", "configs/test_grasp.yaml",
                          ("env.axis=y", "run.backend=auto")),
    "pickplace_up_sequence": Experiment("pickplace", "Sec. V-C1, Fig. 13-14", _UP, "configs/test_pickplace.yaml",
                                        ("env.direction=up", "learner.strategy=sequence", "env.arm=free", "run.backend=auto")),
    "pickplace_down_sequence": Experiment("pickplace", "Sec. V-C1, Fig. 13-14", _DOWN, "configs/test_pickplace.yaml",
                                          ("env.direction=down", "learner.strategy=sequence", "env.arm=free", "run.backend=auto")),
    **{f"pickplace_up_{s}": Experiment("strategies", "Sec. V-C2, Fig. 15", _UP, "configs/test_pickplace.yaml",
                                       ("env.direction=up", f"learner.strategy={s}", "env.arm=free", "run.backend=auto"))
       for s in ("shape", "goal", "greedy")},
}
# learners beyond the paper on the paper's tasks, at the same rollouts (and the paper's PI²
# without its reuse of trials, Sec. IV-D a): name -> (label, overrides, base experiments)
LEARNER_BASES = ("grasp_x", "grasp_y", "pickplace_up_sequence")
LEARNERS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "pibb": ("PI^BB", ("learner.weighting=pibb",), LEARNER_BASES),
    "pibb_cma": ("PI^BB-CMA (diagonal)", ("learner.weighting=pibb", "learner.covariance=diagonal",
                                          "learner.covariance_rate=0.3"), LEARNER_BASES),
    "cma_es": ("CMA-ES (evosax)", ("learner.optimizer=cma_es", "learner.reuse=none", "learner.n_reuse=0"),
               LEARNER_BASES),
    "no_reuse": ("PI², no reuse of trials", ("learner.reuse=none", "learner.n_reuse=0"), ("pickplace_up_sequence",)),
    # the self-setting learner: no Sigma_init from the paper for the shapes (the goals keep
    # theirs); pick-and-place's task offers no trajectory for the DMP scale
    "pibb_csa": ("PI^BB-CSA (self-setting: shape σ₀ from the DMP)",
                 ("learner.weighting=pibb", "learner.covariance=csa", "learner.covariance_rate=0.3",
                  "exploration.shape_scale=dmp", "exploration.shape_noise=[1.0,1.0,1.0]"), ("grasp_x", "grasp_y")),
}
EXPERIMENTS.update({
    f"{b}_{name}": EXPERIMENTS[b]._replace(group="learners", paper=f"{EXPERIMENTS[b].paper}, learner {label}",
                                         overrides=(*EXPERIMENTS[b].overrides, *ov), base=b,
                                         changes=(f"learner {label} instead of PI²",))
    for name, (label, ov, bases) in LEARNERS.items() for b in bases})
# the pick-and-place experiments above name the free hand (env.arm=free), with which their
# committed records were trained; this group runs them again with the hand on the WAM-like
# arm (envs/assets/wam.xml), which the configs now carry by default. The published records of
# this group were trained on an earlier arm law (a Cartesian PD at the palm through J^T) whose
# palm force bound had to be raised from the free hand's 40 N to 150 N; the override stays so
# that their recorded commands are the ones that trained them. The arm's current controller
# (envs/arm_control.py) has no palm force bound: env.arm_max_force acts on the free hand only.
ARM_SUFFIX = "_wam"
ARM_OVERRIDES = ("env.arm=wam", "env.arm_max_force=150")
PICKPLACE_NAMES = tuple(n for n, e in EXPERIMENTS.items() if e.group in ("pickplace", "strategies"))
EXPERIMENTS.update({
    f"{n}{ARM_SUFFIX}": EXPERIMENTS[n]._replace(group="arm", paper=f"{EXPERIMENTS[n].paper}, on the WAM arm",
                                              overrides=(*EXPERIMENTS[n].overrides, *ARM_OVERRIDES), base=n)
    for n in PICKPLACE_NAMES})
GROUPS = ("grasp", "pickplace", "strategies", "learners", "arm")
PAPER_GROUPS = ("grasp", "pickplace", "strategies")  # what runs when no --only is given
STRATEGIES = ("shape", "goal", "greedy", "sequence")
# --laptop: both grasp axes and pick-and-place moving up, the configs' settings, few sessions
LAPTOP = dict(names=("grasp_x", "grasp_y", "pickplace_up_sequence"), sessions=5,
              overrides=("run.backend=native", "run.plots=false"))


def analysis_group(name: str) -> str:
    """``grasp`` or ``pickplace``: how experiment ``name``'s run is analysed."""
    e = EXPERIMENTS[name]
    group = EXPERIMENTS[e.base].group if e.base else e.group
    return "grasp" if group == "grasp" else "pickplace"


def select(only: str | None) -> list[str]:
    """Experiment names picked by ``--only`` (comma-separated names or groups; None: the
    paper's experiments, :data:`PAPER_GROUPS`; the groups ``learners`` and ``arm`` run when named).

    Raises:
        ValueError: an unknown name, naming it and the known ones.
    """
    if only is None:
        return [n for n, e in EXPERIMENTS.items() if e.group in PAPER_GROUPS]
    items = [s.strip() for s in only.split(",") if s.strip()]
    bad = [s for s in items if s not in EXPERIMENTS and s not in GROUPS]
    if bad or not items:
        raise ValueError(f"--only: unknown {', '.join(bad) or repr(only)} (experiments: {', '.join(EXPERIMENTS)}; "
                         f"groups: {', '.join(GROUPS)})")
    groups = {"pickplace_up_sequence": {"pickplace", "strategies"}}
    return [n for n, e in EXPERIMENTS.items() if n in items or groups.get(n, {e.group}) & set(items)]
