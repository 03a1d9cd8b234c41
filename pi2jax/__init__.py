"""pi2jax: PI², goal learning and PI²SEQ for sequences of Dynamic Movement Primitives in JAX.

Modules:
    dmp: Dynamic Movement Primitives (Eq. 1-4, 12-13, 25), fitting from demonstrations.
    pi2: the PI² equations (Eq. 7-11 shape, 14-16 goal, 17-22 subgoals).
    exploration: noise magnitudes, decay, reuse of best trials, importance mixing.
    types: Policy, Rollout and the Task protocol (what environments depend on).
    learners: learners as values, ``Learner(init, ask, tell, default_params)``: PI²,
        PI^BB, PI²-CMA, evosax strategies, one table from the config (``from_config``).
    learner: the config's learner called with the config (init / ask / tell, step,
        tell_with_metrics); the config is a pytree (jit it, vmap its hyperparameters).
    tasks: finding tasks by name (entry points ``pi2jax.tasks``), physics-free toy tasks.
    xla_flags: the XLA flags pi2jax recommends on the CPU. ``import pi2jax`` leaves
        ``XLA_FLAGS`` alone; the command line applies them, and so can you, before your first
        JAX computation: ``pi2jax.xla_flags.apply()`` (it never changes a flag you set).
        Without them XLA's CPU scheduler can hang on batched MJX rollouts of a few hundred
        trials, and on jaxlib 0.10 the MJX programs compile 11-38 % slower.
"""

from pi2jax import dmp, exploration, learner, learners, pi2, strict, tasks, types, xla_flags
from pi2jax.exploration import Noise, Schedule
from pi2jax.learner import (
    Costs,
    LearnerConfig,
    LearnerState,
    Samples,
    TellMetrics,
    ask,
    expected_costs,
    init,
    step,
    tell,
    tell_with_metrics,
)
from pi2jax.types import Policy, Rollout, Task

__all__ = [
    "dmp",
    "exploration",
    "learner",
    "learners",
    "pi2",
    "strict",
    "tasks",
    "types",
    "xla_flags",
    "Noise",
    "Schedule",
    "TellMetrics",
    "Costs",
    "LearnerConfig",
    "LearnerState",
    "Policy",
    "Rollout",
    "Samples",
    "Task",
    "ask",
    "expected_costs",
    "init",
    "step",
    "tell",
    "tell_with_metrics",
]

__version__ = "0.1.0"

# Training entry points (config, trainer, checkpoint, plots) load lazily: they pull in
# orbax-checkpoint and matplotlib, which plain ``import pi2jax`` should not pay for.
_LAZY = {
    "config": ("pi2jax.config", None),
    "trainer": ("pi2jax.trainer", None),
    "checkpoint": ("pi2jax.checkpoint", None),
    "plots": ("pi2jax.plots", None),
    "batch": ("pi2jax.batch", None),
    "run_dir": ("pi2jax.run_dir", None),
    "evaluate": ("pi2jax.evaluate", None),
    "render": ("pi2jax.render", None),
    "stats": ("pi2jax.stats", None),
    "report": ("pi2jax.report", None),
    "load_run": ("pi2jax.evaluate", "load_run"),
    "evaluate_run": ("pi2jax.evaluate", "evaluate_run"),
    "ExperimentConfig": ("pi2jax.config", "ExperimentConfig"),
    "load_config": ("pi2jax.config", "load"),
    "ConfigError": ("pi2jax.strict", "ConfigError"),
    "train": ("pi2jax.trainer", "train"),
    "train_group": ("pi2jax.trainer", "train_group"),
    "load_history": ("pi2jax.trainer", "load_history"),
    "Checkpoints": ("pi2jax.checkpoint", "Checkpoints"),
}
__all__ += list(_LAZY)


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module 'pi2jax' has no attribute {name!r}")
    import importlib

    module, attr = _LAZY[name]
    mod = importlib.import_module(module)
    return mod if attr is None else getattr(mod, attr)
