"""A C MuJoCo worker process of :class:`envs.workers.Pool`: reads the engine's import path
and the task's config, then chunks of trials, from stdin and writes their results, pickled,
to the file descriptor it is given (the process's original stdout), until stdin closes."""

import os
import signal
import sys


def main(fd: int) -> None:
    """Serve requests; results go to ``fd`` (stdout was pointed at /dev/null before any
    import, so nothing a library prints lands in the results stream)."""
    out = os.fdopen(fd, "wb")
    for s in (signal.SIGINT, signal.SIGTERM):  # the parent stops between updates
        signal.signal(s, signal.SIG_IGN)
    import importlib
    import pickle

    inp = sys.stdin.buffer
    spec, config = pickle.load(inp)
    module, name = spec.split(":")
    engine = getattr(importlib.import_module(module), name).from_config(config)
    while True:
        try:
            arrays = pickle.load(inp)
        except EOFError:
            return
        try:
            result = tuple(engine.simulate(*arrays))
        except Exception as e:  # noqa: BLE001 - handed to the parent, which raises it
            result = RuntimeError(f"C MuJoCo worker: {type(e).__name__}: {e}")
        pickle.dump(result, out, protocol=pickle.HIGHEST_PROTOCOL)
        out.flush()
