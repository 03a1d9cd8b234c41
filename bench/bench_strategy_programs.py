"""Do experiments that differ only in the PI²SEQ strategy share one compiled update program?

Each strategy is measured in a fresh process (as ``train.py`` and ``scripts/reproduce_paper.py
--jobs`` run them), all with one persistent compilation cache in a new directory: the first
strategy compiles its update program, and a later one that lowers to the same program
loads it from the cache instead of compiling. Printed per strategy: trace + lower seconds,
compile seconds (a cache hit: load seconds), the program's fingerprint (sha256 of its
StableHLO text with JAX's numbering of private functions removed) and whether it equals the
first strategy's.

    python bench/bench_strategy_programs.py                                   # pick-and-place, MJX
    python bench/bench_strategy_programs.py --backend native                  # its C MuJoCo halves
    python bench/bench_strategy_programs.py --strategies sequence greedy --set run.n_sessions=5

On the native backend the update is two programs (ask + DMP, then the costs + tell); both
are measured.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def measure(config: str, strategy: str, backend: str, overrides: list[str]) -> dict:
    """One strategy in this process: lower and compile the trainer's update program(s)."""
    import dataclasses

    import jax

    from pi2jax import batch, compile_cache
    from pi2jax import config as config_lib

    compile_cache.enable(os.environ["PI2JAX_BENCH_CACHE"])
    exp = config_lib.build(config_lib.load(config, [f"learner.strategy={strategy}", f"run.backend={backend}",
                                                    *overrides]))
    exp = exp._replace(config=dataclasses.replace(exp.config, run=dataclasses.replace(exp.config.run, backend=backend)))
    fns = batch.functions(exp)
    programs = fns.programs["update"]
    programs = programs if isinstance(programs, tuple) else (programs,)
    states = fns.init(0) if len(programs) > 1 else jax.eval_shape(fns.init, 0)
    args, out = (states, fns.contexts, fns.params), []
    for i, prog in enumerate(programs):
        t0 = time.perf_counter()
        low = prog.lower(*args)
        t1 = time.perf_counter()
        compiled = low.compile()
        t2 = time.perf_counter()
        text = re.sub(r"@([A-Za-z_][\w.]*?)_\d+\b", r"@\1", low.as_text())
        out.append(dict(lower_s=t1 - t0, compile_s=t2 - t1, sha=hashlib.sha256(text.encode()).hexdigest()[:16]))
        if i + 1 < len(programs):  # the native update's second half: (nxt, samples, a, host(a), contexts, params)
            samples, nxt, a = compiled(*args)
            stages = batch.native_stages(batch.backend_task(exp.task, backend))
            args = (nxt, samples, a, stages.host(jax.device_get(a)), fns.contexts, fns.params)
    return dict(strategy=strategy, backend=backend, programs=out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=os.path.join(REPO, "configs", "pickplace_up.yaml"))
    ap.add_argument("--strategies", nargs="+", default=["sequence", "greedy"])
    ap.add_argument("--backend", choices=("mjx", "native"), default="mjx")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides, e.g. run.n_sessions=5")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # a child process: measure this strategy
    a = ap.parse_args()
    if a.one:
        print(json.dumps(measure(a.config, a.one, a.backend, a.set)))
        return
    env = dict(os.environ, PI2JAX_BENCH_CACHE=tempfile.mkdtemp(prefix="pi2jax-strategies-"))
    rows = []
    for s in a.strategies:
        cmd = [sys.executable, os.path.abspath(__file__), "--one", s, "--config", a.config, "--backend", a.backend,
               "--set", *a.set]
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    first = rows[0]["programs"]
    print(f"{os.path.basename(a.config)}, backend {a.backend}, overrides {a.set or 'none'}; one fresh process per "
          f"strategy, one persistent compilation cache")
    print("| strategy | program | trace + lower s | compile s | fingerprint | same as the first |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        for i, p in enumerate(r["programs"]):
            same = "yes" if p["sha"] == first[i]["sha"] else "no"
            print(f"| {r['strategy']} | update[{i}] | {p['lower_s']:.2f} | {p['compile_s']:.2f} | {p['sha']} | {same} |")


if __name__ == "__main__":
    main()
