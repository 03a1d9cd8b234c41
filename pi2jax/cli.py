"""The command line of :func:`pi2jax.trainer.train` (``train.py``, ``pi2jax-train``).

Every refusal is one line on stderr and exit status 2, raised before anything is compiled or
written; ``--verbose`` adds the underlying detail of a checkpoint error (and lets absl,
orbax and XLA log). SIGINT / SIGTERM are handled from the first line of :func:`main` to the
exit by one regime (:mod:`pi2jax.signals`): a signal sets a flag, checked after the
imports, between the steps of the run and at the end; the process then exits with
128 + signum and one line that says what exists on disk. ``--evaluate`` and ``--render``
run under the same regime (their line says which of their files were written).

Imports only the standard library (``pi2jax.signals`` and ``pi2jax.run_cli`` included):
``train.py`` loads it before the package ``pi2jax`` (which imports JAX), so arguments are
checked and signals handled before anything heavy is imported.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib.metadata
import importlib.util
import os
import sys
import traceback

from pi2jax.run_cli import OneLineParser
from pi2jax.signals import Interrupted, Signals, printable, stdout_closed, stdout_gone

__all__ = ["EPILOG", "main", "parse_args", "console_main", "path_problem", "packaged_configs", "versions_text",
           "show_config", "plain_text"]

EPILOG = """\
overrides:
  Any config field can be set after the config as dotted.key=value; the value is
  parsed as YAML (numbers, true/false, null, [lists]). Unknown keys are errors.
    python train.py configs/viapoint.yaml learner.n_trials=20 run.n_sessions=8
    python train.py configs/viapoint.yaml exploration.shape_noise=[10.0] --out-dir runs/v10

resume:
  python train.py --resume runs/viapoint                    continue from the last checkpoint
  python train.py --resume runs/viapoint run.n_updates=100  extend a finished run
  Fields that shape the learner state (env.name, DMP dims / basis / steps, P,
  learner.n_trials, learner.reuse, learner.n_reuse, run.n_sessions) cannot change, nor
  can run.seed and exploration.* (the checkpoint restores the keys and noise they set).
  Learner and env settings given as overrides apply from the checkpoint on.

outputs (in the run directory):
  config.yaml, metrics.jsonl, metrics.csv, checkpoints/, final_policy.npz, *.png, .lock,
  meta.json (versions, git commit, command, devices, host, start / end of each session),
  report.html (one self-contained page of all of it; --report RUN writes it anew),
  eval/ (--evaluate), render/ (--render), tensorboard/ and wandb/ (run.loggers)
  One process at a time writes a run directory (a second one is refused with the PID);
  --evaluate, --render and --report read it under a shared lock (refused while a run writes it).

before a run:
  python train.py --check configs/grasp_x.yaml     what the run would do (sizes, trials,
                                                   memory, backend, cache, run directory)
  python train.py --show-config grasp_x            every field: value, default, meaning
  python train.py --show-config grasp              a task's fields and their defaults
  python train.py --list-configs                   the example configs installed
  CONFIG may name an installed example config (grasp_x) instead of a path.

after a run (see --evaluate --help, --render --help):
  python train.py --evaluate runs/grasp_x [env.offsets=[-0.05,0.05] ...]   per-context table
  python train.py --render runs/grasp_x [--session N] [overrides]           MP4 + PNG strip
  python train.py --report runs/grasp_x                                     report.html anew

tasks (env.name), found through the "pi2jax.tasks" entry points:
  {tasks}
  Each task's env fields are the attributes of its config dataclass (e.g. GraspConfig in
  envs/grasp/config.py, PickPlaceConfig in envs/pickplace/config.py); an unknown field
  is an error that names the closest valid one.

exit status:
  0 done (--check: a run would start); 1 a failure once the run directory exists: a checkpoint could not be saved or
  restored, or a file of the run could not be written (full disk, file-size limit,
  read-only file system, ...); 2 bad config, arguments, paths or run directory, found
  before anything is written; 130 / 143 stopped by Ctrl-C / SIGTERM, at any moment from
  start-up to the exit, with one line that says what was written and which command
  continues (a checkpoint is saved first once the first one exists; a second signal
  stops at once; --evaluate / --render: which of their files were written); 141 stdout
  closed by its reader (| head): nothing more printed. Every refusal and failure is one
  line on stderr (--verbose: the detail of a checkpoint error, and the log lines of
  absl / orbax / XLA).
