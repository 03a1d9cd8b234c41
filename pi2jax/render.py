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
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from typing import Any, Callable, Sequence

import numpy as np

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


class RenderError(RuntimeError):
    """Rendering is not possible here (no OpenGL backend, no encoder, no scene)."""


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
        import imageio_ffmpeg  # noqa: F401
    except ImportError as e:
        raise RenderError(
            f"writing MP4 needs imageio and imageio-ffmpeg ({e}); install the render extra: "
            f'python3 -m pip install -e ".[render]"'
        ) from None
    return imageio


# ---------------------------------------------------------------------------- frames


def _camera(m, d, camera: str | None):
    """A camera of ``m`` named ``camera`` (or the first of "overview", "side"), else a free
    camera from the side and a little above, framing the bodies where they are in ``d``."""
    import mujoco

    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
    if camera is not None:
        if camera not in names:
            raise RenderError(f"camera {camera!r} is not in the scene (cameras: {names or 'none'})")
        return camera
    for name in ("overview", "side"):
        if name in names:
            return name
    cam = mujoco.MjvCamera()
    pos = np.asarray(d.xpos[1:]) if m.nbody > 1 else np.asarray([m.stat.center])
    cam.lookat[:] = pos.mean(axis=0)
    cam.distance = max(0.6, 3.0 * float(np.max(np.ptp(pos, axis=0))))
    cam.azimuth, cam.elevation = 120.0, -20.0
    return cam


class FrameGrabber:
    """``on_step(mj_model, mj_data)`` callback that renders every ``every``-th call.

    The panel is at most the model's offscreen buffer (``visual/global offwidth/offheight``).

    Attributes:
        frames: list of [H, W, 3] uint8 images.
    """

    def __init__(self, every: int, width: int, height: int, camera: str | None = None, shadows: bool = False):
        self.every, self.width, self.height, self.camera, self.shadows = every, width, height, camera, shadows
        self.frames: list[np.ndarray] = []
        self._renderer = None
        self._cam = None
        self._calls = 0

    def __call__(self, m, d) -> None:
        import mujoco

        self._calls += 1
        if (self._calls - 1) % self.every:
            return
        if self._renderer is None:
            w = min(self.width, int(m.vis.global_.offwidth))
            h = min(self.height, int(m.vis.global_.offheight))
            self._renderer = mujoco.Renderer(m, h, w)
            self._cam = _camera(m, d, self.camera)
        self._renderer.update_scene(d, camera=self._cam)
        # shadows cost ~6x the frame time with software OpenGL (Mesa llvmpipe)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        self.frames.append(self._renderer.render().copy())

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def native_replay(task, policy, context, on_step: Callable | None = None) -> dict:
    """Replay one trial in C MuJoCo through the task's ``native_replay`` hook.

    The hook calls ``on_step(mj_model, mj_data)`` once per control (DMP) step.

    Returns:
        The native result; ``success`` where the task defines one.
    """
    hook = getattr(task, "native_replay", None)
    if not callable(hook):
        raise RenderError(f"task {getattr(task, 'name', task)!r} has no native replay (task.native_replay): nothing to render")
    return hook(policy, context, on_step=on_step)


# ---------------------------------------------------------------------------- composition


