"""The structure of ``envs/`` and of the library: no import cycles among the modules of
``envs/``, C MuJoCo engines that import no MJX, and across ``pi2jax/``, ``envs/``, ``bench/``
and ``scripts/`` the task contract kept (a task's optional attributes are read only through
:func:`pi2jax.tasks.capabilities`, never with ``getattr`` / ``hasattr`` outside
``pi2jax/tasks/``) and no module calling another module's private function.

The imports are read with ``ast`` from the source (every ``import`` and ``from ... import``,
at module level or inside a function, relative ones resolved), so a cycle hidden in a
function body counts too. The engines are also imported in a fresh interpreter, which must
not load ``mujoco.mjx``.
"""

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ENVS = ROOT / "envs"
PACKAGE = "envs"
# the C MuJoCo side: the engines, what they step with, the worker and the scene modules
ENGINES = ("envs.grasp.native", "envs.pickplace.native", "envs.lockstep", "envs.workers", "envs._worker",
           "envs.grasp.scene", "envs.pickplace.scene", "envs.hand", "envs.scene_config")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ENVS.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(ENVS.rglob("*.py"))}


def _imports(name: str, path: Path, known) -> tuple[set[str], set[str]]:
    """(envs modules that ``name`` imports, every absolute module name it imports)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    inside, everything = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                root = base[: len(base) - node.level + 1]
                mod = ".".join(root + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from . import hand" imports a module; "from .scene import X" a name of one
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            t = t.replace("pi2jax_envs", PACKAGE, 1) if t.startswith("pi2jax_envs") else t
            everything.add(t)
            if t in known and t != name:
                inside.add(t)
    return inside, everything


def _graph():
    mods = _modules()
    graph, absolute = {}, {}
    for name, path in mods.items():
        graph[name], absolute[name] = _imports(name, path, mods)
    return graph, absolute


def _cycle(graph) -> list[str] | None:
    """One import cycle of ``graph`` (a list of modules, first = last), or None."""
    state, stack = {}, []

    def visit(n):
        state[n] = "open"
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == "open":
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        state[n] = "done"
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_the_graph_is_read_from_the_source():
    graph, _ = _graph()
    assert "envs.grasp.env" in graph and "envs.pickplace.native" in graph
    assert "envs.grasp.scene" in graph["envs.grasp.env"] and "envs.hand" in graph["envs.pickplace.scene"]
    assert graph["envs.grasp"] <= {"envs"}  # the lazy package names its modules, importing only its loader


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles_among_envs_modules():
    graph, _ = _graph()
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


@pytest.mark.parametrize("engine", ENGINES)
def test_the_c_mujoco_side_imports_no_mjx(engine):
    graph, absolute = _graph()
    seen, todo = set(), [engine]
    while todo:  # everything it reaches inside envs/
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph[m])
    # "from mujoco import mjx" reads as the module "mujoco" and the name "mujoco.mjx"
    mjx_from = {m: sorted(i for i in absolute[m] if i.startswith("mujoco.mjx")) for m in seen}
    mjx_from = {m: v for m, v in mjx_from.items() if v}
    assert not mjx_from, f"{engine} reaches MJX through {mjx_from}"


def test_the_engines_load_no_mjx_when_imported(repo_root):
    code = ("import sys; import pi2jax_envs.grasp.native, pi2jax_envs.pickplace.native;"
            "bad = [m for m in sys.modules if m.startswith('mujoco.mjx')]; assert not bad, bad")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(repo_root), os.environ.get("PYTHONPATH")])))
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_scene_fields_are_declared_once():
    """Both configs take the physics, DMP, arm and blow-up fields from SceneConfig; only the
    documented per-task defaults are declared again."""
    from pi2jax_envs.grasp.config import GraspConfig
    from pi2jax_envs.pickplace.config import PickPlaceConfig
    from pi2jax_envs.scene_config import SceneConfig

    shared = set(SceneConfig.__annotations__)
    assert {"dmp_scaling", "impl", "arm_max_force", "max_qpos"} <= shared
    assert issubclass(GraspConfig, SceneConfig) and issubclass(PickPlaceConfig, SceneConfig)
    assert not shared & set(GraspConfig.__annotations__)
    assert shared & set(PickPlaceConfig.__annotations__) == {"dmp_scaling", "blowup_dist"}
    assert PickPlaceConfig().dmp_scaling == "none" and GraspConfig().dmp_scaling == "amplitude"


@pytest.mark.parametrize("name", ["grasp", "pickplace"])
def test_scene_fields_reach_the_task(name):
    from pi2jax import plots, strict, tasks

    small = {"dmp_dt": 0.05, "n_basis": 5} | ({"duration": 1.0} if name == "pickplace" else {})
    t = tasks.make(name, {**small, "dmp_scaling": "amplitude", "arm_max_force": 30.0})
    assert t.dmp.scaling == "amplitude" and t.arm.max_force == 30.0 and t.scene.arm == t.arm
    groups = plots.dim_groups(t, t.dmp.n_dims)  # the task's names, not "noise group 1, d0..."
    assert [len(g.dims) for g in groups] == list(t.noise_groups) and groups[0].unit == "m"
    assert set(t.cost_terms) >= {"terminal"}
    for key, value, match in (("impl", "cuda", r"env.impl: 'cuda' is not one of \['auto', 'jax', 'warp'\]"),
                              ("dmp_scaling", "both", "env.dmp_scaling: 'both' is not one of"),
                              ("max_speed", -1.0, "env.max_speed must be > 0")):
        with pytest.raises(strict.ConfigError, match=match):
            tasks.make(name, {**small, key: value})


def test_impl_warp_without_warp_lang_is_a_clear_error():
    import importlib.util

    from pi2jax import strict, tasks

    if importlib.util.find_spec("warp") is not None:
        pytest.skip("warp-lang is installed")
    with pytest.raises(strict.ConfigError, match="env.impl=warp needs the warp-lang package"):
        tasks.make("grasp", {"impl": "warp", "dmp_dt": 0.05})


def test_impl_auto_is_warp_on_a_gpu_with_warp_lang_and_jax_elsewhere(monkeypatch):
    import importlib.util

    from pi2jax import tasks
    from pi2jax_envs import mjx_lazy

    has_warp = importlib.util.find_spec("warp") is not None
    assert mjx_lazy.resolve_impl("auto", "cpu") == "jax"
    assert mjx_lazy.resolve_impl("auto", "gpu") == ("warp" if has_warp else "jax")
    assert mjx_lazy.resolve_impl("jax", "gpu") == "jax" and mjx_lazy.resolve_impl("warp", "cpu") == "warp"
    assert mjx_lazy.resolve_impl("auto", "gpu", warp_measured=False) == "jax"  # a scene not measured on Warp
    from pi2jax_envs.grasp.env import GraspTask
    from pi2jax_envs.pickplace.env import PickPlaceTask

    assert GraspTask.warp_measured and PickPlaceTask.warp_measured  # docs/gpu.md: what was measured
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "warp" else object())
    assert mjx_lazy.resolve_impl("auto", "gpu") == "jax"  # no warp-lang: never asked for
    t = tasks.make("grasp", {"dmp_dt": 0.05})
    assert t.config.impl == "auto" and tasks.capabilities(t).mjx_impl == "jax"  # this CPU


# ---------------------------------------------------------------------------- the library

SCANNED = ("pi2jax", "envs", "bench", "scripts")  # the folders whose modules the rules below hold for
CONTRACT = ROOT / "pi2jax" / "tasks"  # the contract module: the one reader of a task's optional attributes
# what reads a task's attributes on purpose, with the reason
ATTRIBUTE_READS_ALLOWED: dict = {}
NAMEDTUPLE_API = {"_replace", "_asdict", "_make", "_fields"}  # public by convention, though underscored
TASK_NAME = re.compile(r"^_?(\w+_)?task$")  # task, _task, native_task, ...


def _sources(roots=SCANNED) -> list[Path]:
    return [p for r in roots for p in sorted((ROOT / r).rglob("*.py"))]


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _chain(node) -> list[str] | None:
    """``a.b.c`` as ["a", "b", "c"], or None for an expression that is no dotted name."""
    names = []
    while isinstance(node, ast.Attribute):
        names.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return [node.id] + names[::-1]


def _scopes(tree):
    """(node, qualified name of the function or class it is in) for every node."""
    todo = [(tree, "")]
    while todo:
        node, scope = todo.pop()
        yield node, scope
        inner = scope
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            inner = f"{scope}.{node.name}" if scope else node.name
        todo.extend((child, inner) for child in ast.iter_child_nodes(node))


def _optional_capabilities() -> set[str]:
    from pi2jax.types import OPTIONAL_CAPABILITIES

    return set(OPTIONAL_CAPABILITIES)


def attribute_reads(path: Path, source: str | None = None) -> list[str]:
    """The ``getattr`` / ``hasattr`` calls of a module that read a task's attributes: on an
    expression naming a task (``task``, ``self._task``, ``task.config``, ...), or of an
    optional capability's name on anything (``getattr(t, "dim_groups", None)``)."""
    tree = ast.parse(source if source is not None else path.read_text(), str(path))
    optional, found = _optional_capabilities(), []
    for node, scope in sorted(_scopes(tree), key=lambda ns: (getattr(ns[0], "lineno", 0), getattr(ns[0], "col_offset", 0))):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "hasattr") and len(node.args) >= 2):
            continue
        chain = _chain(node.args[0]) or []
        attr = node.args[1].value if isinstance(node.args[1], ast.Constant) else None
        if any(TASK_NAME.match(n) for n in chain) or attr in optional:
            if (_rel(path), scope) not in ATTRIBUTE_READS_ALLOWED:
                found.append(f"{_rel(path)}:{node.lineno} in {scope or 'the module'}: {ast.unparse(node)}")
    return found


