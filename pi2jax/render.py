"""Render a finished run: the initial and a learned policy in every context, replayed in C
MuJoCo through the task's native twin and drawn with ``mujoco.Renderer`` (offscreen).

    python3 -m pi2jax.render RUN_DIR [--session N] [dotted.key=value ...]

Writes into ``RUN_DIR/render/`` (nothing else in the run directory changes), ``<name>``
derived from the overrides as for :mod:`pi2jax.evaluate` plus ``__session<N>``:

* ``<name>.mp4`` - per context, the initial policy (left) beside the learned one (right),
  in real time at about 30 frames/s (every n-th DMP step), labelled with the context and the
  native success;
* ``<name>.png`` - a strip of 5 frames (initial on top, learned below) at the context where
  learning changed the native success most, for READMEs;
* ``<name>.json`` - per context the native (C MuJoCo) success of both policies beside the
  MJX evaluation's (from ``RUN_DIR/eval/``, computed there first if missing).

The replay is ``task.native_replay(policy, context, on_step)``, which runs the trial in C
MuJoCo and calls ``on_step(mj_model, mj_data)`` once per DMP step. C MuJoCo and MJX use
different collision routines for some geom pairs (see the tasks' ``native.py``), so a
borderline grasp can succeed in one and fail in the other: the JSON shows both.

Offscreen OpenGL: ``MUJOCO_GL`` is used if set; otherwise ``egl`` and then ``osmesa`` are
probed (each in a short subprocess, since MuJoCo fixes its backend when it is imported) and
the first that renders is set before MuJoCo is imported. The encoder (imageio with
imageio-ffmpeg, the ``render`` extra) is imported only here, with a clear message if missing.
The camera, frame grabbing, labels and the video / strip composition are
:mod:`pi2jax.render_frames` (:class:`RenderError`, :class:`FrameGrabber` re-exported here).
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import math
import os
import subprocess
import sys
import tempfile
from typing import Any, Callable, Sequence

import numpy as np

from pi2jax import safe_io, tasks
from pi2jax.eval_report import eval_name, report_paths
from pi2jax.render_frames import FrameGrabber, RenderError, filmstrip, label_frame, write_video
from pi2jax.run_cli import finite_number, parse_run_args, run_parser
from pi2jax.signals import Signals, Unhandled, command, printable, stdout_gone
from pi2jax.types import Task

__all__ = [
    "RenderError",
    "select_gl_backend",
    "FrameGrabber",
    "native_replay",
    "render_run",
    "main",
]

RENDER_DIR = "render"
GL_CANDIDATES = ("egl", "osmesa")
_PROBE = (
    "import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); "
    "r = mujoco.Renderer(m, 16, 16); r.update_scene(mujoco.MjData(m)); r.render(); r.close()"
)


def _probe(backend: str, timeout: float = 60.0) -> str | None:
    """None if a subprocess with ``MUJOCO_GL=backend`` renders, else the reason."""
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)  # MuJoCo's egl / osmesa modules set it to match
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timed out"
    if r.returncode == 0:
        return None
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit status {r.returncode}"


def select_gl_backend(candidates: Sequence[str] = GL_CANDIDATES) -> str:
    """Choose the offscreen OpenGL backend and set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``).

    ``MUJOCO_GL`` set by the user is kept (and checked). Otherwise each candidate is probed
    in a subprocess and the first that renders is set; this must happen before MuJoCo is
    imported in this process, which fixes its backend at import.

    Returns:
        The backend name.

    Raises:
        RenderError: none works, or MuJoCo was already imported with another backend.
    """
    user = os.environ.get("MUJOCO_GL")
    if user:
        candidates = (user,)
    if "mujoco" in sys.modules:
        try:
            _render_in_process()
        except Exception as e:  # noqa: BLE001
            raise RenderError(
                f"offscreen rendering failed with MUJOCO_GL={user!r} ({type(e).__name__}: {e}); MuJoCo was "
                f"imported before the backend could be chosen: start Python with MUJOCO_GL=egl (or osmesa)"
            ) from None
        return user or "default"
    reasons = {}
    for backend in candidates:
        why = _probe(backend)
        if why is None:
            os.environ["MUJOCO_GL"] = backend
            if os.environ.get("PYOPENGL_PLATFORM") not in (None, backend):  # probed without it
                os.environ["PYOPENGL_PLATFORM"] = backend
            return backend
        reasons[backend] = why
    tried = "; ".join(f"MUJOCO_GL={b}: {w}" for b, w in reasons.items())
    raise RenderError(
        f"no offscreen OpenGL backend works here ({tried}). Install one: EGL (a GPU driver, or "
        f"Mesa: apt-get install libegl1 libgl1-mesa-dri) or OSMesa (apt-get install libosmesa6)"
    )


def _render_in_process() -> None:  # noqa: N802
    import mujoco

    m = mujoco.MjModel.from_xml_string("<mujoco/>")
    with mujoco.Renderer(m, 16, 16) as r:
        r.update_scene(mujoco.MjData(m))
        r.render()


def _encoder():
    try:
        import imageio.v2 as imageio

        importlib.import_module("imageio_ffmpeg")  # imageio's ffmpeg plugin needs it
    except ImportError as e:
        raise RenderError(
            f"writing MP4 needs imageio and imageio-ffmpeg ({e}); install the render extra: "
            f'python3 -m pip install -e ".[render]" -c constraints.txt'
        ) from None
    return imageio


# ---------------------------------------------------------------------------- replay


def native_replay(task: Task, policy, context, on_step: Callable | None = None) -> dict:
    """Replay one trial in C MuJoCo through the task's ``native_replay`` hook.

    The hook calls ``on_step(mj_model, mj_data)`` once per control (DMP) step.

    Returns:
        The native result; ``success`` where the task defines one.
    """
    return _replay_hook(task)(policy, context, on_step=on_step)


def _replay_hook(task: Task) -> Callable:
    """The task's ``native_replay`` hook (its scene in C MuJoCo), or a RenderError."""
    caps = tasks.capabilities(task)
    if caps.native_replay is None:
        raise RenderError(f"task {caps.name!r} has no native replay (task.native_replay): nothing to render")
    return caps.native_replay


