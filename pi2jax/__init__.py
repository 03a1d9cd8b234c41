"""pi2jax: PI², goal learning and PI²SEQ for sequences of Dynamic Movement Primitives in JAX.

Modules:
    dmp: Dynamic Movement Primitives (Eq. 1-4, 12-13, 25), fitting from demonstrations.
    pi2: the PI² equations (Eq. 7-11 shape, 14-16 goal, 17-22 subgoals).
    exploration: noise magnitudes, decay, reuse of best trials, importance mixing.
    types: Policy, Rollout and the Task protocol (what environments depend on).
    learner: learner state and pure init / ask / tell (tell as named steps), step; the
        config is a pytree (jit it, vmap its hyperparameters), tell_with_metrics.
    tasks: finding tasks by name (entry points ``pi2jax.tasks``), physics-free toy tasks.
"""

import os as _os

# XLA's concurrency-optimised CPU scheduler hangs (all threads idle, the result never ready)
# on the batched MJX rollouts here once a batch reaches a few hundred trials (seen with
# jax 0.10.2: grasp, 10 sessions x 5 motions x 5 positions). Turn it off unless the user set
# it; this only takes effect if pi2jax is imported before JAX runs its first computation.
if "xla_cpu_enable_concurrency_optimized_scheduler" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (
        _os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_concurrency_optimized_scheduler=false"
    ).strip()


def _jaxlib_version() -> str:
    try:
        from importlib.metadata import version

        return version("jaxlib")
    except Exception:  # noqa: BLE001  (not installed as a distribution: leave XLA's defaults)
        return ""


# XLA's CPU fusion emitters (the default of jaxlib 0.10) compile the MJX programs here
# 11-38 % slower than XLA's older emitters, and run some far slower: MJX's forward
# kinematics of the 7-joint arm (env.arm=wam) took 14.8 ms a call against 0.8 ms, its
# pick-and-place rollout 59 s against 0.65 s (jaxlib 0.10.2; bench/bench_xla_flags.py,
# docs/benchmarks.md). Turn them off on the jaxlib line this was measured with (later lines
# may not know the flag, and XLA refuses unknown flags), unless the user set the flag.
# Float32 results differ from the fusion emitters' in the last bits (another operation order).
if _jaxlib_version().startswith("0.10.") and "xla_cpu_use_fusion_emitters" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

from pi2jax import dmp, exploration, learner, pi2, strict, tasks, types  # noqa: E402
from pi2jax.exploration import Noise, Schedule  # noqa: E402
from pi2jax.learner import (  # noqa: E402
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
from pi2jax.types import Policy, Rollout, Task  # noqa: E402

__all__ = [
    "dmp",
    "exploration",
    "learner",
    "pi2",
    "strict",
    "tasks",
    "types",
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
