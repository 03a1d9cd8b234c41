"""SIGINT / SIGTERM during a run: stop at the next step, after saving what can be saved.

:class:`Signals` is held for the whole run (start-up, loop, finish): a signal only sets a
flag, which the run checks between its steps (:meth:`Signals.stop_if_signalled`) and turns
into :class:`Interrupted`; a second signal acts at once, with the handler that was there
before (restored on exit, whatever it was: default, ``SIG_IGN`` under ``nohup``, ...).
"""

from __future__ import annotations

import signal
import threading
from typing import Any

__all__ = ["Interrupted", "Signals"]


class Interrupted(Exception):
    """Training stopped by a signal.

    Attributes:
        signum: the signal.
        update: the update count of the checkpoint saved, or None if stopped before the
            first one (``--resume`` or ``--overwrite`` then starts the run again).
    """

    def __init__(self, signum: int, update: int | None):
        name = signal.Signals(signum).name
        if update is None:
            msg = f"stopped by {name} before the first checkpoint (--resume or --overwrite starts the run again)"
        else:
            msg = f"stopped by {name} at update {update} (checkpoint saved)"
        super().__init__(msg)
        self.signum = signum
        self.update = update


class Signals:
    """SIGINT / SIGTERM set a flag, checked between the steps of a run; a second one acts at
    once with the handler found on entry, which is restored on exit."""

    def __init__(self, enabled: bool):
        self.signum: int | None = None
        self._old: dict[int, Any] = {}
        self._enabled = enabled and threading.current_thread() is threading.main_thread()

    def _handle(self, signum, frame):
        self.signum = signum
        signal.signal(signum, self._old.get(signum, signal.SIG_DFL))

    def stop_if_signalled(self, update: int | None) -> None:
        """Raise :class:`Interrupted` if a signal came (``update``: the checkpoint saved)."""
        if self.signum is not None:
            raise Interrupted(self.signum, update)

    def __enter__(self):
        if self._enabled:
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
