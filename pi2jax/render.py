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
import json
import os
import subprocess
import sys
from typing import Any, Callable, Sequence

import numpy as np

from pi2jax.eval_report import eval_name
from pi2jax.render_frames import FrameGrabber, RenderError, _label, _strip, write_video
from pi2jax.run_cli import parse_run_args, run_parser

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
            f'python3 -m pip install -e ".[render]"'
        ) from None
    return imageio


# ---------------------------------------------------------------------------- replay


def native_replay(task, policy, context, on_step: Callable | None = None) -> dict:
    """Replay one trial in C MuJoCo through the task's ``native_replay`` hook.

    The hook calls ``on_step(mj_model, mj_data)`` once per control (DMP) step.

    Returns:
        The native result; ``success`` where the task defines one.
    """
    return _replay_hook(task)(policy, context, on_step=on_step)


def _replay_hook(task) -> Callable:
    """The task's ``native_replay`` hook (its scene in C MuJoCo), or a RenderError."""
    hook = getattr(task, "native_replay", None)
    if not callable(hook):
        raise RenderError(f"task {getattr(task, 'name', task)!r} has no native replay (task.native_replay): nothing to render")
    return hook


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
    mjx: bool = True,
    log: Callable[[str], None] | None = print,
) -> dict:
    """Render the initial and the learned policy of ``session`` in every context.

    Args:
        run_dir: a finished run.
        overrides: dotted overrides of the run's config (contexts, env fields).
        session: which session's final policy.
        fps: target frame rate; every ``round(1 / (fps * dmp.dt))``-th DMP step is drawn and
            the video runs in real time at the resulting rate.
        width, height: size of one panel (the video is two panels wide).
        camera: a named camera of the scene; default "overview" (then "side") if the scene
            has one, else a free camera.
        shadows: draw shadows (slow with software OpenGL).
        mjx: also report the MJX evaluation's success (reads or writes ``RUN_DIR/eval/``).
        log: progress messages (None: silent).

    Returns:
        dict with ``mp4``, ``png``, ``json`` paths and ``contexts``: per context ``label``,
        ``native`` {initial, learned} (the native results' scalars) and ``mjx_success``
        {initial, learned}.
    """
    say = log or (lambda msg: None)
    # Checks in the order a user can act on: the run and what its task can do (a native replay,
    # a scene), then the encoder (pip), then the OpenGL backend (system libraries). The backend
    # is chosen first all the same, since MuJoCo fixes it at import; its failure is kept until
    # the checks before it have passed, and MuJoCo is then imported without OpenGL.
    try:
        backend, no_gl = select_gl_backend(), None
    except RenderError as e:
        backend, no_gl = None, e
    with _gl_disabled(no_gl is not None):
        from pi2jax import evaluate

        run = evaluate.load_run(run_dir, overrides)  # after the backend is set: imports MuJoCo
    task = run.experiment.task
    _replay_hook(task)
    policies = (("initial", run.experiment.policy), ("learned", _session_policy(run, session)))
    imageio = _encoder()
    if no_gl is not None:
        raise no_gl
    every = max(1, int(round(1.0 / (fps * task.dmp.dt))))
    fps_out = 1.0 / (every * task.dmp.dt)
    mjx_success = _mjx_success(run, session, say) if mjx else None

    def grabber() -> FrameGrabber:
        return FrameGrabber(every, width, height, camera, shadows)

    results, videos = [], []
    for c, ctx in enumerate(np.asarray(task.contexts)):
        row, panels = _render_context(task, c, ctx, policies, grabber, mjx_success, session, say)
        results.append(row)
        videos.append(panels)
    extra = {"session": session, "gl_backend": backend, "fps": fps_out}
    return _write_outputs(imageio, run, extra, results, videos, say)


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


def _mjx_success(run, session: int, say: Callable[[str], None]) -> list[tuple] | None:
    """Per context the MJX success (initial, learned of ``session``) from ``RUN_DIR/eval/``,
    evaluated (and written there) first if missing or stale; None: the task has no success."""
    from pi2jax import evaluate  # imported by render_run once the backend is set

    path = os.path.join(run.run_dir, evaluate.EVAL_DIR, evaluate.eval_name(run.overrides) + ".json")
    report = None
    if os.path.isfile(path):
        with open(path) as f:
            report = json.load(f)
        if report.get("final_updates") != np.asarray(run.updates).tolist():
            report = None  # the run went on since: evaluate again
    if report is None:
        say("MJX evaluation (compiles on first use) ...")
        report = evaluate.evaluate_loaded(run)
        report["json"], report["csv"] = evaluate.write_report(report)
    if "success" not in report["quantities"]:
        return None
    return [
        (c["initial"]["metrics"]["success"]["values"][0], c["learned"]["metrics"]["success"]["values"][session])
        for c in report["contexts"]
    ]


