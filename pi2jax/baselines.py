"""The evosax baselines' helpers under their former module name: the search vector of a
policy (:func:`flatten` / :func:`unflatten`), the fitness (:func:`total_costs`) and the
strategy cache (:func:`strategy`). The learners are :mod:`pi2jax.learners.evosax_adapter`
(``pi2jax.learners.cma(cfg)``, ...).
"""

from pi2jax.learners.base import total_costs
from pi2jax.learners.evosax_adapter import EVOSAX_NAMES, flatten, strategy, unflatten

__all__ = ["EVOSAX_NAMES", "strategy", "flatten", "unflatten", "total_costs"]
