"""A C MuJoCo worker process of :class:`envs.grasp.native.NativeGrasp`: reads the task's
config, then chunks of trials, from stdin and writes their outcomes, pickled, to the file
descriptor it is given (the process's original stdout), until stdin closes."""

import os
import signal
import sys


def main(fd: int) -> None:
    """Serve requests; results go to ``fd`` (stdout was pointed at /dev/null before any
    import, so nothing a library prints lands in the results stream)."""
    out = os.fdopen(fd, "wb")
    for s in (signal.SIGINT, signal.SIGTERM):  # the parent stops between updates
        signal.signal(s, signal.SIG_IGN)
    import pickle

    from pi2jax_envs.grasp.env import GraspTask
    from pi2jax_envs.grasp.native import NativeGrasp

    inp = sys.stdin.buffer
    twin = NativeGrasp(GraspTask(pickle.load(inp)), workers=1)
    while True:
        try:
            x, xd, contexts = pickle.load(inp)
        except EOFError:
            return
        try:
            result = tuple(twin.outcomes(x, xd, contexts))
        except Exception as e:  # noqa: BLE001 - handed to the parent, which raises it
            result = RuntimeError(f"C MuJoCo worker: {type(e).__name__}: {e}")
        pickle.dump(result, out, protocol=pickle.HIGHEST_PROTOCOL)
        out.flush()

