"""The task contract (pi2jax/types.py): checked where a task is made, one line naming the
task, the attribute and what is wrong; the optional capabilities read through one record;
a rollout's outputs checked when traced; and docs/own_task.md's example runs and learns."""

import os
import re

import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from pi2jax import cli, tasks
from pi2jax.tasks import TaskError, toy
from pi2jax.types import Capabilities, DimGroup

from toyrun import REPO, TEST_CONFIG


class Point(toy.PointTask):
    """The via-point task with attributes replaced or removed (``edits``)."""

    edits: dict = {}

    def __init__(self, config, name):
        super().__init__(config, name)
        for attr, value in self.edits.items():
            if value is DELETE:
                if attr in vars(self):
                    delattr(self, attr)
            else:
                setattr(self, attr, value)

    def __getattribute__(self, attr):
        if attr != "edits" and attr in type(self).edits and type(self).edits[attr] is DELETE:
            raise AttributeError(attr)
        return super().__getattribute__(attr)


DELETE = object()


def register(name, **edits):
    """Register a via-point variant as ``name``: each keyword replaces that attribute
    (``DELETE``: removes it)."""
    cls = type(f"Point_{name}", (Point,), {"edits": edits})
    tasks.register(name, lambda overrides: cls(toy.make("viapoint", overrides).config, name))
    return name


def config_file(tmp_path, task_name, **run):
    with open(TEST_CONFIG) as f:
        d = yaml.safe_load(f)
    d["env"]["name"] = task_name
    d["run"].update(run)
    path = tmp_path / f"{task_name}.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def cli_refusal(capsys, argv) -> str:
    """``cli.main(argv)`` must exit 2 with exactly one line on stderr; returns it."""
    assert cli.main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


# ---------------------------------------------------------------------------- required attributes


def test_a_task_without_contexts_is_refused_in_one_line_with_exit_2(tmp_path, capsys):
    name = register("contract_no_contexts", contexts=DELETE)
    with pytest.raises(TaskError, match=r"task 'contract_no_contexts' has no attribute 'contexts'; .*\[C, \.\.\.\]"):
        tasks.make(name)
    out = tmp_path / "run"
    err = cli_refusal(capsys, [config_file(tmp_path, name), "--out-dir", out])
    assert "contract_no_contexts" in err and "'contexts'" in err
    assert not out.exists()  # refused before anything is written
    err = cli_refusal(capsys, [config_file(tmp_path, name), "--check"])
    assert "'contexts'" in err


@pytest.mark.parametrize("edits, needle", [
    (dict(noise_groups=(1, 2)), r"noise_groups \(1, 2\) sum to 3, not D = dmp.n_dims = 2"),
    (dict(noise_groups=(2.0,)), r"noise_groups is \(2.0,\); it must be a tuple of ints"),
    (dict(contexts=[[0.0]]), r"contexts is a list; it must be an array \[C, \.\.\.\]"),
    (dict(contexts=jnp.zeros(())), r"contexts has shape \(\); it must be an array \[C, \.\.\.\]"),
    (dict(contexts=jnp.zeros((0, 1))), r"contexts has shape \(0, 1\)"),
    (dict(n_primitives=0), r"n_primitives is 0; it must be an int P >= 1"),
    (dict(dmp="dmp"), r"dmp is a str; it must be a pi2jax.dmp.DmpConfig"),
    (dict(rollout=DELETE), r"has no attribute 'rollout'"),
    (dict(initial_policy=3), r"initial_policy is a int; it must be a method"),
])
def test_a_required_attribute_of_the_wrong_type_or_size_is_named(edits, needle):
    name = register(f"contract_{abs(hash(needle))}", **edits)
    with pytest.raises(TaskError, match=needle):
        tasks.make(name)


def test_an_initial_policy_of_the_wrong_shape_is_one_line_exit_2(tmp_path, capsys):
    def wrong(self):
        p = toy.PointTask.initial_policy(self)
        return p._replace(theta=p.theta[:, :, :-1])

    name = register("contract_short_theta")
    cls = type("Short", (toy.PointTask,), {"initial_policy": wrong})
    tasks.register(name, lambda overrides: cls(toy.make("viapoint", overrides).config, name))
    err = cli_refusal(capsys, [config_file(tmp_path, name), "--out-dir", tmp_path / "run"])
    assert "contract_short_theta" in err and "initial policy theta has shape (1, 2, 4)" in err
    assert not (tmp_path / "run").exists()


# ---------------------------------------------------------------------------- optional capabilities


