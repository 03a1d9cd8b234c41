"""A run directory from anyone is safe to open by the commands other than training:
``--evaluate``, ``--render`` and ``--check`` open its files the safe way (``pi2jax.safe_io``),
under the run's shared lock, stop on SIGINT / SIGTERM with one line, and refuse every fault
in one line naming the file (exit 2, nothing written). One test per fault. Toy via-point runs for ``--evaluate``; for ``--render`` a
grasp run in the trainer's format (no training), rendered in process with OpenGL left out:
every refusal comes before a frame is drawn, so they run without a display."""

import contextlib
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from pi2jax import cli, evaluate, render
from pi2jax import config as config_lib
from pi2jax.run_dir import RunDir
from pi2jax.safe_io import UnsafePath

from toyrun import N_UPDATES as N, OVERRIDES, REPO, TEST_CONFIG, TRAIN, digest

GRASP = os.path.join(REPO, "configs", "test_grasp.yaml")
OUTPUTS = [f"run_config__session0{ext}" for ext in (".mp4", ".png", ".json")]

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


# ----------------------------------------------------------------------------- fixtures and helpers


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """Subprocesses share one compilation cache (``run.cache_dir: auto``): compiled once."""
    e = dict(os.environ, XDG_CACHE_HOME=str(tmp_path_factory.mktemp("xdg")))
    e.pop("JAX_COMPILATION_CACHE_DIR", None)
    return e


@pytest.fixture(scope="module")
def grasp(tmp_path_factory):
    """A finished grasp run as the trainer writes it: both sessions hold the initial policy."""
    exp = config_lib.build(config_lib.load(GRASP))
    out = tmp_path_factory.mktemp("grasp") / "run"
    os.makedirs(out / "checkpoints")
    (out / "config.yaml").write_text(config_lib.dump(exp.config))
    np.savez(out / "final_policy.npz", theta=np.stack([np.asarray(exp.policy.theta)] * 2),
             goal=np.stack([np.asarray(exp.policy.goal)] * 2), update=np.array([2, 2]))
    return out


@pytest.fixture
def grasp_copy(grasp, tmp_path):
    out = tmp_path / "grasp"
    shutil.copytree(grasp, out)
    return out


@pytest.fixture
def no_gl(monkeypatch):
    """No OpenGL backend: --render refuses after every check of the run, before drawing."""
    def none(*_):
        raise render.RenderError("no offscreen OpenGL backend works here (test)")

    monkeypatch.setattr(render, "select_gl_backend", none)


@pytest.fixture
def outside(tmp_path):
    d = tmp_path / "outside"
    d.mkdir()
    for name in ("a.mp4", "a.png", "a.json", "data.txt"):
        (d / name).write_text("IMPORTANT DATA\n")
    return d




def one_line(err: str) -> str:
    assert "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    return err.strip()


def refused(capsys, main, argv) -> str:
    """``main(argv)`` returns 2 with one line on stderr (returned)."""
    assert main([*map(str, argv)]) == 2
    return one_line(capsys.readouterr().err)


