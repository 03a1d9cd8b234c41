"""SIGINT / SIGTERM: a signal only sets a flag, which the program checks at safe points.

A handler that raises (``KeyboardInterrupt``, or an exception of our own) fires wherever
Python happens to be, often inside an import, a ``try`` of some library or a JAX callback
that swallows it: the signal is then lost or ends in a traceback. So nothing here raises
from a handler. :class:`Signals` holds the flag; the program calls
:meth:`Signals.stop_if_signalled` between its steps, which records what exists on disk (a
:class:`Stage`) and turns a signal into :class:`Interrupted`, whose message says what was
written and which command continues.

Two uses:

* the command line (:mod:`pi2jax.cli`, ``train.py``): :meth:`Signals.for_command` from the
  first line of ``main`` to the exit. A second signal acts at once: one line on stderr and
  ``os._exit(128 + signum)``; after the command has returned (``until_exit``) any signal
  does. A training run inside it (``train(handle_signals=True)``) joins it: one flag, one
  regime, no gap in which a signal could be lost.
* a library call (``train(..., handle_signals=True)``): ``with Signals(True)`` for the run; a
  second signal acts with the handler that was there before (restored on exit, whatever it
  was: default, ``SIG_IGN`` under ``nohup``, a notebook's ...).

Imports only the standard library: ``train.py`` loads it before anything heavy.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shlex
import signal
import sys
import threading
from typing import Any, Iterable, Mapping

__all__ = ["Interrupted", "Signals", "Stage", "describe", "printable", "stdout_gone", "stdout_closed",
           "command", "Unhandled"]

_HANDLED = (signal.SIGINT, signal.SIGTERM)
# the run directory's files (pi2jax.run_dir; not imported here: it imports JAX)
_LOCK_FILE = ".lock"


@dataclasses.dataclass(frozen=True)
class Stage:
    """What a stop leaves on disk.

    Attributes:
        target: the run directory (absolute), once known; it may not exist yet.
        resume: the command continues the run in ``target`` (which existed before it).
        exists: the run directory exists as this run's (created, or taken over by a resume).
        update: the update of its latest checkpoint (None: none yet).
        complete: every update done and every output written.
        note: for a command that reads a finished run (``--evaluate``, ``--render``): what a
            stop now leaves, the end of its line (``"while evaluating RUN (nothing written); ..."``);
            set, it replaces the training run's account above.
    """

    target: str | None = None
    resume: bool = False
    exists: bool = False
    update: int | None = None
    complete: bool = False
    note: str | None = None


def printable(text: str, limit: int | None = None) -> str:
    """``text`` on one line: control characters, NUL and undecodable bytes escaped; cut in
    the middle beyond ``limit`` characters."""
    s = "".join(c if c.isprintable() else ascii(c)[1:-1] for c in str(text))
    if limit is not None and len(s) > limit:
        s = f"{s[: limit // 2]}...{s[-(limit // 2):]} ({len(s)} characters)"
    return s


def _arg(path: str) -> str:
    return shlex.quote(printable(path))


def describe(signum: int, stage: Stage, prog: str = "train.py") -> str:
    """The one line that says where a stop by ``signum`` left the run (``stage``)."""
    name = signal.Signals(signum).name
    if stage.note is not None:
        return f"stopped by {name} {stage.note}"
    d = _arg(stage.target) if stage.target else "RUNDIR"
    if not stage.exists:
        if stage.resume and stage.target:
            return f"stopped by {name} before resuming {d} (nothing changed); run the same command again"
        return f"stopped by {name} before the run directory was created (nothing written); run the same command again"
    if stage.complete:
        n = "" if stage.update is None else f", update {stage.update}, checkpoint {stage.update} saved"
        return f"stopped by {name} after the run was complete ({d}{n}); nothing is left to run"
    if stage.update is None:
        again = "" if stage.resume else ", or run the same command with --overwrite"
        return (f"stopped by {name} before the first checkpoint ({d} holds none yet); start it again with: "
                f"{prog} --resume {d} (from update 0){again}")
    return f"stopped by {name} at update {stage.update} (checkpoint {stage.update} saved); continue with: {prog} --resume {d}"


def _locked_by_this_process(run_dir: str) -> bool:
    try:
        with open(os.path.join(run_dir, _LOCK_FILE)) as f:
            return f.read(32).strip() == str(os.getpid())
    except (OSError, ValueError):
        return False


def _describe_at_once(signum: int, stage: Stage, prog: str) -> str:
    """A second signal, between two checks: the stage recorded may lag behind the disk."""
    name = signal.Signals(signum).name
    if stage.complete or stage.note is not None:  # a note is kept true at every moment
        return describe(signum, stage, prog)
    if stage.target and (stage.exists or stage.resume or _locked_by_this_process(stage.target)):
        d = _arg(stage.target)
        return (f"stopped at once by a second {name}; continue with: {prog} --resume {d} "
                "(from its latest complete checkpoint, or update 0 if it has none)")
    return (f"stopped at once by a second {name} before the run directory was created (nothing written); "
            "run the same command again")


class Interrupted(Exception):
    """Training stopped by a signal.

    Attributes:
        signum: the signal.
        update: the update count of the checkpoint saved, or None if stopped before the
            first one.
        stage: what exists on disk (:class:`Stage`); ``str(e)`` and :meth:`message` say it.
        run_dir: the run directory if it exists, else None.
        complete: the run was complete when the signal was acted on.
    """

    def __init__(self, signum: int, update: int | None = None, *, stage: Stage | None = None):
        if stage is None:
            stage = Stage(exists=update is not None, update=update)
        self.signum = signum
        self.update = update
        self.stage = stage
        self.run_dir = stage.target if stage.exists else None
        self.complete = stage.complete
        super().__init__(describe(signum, stage))

    def message(self, prog: str = "train.py") -> str:
        """The one line, with ``prog`` in the command that continues."""
        return describe(self.signum, self.stage, prog)


def _on_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class Signals:
    """SIGINT / SIGTERM set a flag, checked between the steps of a run.

    ``Signals(True)`` (a library call): installed on entry (main thread only), restored on
    exit; a second signal acts at once with the handler found on entry. If a regime is
    already installed (the command line's, :meth:`for_command`), it joins it instead: the
    same flag, handlers untouched.
    """

    def __init__(self, enabled: bool, *, prog: str | None = None):
        self._signum: int | None = None
        self._old: dict[int, Any] = {}
        self._root: Signals | None = None
        self._enabled = enabled
        self._prog = prog  # set: the command line's regime (second signal: one line, os._exit)
        self._stage = Stage()
        self._installed = False
        self._exiting = False  # the command returned: any signal acts at once
        self._exit_status = 0
        self._reported = False  # the line of a stop was printed
        self._owns_process = False  # the caller exits after the command (at_once may end the process)
        self._at_once = False  # inside at_once(): a first signal ends the process

    # ------------------------------------------------------------------ the flag

    @property
    def signum(self) -> int | None:
        """The first signal that came (None: none)."""
        return self._root.signum if self._root is not None else self._signum

    @property
    def stage(self) -> Stage:
        """What exists on disk, as of the last check."""
        return self._root.stage if self._root is not None else self._stage

    def _set_stage(self, stage: Stage) -> None:
        if self._root is not None:
            self._root._set_stage(stage)
        else:
            self._stage = stage

    def runs_in(self, run_dir: str | os.PathLike, resume: bool = False) -> None:
        """The run directory this run writes (it may not exist yet) and whether it is resumed."""
        self._set_stage(dataclasses.replace(self.stage, target=os.path.abspath(os.fspath(run_dir)), resume=resume))

    def note(self, text: str) -> None:
        """For a command that reads a finished run: what a stop at this moment leaves on disk,
        the end of its line (``"while evaluating RUN (nothing written); run the same command
        again"``). Keep it true at every moment: a second signal prints it as it is."""
        self._set_stage(dataclasses.replace(self.stage, note=text))

    def check(self) -> None:
        """Raise :class:`Interrupted` (its line: the :meth:`note`) if a signal came."""
        if self.signum is not None:
            raise Interrupted(self.signum, stage=self.stage)

    @contextlib.contextmanager
    def at_once(self):
        """Within: a signal ends the process at once (its line, exit 128 + signum), for code
        that writes nothing and may block in a system call (an open of a named pipe, a hung
        file system), which Python retries after a handler that only sets a flag. Only in the
        regime of a command whose caller exits after it (``for_command(exits=True)``);
        elsewhere a signal sets the flag as usual. A signal that came before is raised on
        entry (:meth:`check`)."""
        self.check()
        if not (self._owns_process and self._installed):
            yield
            return
        self._at_once = True
        try:
            yield
        finally:
            self._at_once = False

    def stop_if_signalled(self, update: int | None, *, created: bool = True, complete: bool = False) -> None:
        """Record where the run stands and raise :class:`Interrupted` if a signal came.

        Args:
            update: the update of the latest checkpoint saved (None: none yet).
            created: the run directory exists (False before it is created).
            complete: the run is complete (every output written).
        """
        self._set_stage(dataclasses.replace(self.stage, exists=created, update=update, complete=complete))
        if self.signum is not None:
            raise Interrupted(self.signum, update, stage=self.stage)

    # ------------------------------------------------------------------ the handler

    def _handle(self, signum, frame):
        if self._prog is None:  # a library call: the next signal goes to the handler found on entry
            if self._signum is None:
                self._signum = signum
            signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            return
        if self._signum is None and not self._exiting:
            self._signum = signum
            if not self._at_once:
                return
        self._stop_now(signum)

    def _stop_now(self, signum: int) -> None:
        """One line on stderr (unless a stop was reported already) and exit 128 + signum."""
        if not self._reported:
            if not self._exiting:
                line = _describe_at_once(signum, self._stage, self._prog)
            elif self._exit_status == 0:
                line = describe(signum, self._stage, self._prog)
            else:
                line = f"stopped by {signal.Signals(signum).name} while exiting (exit status {self._exit_status})"
            try:
                os.write(2, f"{self._prog}: {line}\n".encode("utf-8", "backslashreplace"))
            except OSError:
                pass
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001  (reentrant flush, closed stream: exit anyway)
                pass
        os._exit(128 + signum)

    # ------------------------------------------------------------------ the command line

    @classmethod
    def for_command(cls, prog: str, caught: Iterable[int] = (), previous: Mapping[int, Any] | None = None, *,
                    exits: bool = False) -> Signals:
        """The regime of a command line, installed now (from the first line of its ``main``).

        Args:
            prog: the command's name, in its messages.
            caught: signals recorded before (``train.py`` records them while it imports).
            previous: the handlers to restore (default: those found now).
            exits: the caller exits right after the command (``train.py``): inside
                :meth:`at_once` a signal may end the process.
        """
        self = cls(True, prog=prog)
        self._owns_process = exits
        if _on_main_thread():
            for s in _HANDLED:
                found = signal.signal(s, self._handle)
                self._old[s] = found if previous is None or s not in previous else previous[s]
            if hasattr(signal, "SIGXFSZ"):  # past the file-size limit a write fails with EFBIG, not a kill
                self._old[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            self._installed = True
        for s in caught:  # after installing: none is lost in between
            self._handle(s, None)
        return self

    def report(self, line: str) -> None:
        """Print the line of a stop (the only one: a later signal exits silently)."""
        self._reported = True
        print(f"{self._prog}: {line}", file=sys.stderr, flush=True)

    def exit_status(self, status: int, until_exit: bool = False) -> int:
        """The command's exit status: a signal that came but was not acted on (the command
        ended first) still ends it with 128 + signum and its line, unless an error was
        reported (``status`` != 0). Then ``until_exit``: any later signal acts at once
        (the interpreter may take a while to shut down); else the handlers are restored."""
        if self.signum is not None and status == 0 and not self._reported:
            self.report(describe(self.signum, self.stage, self._prog))
            status = 128 + self.signum
        if until_exit and self._installed:
            self._exit_status, self._exiting = status, True
        else:
            self.restore()
        return status

    def restore(self) -> None:
        """Put back the handlers found (or given) on installing; signals are no longer handled here."""
        if self._installed:
            for s, h in self._old.items():
                signal.signal(s, h)
            self._installed = False

    # ------------------------------------------------------------------ a library call

    def __enter__(self):
        installed = signal.getsignal(signal.SIGTERM)
        outer = getattr(installed, "__self__", None)
        if self._enabled and isinstance(outer, Signals) and outer is not self and outer._prog is not None:
            self._root = outer  # the command line's regime: one flag from start-up to the exit
        elif self._enabled and _on_main_thread():
            for s in _HANDLED:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        if self._root is None:
            for s, h in self._old.items():
                signal.signal(s, h)


# ---------------------------------------------------------------------------- the commands that read a run


class Unhandled:
    """What a library call that handles no signal uses in place of a :class:`Signals`
    regime (``evaluate_run(signals=None)``): notes, checks and :meth:`at_once` do nothing."""

    def note(self, text: str) -> None:
        pass

    def check(self) -> None:
        pass

    def at_once(self):
        return contextlib.nullcontext()


def stdout_gone() -> bool:
    """Whether stdout is a pipe whose reader has gone (``train.py --check | head -0``)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # no poll, no stdout
        return False


def stdout_closed() -> int:
    """The end of a command whose stdout lost its reader: stdout goes to /dev/null (so that
    nothing more fails on it, the flush at the exit included) and the status is the
    conventional one of a process ended by a closed pipe, 128 + SIGPIPE (141); nothing is
    printed (the reader asked for no more)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    return 128 + signal.SIGPIPE


def command(prog: str, body, *, until_exit: bool = False) -> int:
    """Run ``body(sig)`` (it returns the exit status) under a command's regime
    (:meth:`Signals.for_command`): a stop is its one line and 128 + signum, a stdout
    without reader :func:`stdout_closed`. ``SystemExit`` (argparse: ``--help``, a refusal)
    passes through, the handlers put back.

    Args:
        until_exit: the caller exits right after (``python -m pi2jax.evaluate``): see
            :meth:`Signals.exit_status`.
    """
    sig = Signals.for_command(prog, exits=until_exit)
    try:
        try:
            status = body(sig)
            sys.stdout.flush()
        except Interrupted as e:
            sig.report(e.message(prog))
            status = 128 + e.signum
        except BrokenPipeError:
            if not stdout_gone():
                raise
            status = stdout_closed()
    except BaseException:
        sig.restore()
        raise
    return sig.exit_status(status, until_exit=until_exit)