def _module_names() -> dict[str, Path]:
    """Dotted name -> file of every module of pi2jax/ and envs/ (envs also as pi2jax_envs)."""
    out = {}
    for path in _sources(("pi2jax", "envs")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
        if parts[0] == "envs":
            out[".".join(["pi2jax_envs"] + parts[1:])] = path
    return out


def private_calls(path: Path, source: str | None = None, modules: dict[str, Path] | None = None) -> list[str]:
    """Where a module calls a private function (``_name``) of another module of pi2jax/ or
    envs/: ``module._name(...)`` through an imported module, or ``from module import _name``."""
    modules = _module_names() if modules is None else modules
    tree = ast.parse(source if source is not None else path.read_text(), str(path))
    rel = path.relative_to(ROOT).with_suffix("").parts
    package = list(rel[:-1])  # what a relative import starts from (a package's __init__ included)
    own = modules.get(".".join(p for p in rel if p != "__init__"))
    bound, found = {}, []  # a name this module binds -> the dotted module it is
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.asname:
                    bound[a.asname] = a.name
                else:
                    bound[a.name.split(".")[0]] = a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            mod = ".".join(package[: len(package) - node.level + 1] + [node.module or ""]).strip(".") \
                if node.level else (node.module or "")
            for a in node.names:
                target = f"{mod}.{a.name}"
                if target in modules:
                    bound[a.asname or a.name] = target
                elif mod in modules and a.name.startswith("_") and not a.name.startswith("__") \
                        and modules[mod] != path:
                    found.append(f"{_rel(path)}:{node.lineno}: from {mod} import {a.name}")
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)):
            continue
        name = node.func.attr
        if not name.startswith("_") or name.startswith("__") or name in NAMEDTUPLE_API:
            continue
        chain = _chain(node.func.value)
        if not chain or chain[0] not in bound:
            continue
        dotted = ".".join([bound[chain[0]]] + chain[1:])
        if dotted in modules and modules[dotted] != own:
            found.append(f"{_rel(path)}:{node.lineno}: {ast.unparse(node.func)}(...) (a private function of {dotted})")
    return found