def _scalars(result: dict) -> dict[str, float]:
    """The numeric scalar entries of a native result (arrays and text left out)."""
    out = {}
    for k, v in result.items():
        a = np.asarray(v) if isinstance(v, (bool, int, float, np.generic, np.ndarray)) or hasattr(v, "__array__") else None
        if a is not None and a.ndim == 0 and a.dtype.kind in "biuf":
            out[k] = float(a)
    return out


def _fmt(x: Any) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def render_run(
    run_dir: str | os.PathLike,
    overrides: Sequence[str] = (),
    *,
    session: int = 0,
    fps: float = 30.0,
    width: int = 480,
    height: int = 352,
    camera: str | None = None,
    shadows: bool = False,
    mjx: bool | None = None,
    log: Callable[[str], None] | None = print,
    signals: Signals | None = None,
) -> dict:
    """Render the initial and the learned policy of ``session`` in every context.

    The run is read under its shared lock (refused while a run writes it, as
    :func:`pi2jax.evaluate.evaluate_run`), and its files are opened as
    :mod:`pi2jax.safe_io` opens them: ``render/`` and the three files it gets (and
    ``eval/`` for the MJX evaluation) are checked before anything is replayed (a link, an
    entry of another kind, a directory that cannot be written is refused, naming it), the
    MJX evaluation's JSON is read without following a link, bounded, and refused if
    damaged, and the outputs are written atomically (never through an existing path).

    Args:
        run_dir: a finished run.
        overrides: dotted overrides of the run's config (contexts, env fields).
        session: which session's final policy.
        fps: target frame rate, finite and above 0; every ``round(1 / (fps * dmp.dt))``-th
            DMP step is drawn and the video runs in real time at the resulting rate.
        width, height: size of one panel (the video is two panels wide).
        camera: a named camera of the scene; default the first of "closeup", "overview",
            "side" the scene has, else a free camera.
        shadows: draw shadows (slow with software OpenGL).
        mjx: also report the MJX evaluation's success (reads or writes ``RUN_DIR/eval/``);
            None: on an accelerator, not on a CPU (:func:`default_mjx`).
        log: progress messages (None: silent).
        signals: the command line's regime (:mod:`pi2jax.signals`): told at each step what a
            stop would leave; a signal that came raises :class:`~pi2jax.signals.Interrupted`
            at the next safe point (between contexts, before the writes; None: not handled).

    Returns:
        dict with ``mp4``, ``png``, ``json`` paths and ``contexts``: per context ``label``,
        ``native`` {initial, learned} (the native results' scalars) and ``mjx_success``
        {initial, learned}.

    Raises:
        RenderError: rendering is not possible, or a file of the run is unsafe, damaged or
            cannot be written (one line naming it); EvaluateError, ConfigError: as
            :func:`pi2jax.evaluate.load_run`.
    """
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise RenderError(f"--fps must be a finite number above 0, got {fps!r}")
    say = log or (lambda msg: None)
    mjx = default_mjx() if mjx is None else mjx
    sig = signals if signals is not None else Unhandled()
    path = os.path.abspath(os.fspath(run_dir))
    sig.note(f"while rendering {printable(path)} (nothing written); run the same command again")
    # Checks in the order a user can act on: the run and what its task can do (a native replay,
    # a scene), then the encoder (pip), then the OpenGL backend (system libraries). The backend
    # is chosen first all the same, since MuJoCo fixes it at import; its failure is kept until
    # the checks before it have passed, and MuJoCo is then imported without OpenGL.
    try:
        backend, no_gl = select_gl_backend(), None
    except RenderError as e:
        backend, no_gl = None, e
    with _gl_disabled(no_gl is not None):
        from pi2jax import evaluate  # after the backend is set: imports MuJoCo
        from pi2jax.run_dir import RunDir, RunDirError
    evaluate.refuse_a_config_file(run_dir, "render", RenderError)
    try:
        with RunDir(run_dir) as rd:
            rd.lock_shared()  # no run writes it while it is read (nor starts to)
            with sig.at_once():  # reads only: a signal, even in a blocked open, ends it at once
                run = evaluate.load_run(run_dir, overrides)
            task = run.experiment.task
            _replay_hook(task)
            policies = (("initial", run.experiment.policy), ("learned", _session_policy(run, session)))
            stem = _stem(path, overrides, session)  # the files, before anything is replayed
            safe_io.check_outputs(os.path.dirname(stem), [os.path.basename(stem) + e for e in OUTPUTS])
            mjx_success = _read_mjx_success(run, session, sig) if mjx else None
            imageio = _encoder()
            if no_gl is not None:
                raise no_gl
            every = max(1, int(round(1.0 / (fps * task.dmp.dt))))
            fps_out = 1.0 / (every * task.dmp.dt)
            if mjx_success is _MISSING:
                mjx_success = _evaluate_mjx(run, session, say, sig)

            def grabber() -> FrameGrabber:
                return FrameGrabber(every, width, height, camera, shadows)

            results, videos = [], []
            for c, ctx in enumerate(np.asarray(task.contexts)):
                sig.check()  # between contexts: a replay takes seconds
                row, panels = _render_context(task, c, ctx, policies, grabber, mjx_success, session, say)
                results.append(row)
                videos.append(panels)
            sig.check()
            extra = {"session": session, "gl_backend": backend, "fps": fps_out}
            summary = _write_outputs(imageio, run, extra, results, videos, say, sig)
            sig.check()
            return summary
    except (RunDirError, safe_io.UnsafePath) as e:
        raise RenderError(f"cannot render {path}: {getattr(e, 'strerror', None) or e}") from None
    except OSError as e:
        if isinstance(e, BrokenPipeError) and stdout_gone():
            raise  # its log lines' reader has gone (| head): the command ends quietly
        raise RenderError(f"cannot render {path}: {safe_io.failure(e)}") from None


