"""Worker processes for the C MuJoCo engines: a batch of trials shared out over the cores.

``mj_step`` releases the GIL, but the NumPy work between steps does not, so threads scale
poorly; a :class:`Pool` keeps one process per core (:func:`native_workers`), each running its
own copy of an engine (``engine.simulate(*arrays)``) on its chunk of the trials. A worker is
started with the engine's import path and the task's config (:mod:`envs._worker`), reads
chunks from its stdin and writes results to its stdout, pickled; it ignores SIGINT / SIGTERM
(the trainer stops between updates, after the batch in flight) and ends when its stdin
closes, also when the parent is killed.

Axis letters: ``N`` trials.
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["Pool", "native_workers"]


def native_workers() -> int:
    """Workers for C MuJoCo batches: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class _Worker:
    """One worker process serving ``engine`` (``"module:Class"``) built from ``config``."""

    def __init__(self, engine: str, config: Any):
        env = dict(os.environ, JAX_PLATFORMS="cpu")  # the worker never takes an accelerator
        # stdout is the results stream: it is moved aside before anything is imported, and
        # what libraries print there is dropped
        boot = (f"import os; fd = os.dup(1); os.dup2(os.open(os.devnull, os.O_WRONLY), 1); "
                f"from {__package__} import _worker; _worker.main(fd)")
        self.proc = subprocess.Popen([sys.executable, "-c", boot], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env)
        pickle.dump((engine, config), self.proc.stdin)
        self.proc.stdin.flush()

    def submit(self, arrays: Sequence[np.ndarray]) -> None:
        pickle.dump(tuple(arrays), self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        self.proc.stdin.flush()

    def result(self) -> tuple:
        try:
            out = pickle.load(self.proc.stdout)
        except EOFError:
            raise RuntimeError(f"a C MuJoCo worker ended (exit status {self.proc.wait()})") from None
        if isinstance(out, BaseException):
            raise out
        return out

    def close(self) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()


class Pool:
    """Worker processes of one engine, started on first use.

    Args:
        engine: ``"module:Class"`` of the engine; the worker builds ``Class.from_config(config)``.
        config: the task's config (picklable).
        workers: processes (default :func:`native_workers`); 1 simulates in-process only.
    """

    MIN_PER_WORKER = 4  # smaller batches are simulated in-process
    _running: list["Pool"] = []  # pools with live processes (at most one: see start)

    def __init__(self, engine: str, config: Any, workers: int | None = None):
        self.engine, self.config = engine, config
        self.workers = workers or native_workers()
        self._procs: list[_Worker] = []

    def start(self) -> None:
        """Start the worker processes (once; each boots in the background).

        Another pool's processes are ended first: each pool uses every core, and an idle
        one only holds memory (a process per core, each with its model), which a process
        that trains one experiment after another (``scripts/reproduce_paper.py``) would
        otherwise pile up. An ended pool starts again when it is next used."""
        if not self._procs and self.workers > 1:
            for other in [p for p in Pool._running if p is not self]:
                other.close()
            self._procs = [_Worker(self.engine, self.config) for _ in range(self.workers)]
            Pool._running.append(self)
            atexit.register(self.close)

    def close(self) -> None:
        """End the worker processes (they are started again when needed)."""
        if self in Pool._running:
            Pool._running.remove(self)
        procs, self._procs = self._procs, []
        for w in procs:
            w.close()

    def run(self, simulate: Callable, arrays: Sequence[np.ndarray], result_type: Callable):
        """``simulate(*arrays)`` of N trials ([N, ...] each), split over the workers when
        N is at least ``2 * MIN_PER_WORKER``; the chunks' results (``result_type`` of
        [n, ...] fields) concatenated in order."""
        n = len(arrays[0])
        k = min(self.workers, n // self.MIN_PER_WORKER)
        if k < 2:
            return simulate(*arrays)
        self.start()
        chunks = np.array_split(np.arange(n), k)
        for w, idx in zip(self._procs, chunks):
            w.submit([a[idx] for a in arrays])
        parts = [w.result() for w, _ in zip(self._procs, chunks)]
        return result_type(*(np.concatenate(f) for f in zip(*parts)))