def _label(img: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont

    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    try:
        font = ImageFont.load_default(size=max(10, img.shape[0] // 24))
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    y = 4
    for line in lines:
        box = draw.textbbox((6, y), line, font=font)
        draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(0, 0, 0))
        draw.text((6, y), line, fill=(255, 255, 255), font=font)
        y = box[3] + 5
    return np.asarray(im)


def _pad(frames: list[np.ndarray], n: int) -> list[np.ndarray]:
    return frames + [frames[-1]] * (n - len(frames))


def _strip(initial: list[np.ndarray], learned: list[np.ndarray], n: int = 5, scale: float = 0.5) -> np.ndarray:
    from PIL import Image

    length = max(len(initial), len(learned))
    idx = np.linspace(0, length - 1, n).round().astype(int)
    rows = []
    for frames in (_pad(initial, length), _pad(learned, length)):
        tiles = []
        for i in idx:
            im = Image.fromarray(frames[i])
            tiles.append(np.asarray(im.resize((int(im.width * scale), int(im.height * scale)), Image.LANCZOS)))
        rows.append(np.concatenate(tiles, axis=1))
    return np.concatenate(rows, axis=0)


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
    backend = select_gl_backend()
    imageio = _encoder()
    from pi2jax import evaluate  # after the backend is set: this imports MuJoCo

    run = evaluate.load_run(run_dir, overrides)
    exp, task = run.experiment, run.experiment.task
    n_sessions = int(run.learned.theta.shape[0])
    if not 0 <= session < n_sessions:
        raise RenderError(f"--session {session}: the run has sessions 0..{n_sessions - 1}")
    learned = type(exp.policy)(*(np.asarray(a[session]) for a in run.learned))
    every = max(1, int(round(1.0 / (fps * task.dmp.dt))))
    fps_out = 1.0 / (every * task.dmp.dt)

    mjx_success = None
    if mjx:
        name = evaluate.eval_name(run.overrides)
        path = os.path.join(run.run_dir, evaluate.EVAL_DIR, name + ".json")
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
        if "success" in report["quantities"]:
            mjx_success = [
                (c["initial"]["metrics"]["success"]["values"][0], c["learned"]["metrics"]["success"]["values"][session])
                for c in report["contexts"]
            ]

    contexts = np.asarray(task.contexts)
    results, videos = [], []
    for c, ctx in enumerate(contexts):
        label = evaluate._context_label(ctx)
        panels, native = {}, {}
        for kind, pol in (("initial", exp.policy), ("learned", learned)):
            grab = FrameGrabber(every, width, height, camera, shadows)
            try:
                r = native_replay(task, pol, ctx, on_step=grab)
            finally:
                grab.close()
            if not grab.frames:
                raise RenderError(f"the native replay of {task.name} never called on_step: no frames")
            native[kind] = _scalars(r)
            panels[kind] = grab.frames
        succ = {k: native[k].get("success") for k in native}
        row = {"index": c, "context": ctx.tolist(), "label": label, "native": native}
        if mjx_success is not None:
            row["mjx_success"] = {"initial": mjx_success[c][0], "learned": mjx_success[c][1]}
        results.append(row)
        say(f"context {c} {label}: native success initial {_fmt(succ['initial'])}, learned {_fmt(succ['learned'])}"
            + (f"; MJX {mjx_success[c][0]:.2f}, {mjx_success[c][1]:.2f}" if mjx_success else ""))
        for kind in panels:
            mj = f", MJX {row['mjx_success'][kind]:.2f}" if "mjx_success" in row else ""
            head = "initial policy" if kind == "initial" else f"learned, session {session}"
            text = [f"{task.name} context {c} {label}", f"{head}: success {_fmt(succ[kind])} (native{mj})"]
            panels[kind] = [_label(f, text) for f in panels[kind]]
        videos.append(panels)

    out_dir = os.path.join(run.run_dir, RENDER_DIR)
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.join(out_dir, f"{evaluate.eval_name(run.overrides)}__session{session}")
    with warnings.catch_warnings():  # ffmpeg runs as a subprocess; JAX's fork warning does not apply
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        writer = imageio.get_writer(stem + ".mp4", fps=fps_out, codec="libx264", quality=7, macro_block_size=16,
                                    ffmpeg_log_level="error")
        try:
            for panels in videos:
                n = max(len(panels["initial"]), len(panels["learned"]))
                pairs = zip(_pad(panels["initial"], n), _pad(panels["learned"], n))
                frames = [np.concatenate(pair, axis=1) for pair in pairs]
                for f in frames + [frames[-1]] * int(fps_out // 2):  # hold the end for half a second
                    writer.append_data(f)
        finally:
            writer.close()

    gain = [(r["native"]["learned"].get("success", 0.0) - r["native"]["initial"].get("success", 0.0)) for r in results]
    best = int(np.argmax(gain))
    imageio.imwrite(stem + ".png", _strip(videos[best]["initial"], videos[best]["learned"]))
    summary = {
        "run_dir": run.run_dir,
        "overrides": list(run.overrides),
        "session": session,
        "gl_backend": backend,
        "fps": fps_out,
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
