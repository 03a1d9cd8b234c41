"""The XLA flags pi2jax recommends (``pi2jax/xla_flags.py``): ``import pi2jax`` leaves
``XLA_FLAGS`` unchanged, ``apply()`` adds the recommended flags
and never changes one the user set, the module imports no JAX (``pi2jax_cli`` loads it before
JAX), and ``train.py`` runs with the flags applied (its run's ``meta.json`` says so)."""

import ast
import json
import os
import subprocess
import sys
import warnings

import pytest

from pi2jax import xla_flags

pytestmark = pytest.mark.medium

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCHEDULER = "xla_cpu_enable_concurrency_optimized_scheduler"
EMITTERS = "xla_cpu_use_fusion_emitters"
ON_010 = xla_flags._jaxlib_version().startswith("0.10.")


def _env(xla):
    """This process's environment with ``XLA_FLAGS`` unset (None) or ``xla``, the worktree first."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = REPO + os.pathsep + os.environ.get("PYTHONPATH", "")
    env["JAX_PLATFORMS"] = "cpu"
    if xla is not None:
        env["XLA_FLAGS"] = xla
    return env


def _python(code, xla=None, **kw):
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=_env(xla), capture_output=True, text=True,
                       timeout=300, **kw)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return r.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("xla", [None, "", "--xla_force_host_platform_device_count=2",
                                 f"--{EMITTERS}=true --xla_backend_optimization_level=1"])
def test_import_pi2jax_leaves_xla_flags_unchanged(xla):
    """import pi2jax leaves XLA_FLAGS unchanged (unset stays unset), and
    starts no JAX backend, so that pi2jax.xla_flags.apply() after it still takes effect."""
    code = ("import os, json, pi2jax, jax._src.xla_bridge as xb; "
            "print(json.dumps([os.environ.get('XLA_FLAGS'), len(xb._backends)]))")
    flags, backends = json.loads(_python(code, xla))
    assert flags == xla and backends == 0


def test_the_documented_call_is_on_the_package():
    import pi2jax

    assert pi2jax.xla_flags is xla_flags and "xla_flags" in pi2jax.__all__
    assert "pi2jax.xla_flags.apply()" in pi2jax.__doc__ and "pi2jax.xla_flags.apply()" in xla_flags.__doc__


def test_the_module_imports_no_jax():
    """pi2jax_cli loads pi2jax.xla_flags before anything imports JAX: neither it nor apply()
    imports JAX (or the package pi2jax, whose __init__ does), and its imports are stdlib only."""
    code = ("import sys, json, pi2jax_cli; m = pi2jax_cli._import_early('xla_flags'); added = m.apply(); "
            "print(json.dumps([added, sorted(k for k in sys.modules if k.split('.')[0] in ('jax', 'jaxlib', 'pi2jax'))]))")
    added, loaded = json.loads(_python(code))
    assert added == xla_flags.recommended({}) and loaded == ["pi2jax.xla_flags"], loaded
    tree = ast.parse(open(xla_flags.__file__).read())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported <= set(sys.stdlib_module_names) | {"__future__"}, imported - set(sys.stdlib_module_names)


@pytest.mark.parametrize("version, expected", [
    ("0.10.2", [f"--{SCHEDULER}=false", f"--{EMITTERS}=false"]),
    ("0.11.0", [f"--{SCHEDULER}=false"]),  # a later line may not know the emitters' flag
    ("", [f"--{SCHEDULER}=false"]),  # jaxlib not installed as a distribution
])
def test_recommended_follows_the_jaxlib_line(monkeypatch, version, expected):
    monkeypatch.setattr(xla_flags, "_jaxlib_version", lambda: version)
    assert xla_flags.recommended({}) == expected


def test_apply_adds_the_recommended_flags_once():
    env = {}
    added = xla_flags.apply(env)
    assert added == xla_flags.recommended({}) and f"--{SCHEDULER}=false" in added
    assert (f"--{EMITTERS}=false" in added) == ON_010
    assert env["XLA_FLAGS"] == " ".join(added)
    assert xla_flags.apply(env) == [] and env["XLA_FLAGS"] == " ".join(added)  # again: nothing to add


@pytest.mark.parametrize("user", [
    f"--{SCHEDULER}=true", f"--{SCHEDULER}=false", f"--{SCHEDULER}", f"--no{SCHEDULER}",
    f"--xla_force_host_platform_device_count=4 --{SCHEDULER}=true",
])
def test_apply_never_overrides_the_scheduler_flag_a_user_set(user):
    env = {"XLA_FLAGS": user}
    added = xla_flags.apply(env)
    assert not any(SCHEDULER in a for a in added)
    assert env["XLA_FLAGS"].startswith(user) and env["XLA_FLAGS"].split() == user.split() + added


@pytest.mark.skipif(not ON_010, reason="pi2jax recommends the emitters' flag on jaxlib 0.10 only")
@pytest.mark.parametrize("value", ["true", "false"])
def test_apply_never_overrides_the_emitters_flag_a_user_set(value):
    env = {"XLA_FLAGS": f"--xla_force_host_platform_device_count=4  --{EMITTERS}={value}"}
    assert xla_flags.apply(env) == [f"--{SCHEDULER}=false"]
    assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=4  --{EMITTERS}={value} --{SCHEDULER}=false"


def test_a_similar_flag_name_is_not_the_flag():
    env = {"XLA_FLAGS": f"--{SCHEDULER}_extra=1"}
    assert f"--{SCHEDULER}=false" in xla_flags.apply(env)


def test_apply_after_jax_started_warns_once(monkeypatch):
    """Here JAX has started its backend (pytest's process): the flags go into XLA_FLAGS, for
    child processes, with one warning that they take effect only in a new process."""
    import jax.numpy as jnp

    jnp.zeros(1).block_until_ready()
    monkeypatch.setattr(xla_flags, "_warned", False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    with pytest.warns(RuntimeWarning, match="new process"):
        added = xla_flags.apply()
    assert added and os.environ["XLA_FLAGS"].split() == ["--xla_force_host_platform_device_count=1", *added]
    monkeypatch.setenv("XLA_FLAGS", "")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert xla_flags.apply() == added  # added again, not warned again
        assert xla_flags.apply({}) == added  # another mapping than os.environ: no warning either


@pytest.mark.slow  # a train.py subprocess
def test_train_py_runs_with_the_flags_applied(tmp_path):
    """A tiny toy run of train.py, XLA_FLAGS set by the user for the emitters only: its
    meta.json records the user's flag kept and the scheduler flag added."""
    user = f"--{EMITTERS}=true" if ON_010 else "--xla_force_host_platform_device_count=1"
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "train.py", "configs/test_viapoint.yaml", "--out-dir", str(out),
                        "run.n_updates=1", "run.plots=false", "--quiet"], cwd=REPO, env=_env(user),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    with open(out / "meta.json") as f:
        recorded = json.load(f)["sessions"][-1]["xla_flags"]
    assert recorded.split() == [user, f"--{SCHEDULER}=false"], recorded