OUTPUTS = (".mp4", ".png", ".json")


def _stem(run_dir: str, overrides: Sequence[str], session: int) -> str:
    """``RUN_DIR/render/<name>__session<N>``, the outputs' path without their extension."""
    return os.path.join(run_dir, RENDER_DIR, f"{eval_name(overrides)}__session{session}")


@contextlib.contextmanager
def _gl_disabled(disable: bool):
    """``MUJOCO_GL=disable`` while MuJoCo is first imported, if no backend works (an unusable
    user value would otherwise fail the import before the run is checked)."""
    if not disable or "mujoco" in sys.modules:
        yield
        return
    user = os.environ.get("MUJOCO_GL")
    os.environ["MUJOCO_GL"] = "disable"
    try:
        yield
    finally:
        if user is None:
            os.environ.pop("MUJOCO_GL", None)
        else:
            os.environ["MUJOCO_GL"] = user


def _session_policy(run, session: int):
    """The final policy of ``session`` (numpy arrays, the policy type of the experiment)."""
    n_sessions = int(run.learned.theta.shape[0])
    if not 0 <= session < n_sessions:
        raise RenderError(f"--session {session}: the run has sessions 0..{n_sessions - 1}")
    return type(run.experiment.policy)(*(np.asarray(a[session]) for a in run.learned))


