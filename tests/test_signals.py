"""SIGINT / SIGTERM from start-up to the exit, and one-line refusals and I/O failures of
train.py: every stop exits 128 + signum with one line on stderr that says what exists on
disk (and the command that continues); every refusal is one line, exit 2; an I/O failure
of a started run is one line, exit 1."""

import os
import random
import re
import resource
import shlex
import signal
import subprocess
import sys
import time

import pytest

from pi2jax import cli
from pi2jax.signals import Interrupted, Signals, Stage, describe

from toyrun import REPO, TEST_CONFIG, TRAIN

# a run that does not end by itself: a late signal lands in the loop, never after the exit
FOREVER = ["run.n_updates=100000", "run.checkpoint_every=2", "run.plots=false", "run.n_sessions=2"]


# ------------------------------------------------------------------------------ in process


def test_describe_says_what_exists():
    term = signal.SIGTERM
    before = describe(term, Stage(target="/r/run"))
    assert "before the run directory was created (nothing written)" in before and "--resume" not in before
    assert "run the same command again" in before
    resuming = describe(term, Stage(target="/r/run", resume=True))
    assert "before resuming /r/run (nothing changed)" in resuming
    none = describe(term, Stage(target="/r/my run", exists=True))
    assert "before the first checkpoint" in none and "--resume '/r/my run' (from update 0)" in none
    assert "--overwrite" in none and "--overwrite" not in describe(term, Stage(target="/r", resume=True, exists=True))
    at = describe(signal.SIGINT, Stage(target="/r/run", exists=True, update=6), prog="pi2jax-train")
    assert at == ("stopped by SIGINT at update 6 (checkpoint 6 saved); continue with: "
                  "pi2jax-train --resume /r/run")
    done = describe(term, Stage(target="/r/run", exists=True, update=6, complete=True))
    assert "after the run was complete" in done and "--resume" not in done
    odd = describe(term, Stage(target="/r/a\nb", exists=True, update=1))
    assert len(odd.splitlines()) == 1  # a newline in a path does not break the one line


def test_a_training_run_joins_the_command_line_regime():
    before = signal.getsignal(signal.SIGTERM)
    sig = Signals.for_command("train.py")
    try:
        installed = signal.getsignal(signal.SIGTERM)
        with Signals(True) as inner:  # what train(handle_signals=True) does inside main
            assert signal.getsignal(signal.SIGTERM) is installed  # no handler of its own
            inner.runs_in("/r/run")
            inner.stop_if_signalled(None, created=False)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
            assert inner.signum == sig.signum == signal.SIGTERM  # one flag
            with pytest.raises(Interrupted) as e:
                inner.stop_if_signalled(4)
        assert e.value.update == 4 and e.value.run_dir == "/r/run"
        assert "at update 4 (checkpoint 4 saved)" in e.value.message()
        assert sig.stage.update == 4 and signal.getsignal(signal.SIGTERM) is installed
    finally:
        sig.restore()
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_signal_the_command_did_not_act_on_still_exits_128(monkeypatch, capsys, tmp_path):
    import pi2jax.trainer

    check_run = pi2jax.trainer.check_run

    def check_then_signal(*args, **kw):  # the signal comes after the last check
        report = check_run(*args, **kw)
        os.kill(os.getpid(), signal.SIGTERM)
        return report

    monkeypatch.setattr(pi2jax.trainer, "check_run", check_then_signal)
    before = signal.getsignal(signal.SIGTERM)
    assert cli.main([TEST_CONFIG, "--check", "--quiet", "--out-dir", str(tmp_path / "run")]) == 143
    err = capsys.readouterr().err
    assert err == ("train.py: stopped by SIGTERM before the run directory was created (nothing written); "
                   "run the same command again\n")
    assert signal.getsignal(signal.SIGTERM) is before  # in process: the handlers are put back
    # recorded before main (train.py records them while it imports): acted on at once
    assert cli.main([TEST_CONFIG, "--check", "--quiet"], caught=[signal.SIGINT]) == 130
    assert "stopped by SIGINT before the run directory" in capsys.readouterr().err