def test_the_scans_find_what_they_look_for():
    src = ROOT / "pi2jax" / "example.py"
    reads = attribute_reads(src, (
        "def f(task, t, exp):\n"
        "    a = getattr(task, 'cost_terms', None)\n"      # a task
        "    b = hasattr(exp.task, 'trajectory')\n"        # a task reached through another object
        "    c = getattr(task.config, 'axis', '?')\n"      # inside a task's attribute
        "    d = getattr(t, 'dim_groups', None)\n"         # an optional capability by name
        "    e = getattr(t, 'shape', None)\n"              # not a task's: fine
        "    return getattr(self._task, name)\n"))
    assert [r.split(": ", 1)[1] for r in reads] == [
        "getattr(task, 'cost_terms', None)", "hasattr(exp.task, 'trajectory')", "getattr(task.config, 'axis', '?')",
        "getattr(t, 'dim_groups', None)", "getattr(self._task, name)"]
    calls = private_calls(src, (
        "from pi2jax import batch, learner as lrn\n"
        "import pi2jax.evaluate\n"
        "from pi2jax.render_frames import _label, write_video\n"
        "def f(state):\n"
        "    batch._memory_available(1)\n"
        "    lrn._flat(state)\n"
        "    pi2jax.evaluate._context_label(state)\n"
        "    state._replace(x=1)\n"                     # a NamedTuple's method
        "    batch.memory_estimate(state)\n"            # public
        "    _own_helper()\n"))
    assert [c.split(": ", 1)[1].split(" (")[0] for c in calls] == [
        "from pi2jax.render_frames import _label", "batch._memory_available(...)", "lrn._flat(...)",
        "pi2jax.evaluate._context_label(...)"]