_MISSING = object()  # no MJX evaluation of the run as it is in eval/: one is made


def _mjx_success(run, session: int, say: Callable[[str], None], sig=None) -> list[tuple] | None:
    """Per context the MJX success (initial, learned of ``session``) from ``RUN_DIR/eval/``,
    evaluated (and written there) first if missing or stale; None: the task has no success.

    Raises:
        RenderError: the evaluation's JSON is a link, not a regular file, too large or
            damaged, or ``eval/`` cannot be written (one line naming it; nothing written).
    """
    found = _read_mjx_success(run, session, sig)
    return _evaluate_mjx(run, session, say, sig) if found is _MISSING else found


def _read_mjx_success(run, session: int, sig=None):
    """:func:`_mjx_success` from the evaluation in ``RUN_DIR/eval/``, read without following
    a link and with a bound on its size; ``_MISSING`` if there is none or it is stale (the
    run went on since), after checking that ``eval/`` can take the one to be made.

    Raises:
        RenderError: a link or not a regular file, too large, damaged (``--evaluate``
            writes it anew), or ``eval/`` cannot be written (one line naming it).
    """
    sig = sig if sig is not None else Unhandled()
    json_path, csv_path = report_paths(run.run_dir, run.overrides)
    n_contexts = len(np.asarray(run.experiment.task.contexts))
    n_sessions = int(np.shape(run.learned.theta)[0])
    limit = (1 << 20) + 64 * 1024 * (n_sessions + 1) * n_contexts  # a report: a few numbers per session and context
    try:
        safe_io.check_entry(os.path.dirname(json_path), "dir")
        with sig.at_once():  # a read: a signal, even in a blocked open, ends it at once
            data = safe_io.read_bytes(json_path, limit)
    except FileNotFoundError:
        data = None
    except safe_io.UnsafePath as e:
        raise RenderError(f"cannot render {run.run_dir}: {e.strerror}") from None
    except OSError as e:
        raise RenderError(f"cannot render {run.run_dir}: cannot read {json_path}: {e.strerror or e}") from None
    if data is not None:
        try:
            report = json.loads(data)
            if not isinstance(report, dict):
                raise ValueError(f"it holds {type(report).__name__}, not a report")
            if report.get("final_updates") == np.asarray(run.updates).tolist():
                return _success_pairs(report, n_contexts, session)
        except (ValueError, TypeError, KeyError, IndexError, AttributeError, RecursionError) as e:
            why = " ".join(str(e).split())[:160]
            again = " ".join(["--evaluate", run.run_dir, *run.overrides])
            raise RenderError(f"cannot render {run.run_dir}: {json_path} is damaged ({type(e).__name__}: {why}); "
                              f"write it anew ({again}) or remove it") from None
    try:  # the evaluation to be made must be writable, before anything is compiled
        safe_io.check_outputs(os.path.dirname(json_path), [os.path.basename(json_path), os.path.basename(csv_path)])
    except safe_io.UnsafePath as e:
        raise RenderError(f"cannot render {run.run_dir}: {e.strerror}") from None
    except OSError as e:
        raise RenderError(f"cannot render {run.run_dir}: cannot write the MJX evaluation into {e.filename}: "
                          f"{e.strerror}") from None
    return _MISSING