@pytest.mark.parametrize("argv,needle", [
    (["--bogus", TEST_CONFIG], "unrecognized arguments: --bogus"),
    ([TEST_CONFIG, "--out-dir"], "expected one argument"),
    ([TEST_CONFIG, "a.b=1", "other.yaml"], "expected a dotted.key=value override"),
    ([], "a config file is needed"),
    ([TEST_CONFIG, "--out-dir", "/tmp/a\0b"], "contains a NUL byte"),
    ([TEST_CONFIG, "--out-dir", "/tmp/" + "x" * 300], "NAME_MAX 255"),
    ([TEST_CONFIG, "--out-dir", "/tmp/" + "x" * 250], "less 14 for the temporary sibling"),
    ([TEST_CONFIG, "--out-dir", "/tmp/" + "d/" * 2000], "PATH_MAX"),
    ([TEST_CONFIG, "--out-dir", os.fsdecode(b"/tmp/\xff\xfe")], "not valid UTF-8"),
    (["--resume", "/tmp/\0"], "--resume contains a NUL byte"),
])
def test_refusals_are_one_line(capsys, argv, needle):
    with pytest.raises(SystemExit) as e:
        cli.parse_args(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("train.py: error: ") and "usage" not in err, err
    assert needle in err and err.endswith(" (see --help)\n"), err


# ------------------------------------------------------------------------------ train.py


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """train.py subprocesses share a compilation cache (the first one fills it)."""
    return dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path_factory.mktemp("xla")))


def start(env, *args, **kw):
    return subprocess.Popen([sys.executable, TRAIN, *map(str, args)], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


def handlers_installed(proc, signum, timeout=60.0):
    """Wait until ``proc`` catches ``signum`` (train.py's first line installs the handler;
    before it, the interpreter itself is starting and no Python code can run)."""
    t = time.time()
    while time.time() - t < timeout and proc.poll() is None:
        try:
            with open(f"/proc/{proc.pid}/status") as f:
                caught = int(next(line for line in f if line.startswith("SigCgt:")).split()[1], 16)
        except (OSError, StopIteration):
            return  # no /proc: fall back on the delays alone
        if caught >> (signum - 1) & 1:
            return
        time.sleep(0.002)


def ended(proc, timeout=120):
    _, err = proc.communicate(timeout=timeout)
    assert "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err  # the whole of stderr: one line
    return proc.returncode, err.strip()


def wait_for(path, proc, lines=0, timeout=120):
    t = time.time()
    while time.time() - t < timeout:
        assert proc.poll() is None, proc.communicate()
        if os.path.exists(path) and (not lines or sum(1 for _ in open(path)) >= lines):
            return
        time.sleep(0.002)
    raise AssertionError(f"{path} did not appear")


def checkpoints(run):
    d = os.path.join(run, "checkpoints")
    return sorted(int(n) for n in os.listdir(d) if n.isdigit()) if os.path.isdir(d) else []


def rerun(env, line, *extra):
    """Run the command a stop message advises (``continue with: train.py ...``)."""
    cmd = shlex.split(line.split("with: ", 1)[1].split(" (from")[0].split(", or ")[0])
    assert cmd[0] == "train.py"
    return subprocess.run([sys.executable, TRAIN, *cmd[1:], *extra, "--quiet"], cwd=REPO, env=env,
                          capture_output=True, text=True)


def assert_true_to_disk(line, run, signum):
    """The stop message says what the run directory holds."""
    name = signal.Signals(signum).name
    if not os.path.exists(run):
        assert f"stopped by {name} before the run directory was created (nothing written)" in line, line
        assert "--resume" not in line, line
    elif not checkpoints(run):
        assert f"stopped by {name} before the first checkpoint ({run} holds none yet)" in line, line
        assert f"--resume {run} (from update 0)" in line, line
    else:
        n = max(checkpoints(run))
        assert f"stopped by {name} at update {n} (checkpoint {n} saved); continue with: train.py --resume {run}" \
            in line, line


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_at_any_moment_of_start_up(tmp_path, env, signum):
    """Imports, set-up, compile, first updates: each stop is 128 + signum and one true line."""
    rng = random.Random(signum)
    for i, delay in enumerate(sorted(rng.uniform(0.05, 3.0) for _ in range(4))):
        run = str(tmp_path / f"run{i}")
        proc = start(env, TEST_CONFIG, *FOREVER, "--out-dir", run, "--quiet")
        handlers_installed(proc, signum)  # the delay counts from train.py's first line
        time.sleep(delay)
        proc.send_signal(signum)
        status, line = ended(proc)
        assert status == 128 + signum, (delay, line)
        assert line.startswith(f"train.py: stopped by {signal.Signals(signum).name} "), (delay, line)
        assert_true_to_disk(line, run, signum)


@pytest.mark.slow
def test_a_stop_before_the_first_checkpoint_then_resume(tmp_path):
    run = str(tmp_path / "run")
    cold = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "xla"))  # compiling: seconds to stop in
    proc = start(cold, TEST_CONFIG, *FOREVER, "--out-dir", run, "--quiet")
    wait_for(os.path.join(run, "config.yaml"), proc)  # the run directory appears before the compile
    proc.send_signal(signal.SIGINT)
    status, line = ended(proc)
    assert status == 130
    assert_true_to_disk(line, run, signal.SIGINT)
    res = rerun(cold, line, "run.n_updates=1")
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert checkpoints(run) == [0, 1]


