#!/usr/bin/env python
"""Whole-process time of ``train.py`` on a config, cold (empty compilation cache) and warm
(the same config again), and how many programs each run compiled.

A program compiled is one that JAX's persistent cache (``run.cache_dir``) did not serve: the
"cache miss" lines of ``jax._src.compiler``'s debug log (``JAX_DEBUG_LOG_MODULES``), which
also count the programs JAX compiles but never stores (those holding a host callback), so
the warm run's count shows whether a second run of the same config compiles anything. Each
run is a fresh process with its own run directory; the cache lives in a temporary
directory unless ``--cache-dir`` is given.

    python bench/bench_startup.py                                  # the toy config, 3 repeats
    python bench/bench_startup.py configs/grasp_x.yaml --repeats 1  # the quick start

Targets on a 2-core CPU (printed beside the figures): ``configs/test_viapoint.yaml``
<= 3 s; the quick start ``configs/grasp_x.yaml`` <= 60 s cold and <= 20 s warm.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGETS = {  # config: (cold s, warm s); None: no target
    "test_viapoint.yaml": (None, 3.0),
    "grasp_x.yaml": (60.0, 20.0),
}


MISS = "PERSISTENT COMPILATION CACHE MISS"  # jax._src.compiler's debug line for a program it compiles


def run_once(config: str, cache: str, out: str, overrides: list[str]) -> tuple[float, int]:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["JAX_DEBUG_LOG_MODULES"] = "jax._src.compiler"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, os.path.join(REPO, "train.py"), config, "--out-dir", out, "--quiet",
                           "--verbose", f"run.cache_dir={cache}", *overrides], cwd=REPO, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"train.py failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    return wall, (proc.stdout + proc.stderr).count(MISS)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", nargs="?", default=os.path.join(REPO, "configs", "test_viapoint.yaml"))
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.add_argument("--repeats", type=int, default=3, help="warm runs timed (after the cold one)")
    p.add_argument("--cache-dir", default=None, help="cache to use (default: a new temporary one, so run 1 is cold)")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pi2jax-bench-") as tmp:
        cache = a.cache_dir or os.path.join(tmp, "xla")
        cold, cold_n = run_once(a.config, cache, os.path.join(tmp, "run0"), a.overrides)
        warm = [run_once(a.config, cache, os.path.join(tmp, f"run{i + 1}"), a.overrides) for i in range(a.repeats)]
    times = [w for w, _ in warm]
    target = TARGETS.get(os.path.basename(a.config), (None, None))
    fmt = lambda t: "-" if t is None else f"<= {t:g} s"  # noqa: E731
    print(f"config: {os.path.relpath(a.config, REPO)} {' '.join(a.overrides)}".rstrip())
    print(f"{'run':<6} {'wall s (min / median / max)':<30} {'programs compiled':<18} target")
    print(f"{'cold':<6} {cold:<30.2f} {cold_n:<18d} {fmt(target[0])}")
    print(f"{'warm':<6} {f'{min(times):.2f} / {statistics.median(times):.2f} / {max(times):.2f}':<30} "
          f"{max(n for _, n in warm):<18d} {fmt(target[1])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
