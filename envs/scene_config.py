"""The settings both scenes share: :class:`SceneConfig`, the base of ``GraspConfig`` and
``PickPlaceConfig``.

One definition of the physics (time step, solver, MJX implementation), DMP (time step,
kernels, forcing-term scaling), arm (force and torque bounds) and blow-up fields, so the two
tasks cannot drift apart in what these names mean or in their defaults. Fields are flat: a
config sets them as ``env.<field>`` next to the task's own fields. Strict as every config
(:mod:`pi2jax.strict`): an unknown key or a value outside its range is an error that names
the field and the value; enumerations are ``Literal`` types.

No MuJoCo here (a config is read before anything is simulated); :meth:`SceneConfig.dmp_config`
builds the task's :class:`pi2jax.dmp.DmpConfig`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from pi2jax import dmp, strict

__all__ = ["SceneConfig", "ARM_MAX_FORCE", "ARM_MAX_TORQUE", "ARMS", "DMP_SCALINGS", "IMPLS", "WARP_GRAPHS"]

ARM_MAX_FORCE = 40.0  # N, the order of a Barrett WAM's end-effector force (envs/hand.py)
ARM_MAX_TORQUE = 5.0  # N m
DMP_SCALINGS = ("amplitude", "none")
IMPLS = ("auto", "jax", "warp")
WARP_GRAPHS = ("auto", "none", "jax", "warp")
ARMS = ("free", "wam")


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Fields every scene has (strict: unknown keys are errors).

    Attributes:
        dmp_dt: DMP time step (s); one control update per step.
        n_basis: B, kernels per DMP dimension.
        dmp_scaling: ``amplitude``: the forcing term is multiplied by ``(g - x0)`` as Eq. 2
            of the paper writes it; ``none``: unscaled forcing term (a dimension that starts
            and ends at the same value can still be shaped).
        substeps: physics steps per DMP step (physics time step = dmp_dt / substeps).
        solver_iterations: Newton iterations of the constraint solver.
        ls_iterations: line-search iterations of the constraint solver.
        impl: the MJX implementation ``mjx.put_model`` is given: ``jax`` (any device),
            ``warp`` (MuJoCo Warp: NVIDIA GPUs, or Warp's CPU device; needs the ``warp-lang``
            package, the ``warp`` extra; ``envs/mjx_warp.py``) or ``auto``: Warp on a GPU
            where ``warp-lang`` is installed, for a scene whose Warp training was measured
            to be faster there with the same results (the grasp; docs/gpu.md), else JAX
            (:func:`envs.mjx_lazy.resolve_impl`). The C MuJoCo engine ignores it.
        warp_graph: CUDA graph capture of Warp's calls (``env.impl=warp``): ``auto`` (Warp's
            own on a GPU, about 27x faster there than none for the grasp; JAX's on the CPU),
            ``none`` (kernels launched one by one: the fallback if Warp's capture fails
            inside XLA's callback with "unknown stream"), ``jax`` (XLA's command buffers) or
            ``warp`` (Warp captures and replays a graph per call; GPU only).
        arm: what carries the hand: ``free`` (a free body moved by the bounded wrench at the
            palm; it reaches any pose) or ``wam`` (the wrist of a 7-DOF Barrett WAM-like arm,
            ``envs/assets/wam.xml``, driven by the paper's controller,
            ``envs/arm_control.py``; the joints' ranges bound the workspace).
        arm_max_force: bound on the norm of the free hand's force (N), ``envs/hand.py``
            (the WAM's effort is bounded by its joint torque limits).
        arm_max_torque: bound on the norm of the free hand's torque (N m).
        contact_dist: a finger touches the object when a contact distance is below this (m).
        blowup_dist: the trial blew up when the object ends farther than this from its start (m).
        max_qpos: ... or when any |qpos| exceeds this (m, or the unit of the joint).
        max_speed: ... or when any |qvel| exceeds this (m/s, rad/s); normal trials stay below ~20.
    """

    dmp_dt: float = 0.01
    n_basis: int = 20
    dmp_scaling: Literal["amplitude", "none"] = "amplitude"
    substeps: int = 2
    solver_iterations: int = 4
    ls_iterations: int = 8
    impl: Literal["auto", "jax", "warp"] = "auto"
    warp_graph: Literal["auto", "none", "jax", "warp"] = "auto"
    arm: Literal["free", "wam"] = "free"
    arm_max_force: float = ARM_MAX_FORCE
    arm_max_torque: float = ARM_MAX_TORQUE
    contact_dist: float = 1e-3
    blowup_dist: float = 1.0
    max_qpos: float = 1e3
    max_speed: float = 100.0

    def __post_init__(self):
        # strict.from_dict checks the Literal types; a config built in code is checked here
        for name, allowed in (("dmp_scaling", DMP_SCALINGS), ("impl", IMPLS), ("arm", ARMS),
                              ("warp_graph", WARP_GRAPHS)):
            if getattr(self, name) not in allowed:
                raise strict.ConfigError(f"env.{name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        for name in ("dmp_dt", "arm_max_force", "arm_max_torque", "contact_dist", "blowup_dist",
                     "max_qpos", "max_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 and not math.isnan(v)):
                raise strict.ConfigError(f"env.{name} must be > 0, got {v!r}")
        for name in ("substeps", "n_basis", "solver_iterations", "ls_iterations"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise strict.ConfigError(f"env.{name} must be a positive int, got {v!r}")

    @property
    def timestep(self) -> float:
        """Physics time step in seconds."""
        return self.dmp_dt / self.substeps

    def dmp_config(self, n_dims: int, duration: float) -> dmp.DmpConfig:
        """The DMP settings of this scene: ``n_dims`` dims of ``duration`` seconds."""
        return dmp.DmpConfig(n_dims=n_dims, n_basis=self.n_basis, duration=duration, dt=self.dmp_dt,
                             scaling=self.dmp_scaling)