def _evaluate_mjx(run, session: int, say: Callable[[str], None], sig=None) -> list[tuple] | None:
    """The MJX evaluation of the run, written to ``RUN_DIR/eval/``, as :func:`_mjx_success`."""
    from pi2jax import evaluate  # imported by render_run once the backend is set

    sig = sig if sig is not None else Unhandled()
    json_path, csv_path = report_paths(run.run_dir, run.overrides)
    say("MJX evaluation (compiles on first use) ...")
    report = evaluate.evaluate_loaded(run)
    sig.check()
    sig.note(f"while writing {printable(json_path)} and {printable(csv_path)} (each is its previous version or the "
             "new one, whole; nothing in render/); run the same command again")
    try:
        report["json"], report["csv"] = evaluate.write_report(report)
    except safe_io.UnsafePath as e:
        raise RenderError(f"cannot render {run.run_dir}: {e.strerror}") from None
    except OSError as e:
        raise RenderError(f"cannot render {run.run_dir}: {safe_io.failure(e)}") from None
    sig.note(f"while rendering {printable(run.run_dir)} (the MJX evaluation written: {printable(json_path)}, "
             f"{printable(csv_path)}; nothing in render/); run the same command again")
    return _success_pairs(report, len(np.asarray(run.experiment.task.contexts)), session)


def _success_pairs(report: dict, n_contexts: int, session: int) -> list[tuple[float, float]] | None:
    """(initial, learned of ``session``) MJX success per context of an evaluation report;
    None if it has no ``success``.

    Raises:
        ValueError, TypeError, KeyError, IndexError: the report is not one of this run.
    """
    quantities = report["quantities"]
    if not isinstance(quantities, list):
        raise TypeError("quantities is not a list")
    if "success" not in quantities:
        return None
    contexts = report["contexts"]
    if not isinstance(contexts, list) or len(contexts) != n_contexts:
        raise ValueError(f"{len(contexts) if isinstance(contexts, list) else 'no list of'} contexts; the run has "
                         f"{n_contexts}")
    out = []
    for c in contexts:
        pair = (c["initial"]["metrics"]["success"]["values"][0], c["learned"]["metrics"]["success"]["values"][session])
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in pair):
            raise ValueError(f"a success value is {pair!r}, not a finite number")
        out.append((float(pair[0]), float(pair[1])))
    return out


def _replay_frames(task: Task, policy, ctx, grabber: Callable[[], FrameGrabber]) -> tuple[list[np.ndarray], dict]:
    """The frames and the native result's scalars of one replay."""
    grab = grabber()
    try:
        r = native_replay(task, policy, ctx, on_step=grab)
    finally:
        grab.close()
    if not grab.frames:
        raise RenderError(f"the native replay of {task.name} never called on_step: no frames")
    return grab.frames, _scalars(r)