@pytest.mark.parametrize("edits, needle", [
    (dict(cost_terms="acc"), r"cost_terms is 'acc'; it must be a tuple of metric names"),
    (dict(success_metric=1), r"success_metric is 1; it must be the name of a metric, or None"),
    (dict(dim_groups=(("a", "m", ("x", "y")), ("b", "m", ("z",)))), r"dim_groups has 2 entries; .* one .* per noise group"),
    (dict(dim_groups=(("a", "m", ("x",)),)), r"dim_groups\[0\] names 1 dims but noise group 0 has 2"),
    (dict(dim_groups=(("a", ("x", "y")),)), r"dim_groups\[0\] is .*; it must be \(name: str, unit: str, dims"),
    (dict(plot="plot.png"), r"plot is a str; it must be a method \(run_dir, history\)"),
    (dict(native_rollout=1.0), r"native_rollout is a float; it must be a method"),
    (dict(prepare_mjx=True), r"prepare_mjx is a bool; it must be a method \(\) -> None"),
    (dict(config={"dt": 0.01}), r"config is a dict; it must be a dataclass instance"),
    (dict(native_rollout=lambda p, c: None, native_prepare=lambda p, c: p),
     r"has native_prepare but not native_host, native_finish: a staged C MuJoCo rollout needs all of"),
    (dict(native_prepare=lambda p, c: p, native_host=lambda a: a, native_finish=lambda p, c, a, b: None),
     r"has the native rollout stages but no native_rollout"),
])
def test_a_malformed_optional_capability_is_named(edits, needle):
    name = register(f"contract_opt_{abs(hash(needle))}", **edits)
    with pytest.raises(TaskError, match=needle):
        tasks.make(name)


class Bare:
    """Only the Task protocol: the via-point task's required attributes, no optional one."""

    def __init__(self):
        t = toy.make("viapoint")
        self.name, self.dmp, self.n_primitives, self.noise_groups = "bare", t.dmp, 1, (2,)
        self.contexts, self.initial_policy, self.rollout = t.contexts, t.initial_policy, t.rollout


def test_capabilities_are_one_checked_record():
    caps = tasks.capabilities(Bare())
    assert isinstance(caps, Capabilities) and caps.name == "bare"
    assert caps.config is None and caps.native_rollout is None and caps.plot is None and caps.dim_groups is None
    assert not caps.success_declared and caps.cost_terms is None
    assert tasks.capabilities(tasks.make("viapoint")).config == toy.PointConfig()
    assert caps.success_name(["acc", "success"]) == "success" and caps.success_name(["acc"]) is None
    name = register("contract_roles", success_metric="via", cost_terms=["acc"], dim_groups=(("pos", "m", ["x", "y"]),))
    caps = tasks.capabilities(tasks.make(name))
    assert caps.success_declared and caps.success_name(["acc", "via", "success"]) == "via"
    assert caps.cost_terms == ("acc",) and caps.dim_groups == (DimGroup("pos", "m", ("x", "y")),)
    caps = tasks.capabilities(tasks.make(register("contract_no_success", success_metric=None)))
    assert caps.success_declared and caps.success_name(["success"]) is None  # declared: no success flag


def test_capabilities_are_computed_once_per_task(monkeypatch):
    """make checks a task and keeps its record: reading it again checks nothing; a task made
    without make is checked on its first read; a copy of a task has a record of its own."""
    import copy

    from pi2jax.tasks import base

    checked = []
    real = base.check
    monkeypatch.setattr(base, "check", lambda task, name=None: checked.append(task) or real(task, name))
    task = tasks.make("viapoint")
    assert len(checked) == 1
    caps = tasks.capabilities(task)
    assert tasks.capabilities(task) is caps and len(checked) == 1 and caps.trajectory == task.trajectory
    bare = Bare()
    assert tasks.capabilities(bare) is tasks.capabilities(bare) and len(checked) == 2
    twin = copy.copy(task)
    assert tasks.capabilities(twin).trajectory.__self__ is twin and len(checked) == 3  # not the original's methods


# ---------------------------------------------------------------------------- the rollout, when traced


def _per_step_metric(self, policy, context):
    r = toy.PointTask.rollout(self, policy, context)
    return r._replace(metrics={**r.metrics, "speed": jnp.zeros(self.dmp.n_steps)})


def _no_p_axis(self, policy, context):
    r = toy.PointTask.rollout(self, policy, context)
    return r._replace(terminal=r.terminal[0])


@pytest.mark.parametrize("rollout, needle", [
    (_per_step_metric, r"rollout metric 'speed' has shape \(50,\); metrics must be \[\] scalars per trial"),
    (_no_p_axis, r"rollout's terminal has shape \(\), not \[P\] = \(1,\)"),
])
def test_rollout_outputs_are_checked_when_traced_and_nothing_is_left(tmp_path, capsys, rollout, needle):
    name = f"contract_rollout_{rollout.__name__}"
    cls = type("Bad", (toy.PointTask,), {"rollout": rollout})
    tasks.register(name, lambda overrides: cls(toy.make("viapoint", overrides).config, name))
    out = tmp_path / "run"
    err = cli_refusal(capsys, [config_file(tmp_path, name), "--out-dir", out])
    assert re.search(needle, err), err
    assert not out.exists() and os.listdir(tmp_path) == [f"{name}.yaml"]  # the run directory made is removed


