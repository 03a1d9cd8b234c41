"""Frames of :mod:`pi2jax.render`: the camera, the offscreen grabber called once per DMP step,
the labels drawn on the panels, the side-by-side video and the strip of frames.

MuJoCo, Pillow and the encoder are imported only inside the functions: :mod:`pi2jax.render`
chooses the OpenGL backend before MuJoCo is imported. :mod:`pi2jax.render` re-exports
:class:`RenderError` and :class:`FrameGrabber`.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from pi2jax.errors import RenderError

__all__ = ["RenderError", "CAMERAS", "FrameGrabber", "scene_option", "write_video", "label_frame", "filmstrip"]


# ---------------------------------------------------------------------------- frames


CAMERAS = ("closeup", "overview", "side")  # the default camera: the first of these a scene has


def scene_option():
    """The ``mujoco.MjvOption`` of every frame: MuJoCo's default geom groups (0-2: the scenes'
    visual geoms and the hand's collision capsules, its finger links) and the contacts drawn,
    their points and their forces (arrows), so that a grasp shows where the fingers touch."""
    import mujoco

    opt = mujoco.MjvOption()
    opt.flags[mujoco.mjtVisFlag.mjVIS_CONTACTPOINT] = True
    opt.flags[mujoco.mjtVisFlag.mjVIS_CONTACTFORCE] = True
    return opt


def _camera(m, d, camera: str | None):
    """A camera of ``m`` named ``camera`` (or the first of :data:`CAMERAS` the scene has:
    "closeup", then "overview", "side"), else a free camera from the side and a little above,
    framing the bodies where they are in ``d``."""
    import mujoco

    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
    if camera is not None:
        if camera not in names:
            raise RenderError(f"camera {camera!r} is not in the scene (cameras: {names or 'none'})")
        return camera
    for name in CAMERAS:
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
        self._option = None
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
            self._option = scene_option()
        self._renderer.update_scene(d, camera=self._cam, scene_option=self._option)
        # shadows cost ~6x the frame time with software OpenGL (Mesa llvmpipe)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        self.frames.append(self._renderer.render().copy())

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

# ---------------------------------------------------------------------------- composition


def label_frame(img: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """``img`` [H, W, 3] with ``lines`` written at its top left, white on black boxes."""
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


def filmstrip(initial: list[np.ndarray], learned: list[np.ndarray], n: int = 5, scale: float = 0.5) -> np.ndarray:
    """Two rows of ``n`` frames, evenly spaced over the longer of the two videos (the shorter
    held at its last frame), each scaled by ``scale``: ``initial`` above ``learned``."""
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


def write_video(imageio, path: str, videos: list[dict], fps: float) -> None:
    """Write ``videos`` (per context ``{"initial": frames, "learned": frames}``) to ``path``:
    the two panels side by side, the shorter one held at its last frame, each context's end
    held for half a second."""
    with warnings.catch_warnings():  # ffmpeg runs as a subprocess; JAX's fork warning does not apply
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        writer = imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=16,
                                    ffmpeg_log_level="error")
        try:
            for panels in videos:
                n = max(len(panels["initial"]), len(panels["learned"]))
                pairs = zip(_pad(panels["initial"], n), _pad(panels["learned"], n))
                frames = [np.concatenate(pair, axis=1) for pair in pairs]
                for f in frames + [frames[-1]] * int(fps // 2):  # hold the end for half a second
                    writer.append_data(f)
        finally:
            writer.close()
