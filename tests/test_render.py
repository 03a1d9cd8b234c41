"""``pi2jax.render``: the native replay of a grasp run drawn offscreen into an MP4, a PNG strip
and a JSON. The render runs only where an offscreen OpenGL backend (EGL or OSMesa) exists;
skipped with the reason otherwise. The encoder (imageio + imageio-ffmpeg, the render extra)
comes with the test extra. The renders run in a subprocess, since MuJoCo fixes its OpenGL
backend when it is first imported. The refusals (a task without a scene, no encoder, no
OpenGL) come in the order a user can act on, whatever is missing here.

The grasp run directory is written in the trainer's format (resolved ``config.yaml`` and
``final_policy.npz``) from the test-mode config, with the initial policy and a moved goal as
the two sessions' policies: rendering needs no training, and the MJX evaluation is left out
(``--no-mjx``; tests/test_evaluate.py covers it).
"""

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pi2jax import config as config_lib
from pi2jax import render

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRASP = os.path.join(REPO, "configs", "test_grasp.yaml")
TOY = os.path.join(REPO, "configs", "test_viapoint.yaml")


def _backend():
    reasons = []
    for b in render.GL_CANDIDATES:
        why = render._probe(b)
        if why is None:
            return b, None
        reasons.append(f"MUJOCO_GL={b}: {why}")
    return None, "; ".join(reasons)


BACKEND, NO_GL = _backend()
needs_gl = pytest.mark.skipif(BACKEND is None, reason=f"no offscreen OpenGL backend here ({NO_GL})")


def run_cli(*args, env=None):
    env = dict(os.environ if env is None else env)
    env.pop("MUJOCO_GL", None)  # let render choose
    return subprocess.run([sys.executable, "-m", "pi2jax.render", *args], cwd=REPO, capture_output=True,
                          text=True, env=env, timeout=900)


def hashes(run_dir):
    out = {}
    for root, _, files in os.walk(run_dir):
        if os.path.relpath(root, run_dir).split(os.sep)[0] == render.RENDER_DIR:
            continue
        for f in files:
            with open(os.path.join(root, f), "rb") as fh:
                out[os.path.relpath(os.path.join(root, f), run_dir)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory):
    exp = config_lib.build(config_lib.load(GRASP))
    out = tmp_path_factory.mktemp("grasp_render") / "run"
    os.makedirs(out / "checkpoints")
    with open(out / "config.yaml", "w") as f:
        f.write(config_lib.dump(exp.config))
    theta = np.stack([np.asarray(exp.policy.theta)] * 2)
    goal = np.stack([np.asarray(exp.policy.goal), np.asarray(exp.policy.goal).copy()])
    goal[1, 0, 0] += 0.04  # session 1: palm goal 4 cm further along x
    np.savez(out / "final_policy.npz", theta=theta, goal=goal, update=np.array([2, 2]))
    return exp, str(out)


