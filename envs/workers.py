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

__all__ = ["Pool", "PoolEngine", "NativeEngineOwner", "native_workers", "over_leading"]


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


class PoolEngine:
    """The base of a scene's C MuJoCo engine: the scene, and a :class:`Pool` of worker
    processes that each build the same engine in-process (:meth:`from_config`) and run its
    :meth:`simulate` on their chunks of a batch.

    A subclass sets ``scene_type`` (the scene class, built from the task's config) and
    defines ``simulate(*arrays)`` (N trials in this process, [N, ...] arrays in, a NamedTuple
    of [N, ...] fields out); :meth:`run` shares a batch out over the workers.

    Args:
        scene: the scene (a task's is ``task.scene``).
        workers: worker processes (default :func:`native_workers`); 1 simulates in-process.
    """

    scene_type: type

    def __init__(self, scene, workers: int | None = None):
        self.scene = scene
        self.pool = Pool(f"{type(self).__module__}:{type(self).__qualname__}", scene.config, workers)

    @classmethod
    def from_config(cls, config):
        """The in-process engine of a worker (:mod:`envs._worker`)."""
        return cls(cls.scene_type(config), workers=1)

    @property
    def workers(self) -> int:
        return self.pool.workers

    def start(self) -> None:
        """Start the worker processes (once; each boots in the background)."""
        self.pool.start()

    def close(self) -> None:
        """End the worker processes (they are started again when needed)."""
        self.pool.close()

    def run(self, arrays: Sequence[np.ndarray], result_type: Callable):
        """:meth:`simulate` of the N trials of ``arrays`` ([N, ...] each), over the workers."""
        return self.pool.run(self.simulate, arrays, result_type)

    def simulate(self, *arrays):  # pragma: no cover - every engine defines it
        raise NotImplementedError


class NativeEngineOwner:
    """For a task class: its C MuJoCo engine (``native``, a :class:`PoolEngine` of the class
    ``native_engine``), made from ``self.scene`` on first use, so that a run in MJX never
    starts the worker processes."""

    native_engine: type
    _native = None

    @property
    def native(self):
        """The C MuJoCo engine, made on first use."""
        if self._native is None:
            self._native = self.native_engine(self.scene)
        return self._native


def over_leading(simulate: Callable, arrays: Sequence, trailing: int):
    """``simulate(*arrays)`` of a batch with any leading axes (vmapped over contexts, trials,
    sessions: the host side of a ``jax.pure_callback``): the leading axes of ``arrays[0]``
    (all but its last ``trailing``) flattened to N and restored on every field of the result,
    which is cast to the dtype of ``arrays[0]`` (bools stay bool)."""
    first = np.asarray(arrays[0])
    lead = first.shape[:first.ndim - trailing]
    n = int(np.prod(lead, dtype=int))
    flat = [np.reshape(np.asarray(a), (n,) + np.shape(a)[len(lead):]) for a in arrays]
    out = simulate(*flat)
    cast = lambda a: np.reshape(a, lead + a.shape[1:]).astype(bool if a.dtype == bool else first.dtype)  # noqa: E731
    return type(out)(*(cast(a) for a in out))
