"""How long the trainer's programs take to trace and lower (host-side: the same on a CPU as
on a GPU node's host), for one experiment and for a batch of experiments.

Per config and program (``evaluate``, ``update``, ``update_evaluating``): the seconds of
``jax.jit(...).trace`` and of ``.lower()``, the number of equations of the traced jaxpr, and
the same for a batch of experiments (``--group KEY=V1,V2,...``: the programs of
:func:`pi2jax.batch.group_functions`, e.g. the four PI²SEQ strategies). Nothing is compiled.
A Markdown table is printed last.

    python bench/bench_trace.py configs/grasp_x.yaml configs/pickplace_up.yaml
    python bench/bench_trace.py configs/pickplace_up.yaml --programs update \\
        --group learner.strategy=sequence,shape,goal,greedy
"""

from __future__ import annotations

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _timed(f, *args) -> tuple[float, float, int]:
    t0 = time.perf_counter()
    traced = f.trace(*args)
    t1 = time.perf_counter()
    traced.lower()
    return t1 - t0, time.perf_counter() - t1, len(traced.jaxpr.eqns)


def one(config: str, programs: list[str], overrides: list[str]) -> list[tuple]:
    """(config, program, E, trace s, lower s, equations) of one experiment's programs."""
    from pi2jax import batch
    from pi2jax import config as config_lib

    exp = config_lib.build(config_lib.load(config, ["run.backend=mjx", *overrides]))
    fns = batch.functions(exp)
    states = fns.init(exp.config.run.seed)
    rows = []
    for name in programs:
        tr, lo, n = _timed(fns.programs[name], states, fns.contexts, fns.params)
        rows.append((os.path.basename(config), name, 1, tr, lo, n))
        print(f"{rows[-1][0]} {name}: trace {tr:.2f} s, lower {lo:.2f} s, {n} equations", flush=True)
    return rows


def group(config: str, programs: list[str], key: str, values: list[str], overrides: list[str]) -> list[tuple]:
    """The same for the batch of experiments ``key`` = each of ``values``."""
    import jax
    import jax.numpy as jnp

    from pi2jax import batch
    from pi2jax import config as config_lib

    exps = [config_lib.build(config_lib.load(config, ["run.backend=mjx", *overrides, f"{key}={v}"])) for v in values]
    why = batch.group_mismatch(exps)
    if why:
        raise SystemExit("bench_trace.py: these configs cannot share a batch: " + "; ".join(why))
    members = [batch.functions(e) for e in exps]
    stack = lambda *xs: jnp.stack([jnp.asarray(x) for x in xs])  # noqa: E731
    contexts = jax.tree.map(stack, *[m.contexts for m in members])
    params = jax.tree.map(stack, *[m.params for m in members])
    states = jax.tree.map(stack, *[m.init(e.config.run.seed) for m, e in zip(members, exps)])
    bodies = members[0].grouped()
    rows = []
    for name in programs:
        tr, lo, n = _timed(jax.jit(bodies[name]), states, contexts, params)
        rows.append((os.path.basename(config), name, len(exps), tr, lo, n))
        print(f"{rows[-1][0]} {name}, {len(exps)} experiments: trace {tr:.2f} s, lower {lo:.2f} s, {n} equations",
              flush=True)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("configs", nargs="+")
    p.add_argument("--programs", nargs="+", default=["evaluate", "update"],
                   choices=["evaluate", "update", "update_evaluating"])
    p.add_argument("--group", default=None, help="KEY=V1,V2,...: also a batch of these experiments")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides of every run")
    a = p.parse_args(argv)
    sys.path.insert(0, REPO)
    import jax

    rows = []
    for config in a.configs:
        rows += one(config, a.programs, a.set)
        if a.group:
            key, _, vals = a.group.partition("=")
            rows += group(config, a.programs, key, vals.split(","), a.set)
    print(f"\nTrace and lower ({jax.devices()[0].platform}, jax {jax.__version__}):")
    print("| config | program | experiments | trace s | lower s | jaxpr equations |")
    print("|---|---|---|---|---|---|")
    for c, name, e, tr, lo, n in rows:
        print(f"| {c} | {name} | {e} | {tr:.2f} | {lo:.2f} | {n} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