@pytest.mark.slow
def test_a_stop_mid_run_names_the_checkpoint_then_resume(tmp_path, env):
    run = str(tmp_path / "run")
    proc = start(env, TEST_CONFIG, *FOREVER, "--out-dir", run, "--quiet")
    wait_for(os.path.join(run, "metrics.jsonl"), proc, lines=4)
    proc.send_signal(signal.SIGTERM)
    status, line = ended(proc)
    assert status == 143
    assert_true_to_disk(line, run, signal.SIGTERM)
    n = int(re.search(r"at update (\d+)", line).group(1))
    res = rerun(env, line, f"run.n_updates={n + 1}")
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert checkpoints(run)[-1] == n + 1


@pytest.mark.slow
def test_a_second_signal_stops_at_once_with_a_true_line(tmp_path, env):
    run = str(tmp_path / "run")
    proc = start(env, TEST_CONFIG, *FOREVER, "--out-dir", run, "--quiet")
    wait_for(os.path.join(run, "metrics.jsonl"), proc, lines=4)
    proc.send_signal(signal.SIGINT)  # recorded; the loop stops at its next step, saving first
    proc.send_signal(signal.SIGTERM)  # meanwhile: at once
    status, line = ended(proc)
    assert status == 143
    assert line == (f"train.py: stopped at once by a second SIGTERM; continue with: train.py --resume {run} "
                    "(from its latest complete checkpoint, or update 0 if it has none)")
    last = checkpoints(run)[-1]
    res = rerun(env, line, f"run.n_updates={last + 1}")
    assert res.returncode == 0 and res.stderr == "", res.stderr


HARNESS = """
import os, signal, sys, time
from pi2jax import cli, trainer
real = trainer._finish
def finish_then_signal(*args):  # the signal comes after the last check of the run
    history = real(*args)
    if os.environ["WHEN"] == "finish":
        os.kill(os.getpid(), signal.SIGTERM)
    return history
trainer._finish = finish_then_signal
status = cli.main(sys.argv[1:], until_exit=True)
if os.environ["WHEN"] == "exit":  # after main: while the interpreter would shut down
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(30)
sys.exit(status)
"""