def test_an_entry_point_that_cannot_load_is_one_line(monkeypatch):
    import importlib.metadata

    ep = importlib.metadata.EntryPoint("broken", "no_such_module_here:make", tasks.ENTRY_POINT_GROUP)
    monkeypatch.setattr(tasks.base, "_entry_points", lambda: {"broken": ep})
    with pytest.raises(TaskError, match=r"task 'broken': its entry point 'no_such_module_here:make' cannot be loaded: "
                                        r"ModuleNotFoundError"):
        tasks.make("broken")


def test_a_declared_metric_that_the_rollout_lacks_is_named():
    task = tasks.make(register("contract_missing_role", success_metric="reached"))
    r = task.rollout(task.initial_policy(), task.contexts[0])
    with pytest.raises(TaskError, match=r"success_metric names 'reached', which is not a rollout metric"):
        tasks.check_rollout(task, r)
    assert tasks.check_rollout(tasks.make("viapoint"), r) is r


@pytest.mark.slow
def test_the_scenes_keep_the_contract_and_their_capabilities():
    for name in ("grasp", "pickplace"):
        caps = tasks.capabilities(tasks.make(name))  # checked: whatever a scene declares is well formed
        assert caps.config is not None and caps.native_replay is not None and caps.plot is not None, name
        assert caps.native_rollout is not None and caps.native_stages, name
        assert caps.prepare_mjx is not None, name  # they build their MJX model on first use
    grasp = tasks.capabilities(tasks.make("grasp"))  # its success flag: declared, or the metric named so
    assert grasp.success_name(["success", "terminal"]) == "success"


# ---------------------------------------------------------------------------- docs/own_task.md


@pytest.mark.medium
def test_the_own_task_example_runs_and_learns(tmp_path, monkeypatch):
    """Every Python block of docs/own_task.md, in order, in a fresh namespace."""
    text = (REPO_ROOT / "docs" / "own_task.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    ns = {"__name__": "own_task"}
    for block in blocks:
        exec(compile(block, "docs/own_task.md", "exec"), ns)
    history = ns["history"]
    assert history["cost"].shape == (16, 2)
    assert history["cost"][-1].mean() < 0.5 * history["cost"][0].mean()
    assert np.all(history["components"]["clear"][0] == 0.0)  # the straight line crosses the disc
    assert os.listdir(tmp_path) == []  # in memory: nothing written
    caps = tasks.capabilities(ns["task"])
    assert caps.success_metric == "clear" and caps.cost_terms == ("obstacle_cost", "acc_cost", "goal_cost")
    assert ns["task"].dmp.scaling == "none"


REPO_ROOT = __import__("pathlib").Path(REPO)


@pytest.mark.slow  # train.py subprocesses
def test_the_own_task_example_as_an_installed_entry_point(tmp_path):
    """docs/own_task.md's task as a package with a ``pi2jax.tasks`` entry point (a dist-info
    on the path, as pip would install it), trained and evaluated through train.py with the
    page's YAML config: the declared success metric is the one --evaluate counts."""
    import subprocess
    import sys

    text = (REPO_ROOT / "docs" / "own_task.md").read_text()
    module = re.findall(r"```python\n(.*?)```", text, re.S)[0].split("\ntasks.register(")[0]
    (tmp_path / "my_reach").mkdir()
    (tmp_path / "my_reach" / "__init__.py").write_text(module)
    info = tmp_path / "my_reach-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-reach\nVersion: 0.1.0\n")
    name, value = re.search(r'^(reach) = "(my_reach:make)"', text, re.M).groups()  # as the page declares it
    (info / "entry_points.txt").write_text(f"[pi2jax.tasks]\n{name} = {value}\n")
    config = yaml.safe_load(re.findall(r"```yaml\n(.*?)```", text, re.S)[0])
    config["run"].update(n_updates=3, n_sessions=2, out_dir=str(tmp_path / "runs" / "reach"))
    (tmp_path / "reach.yaml").write_text(yaml.safe_dump(config))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), REPO]))

    def train(*args):
        res = subprocess.run([sys.executable, os.path.join(REPO, "train.py"), *args], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr
        return res.stdout

    assert "reach (my_reach.ReachTask)" in train("--check", "reach.yaml")
    train("reach.yaml", "--quiet")
    report = train("--evaluate", str(tmp_path / "runs" / "reach"))
    assert "sessions with clear >= 0.9" in report, report
