"""Learners as values: each constructor takes the learner settings and returns one
:class:`~pi2jax.learners.base.Learner` ``(init, ask, tell, default_params)``.

| constructor | file | what it is |
|---|---|---|
| :func:`pi2` | ``path_integral.py`` | PI² / PI²SEQ, the paper (per-step weighting, decaying exploration) |
| :func:`pibb` | ``path_integral.py`` | PI^BB (weights from each trial's total cost) |
| :func:`pi2_cma`, :func:`pibb_cma` | ``path_integral.py`` | the same with the covariance adapted (PI²-CMA) |
| :func:`pi2_csa`, :func:`pibb_csa` | ``path_integral.py`` | self-setting: the adapted covariance also scaled by cumulative step-size adaptation |
| :func:`pi2_levels`, :func:`pibb_levels` | ``path_integral.py`` | self-setting: the trials drawn at several exploration levels |
| :func:`cma`, :func:`sep_cma`, :func:`simple_es`, :func:`evosax_learner` | ``evosax_adapter.py`` | evosax strategies over the explored parameters |

:func:`from_config` maps a config's ``learner.optimizer``, ``learner.weighting`` and
``learner.covariance`` to its constructor through one table, :data:`TABLE`. A learner of
your own is a constructor ``cfg -> Learner`` in a file of your own; ``pi2jax.trainer.train(
config, learner=your_constructor)`` trains with it (``docs/learners.md`` shows one).
"""

from __future__ import annotations

from typing import Callable

from pi2jax.learner_types import LearnerConfig
from pi2jax.learners.base import (
    Costs,
    HasPolicy,
    Learner,
    Samples,
    TellMetrics,
    broadcast_noise,
    check_costs,
    expected_costs,
    policy_control_cost,
    total_costs,
)
from pi2jax.learners.evosax_adapter import EvosaxState, cma, evosax_learner, sep_cma, simple_es
from pi2jax.learners.path_integral import (
    Pi2Params,
    StrategyMask,
    pi2,
    pi2_cma,
    pi2_csa,
    pi2_levels,
    pibb,
    pibb_cma,
    pibb_csa,
    pibb_levels,
)

__all__ = [
    "Learner",
    "HasPolicy",
    "Samples",
    "Costs",
    "TellMetrics",
    "Pi2Params",
    "StrategyMask",
    "EvosaxState",
    "TABLE",
    "from_config",
    "pi2",
    "pibb",
    "pi2_cma",
    "pibb_cma",
    "pi2_csa",
    "pibb_csa",
    "pi2_levels",
    "pibb_levels",
    "cma",
    "sep_cma",
    "simple_es",
    "evosax_learner",
    "broadcast_noise",
    "check_costs",
    "expected_costs",
    "policy_control_cost",
    "total_costs",
]

Constructor = Callable[[LearnerConfig], Learner]

TABLE: dict[tuple[str, str, str], Constructor] = {
    ("pi2", "pi2", "decay"): pi2,
    ("pi2", "pibb", "decay"): pibb,
    ("pi2", "pi2", "diagonal"): pi2_cma,
    ("pi2", "pi2", "full"): pi2_cma,
    ("pi2", "pibb", "diagonal"): pibb_cma,
    ("pi2", "pibb", "full"): pibb_cma,
    ("pi2", "pi2", "csa"): pi2_csa,
    ("pi2", "pibb", "csa"): pibb_csa,
    ("pi2", "pi2", "levels"): pi2_levels,
    ("pi2", "pibb", "levels"): pibb_levels,
    ("cma_es", "pi2", "decay"): cma,
    ("sep_cma_es", "pi2", "decay"): sep_cma,
    ("simple_es", "pi2", "decay"): simple_es,
}
"""``(learner.optimizer, learner.weighting, learner.covariance)`` -> the constructor."""


def from_config(cfg: LearnerConfig) -> Learner:
    """The learner the settings name (:data:`TABLE`), built from them.

    Raises:
        ValueError: a combination with no learner (names the three fields).
    """
    key = (cfg.optimizer, cfg.weighting, cfg.covariance)
    if key not in TABLE:
        raise ValueError(f"no learner for optimizer={cfg.optimizer!r}, weighting={cfg.weighting!r}, "
                         f"covariance={cfg.covariance!r}; known: {sorted(TABLE)}")
    return TABLE[key](cfg)