"""


def _epilog() -> str:
    try:
        from pi2jax.tasks import names  # reads installed metadata only, imports no task

        listed = ", ".join(names()) or "(none installed: pip install -e .)"
    except Exception as e:  # noqa: BLE001  (help must print whatever the install state)
        listed = f"(could not list: {e})"
    return EPILOG.replace("{tasks}", listed)


def _one_line(e: BaseException | str) -> str:
    return " ".join(str(e).split())


class _Parser(OneLineParser):
    """The one-line parser of :mod:`pi2jax.run_cli` (``prog: error: message (see --help)``,
    exit 2), with control characters of the message escaped, and an epilog made only when
    the help is printed (the task list imports the package, i.e. JAX)."""

    def error(self, message):
        super().error(printable(message))

    def format_help(self):
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()


# ---------------------------------------------------------------------------- paths

_NAME_MAX, _PATH_MAX = 255, 4096
# bytes kept for what a run writes inside its directory (checkpoints/N.orbax-checkpoint-tmp-*/...)
_ROOM_INSIDE = 256
# ".NAME.tmp-XXXXXXXX": the sibling a new run directory is filled in before it is renamed
_ROOM_SIBLING = len("..tmp-") + 8


def _limit(path: str, name: str, default: int) -> int:
    ancestor = path
    while ancestor and not os.path.isdir(ancestor):
        parent = os.path.dirname(ancestor)
        if parent == ancestor:
            break
        ancestor = parent
    try:
        return int(os.pathconf(ancestor or "/", name))
    except (OSError, ValueError, TypeError):
        return default


def path_problem(value: str, new: bool) -> str | None:
    """Why ``value`` cannot be a run directory (``new``: one that is created), or None:
    a NUL byte, not encodable (file-system encoding; UTF-8 for the checkpoints), a name
    longer than NAME_MAX, a path longer than PATH_MAX (less room for the files inside)."""
    if "\0" in value:
        return "contains a NUL byte"
    try:
        os.fsencode(value)
    except UnicodeEncodeError:
        return f"cannot be encoded in the file-system encoding ({sys.getfilesystemencoding()})"
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        return "is not valid UTF-8 (checkpoints need UTF-8 paths)"
    path = os.path.abspath(value)
    name_max = _limit(path, "PC_NAME_MAX", _NAME_MAX)
    parts = [c for c in path.split(os.sep) if c]
    for i, part in enumerate(parts):
        room = _ROOM_SIBLING if new and i == len(parts) - 1 else 0
        if len(os.fsencode(part)) + room > name_max:
            extra = f", less {room} for the temporary sibling it is created in" if room else ""
            return f"has a name of {len(os.fsencode(part))} bytes; at most {name_max - room} (NAME_MAX {name_max}{extra})"
    path_max = _limit(path, "PC_PATH_MAX", _PATH_MAX)
    if len(os.fsencode(path)) + _ROOM_INSIDE > path_max:
        return (f"is {len(os.fsencode(path))} bytes long; at most {path_max - _ROOM_INSIDE} "
                f"(PATH_MAX {path_max} less {_ROOM_INSIDE} for the files inside)")
    return None


# ---------------------------------------------------------------------------- installed configs


def packaged_configs() -> dict[str, str]:
    """The example configs installed with pi2jax, ``{name: path}``: the package
    ``pi2jax_configs`` (the repository's ``configs/``, installed as package data), or in a
    source checkout its ``configs/`` folder."""
    folders = []
    try:
        spec = importlib.util.find_spec("pi2jax_configs")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        folders += list(spec.submodule_search_locations)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if os.path.isfile(os.path.join(root, "pyproject.toml")):  # a source checkout
        folders.append(os.path.join(root, "configs"))
    out: dict[str, str] = {}
    for folder in folders:
        try:
            names = sorted(os.listdir(folder))
        except OSError:
            continue
        for n in names:
            if n.endswith(".yaml") and os.path.isfile(os.path.join(folder, n)):
                out.setdefault(n[: -len(".yaml")], os.path.join(folder, n))
    return dict(sorted(out.items()))


def _config_path(value: str) -> str:
    """``value``, or the installed example config it names (``grasp_x``, ``grasp_x.yaml``)
    when there is no such file."""
    if os.path.exists(value) or os.sep in value:
        return value
    found = packaged_configs().get(value[: -len(".yaml")] if value.endswith(".yaml") else value)
    return found or value


def _closest_config(value: str) -> str | None:
    """The installed example config whose name is closest to a config that does not exist
    (``grasp_xx``, ``configs/grasp_xx.yaml``), or None."""
    import difflib

    if os.path.exists(value):
        return None
    stem = os.path.basename(value)
    stem = stem[: -len(".yaml")] if stem.endswith(".yaml") else stem
    close = difflib.get_close_matches(stem, list(packaged_configs()), n=1)
    return close[0] if close else None


def versions_text() -> str:
    """One line per package: pi2jax, jax, jaxlib, mujoco, mujoco-mjx (installed metadata,
    nothing imported), and Python."""
    lines = []
    for name in ("pi2jax", "jax", "jaxlib", "mujoco", "mujoco-mjx"):
        try:
            v = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            v = "not installed"
        lines.append(f"{name} {v}")
    return "\n".join(lines + [f"python {sys.version.split()[0]}"])


class _VersionAction(argparse.Action):
    def __call__(self, parser, namespace, values, option_string=None):
        print(versions_text())
        parser.exit(0)


def parse_args(argv, prog: str = "train.py"):
    p = _Parser(
        prog=prog,
        description="Run PI² learning sessions (all S sessions batched) from a YAML config.",
        epilog=_epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("args", nargs="*", metavar="CONFIG [key=value ...]",
                   help="config YAML (optional with --resume), then dotted overrides")
    p.add_argument("--resume", metavar="RUNDIR", help="continue the run in RUNDIR from its latest checkpoint")
    p.add_argument("--out-dir", metavar="DIR", help="run directory (default: run.out_dir of the config)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar or log lines (warnings still shown)")
    p.add_argument("--verbose", action="store_true",
                   help="the full detail of checkpoint errors; absl / orbax / XLA log lines")
    p.add_argument("--check", action="store_true",
                   help="print what the run would do (task, P/D/B/T, trials per update, memory, backend, compilation "
                        "cache, run directory) and exit 0, or 2 if it would be refused; compiles and writes nothing")
    p.add_argument("--show-config", metavar="CONFIG|TASK",
                   help="print every field of a config (or of a task's defaults): value, default and meaning")
    p.add_argument("--list-configs", action="store_true", help="list the example configs installed with pi2jax")
    p.add_argument("--version", action=_VersionAction, nargs=0,
                   help="print the versions of pi2jax, JAX, jaxlib, MuJoCo, MJX and Python")
    p.add_argument("--batch-over", metavar="KEY=V1,V2,...",
                   help="train one run per value of KEY (e.g. learner.strategy=shape,goal,greedy,sequence) as one "
                        "batch in this process, each in OUT_DIR/<value>; the runs must share their programs")
    p.add_argument("--no-cache", action="store_true",
                   help="no persistent compilation cache (run.cache_dir=null; default: under ~/.cache/pi2jax)")
    # taken by _main before this parser (each has its own: --evaluate --help, ...); listed so
    # that the usage line and the options name them
    p.add_argument("--evaluate", metavar="RUN_DIR", help="evaluate a finished run per context (--evaluate --help)")
    p.add_argument("--render", metavar="RUN_DIR", help="render a finished run to MP4 + PNG (--render --help)")
    p.add_argument("--report", metavar="RUN_DIR", help="write RUN_DIR/report.html anew (--report --help)")
    a = p.parse_intermixed_args(argv)  # options and key=value overrides in any order
    config, overrides = None, list(a.args)
    if overrides and "=" not in overrides[0]:
        config = _config_path(overrides.pop(0))
        close = _closest_config(config)
        if close is not None:
            p.error(f"config file {printable(config, 120)!r} does not exist; did you mean {close!r}? "
                    "(--list-configs lists the installed ones)")
    for o in overrides:
        if "=" not in o:
            p.error(f"expected a dotted.key=value override, got {o!r} (only one config file is allowed)")
    for name in ("resume", "out_dir"):
        value = getattr(a, name)
        if value is None:
            continue
        flag = f"--{name.replace('_', '-')}"
        if not value.strip():
            p.error(f"{flag} must not be empty")
        why = path_problem(value, new=name == "out_dir" and a.resume is None)
        if why:
            p.error(f"{flag} {why} ({printable(value, 120)})")
    if a.show_config is not None or a.list_configs:
        if config is not None or a.resume is not None or a.check:
            p.error("--show-config and --list-configs take no other config, --resume or --check")
        return a, None, overrides
    if config is None and a.resume is None:
        p.error("a config file is needed (or --resume RUNDIR)")
    if a.check and a.resume is not None:
        p.error("--check validates a new run; it does not take --resume")
    if a.resume is not None and a.overwrite:
        p.error("--resume and --overwrite exclude each other (--resume continues a run, --overwrite replaces it)")
    if a.resume is not None and a.out_dir is not None and os.path.abspath(a.resume) != os.path.abspath(a.out_dir):
        p.error("--resume RUNDIR and --out-dir disagree")
    if a.batch_over is not None:
        key, sep, values = a.batch_over.partition("=")
        vals = [v for v in values.split(",") if v]
        if not sep or not key or len(vals) < 1 or len(set(vals)) != len(vals):
            p.error(f"--batch-over expects KEY=V1,V2,... with distinct values, got {printable(a.batch_over, 120)!r}")
        if any("/" in v or v in (".", "..") for v in vals):
            p.error(f"--batch-over: each value names a run directory, so none may be '.', '..' or hold '/': {vals}")
        if config is None or a.resume is not None or a.check:
            p.error("--batch-over starts new runs from a config; it takes no --resume or --check "
                    "(resume each run on its own: --resume OUT_DIR/<value>)")
        if any(o.split("=", 1)[0] == key for o in overrides):
            p.error(f"--batch-over {key}: the same key is also given as an override")
        a.batch_over = (key, vals)
    if a.no_cache:
        overrides.append("run.cache_dir=null")
    return a, config, overrides


# ---------------------------------------------------------------------------- main


def main(argv=None, prog: str = "train.py", *, caught=(), previous=None, until_exit: bool = False) -> int:
    """Run the command line; returns the exit status (see ``--help``).

    SIGINT / SIGTERM only set a flag from here on (:meth:`Signals.for_command`), acted on
    at the next safe point: exit 128 + signum with one line.

    Args:
        caught: signals that came before (``train.py`` records them while importing this).
        previous: the handlers to restore when ``main`` returns (default: those found).
        until_exit: the caller exits right after (``train.py``, ``pi2jax-train``): a
            signal that comes after ``main`` has returned still ends the process with
            128 + signum and one line (else the handlers found are restored).
    """
    sig = Signals.for_command(prog, caught=caught, previous=previous, exits=until_exit)  # first: a signal sets a flag
    try:
        try:
            status = _main(argv, prog, sig)
            sys.stdout.flush()  # a reader that has gone is found here, not at the exit
        except SystemExit as e:  # argparse: --help (0) or a refusal (2, its line printed)
            status = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        except Interrupted as e:
            sig.report(e.message(prog))
            status = 128 + e.signum
        except BrokenPipeError:  # stdout piped into a reader that stopped (--check | head -0)
            if not stdout_gone():
                raise
            status = stdout_closed()
    except BaseException:
        sig.restore()
        raise
    return sig.exit_status(status, until_exit=until_exit)


def _main(argv, prog: str, sig: Signals) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    for flag, module, what in (("--evaluate", "pi2jax.evaluate", "evaluation"), ("--render", "pi2jax.render", "render"),
                               ("--report", "pi2jax.report", "report")):
        if flag in argv:  # a finished run's evaluation / rendering: their own argument parsers
            import importlib

            sig.note(f"before the {what} started (nothing written); run the same command again")
            sig.check()
            argv.remove(flag)
            # under this regime to the exit: they say at their safe points what a stop leaves
            return importlib.import_module(module).main(argv, prog=f"{prog} {flag}", signals=sig)
    a, config, overrides = parse_args(argv, prog)
    if a.resume is not None:
        sig.runs_in(a.resume, resume=True)
    elif a.out_dir is not None:
        sig.runs_in(a.out_dir)
    sig.stop_if_signalled(None, created=False)
    _quiet_libraries(a.verbose)
    return _run(a, config, overrides, prog, sig)


def _quiet_libraries(verbose: bool) -> None:
    """Unless ``--verbose``: no log lines of absl / orbax (a failure is reported in one
    line of ours; --verbose shows the detail) nor XLA's C++ INFO / WARNING lines."""
    if verbose:
        return
    import logging

    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        from absl import logging as absl_logging
    except ImportError:
        pass
    else:
        absl_logging.set_verbosity(absl_logging.FATAL)
    # asyncio: orbax's unretrieved read errors; matplotlib.font_manager: a font cache it could
    # not save (full disk, file-size limit), which costs only the time to build it again
    for name in ("absl", "orbax", "asyncio", "matplotlib.font_manager"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    import warnings

    # JAX warns for each program it cannot keep in its compilation cache (full disk, file-size
    # limit): compiling again next time is the only cost
    warnings.filterwarnings("ignore", message="Error writing persistent compilation cache entry")
    # nor for an entry it cannot read (cut short by a process killed while writing it): it
    # compiles the program again and writes the entry anew
    warnings.filterwarnings("ignore", message="Error reading persistent compilation cache entry")
    sys.unraisablehook = _without_closed_loop_noise(sys.unraisablehook)


def _without_closed_loop_noise(hook):
    """``sys.unraisablehook`` minus tensorstore's late callbacks after a failed orbax read:
    they call ``call_soon_threadsafe`` on the already closed event loop of the read, and
    each prints a "RuntimeError: Event loop is closed" traceback (dozens of lines under our
    one line that says the checkpoint is damaged and which one is resumed instead)."""

    def hook_(unraisable):
        value = unraisable.exc_value
        if isinstance(value, RuntimeError) and str(value) == "Event loop is closed":
            return
        hook(unraisable)

    return hook_


def _bind_early_modules() -> None:
    """``train.py`` loads this module, pi2jax.signals and pi2jax.run_cli before the package:
    make them its attributes too, as an ordinary import would have."""
    package = sys.modules.get("pi2jax")
    for name in ("cli", "signals", "run_cli"):
        module = sys.modules.get(f"pi2jax.{name}")
        if package is not None and module is not None and name not in vars(package):
            setattr(package, name, module)


def _run(a, config, overrides, prog: str, sig: Signals) -> int:
    try:
        from pi2jax.checkpoint import CheckpointError
        from pi2jax.strict import ConfigError
        from pi2jax.trainer import Diverged, RunDirError, check_run, format_check, train

        _bind_early_modules()
        sig.stop_if_signalled(None, created=False)  # a safe point: after the imports (seconds)
        def log(msg: str) -> None:  # --quiet keeps the warnings (a checkpoint set aside, rows dropped)
            if not a.quiet or msg.startswith("warning:"):
                print(printable(msg), file=sys.stderr, flush=True)  # a path's newline escaped

        try:
            if a.list_configs:
                for name, path in packaged_configs().items():
                    print(f"{name:<28} {path}")
                return 0
            if a.show_config is not None:
                with _library_prints_dropped(a.verbose):
                    text = show_config(a.show_config, overrides)
                print(text)
                return 0
            if a.check:
                with _library_prints_dropped(a.verbose):
                    report = check_run(config, a.out_dir, overrides=overrides, overwrite=a.overwrite)
                print(format_check(report), flush=True)
                if report["refusal"] is not None:
                    print(f"{prog}: error: {printable(_one_line(report['refusal']))}", file=sys.stderr)
                    return 2
                return 0
            if a.batch_over is not None:
                _train_batch(a, config, overrides, log)
                return 0
            train(
                config,
                out_dir=a.resume if a.resume is not None else a.out_dir,
                resume=a.resume is not None,
                overrides=overrides,
                overwrite=a.overwrite,
                progress=not a.quiet and sys.stdout.isatty(),
                log=log,
                handle_signals=True,
            )
        except (ConfigError, RunDirError) as e:
            print(f"{prog}: error: {printable(_one_line(e))}", file=sys.stderr)
            return 2
        except Diverged as e:
            print(f"{prog}: error: {printable(_one_line(e))}", file=sys.stderr)
            return 1
        except CheckpointError as e:
            detail = f"\n{e.detail}" if a.verbose and getattr(e, "detail", None) else ""
            hint = " (--verbose for the detail)" if not a.verbose and getattr(e, "detail", None) else ""
            print(f"{prog}: checkpoint error: {printable(_one_line(e))}{hint}{detail}", file=sys.stderr)
            return 1
    except OSError as e:
        if isinstance(e, BrokenPipeError) and stdout_gone():
            raise  # not a failure of the run: main ends quietly
        return _failure(prog, sig, _os_error(e), e.filename, e.filename2)
    except UnicodeError as e:  # before ValueError: a path that cannot be encoded
        return _failure(prog, sig, f"a path cannot be encoded ({e.reason})", None)
    except ValueError as e:
        if "null byte" not in str(e):
            raise
        return _failure(prog, sig, "a path contains a NUL byte", None)
    except RecursionError as e:
        frames = {f.name for f in traceback.extract_tb(e.__traceback__)}
        what = ("too many nested directories to create" if frames & {"makedirs", "mkdir"}
                else "maximum recursion depth exceeded")
        return _failure(prog, sig, what, None)
    return 0


def _train_batch(a, config, overrides, log) -> None:
    """``--batch-over KEY=V1,V2,...``: one run per value, in ``OUT_DIR/<value>``, named
    ``<name>_<value>``, trained as one batch (:func:`pi2jax.trainer.train_group`)."""
    from pi2jax import config as config_lib
    from pi2jax.trainer import train_group

    key, values = a.batch_over
    cfg = config_lib.load(config, overrides)
    out = a.out_dir if a.out_dir is not None else cfg.run.out_dir
    if out is None:
        raise config_lib.ConfigError("run.out_dir is not set and no --out-dir was given")
    runs = [(config, os.path.join(out, v), [*overrides, f"{key}={v}", f"name={cfg.name}_{v}"]) for v in values]
    train_group(runs, overwrite=a.overwrite, log=log, handle_signals=True)


@contextlib.contextmanager
def _library_prints_dropped(verbose: bool):
    """Unless ``verbose``: what libraries print on stdout while the experiment is built
    (MJX's notice that warp is not installed) is dropped, so that stdout holds only the
    summary asked for."""
    if verbose:
        yield
        return
    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):
        yield


def _os_error(e: OSError) -> str:
    what = e.strerror or _one_line(e) or type(e).__name__
    if e.errno == errno.EFBIG:
        what += " (the file-size limit: ulimit -f)"
    return what


def _failure(prog: str, sig: Signals, what: str, path, path2=None) -> int:
    """One line ``prog: error: <what> (<path>)``; exit 1 once the run directory exists (an
    I/O failure of the run), else 2 (nothing written)."""
    stage = sig.stage
    paths = [os.fsdecode(p) if isinstance(p, bytes) else str(p) for p in (path, path2) if p is not None]
    if not paths and stage.target:
        paths = [stage.target]
    where = f" ({' -> '.join(printable(p, 200) for p in paths)})" if paths else ""
    print(f"{prog}: error: {printable(what)}{where}", file=sys.stderr, flush=True)
    return 1 if stage.exists or stage.resume else 2


def console_main() -> None:
    """Entry point of the ``pi2jax-train`` console script."""
    sys.exit(main(prog="pi2jax-train", until_exit=True))


# ---------------------------------------------------------------------------- --show-config


def _attribute_docs(cls: type) -> dict[str, str]:
    """``{field: meaning}`` from the ``Attributes:`` sections of the docstrings of ``cls``
    and its bases (a subclass's text wins)."""
    import inspect
    import re

    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        doc = inspect.cleandoc(klass.__doc__ or "")
        lines = doc.splitlines()
        try:
            start = [ln.strip() for ln in lines].index("Attributes:") + 1
        except ValueError:
            continue
        base, current = None, []
        for line in lines[start:]:
            if not line.strip():
                continue
            indent = len(line) - len(line.lstrip())
            if base is None:
                base = indent
            if indent < base:
                break
            m = re.match(r"([A-Za-z_]\w*(?:, [A-Za-z_]\w*)*)(?: \([^)]*\))?: (.*)", line.strip())
            if indent == base and m:
                current = m.group(1).split(", ")
                for name in current:
                    out[name] = m.group(2).strip()
            else:
                for name in current:
                    out[name] += " " + line.strip()
    return out


def plain_text(text: str) -> str:
    """A docstring's reStructuredText as a terminal shows it: ``:role:`~a.b.Name``` as
    ``Name`` (``a.b.Name`` without the tilde), double backticks as single ones."""
    import re

    text = re.sub(r":[a-z]+:`(~?)([^`]+)`", lambda m: f"`{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}`",
                  text)
    return text.replace("``", "`")


def _value_text(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value_text(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_value_text(x)}" for k, x in v.items()) + "}"
    if isinstance(v, str):
        return v if v and v.strip() == v and not any(c in v for c in ":#{}[],") else repr(v)
    if callable(v):
        return f"<{getattr(v, '__name__', type(v).__name__)}>"
    return repr(v)


def _field_lines(section: str, cls: type, values, defaults, docs: dict[str, str], skip=()) -> list[str]:
    """One block per field of dataclass ``cls``: ``section.field: value (default ...)`` and
    its meaning, wrapped."""
    import dataclasses
    import textwrap

    from pi2jax import strict

    lines = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        if defaults is not None:
            default = getattr(defaults, f.name)
        elif f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = dataclasses.MISSING
        value = getattr(values, f.name) if values is not None else default
        shown = lambda x: "(required)" if x is dataclasses.MISSING else _value_text(strict.to_dict(x))  # noqa: E731
        text = f"  {section}.{f.name}: {shown(value)}"
        if value is not dataclasses.MISSING and default is not dataclasses.MISSING and shown(value) != shown(default):
            text += f"   (default: {shown(default)})"
        elif default is dataclasses.MISSING and value is not dataclasses.MISSING:
            text += "   (required)"
        lines.append(text)
        meaning = plain_text(docs.get(f.name, "(not documented)"))
        lines += textwrap.wrap(meaning, 96, initial_indent="      ", subsequent_indent="      ")
    return lines


def show_config(target: str, overrides=()) -> str:
    """Every field of a config, or of a task's defaults: its value, its default where it
    differs, and its meaning (the ``Attributes:`` of the config dataclasses' docstrings).

    Args:
        target: a config file, a task name (its defaults), or an installed example config's
            name (``--list-configs``).
        overrides: ``dotted.key=value`` applied (for a task: ``env.*`` only).

    Raises:
        ConfigError: ``target`` is none of these, or the config is invalid.
    """
    from pi2jax import config as config_lib
    from pi2jax import tasks
    from pi2jax.learner_types import LearnerConfig
    from pi2jax.strict import ConfigError

    path = target if os.path.isfile(target) else None
    task_name = None
    if path is None and target in tasks.names():
        task_name = target
    elif path is None:
        path = packaged_configs().get(target[: -len(".yaml")] if target.endswith(".yaml") else target)
    if path is None and task_name is None:
        raise ConfigError(f"--show-config: no config file, task or installed config named {target!r} "
                          f"(tasks: {', '.join(tasks.names())}; configs: {', '.join(packaged_configs())})")
    if path is not None:
        cfg = config_lib.load(path, overrides)
        env = dict(cfg.env)
        task_name = env.pop("name")
        head = [f"{cfg.name} ({os.path.abspath(path)}): every field, its value (its default where it differs) "
                "and its meaning"]
    else:
        bad = [o for o in overrides if not o.startswith("env.")]
        if bad:
            raise ConfigError(f"--show-config {task_name}: a task takes only env.* overrides, got {bad[0]!r}")
        cfg = None
        env = {k[len("env."):]: v for k, v in config_lib.parse_overrides(overrides)}
        head = [f"task {task_name}: the fields of an experiment config and their defaults, and their meaning"]
    try:
        task = tasks.make(task_name, env)
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:  # a task's own check of its fields
        raise ConfigError(f"env ({task_name}): {e}") from None
    caps = tasks.capabilities(task)
    out = head + ["", "  name: " + (cfg.name if cfg else "(required)"),
                  "      " + _attribute_docs(config_lib.ExperimentConfig)["name"], ""]
    out.append(f"env: task {task_name!r}" + (f", config {type(caps.config).__module__}.{type(caps.config).__qualname__}"
                                            if caps.config is not None else ""))
    out += [f"  env.name: {task_name}", "      the registered task (train.py --help lists them)"]
    if caps.config is not None:
        defaults = tasks.default_config(task_name)
        out += _field_lines("env", type(caps.config), caps.config, defaults, _attribute_docs(type(caps.config)))
    else:
        out.append("  (this task has no config dataclass: its factory takes " + (_value_text(env) if env else "no fields")
                   + ")")
    sections = (("learner", config_lib.LearnerSection, LearnerConfig),  # LearnerConfig documents its fields
                ("exploration", config_lib.ExplorationConfig, config_lib.ExplorationConfig),
                ("run", config_lib.RunConfig, config_lib.RunConfig))
    for section, cls, doc_cls in sections:
        values = getattr(cfg, section) if cfg is not None else None
        out += ["", f"{section}:"] + _field_lines(section, cls, values, None, _attribute_docs(doc_cls))
    if cfg is None:
        out += ["", f"exploration.shape_noise (and goal_noise) take one value per noise group: {len(task.noise_groups)} "
                f"for this task, groups of sizes {tuple(task.noise_groups)}"]
    return "\n".join(out)
