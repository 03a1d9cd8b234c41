"""pi2jax: PI², goal learning and PI²SEQ for sequences of Dynamic Movement Primitives in JAX.

Modules:
    dmp: Dynamic Movement Primitives (Eq. 1-4, 12-13, 25), fitting from demonstrations.
    pi2: the PI² equations (Eq. 7-11 shape, 14-16 goal, 17-22 subgoals).
    exploration: noise magnitudes, decay, reuse of best trials, importance mixing.
    learner: learner state and pure init / ask / tell.
    tasks: task interface, registry, physics-free toy tasks.
"""

from pi2jax import dmp, exploration, learner, pi2, strict, tasks
from pi2jax.exploration import Noise
from pi2jax.learner import Costs, LearnerConfig, LearnerState, Policy, Samples, ask, expected_costs, init, tell

__all__ = [
    "dmp",
    "exploration",
    "learner",
    "pi2",
    "strict",
    "tasks",
    "Noise",
    "Costs",
    "LearnerConfig",
    "LearnerState",
    "Policy",
    "Samples",
    "ask",
    "expected_costs",
    "init",
    "tell",
]

__version__ = "0.1.0"
