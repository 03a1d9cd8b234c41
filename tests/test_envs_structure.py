"""The structure of ``envs/``: no import cycles among its modules, and C MuJoCo engines that
import no MJX.

The imports are read with ``ast`` from the source (every ``import`` and ``from ... import``,
at module level or inside a function, relative ones resolved), so a cycle hidden in a
function body counts too. The engines are also imported in a fresh interpreter, which must
not load ``mujoco.mjx``.
"""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ENVS = Path(__file__).resolve().parent.parent / "envs"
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
    for key, value, match in (("impl", "cuda", r"env.impl: 'cuda' is not one of \['jax', 'warp'\]"),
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