def _render_context(task: Task, c: int, ctx, policies, grabber, mjx_success, session: int, say) -> tuple[dict, dict]:
    """Replay both policies in context ``c``; returns its JSON row and its labelled panels."""
    from pi2jax.evaluate import context_label  # imported by render_run once the backend is set

    label = context_label(ctx)
    panels, native = {}, {}
    for kind, pol in policies:
        panels[kind], native[kind] = _replay_frames(task, pol, ctx, grabber)
    succ = {k: native[k].get("success") for k in native}
    row = {"index": c, "context": ctx.tolist(), "label": label, "native": native}
    if mjx_success is not None:
        row["mjx_success"] = {"initial": mjx_success[c][0], "learned": mjx_success[c][1]}
    say(f"context {c} {label}: native success initial {_fmt(succ['initial'])}, learned {_fmt(succ['learned'])}"
        + (f"; MJX {mjx_success[c][0]:.2f}, {mjx_success[c][1]:.2f}" if mjx_success else ""))
    for kind in panels:
        mj = f", MJX {row['mjx_success'][kind]:.2f}" if "mjx_success" in row else ""
        head = "initial policy" if kind == "initial" else f"learned, session {session}"
        text = [f"{task.name} context {c} {label}", f"{head}: success {_fmt(succ[kind])} (native{mj})"]
        panels[kind] = [label_frame(f, text) for f in panels[kind]]
    return row, panels


def _write_outputs(imageio, run, extra: dict, results: list[dict], videos: list[dict], say, sig=None) -> dict:
    """Write the MP4, the PNG strip (the context where learning changed the native success
    most) and the JSON summary into ``RUN_DIR/render/``; returns the summary.

    The video is encoded into a private temporary directory, the strip into memory; the three
    files are then written with :func:`pi2jax.safe_io.write_atomic_all` (each a fresh
    temporary renamed into place, all or none): a link, FIFO or file planted at their names
    is replaced, never written through, and ``render/`` is never followed if it is a link.

    Raises:
        UnsafePath: ``render/`` or an output is a link or of another kind.
        OSError: a file could not be written (its ``filename``).
    """
    sig = sig if sig is not None else Unhandled()
    out_dir = os.path.join(run.run_dir, RENDER_DIR)
    stem = _stem(run.run_dir, run.overrides, extra["session"])
    gain = [(r["native"]["learned"].get("success", 0.0) - r["native"]["initial"].get("success", 0.0)) for r in results]
    best = int(np.argmax(gain))
    summary = {
        "run_dir": run.run_dir,
        "overrides": list(run.overrides),
        **extra,
        "strip_context": best,
        "contexts": results,
        "mp4": stem + ".mp4",
        "png": stem + ".png",
        "json": stem + ".json",
    }
    video = _video_bytes(imageio, videos, extra["fps"], os.path.basename(stem) + ".mp4")
    strip = _png_bytes(filmstrip(videos[best]["initial"], videos[best]["learned"]))
    shown = ", ".join(printable(summary[k]) for k in ("mp4", "png", "json"))
    sig.check()
    sig.note(f"while writing {shown} (each is its previous version or the new one, whole); run the same command again")
    safe_io.ensure_dir(out_dir)  # never through a link: nothing is written outside the run
    safe_io.write_atomic_all([(summary["mp4"], video), (summary["png"], strip),
                              (summary["json"], json.dumps(summary, indent=1) + "\n")])
    sig.note(f"after the render of {printable(run.run_dir)} was written ({shown}); nothing is left to do")
    say("written: " + "\n         ".join(printable(summary[k]) for k in ("mp4", "png", "json")))
    return summary


def _video_bytes(imageio, videos: list[dict], fps: float, name: str) -> bytes:
    """The MP4 of ``videos``, encoded by ffmpeg into a temporary directory of this process
    (made private: ffmpeg opens its output by name, and follows a link there)."""
    with tempfile.TemporaryDirectory(prefix="pi2jax-render-") as tmp:
        path = os.path.join(tmp, name)
        try:
            write_video(imageio, path, videos, fps)
        except OSError as e:
            raise RenderError(f"encoding the video failed ({path}): {e.strerror or e}") from None
        with open(path, "rb") as f:
            return f.read()