@pytest.mark.slow
def test_a_signal_after_the_run_is_complete(tmp_path, env):
    run = str(tmp_path / "run")
    for when, args in (("finish", [TEST_CONFIG, "run.plots=false", "--out-dir", run]), ("exit", ["--resume", run])):
        proc = subprocess.Popen([sys.executable, "-c", HARNESS, *args, "--quiet"], cwd=REPO, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, env=dict(env, WHEN=when))
        status, line = ended(proc)
        assert status == 143, (when, line)  # never 0 after a signal
        assert line == (f"train.py: stopped by SIGTERM after the run was complete ({run}, update 6, "
                        "checkpoint 6 saved); nothing is left to run"), (when, line)
        assert os.path.isfile(os.path.join(run, "final_policy.npz")) and checkpoints(run)[-1] == 6


@pytest.mark.slow
def test_refusals_need_no_jax_and_are_one_line(tmp_path, env):
    for args in (["--bogus"], [TEST_CONFIG, "--out-dir", "/tmp/" + "x" * 300], [TEST_CONFIG, "--out-dir", b"/tmp/\xff"]):
        res = subprocess.run([sys.executable, "-X", "importtime", TRAIN, *args], cwd=REPO, capture_output=True, env=env)
        err = [ln for ln in res.stderr.decode().splitlines() if not ln.startswith("import time:")]
        imported = {ln.split("|")[-1].strip() for ln in res.stderr.decode().splitlines() if ln.startswith("import time:")}
        assert res.returncode == 2 and len(err) == 1 and err[0].startswith("train.py: error: "), err
        assert "jax" not in imported and "numpy" not in imported
    # a NUL byte from the config (a command line cannot hold one): found at the top, exit 2
    proc = start(env, TEST_CONFIG, 'run.out_dir="' + str(tmp_path) + '/a\\0b"', "--quiet")
    status, line = ended(proc)
    assert status == 2 and line.startswith("train.py: error: ") and "NUL" in line, line
    assert os.listdir(tmp_path) == []
    deep = str(tmp_path) + "/d" * 1500  # 3000 characters: too deep for os.makedirs
    proc = start(env, TEST_CONFIG, "--out-dir", deep, "--quiet")
    status, line = ended(proc)
    assert status == 2 and line.startswith("train.py: error: too many nested directories to create (")
    assert not os.path.exists(os.path.join(tmp_path, "d"))


@pytest.mark.slow
def test_a_file_size_limit_is_one_line_exit_1(tmp_path, env):
    """Past RLIMIT_FSIZE a write fails with EFBIG (SIGXFSZ ignored): first a checkpoint,
    then (a larger limit) the metrics; a fresh compilation cache cannot be written either."""
    for limit, needle, cache in ((2000, "train.py: checkpoint error: saving checkpoint step 0", "fresh"),
                                 (3000, "train.py: error: File too large (the file-size limit: ulimit -f)", None)):
        run = tmp_path / f"run{limit}"
        e = dict(env, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "xla")) if cache else env
        proc = start(e, TEST_CONFIG, "run.plots=false", "--out-dir", run, "--quiet",
                     preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)))
        status, line = ended(proc)
        assert status == 1 and line.startswith(needle) and "File too large" in line, line


@pytest.mark.slow  # console-script subprocesses
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_the_console_script_handles_a_signal_during_its_imports_too(tmp_path, env, signum):
    """pi2jax-train starts in pi2jax_cli (standard library only), not in the package whose
    __init__ imports JAX: a signal in those seconds is one line and 128 + signum."""
    script = os.path.join(os.path.dirname(sys.executable), "pi2jax-train")
    if not os.path.exists(script):
        pytest.skip("pi2jax-train is not installed beside this Python")
    proc = subprocess.Popen([script, TEST_CONFIG, *FOREVER, "--out-dir", str(tmp_path / "run"), "--quiet"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    handlers_installed(proc, signum)
    time.sleep(0.2)  # inside the imports of JAX
    proc.send_signal(signum)
    status, line = ended(proc)
    assert status == 128 + signum and line.startswith(f"pi2jax-train: stopped by {signal.Signals(signum).name} "), line