def _replay_frames(task, policy, ctx, grabber: Callable[[], FrameGrabber]) -> tuple[list[np.ndarray], dict]:
    """The frames and the native result's scalars of one replay."""
    grab = grabber()
    try:
        r = native_replay(task, policy, ctx, on_step=grab)
    finally:
        grab.close()
    if not grab.frames:
        raise RenderError(f"the native replay of {task.name} never called on_step: no frames")
    return grab.frames, _scalars(r)


def _render_context(task, c: int, ctx, policies, grabber, mjx_success, session: int, say) -> tuple[dict, dict]:
    """Replay both policies in context ``c``; returns its JSON row and its labelled panels."""
    from pi2jax.evaluate import _context_label  # imported by render_run once the backend is set

    label = _context_label(ctx)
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
        panels[kind] = [_label(f, text) for f in panels[kind]]
    return row, panels


def _write_outputs(imageio, run, extra: dict, results: list[dict], videos: list[dict], say) -> dict:
    """Write the MP4, the PNG strip (the context where learning changed the native success
    most) and the JSON summary into ``RUN_DIR/render/``; returns the summary."""
    out_dir = os.path.join(run.run_dir, RENDER_DIR)
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.join(out_dir, f"{eval_name(run.overrides)}__session{extra['session']}")
    write_video(imageio, stem + ".mp4", videos, extra["fps"])
    gain = [(r["native"]["learned"].get("success", 0.0) - r["native"]["initial"].get("success", 0.0)) for r in results]
    best = int(np.argmax(gain))
    imageio.imwrite(stem + ".png", _strip(videos[best]["initial"], videos[best]["learned"]))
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
    with open(stem + ".json", "w") as f:
        json.dump(summary, f, indent=1)
    say(f"written: {summary['mp4']}\n         {summary['png']}\n         {summary['json']}")
    return summary


HELP = """\
Render a finished run: the initial policy beside the learned policy of one session in every
context (of the run's config or of dotted overrides), replayed in C MuJoCo (the task's
native twin) and drawn offscreen with mujoco.Renderer, e.g.
  python3 -m pi2jax.render runs/grasp_x
  python3 -m pi2jax.render runs/grasp_x --session 2 env.offsets=[-0.05,0.05]
Writes RUN_DIR/render/<name>__session<N>.mp4 (about 30 frames/s, real time), a PNG strip of
5 frames (initial on top, learned below) and a JSON with the native success beside the MJX
evaluation's. Needs an offscreen OpenGL backend (MUJOCO_GL=egl, else osmesa is tried) and
the render extra (pip install -e ".[render]": imageio, imageio-ffmpeg).
Exit status: 0 done; 2 bad overrides, not a finished run, or rendering not possible here.
"""


def main(argv: Sequence[str] | None = None, prog: str = "pi2jax.render") -> int:
    """CLI: ``RUN_DIR [--session N] [key=value ...]``; returns the exit status."""
    p = run_parser(prog, HELP)
    p.add_argument("--session", type=int, default=0, help="which session's final policy (default 0)")
    p.add_argument("--camera", default=None, help="a named camera of the scene (default: overview, else free)")
    p.add_argument("--shadows", action="store_true", help="draw shadows (slow with software OpenGL)")
    p.add_argument("--fps", type=float, default=30.0, help="target frames per second (default 30)")
    p.add_argument("--no-mjx", action="store_true", help="skip the MJX evaluation beside the native success")
    a = parse_run_args(p, argv)
    from pi2jax.evaluate import EvaluateError  # imports no MuJoCo: the backend is chosen first
    from pi2jax.strict import ConfigError

    try:
        render_run(a.run_dir, a.overrides, session=a.session, fps=a.fps, camera=a.camera, shadows=a.shadows,
                   mjx=not a.no_mjx,
                   log=lambda msg: print(msg, flush=True))
    except (ConfigError, RenderError, EvaluateError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