@pytest.mark.slow
@needs_gl
def test_render_grasp_writes_video_strip_and_native_success(grasp_run):
    import imageio.v2 as imageio  # the render extra, in the test extra

    exp, run_dir = grasp_run
    before = hashes(run_dir)
    res = run_cli(run_dir, "--session", "1", "--no-mjx", "env.offsets=[0.0,0.06]")
    assert res.returncode == 0, res.stderr
    assert hashes(run_dir) == before
    stem = os.path.join(run_dir, "render", "env.offsets=0.0,0.06__session1")
    with open(stem + ".json") as f:
        summary = json.load(f)
    assert summary["gl_backend"] in render.GL_CANDIDATES and summary["session"] == 1
    assert [c["context"][0] for c in summary["contexts"]] == pytest.approx([0.0, 0.06])

    # the success reported is the native twin's: the same replay without drawing gives it
    task = config_lib.build(config_lib.from_mapping(
        config_lib.apply_overrides(config_lib.to_dict(exp.config), ["env.offsets=[0.0,0.06]"]))).task
    learned = exp.policy._replace(goal=exp.policy.goal.at[0, 0].add(0.04))
    for c, row in enumerate(summary["contexts"]):
        for kind, pol in (("initial", exp.policy), ("learned", learned)):
            want = render.native_replay(task, pol, np.asarray(task.contexts[c]))["success"]
            assert row["native"][kind]["success"] == pytest.approx(want, abs=1e-9), (c, kind)

    # real time: every n-th control step at ~30 fps, per context the replay plus half a second
    # held (on_step comes once per DMP step, and once per lift step where the replay has one)
    dt = task.dmp.dt
    every = max(1, round(1 / (30 * dt)))
    assert summary["fps"] == pytest.approx(1 / (every * dt))
    hold = int(summary["fps"] // 2)
    reader = imageio.get_reader(stem + ".mp4")
    frames = [f for f in reader]
    reader.close()
    steps = (task.dmp.n_steps, task.dmp.n_steps + task.config.n_lift)
    assert len(frames) in {2 * (-(-n // every) + hold) for n in steps}
    assert frames[0].shape[1] == 2 * 480 and frames[0].shape[0] == 352  # initial | learned
    assert frames[0].std() > 5  # not blank
    strip = imageio.imread(stem + ".png")
    assert strip.shape[:2] == (2 * 176, 5 * 240)


# ``python3 -m pi2jax.render`` as if neither the encoder nor an OpenGL backend were installed:
# imageio cannot be imported and MUJOCO_GL names no backend.
_WITHOUT_ENCODER = (
    "import sys; sys.modules.update(dict.fromkeys(['imageio', 'imageio.v2', 'imageio_ffmpeg']));"
    "from pi2jax.render import main; sys.exit(main(sys.argv[1:]))"
)


@pytest.mark.slow
def test_render_refuses_a_task_without_a_scene(tmp_path):
    from pi2jax.trainer import train

    out = tmp_path / "toy"
    train(TOY, out_dir=out, overrides=["run.n_updates=1", "run.plots=false"])
    # the task is checked first: the same refusal with or without the encoder and OpenGL
    res = run_cli(str(out), "--no-mjx")
    assert res.returncode == 2 and "no native replay" in res.stderr, res.stderr
    env = dict(os.environ, MUJOCO_GL="no_such_gl")
    res = subprocess.run([sys.executable, "-c", _WITHOUT_ENCODER, str(out), "--no-mjx"], cwd=REPO,
                         capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 2 and "no native replay" in res.stderr, res.stderr
    assert "imageio" not in res.stderr and "MUJOCO_GL" not in res.stderr, res.stderr
    assert not os.path.exists(out / "render")


@pytest.mark.slow
def test_render_checks_in_the_order_a_user_can_act_on(grasp_run, monkeypatch, capsys):
    """The run (--session), then the encoder (pip install), then OpenGL (system libraries)."""
    _, run_dir = grasp_run

    def no_gl(*_):
        raise render.RenderError("no offscreen OpenGL backend works here (test)")

    def no_encoder():
        raise render.RenderError("writing MP4 needs imageio and imageio-ffmpeg (test)")

    monkeypatch.setattr(render, "select_gl_backend", no_gl)
    monkeypatch.setattr(render, "_encoder", no_encoder)
    for args, want in (((run_dir, "--session", "5"), "--session 5"),
                       ((run_dir, "--session", "1"), "writing MP4 needs imageio")):
        assert render.main([*args, "--no-mjx"]) == 2
        err = capsys.readouterr().err
        assert want in err and err.count("error:") == 1, err
    monkeypatch.setattr(render, "_encoder", lambda: object())
    assert render.main([run_dir, "--no-mjx"]) == 2
    assert "no offscreen OpenGL backend" in capsys.readouterr().err


def test_no_backend_is_a_clear_error():
    code = "from pi2jax import render; render.select_gl_backend(('no_such_gl',))"
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert res.returncode != 0
    assert "RenderError" in res.stderr and "MUJOCO_GL=no_such_gl" in res.stderr and "libosmesa6" in res.stderr