def test_a_tasks_optional_attributes_are_read_only_through_the_contract():
    """Outside pi2jax/tasks/ a task's capabilities are fields of its checked
    ``pi2jax.tasks.capabilities(task)`` (computed once, the undeclared rules applied there),
    never ``getattr(task, ...)`` / ``hasattr(task, ...)``."""
    found = [r for p in _sources() if not p.is_relative_to(CONTRACT) for r in attribute_reads(p)]
    assert not found, "read through pi2jax.tasks.capabilities(task) instead:\n" + "\n".join(found)


def test_no_module_calls_another_modules_private_function():
    modules = _module_names()
    found = [c for p in _sources() for c in private_calls(p, modules=modules)]
    assert not found, "make these public (renamed, with a docstring) or move them:\n" + "\n".join(found)


def envs_imports(path: Path, source: str | None = None) -> list[str]:
    """``path:line: import ...`` of every import of ``envs`` / ``pi2jax_envs`` in a module."""
    tree = ast.parse(source if source is not None else path.read_text())
    out = []
    for node in ast.walk(tree):
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
        out += [f"{_rel(path)}:{node.lineno}: import {n}" for n in names if n.split(".")[0] in ("envs", "pi2jax_envs")]
    return out


def test_the_library_never_imports_envs():
    """pi2jax/ reaches the scenes only through the task registry (``pi2jax.tasks.make``): an
    installed wheel has no ``envs`` folder, and a user's own task goes the same way."""
    assert envs_imports(ROOT / "x.py", "import envs.grasp\nfrom pi2jax_envs.pickplace import scene\nfrom . import envs\n") \
        == ["x.py:1: import envs.grasp", "x.py:2: import pi2jax_envs.pickplace"]
    found = [r for p in _sources(("pi2jax",)) for r in envs_imports(p)]
    assert not found, "make the task through pi2jax.tasks.make instead:\n" + "\n".join(found)


def library_graph(root: Path = ROOT / "pi2jax") -> dict[str, set[str]]:
    """Module -> the modules of pi2jax/ it imports (at module level or inside a function).

    ``from pkg import name`` imports the module ``pkg.name`` where there is one, else (a name
    defined in ``pkg``) the package ``pkg`` itself; relative imports are resolved."""
    mods = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in mods.items():
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        out = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                out |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                mod = (".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else []))
                       if node.level else (node.module or ""))
                for a in node.names:
                    target = f"{mod}.{a.name}"
                    out |= {target} if target in mods else ({mod} if mod in mods else set())
        graph[name] = out - {name}
    return graph


def test_the_library_graph_is_read_from_the_source():
    graph = library_graph()
    assert "pi2jax.learners" in graph["pi2jax.learner"]  # from pi2jax import learners: the module
    assert "pi2jax.pi2" in graph["pi2jax.learners.path_integral"]  # from pi2jax import pi2 as eq
    assert "pi2jax.report" in graph["pi2jax.trainer"]  # an import inside a function counts
    assert "pi2jax" not in graph["pi2jax.batch"]  # from pi2jax import tasks names a module, not the package


def test_no_import_circle_in_the_library():
    """pi2jax/ imports in one direction: a module never reaches itself through its imports
    (the learners, the trainer and the publishing modules included)."""
    graph = library_graph()
    found = _cycle(graph)
    assert found is None, "import circle: " + " -> ".join(found)


def test_every_package_of_the_library_is_declared_for_the_wheel():
    """A package folder missing from pyproject.toml's list works from a checkout but is left
    out of an installed wheel."""
    import tomllib

    declared = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = set()
    for top, name in (("pi2jax", "pi2jax"), ("envs", "pi2jax_envs")):
        for init in sorted((ROOT / top).rglob("__init__.py")):
            parts = init.parent.relative_to(ROOT / top).parts
            found.add(".".join((name, *parts)))
    assert found <= declared, f"add to [tool.setuptools] packages: {sorted(found - declared)}"