def _png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


HELP = """\
Render a finished run: the initial policy beside the learned policy of one session in every
context (of the run's config or of dotted overrides), replayed in C MuJoCo (the task's
native twin) and drawn offscreen with mujoco.Renderer, e.g.
  python3 -m pi2jax.render runs/grasp_x
  python3 -m pi2jax.render runs/grasp_x --session 2 env.offsets=[-0.05,0.05]
Writes RUN_DIR/render/<name>__session<N>.mp4 (about 30 frames/s, real time), a PNG strip of
5 frames (initial on top, learned below) and a JSON with the native success beside the MJX
evaluation's. Needs an offscreen OpenGL backend (MUJOCO_GL=egl, else osmesa is tried) and
the render extra (pip install -e ".[render]" -c constraints.txt: imageio, imageio-ffmpeg). A
run that is being trained is refused (it is read under its shared lock). On a CPU the MJX
evaluation beside the native success is left out unless --mjx is given (it compiles for
minutes there); on a GPU it is made unless --no-mjx is given.
Exit status: 0 done; 2 bad overrides or arguments, not a finished run, a run being trained,
rendering not possible here, or a file of render/ or eval/ that is a link, of another kind,
damaged or cannot be written (one line naming it; nothing written); 130 / 143 stopped by
Ctrl-C / SIGTERM (one line: what was written).
"""


def default_mjx() -> bool:
    """Whether ``--render`` adds the MJX evaluation when neither ``--mjx`` nor ``--no-mjx``
    is given: on an accelerator, not on a CPU (its compilation takes minutes there)."""
    import jax

    return jax.default_backend() != "cpu"


def main(argv: Sequence[str] | None = None, prog: str = "pi2jax.render", *, signals: Signals | None = None,
         until_exit: bool = False) -> int:
    """CLI: ``RUN_DIR [--session N] [key=value ...]``; returns the exit status.

    SIGINT / SIGTERM end it with 128 + signum and one line that says what was written, under
    ``signals`` (``train.py --render``: the command line's regime) or a regime of its own
    (``until_exit``: the caller exits right after, as ``python -m pi2jax.render``).
    """
    if signals is None:
        return command(prog, lambda sig: main(argv, prog, signals=sig), until_exit=until_exit)
    p = run_parser(prog, HELP)
    p.add_argument("--session", type=int, default=0, help="which session's final policy (default 0)")
    p.add_argument("--camera", default=None, help="a named camera of the scene (default: closeup, else overview, else free)")
    p.add_argument("--shadows", action="store_true", help="draw shadows (slow with software OpenGL)")
    p.add_argument("--fps", type=finite_number(above=0), default=30.0, help="target frames per second, above 0 (default 30)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--mjx", action="store_true", default=None,
                       help="also report the MJX evaluation's success (the default on a GPU or TPU)")
    which.add_argument("--no-mjx", action="store_true",
                       help="skip the MJX evaluation beside the native success (the default on a CPU, where it "
                            "compiles for minutes)")
    a = parse_run_args(p, argv)
    from pi2jax.evaluate import EvaluateError  # imports no MuJoCo: the backend is chosen first
    from pi2jax.strict import ConfigError

    mjx = True if a.mjx else False if a.no_mjx else default_mjx()
    if not (a.mjx or a.no_mjx or mjx):
        print("the MJX evaluation is left out on a CPU (it compiles for minutes): --mjx adds it", flush=True)
    try:
        render_run(a.run_dir, a.overrides, session=a.session, fps=a.fps, camera=a.camera, shadows=a.shadows,
                   mjx=mjx, log=lambda msg: print(msg, flush=True), signals=signals)
    except (ConfigError, RenderError, EvaluateError) as e:
        print(f"{prog}: error: {printable(str(e))}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    from pi2jax import xla_flags

    xla_flags.apply()  # the flags the command line uses; JAX has not started a backend yet
    sys.exit(main(until_exit=True))