@contextlib.contextmanager
def unwritable(path):
    """``path`` (a directory) refuses new entries: mode 0555, or for root the immutable flag."""
    if os.geteuid() != 0:
        os.chmod(path, 0o555)
        try:
            yield
        finally:
            os.chmod(path, 0o755)
        return
    res = subprocess.run(["chattr", "+i", str(path)], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot make a directory unwritable for root here (chattr +i: {res.stderr.strip()})")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


def holds(proc, path, timeout=120.0):
    """Wait until ``proc`` has ``path`` open (the evaluation holds the run's .lock)."""
    if not os.path.isdir(f"/proc/{proc.pid}/fd"):
        pytest.skip("no /proc: cannot tell when the evaluation has begun")
    want, t = os.path.realpath(path), time.time()
    while time.time() - t < timeout:
        assert proc.poll() is None, proc.communicate()
        try:
            links = [os.readlink(f"/proc/{proc.pid}/fd/{n}") for n in os.listdir(f"/proc/{proc.pid}/fd")]
        except OSError:
            links = []
        if want in links:
            return
        time.sleep(0.001)
    raise AssertionError(f"{path} was never opened")


def handlers_installed(proc, signum, timeout=30.0):
    t = time.time()
    while time.time() - t < timeout and proc.poll() is None:
        with open(f"/proc/{proc.pid}/status") as f:
            caught = int(next(line for line in f if line.startswith("SigCgt:")).split()[1], 16)
        if caught >> (signum - 1) & 1:
            return
        time.sleep(0.002)


# ----------------------------------------------------------------------------- signals


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_evaluate_is_one_line_and_128_plus_signum(copy, env, signum):
    proc = subprocess.Popen([sys.executable, TRAIN, "--evaluate", str(copy)], cwd=REPO, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        holds(proc, copy / ".lock")  # the evaluation has begun: it reads the run under its shared lock
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    name = signal.Signals(signum).name
    line = one_line(err)
    assert proc.returncode == 128 + signum, err
    if (copy / "eval" / "run_config.json").exists():  # it ended the evaluation first
        assert line.startswith(f"train.py: stopped by {name} after the evaluation of {copy} was written ("), line
    else:
        assert line == (f"train.py: stopped by {name} while evaluating {copy} (nothing written); "
                        "run the same command again"), line
        assert not (copy / "eval").exists()


AT_ONCE = """
import sys
import pi2jax_cli  # loads pi2jax.signals without the package (no JAX)
signals = pi2jax_cli._import_early("signals")
sig = signals.Signals.for_command("t.py", exits=True)
sig.note("while reading the run (nothing written)")
with sig.at_once():
    open(sys.argv[1]).read()  # a named pipe without a writer: the open blocks
"""


def test_a_blocked_open_does_not_outlive_a_signal(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    proc = subprocess.Popen([sys.executable, "-c", AT_ONCE, str(fifo)], cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        handlers_installed(proc, signal.SIGTERM)
        time.sleep(0.2)  # into the open
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (proc.returncode, err) == (143, "t.py: stopped by SIGTERM while reading the run (nothing written)\n")


# ----------------------------------------------------------------------------- links in render/


@pytest.mark.parametrize("planted", ["files", "dir"])
def test_links_planted_in_render_are_refused_and_their_targets_untouched(grasp_copy, outside, no_gl, capsys,
                                                                               planted):
    d = grasp_copy / "render"
    if planted == "files":
        d.mkdir()
        for name, target in zip(OUTPUTS, ("a.mp4", "a.png", "a.json")):
            (d / name).symlink_to(outside / target)
    else:
        d.symlink_to(outside)
    before = digest(outside)
    err = refused(capsys, render.main, [grasp_copy, "--no-mjx"])
    where = d / OUTPUTS[0] if planted == "files" else d
    assert f"{where} is a symbolic link" in err, err
    assert digest(outside) == before and sorted(os.listdir(outside)) == sorted(before)


def fake_render(run_dir):
    """What _write_outputs gets from a render of one context (tiny frames, no OpenGL)."""
    frames = [np.full((64, 64, 3), 30 * i, np.uint8) for i in range(6)]
    results = [{"index": 0, "label": "[+0.000]", "native": {"initial": {"success": 0.0}, "learned": {"success": 1.0}}}]
    run = SimpleNamespace(run_dir=str(run_dir), overrides=())
    return run, {"session": 0, "gl_backend": None, "fps": 10.0}, results, [{"initial": frames, "learned": frames[::-1]}]


def test_render_replaces_what_is_planted_at_its_outputs_never_writes_through(tmp_path, outside):
    d = tmp_path / "run" / "render"
    d.mkdir(parents=True)
    (d / OUTPUTS[0]).symlink_to(outside / "a.mp4")
    (d / OUTPUTS[1]).symlink_to(outside / "a.png")
    os.mkfifo(d / OUTPUTS[2])
    reader = os.open(d / OUTPUTS[2], os.O_RDONLY | os.O_NONBLOCK)  # a writer that opened it would not block
    before = digest(outside)
    try:
        run, extra, results, videos = fake_render(tmp_path / "run")
        render._write_outputs(render._encoder(), run, extra, results, videos, lambda msg: None)
    finally:
        os.close(reader)
    assert digest(outside) == before
    for name in OUTPUTS:
        assert (d / name).is_file() and not (d / name).is_symlink(), name
    assert (d / OUTPUTS[0]).read_bytes()[4:8] == b"ftyp" and (d / OUTPUTS[1]).read_bytes()[:4] == b"\x89PNG"
    assert json.loads((d / OUTPUTS[2]).read_text())["strip_context"] == 0
    shutil.rmtree(d)
    d.symlink_to(outside)  # the folder itself
    with pytest.raises(UnsafePath, match="symbolic link"):
        render._write_outputs(render._encoder(), run, extra, results, videos, lambda msg: None)
    assert digest(outside) == before and sorted(os.listdir(outside)) == sorted(before)


# ----------------------------------------------------------------------------- the lock


def test_render_is_refused_while_a_run_writes_the_directory(grasp_copy, no_gl, capsys):
    with RunDir(grasp_copy) as writer:
        writer.lock()  # what --resume holds for the whole run
        err = refused(capsys, render.main, [grasp_copy, "--no-mjx"])
    assert f"{grasp_copy} is being written by a run (PID {os.getpid()}); try again when that run ends" in err, err
    assert not (grasp_copy / "render").exists()


# ----------------------------------------------------------------------------- faults


def test_render_refuses_a_named_pipe_at_its_json(grasp_copy, no_gl, capsys):
    (grasp_copy / "render").mkdir()
    os.mkfifo(grasp_copy / "render" / OUTPUTS[2])
    err = refused(capsys, render.main, [grasp_copy, "--no-mjx"])
    assert f"{grasp_copy / 'render' / OUTPUTS[2]} is a named pipe" in err, err
    assert os.listdir(grasp_copy / "render") == [OUTPUTS[2]]


@pytest.mark.parametrize("fault", ["fifo", "not json", "not this run's", "unwritable"])
def test_render_refuses_a_bad_mjx_evaluation_in_one_line(grasp_copy, no_gl, capsys, fault):
    d = grasp_copy / "eval"
    d.mkdir()
    path = d / "run_config.json"
    if fault == "fifo":
        os.mkfifo(path)  # reading it would wait for a writer
    elif fault == "not json":
        path.write_bytes(b'{"final_updates": [2, 2], "contexts": [')
    elif fault == "not this run's":  # the run's updates, one context of the five
        path.write_text(json.dumps({"final_updates": [2, 2], "quantities": ["cost", "success"], "contexts": [{}]}))
    before = digest(grasp_copy)
    with unwritable(d) if fault == "unwritable" else contextlib.nullcontext():
        err = refused(capsys, render.main, [grasp_copy, "--mjx"])  # on a CPU the MJX evaluation is read only when asked
    want = {"fifo": f"{path} is a named pipe", "not json": f"{path} is damaged (JSONDecodeError",
            "not this run's": f"{path} is damaged (ValueError: 1 contexts; the run has 5)",
            "unwritable": f"cannot write the MJX evaluation into {d}"}[fault]
    assert want in err, err
    assert digest(grasp_copy) == before and not (grasp_copy / "render").exists()


@pytest.mark.parametrize("fault", ["unwritable", "fifo"])
def test_evaluate_refuses_an_eval_dir_it_cannot_write(copy, capsys, fault):
    d = copy / "eval"
    d.mkdir()
    if fault == "fifo":
        os.mkfifo(d / "run_config.json")
    with unwritable(d) if fault == "unwritable" else contextlib.nullcontext():
        err = refused(capsys, evaluate.main, [copy])
    want = f"cannot write {d}" if fault == "unwritable" else f"{d / 'run_config.json'} is a named pipe"
    assert err.startswith(f"pi2jax.evaluate: error: cannot evaluate {copy}: ") and want in err, err
    assert os.listdir(d) == ([] if fault == "unwritable" else ["run_config.json"])


# ----------------------------------------------------------------------------- plots


@pytest.mark.slow
def test_a_plot_that_cannot_be_written_is_one_line_exit_1(tmp_path, env):
    """Past RLIMIT_FSIZE (SIGXFSZ ignored) every file of the toy run fits but the plots."""
    run = tmp_path / "run"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    res = subprocess.run([sys.executable, TRAIN, TEST_CONFIG, *OVERRIDES, "run.plots=true", "--out-dir", str(run),
                          "--quiet"], cwd=REPO, env=env, capture_output=True, text=True, timeout=600, preexec_fn=limit)
    line = one_line(res.stderr)
    assert res.returncode == 1, res.stderr
    assert line == f"train.py: error: File too large (the file-size limit: ulimit -f) ({run / 'learning_curve.png'})"
    assert json.loads((run / "meta.json").read_text())["sessions"][-1]["status"] == "failed"
    assert (run / "final_policy.npz").is_file() and not list(run.glob("*.png"))


# ----------------------------------------------------------------------------- arguments, pipes, paths, holders


@pytest.mark.parametrize("value", ["0", "nan", "-5", "inf"])
def test_fps_is_a_finite_number_above_0(grasp, no_gl, capsys, value):
    with pytest.raises(SystemExit) as e:
        render.main([str(grasp), "--fps", value, "--no-mjx"])
    assert e.value.code == 2
    err = one_line(capsys.readouterr().err)
    assert f"argument --fps: expected a finite number above 0, got '{value}'" in err, err
    with pytest.raises(render.RenderError, match="--fps must be a finite number above 0"):
        render.render_run(grasp, fps=float(value), mjx=False)
    assert not (grasp / "render").exists()


@pytest.mark.slow
def test_check_into_a_closed_pipe_is_quiet(env):
    read, write = os.pipe()
    os.close(read)  # train.py --check cfg | head -0
    try:
        res = subprocess.run([sys.executable, TRAIN, TEST_CONFIG, "--check"], cwd=REPO, env=env, stdout=write,
                             stderr=subprocess.PIPE, text=True, timeout=300)
    finally:
        os.close(write)
    assert (res.returncode, res.stderr) == (128 + signal.SIGPIPE, "")


def test_a_newline_in_a_run_path_is_escaped_in_every_line(copy, tmp_path, no_gl, capsys):
    odd = tmp_path / "a\nb"
    copy.rename(odd)
    shown = str(odd).replace("\n", "\\n")
    assert evaluate.main([str(odd)]) == 0  # the table and the files written
    out = capsys.readouterr().out
    assert f"evaluation of {shown} (" in out and f"written: {shown}/eval/run_config.json" in out, out
    assert "a\nb" not in out
    assert cli.main(["--resume", str(odd), f"run.n_updates={N}"]) == 0  # the trainer's log lines
    err = capsys.readouterr().err
    assert f"resumed {shown} at update {N}" in err and f"done: {shown} (" in err and "a\nb" not in err, err
    for main in (evaluate.main, render.main):  # refusals
        err = refused(capsys, main, [tmp_path / "gone\nrun"])
        assert "gone\\nrun: no such directory" in err, err
    lines = []
    run, extra, results, videos = fake_render(odd)
    render._write_outputs(render._encoder(), run, extra, results, videos, lines.append)
    assert lines == [f"written: {shown}/render/{OUTPUTS[0]}\n         {shown}/render/{OUTPUTS[1]}\n"
                     f"         {shown}/render/{OUTPUTS[2]}"]


def test_a_refusal_names_the_evaluation_that_holds_the_lock_not_a_dead_writer(copy, capsys):
    (copy / ".lock").write_text("4194303\n")  # the PID of the writer that made the run, long gone
    with RunDir(copy) as reader:
        reader.lock_shared()  # what --evaluate and --render hold
        for argv in (["--resume", copy, f"run.n_updates={N + 1}"],
                     [TEST_CONFIG, *OVERRIDES, "--out-dir", copy, "--overwrite"]):
            assert cli.main([*map(str, argv), "--quiet"]) == 2
            err = one_line(capsys.readouterr().err)
            assert "4194303" not in err, err
            pid = f", PID {os.getpid()}" if os.path.exists("/proc/locks") else ""
            assert re.search(rf"{re.escape(str(copy))} is in use by an evaluation or render \(shared lock{pid}\)", err), err
    assert (copy / ".lock").read_text() == "4194303\n"
