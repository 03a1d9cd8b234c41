#!/usr/bin/env python
"""XLA's CPU code generators against each other on the MJX rollouts: trace + lower, compile
and run seconds of one jitted, vmapped rollout (the initial policy and 3 draws of its
exploration noise, as the engines' parity tests use), and MJX's forward kinematics alone,
each in a fresh process per XLA_FLAGS variant.

Each process applies the flags pi2jax recommends (``pi2jax.xla_flags.apply()``, as the
command line does), which turn XLA's CPU fusion emitters off on jaxlib 0.10; a variant that
names ``--xla_cpu_use_fusion_emitters`` itself wins (``apply`` never changes a flag that is
set), so the table compares the two settings with everything else equal.

    python bench/bench_xla_flags.py                                     # test-mode grasp, pick-and-place, the arm
    python bench/bench_xla_flags.py --configs test_grasp --variants "" "--xla_backend_optimization_level=0"
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHILD = r"""
import json, sys, time
sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
from pi2jax import xla_flags; xla_flags.apply()  # pi2jax's flags the variant does not set
import jax, numpy as np
from pi2jax import config as config_lib
from toyrun import perturbed_policies
cfg, overrides = {cfg!r}, {overrides!r}
exp = config_lib.build(config_lib.load(f"{repo}/configs/{{cfg}}.yaml", overrides))
task = exp.task
pols = perturbed_policies(exp, 3)
f = jax.jit(jax.vmap(task.rollout, in_axes=(0, None)))
t0 = time.perf_counter(); lowered = f.lower(pols, task.contexts[0])
t1 = time.perf_counter(); compiled = lowered.compile()
t2 = time.perf_counter(); jax.block_until_ready(compiled(pols, task.contexts[0]))
t3 = time.perf_counter(); r = compiled(pols, task.contexts[0]); jax.block_until_ready(r)
t4 = time.perf_counter()
from mujoco.mjx._src import smooth
kin = jax.jit(lambda d: smooth.kinematics(task.mjx_model, d))
jax.block_until_ready(kin(task._data0))
t5 = time.perf_counter()
for _ in range(20):
    out = kin(task._data0)
jax.block_until_ready(out)
kin_ms = (time.perf_counter() - t5) / 20 * 1e3
import os
print(json.dumps(dict(lower=t1 - t0, compile=t2 - t1, run=t4 - t3, kinematics_ms=kin_ms,
                      xla_flags=os.environ.get("XLA_FLAGS", ""),
                      cost=[float(c) for c in np.asarray(r.terminal).reshape(len(r.terminal), -1).sum(-1)])))
"""


def measure(cfg: str, overrides: list[str], variant: str) -> dict:
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=variant)
    code = CHILD.format(repo=REPO, tests=os.path.join(REPO, "tests"), cfg=cfg, overrides=overrides)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode or not lines:
        raise RuntimeError(f"{cfg} {overrides} with XLA_FLAGS={variant!r} failed:\n{out.stderr[-2000:]}")
    return json.loads(lines[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--configs", nargs="+", default=["test_grasp", "test_pickplace", "test_pickplace:env.arm=wam"],
                   help="configs/NAME.yaml, optionally NAME:override,override")
    p.add_argument("--variants", nargs="+", default=["--xla_cpu_use_fusion_emitters=true",
                                                      "--xla_cpu_use_fusion_emitters=false"],
                   help="XLA_FLAGS of each process (pi2jax.xla_flags.apply() adds what they do not set)")
    a = p.parse_args(argv)
    rows = []
    for spec in a.configs:
        cfg, _, over = spec.partition(":")
        overrides = [o for o in over.split(",") if o]
        for v in a.variants:
            r = measure(cfg, overrides, v)
            rows.append((spec, v or "(pi2jax's defaults)", r))
            print(f"{spec} {v!r}: {json.dumps(r)}", flush=True)
    print("\n| config | XLA_FLAGS | trace + lower s | compile s | run s (4 trials) | mjx kinematics ms | terminal costs |")
    print("|---|---|---|---|---|---|---|")
    for spec, v, r in rows:
        costs = ", ".join(f"{c:.4f}" for c in r["cost"])
        print(f"| {spec} | `{v}` | {r['lower']:.1f} | {r['compile']:.1f} | {r['run']:.2f} | "
              f"{r['kinematics_ms']:.2f} | {costs} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
