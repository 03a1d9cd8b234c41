"""Every package the code imports is declared in ``pyproject.toml``, so that the README's
install commands give a fresh machine all it needs (a test must not pass only because a
package happened to be installed by hand).

Static: the imports are read with ``ast`` (nothing is imported, no JAX), mapped to their
distributions with ``importlib.metadata.packages_distributions()`` and checked against
``pyproject.toml`` (``tomllib``):

* ``tests/*.py``: the base dependencies or the ``test`` extra;
* the library (``pi2jax/``, ``envs/``, ``train.py``): the base dependencies; a package of
  another extra only inside a function and under ``try/except ImportError`` (which raises
  the clear error naming the extra, as ``pi2jax.render._encoder`` does);
* the tools (``bench/*.py``, ``scripts/*.py``): the base dependencies or any extra.

Imports under ``try/except ImportError`` or after ``pytest.importorskip`` of the same module
are optional and left out (the library's ones must still name a package of an extra).
A distribution counts as declared if pyproject lists it or it is a requirement of one that
is listed (``importlib.metadata.requires``, walked); the second kind is reported in a
warning (e.g. numpy, which comes with jax), since a new version of the package that brings
it could drop it.
"""

from __future__ import annotations

import ast
import collections
import dataclasses
import functools
import importlib.metadata as md
import re
import sys
import tomllib
import warnings
from pathlib import Path

import pytest
from packaging.requirements import Requirement

REPO = Path(__file__).resolve().parent.parent
TESTS = ("tests/*.py",)
LIBRARY = ("pi2jax/**/*.py", "envs/**/*.py", "train.py")
TOOLS = ("bench/*.py", "scripts/*.py")
IMPORT_ERRORS = {"ImportError", "ModuleNotFoundError"}


@dataclasses.dataclass(frozen=True)
class Import:
    path: str  # relative to the root
    line: int
    module: str  # the top-level module
    in_function: bool
    guarded: bool  # under try/except ImportError, or after pytest.importorskip of it

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: import {self.module}"


class _Collector(ast.NodeVisitor):
    def __init__(self, path: str):
        self.path = path
        self.imports: list[Import] = []
        self.depth = 0  # functions around the node
        self.guard = 0  # try blocks catching ImportError around the node
        self.skipped: list[set[str]] = [set()]  # per scope, modules importorskip'd so far

    def _add(self, node: ast.AST, name: str) -> None:
        top = name.split(".")[0]
        guarded = self.guard > 0 or any(top in s for s in self.skipped)
        self.imports.append(Import(self.path, node.lineno, top, self.depth > 0, guarded))

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(node, alias.name)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level == 0 and node.module:  # relative imports are first-party
            self._add(node, node.module)

    def visit_Call(self, node: ast.Call) -> None:
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
        arg = node.args[0] if node.args else None
        if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            if name == "importorskip":
                self.skipped[-1].add(arg.value.split(".")[0])
            elif name in ("import_module", "__import__"):
                self._add(node, arg.value)
        self.generic_visit(node)

    def _function(self, node: ast.AST) -> None:
        self.depth += 1
        self.skipped.append(set())
        self.generic_visit(node)
        self.skipped.pop()
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_Try(self, node: ast.Try) -> None:
        catches = any(_catches_import_error(h.type) for h in node.handlers)
        self.guard += catches
        for stmt in node.body:
            self.visit(stmt)
        self.guard -= catches
        for part in (node.handlers, node.orelse, node.finalbody):
            for stmt in part:
                self.visit(stmt)

    visit_TryStar = visit_Try

    def visit_If(self, node: ast.If) -> None:
        test = node.test
        if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
                isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"):
            for stmt in node.orelse:  # the body runs only under a type checker
                self.visit(stmt)
            return
        self.generic_visit(node)


def _catches_import_error(t: ast.expr | None) -> bool:
    if t is None:  # a bare except
        return True
    if isinstance(t, ast.Tuple):
        return any(_catches_import_error(e) for e in t.elts)
    return isinstance(t, ast.Name) and t.id in IMPORT_ERRORS


def collect(root: Path, patterns) -> list[Import]:
    """The imports of the files matching ``patterns`` under ``root`` (module level and in
    functions), in file order."""
    out = []
    for pattern in patterns:
        for f in sorted(root.glob(pattern)):
            c = _Collector(f.relative_to(root).as_posix())
            c.visit(ast.parse(f.read_text(), filename=str(f)))
            out.extend(c.imports)
    return out


# ---------------------------------------------------------------------------- pyproject


def norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


@dataclasses.dataclass
class Declared:
    """What pyproject.toml declares: the project's name, first-party modules and, per
    requirement set, the distributions it brings (normalized name -> how: "" if listed,
    else the chain of the declared one that requires it)."""

    name: str
    first_party: set[str]
    base: dict[str, str]
    extras: dict[str, dict[str, str]]

    def of(self, *extras: str) -> dict[str, str]:
        out = {}
        for d in (self.extras[e] for e in extras):
            for k, v in d.items():
                if k not in out or (v == "" and out[k] != ""):
                    out[k] = v
        for k, v in self.base.items():
            if k not in out or out[k] != "":  # listed in an extra, else the base's chain
                out[k] = v
        return out


def declared(pyproject: Path) -> Declared:
    with open(pyproject, "rb") as f:
        data = tomllib.load(f)
    project = data["project"]
    name = norm(project["name"])
    opt = {e: [Requirement(r) for r in reqs] for e, reqs in project.get("optional-dependencies", {}).items()}

    def own(reqs: list[Requirement], seen: frozenset = frozenset()) -> list[Requirement]:
        """Requirements with the project's own extras (``name[extra]``) expanded."""
        out = []
        for r in reqs:
            if norm(r.name) == name:
                for e in sorted(set(r.extras) - seen):
                    out += own(opt[e], seen | {e})
            else:
                out.append(r)
        return out

    setuptools = data.get("tool", {}).get("setuptools", {})
    first = {p.split(".")[0] for p in setuptools.get("packages", [])}
    first |= {str(d).split("/")[0] for d in setuptools.get("package-dir", {}).values() if d}
    first.add(name.replace("-", "_"))
    base = _closure(own([Requirement(r) for r in project.get("dependencies", [])]))
    return Declared(name, first, base, {e: _closure(own(reqs)) for e, reqs in opt.items()})


def _closure(reqs: list[Requirement]) -> dict[str, str]:
    """The listed distributions ("") and those they require, as installed here ("via a")."""
    env_extras = lambda extras: [{"extra": e} for e in sorted(extras) or [""]]  # noqa: E731
    out = {}
    todo = collections.deque()  # breadth first: the shortest chain
    for r in reqs:
        if r.marker is None or any(r.marker.evaluate(e) for e in env_extras(set())):
            out[norm(r.name)] = ""
            todo.append((r.name, set(r.extras), r.name))
    while todo:
        dist, extras, chain = todo.popleft()
        try:
            requires = md.requires(dist) or []
        except md.PackageNotFoundError:
            continue  # not installed here: its requirements are unknown
        for s in requires:
            r = Requirement(s)
            if r.marker is not None and not any(r.marker.evaluate(e) for e in env_extras(extras)):
                continue
            k = norm(r.name)
            if k not in out:
                out[k] = f"{chain} -> {r.name}"
                todo.append((r.name, set(r.extras), out[k]))
    return out


@functools.lru_cache(maxsize=None)
def _module_dists() -> dict[str, tuple[str, ...]]:
    return {m: tuple(norm(d) for d in ds) for m, ds in md.packages_distributions().items()}


def distributions(module: str) -> tuple[str, ...]:
    """The installed distributions that provide ``module``; else its own name (not installed)."""
    return _module_dists().get(module) or (norm(module),)


def is_first_party(imp: Import, root: Path, decl: Declared) -> bool:
    if imp.module in decl.first_party:
        return True
    here = (root / imp.path).parent  # a sibling module (tests' reference, toyrun, conftest)
    return (here / f"{imp.module}.py").is_file() or (here / imp.module / "__init__.py").is_file()


# ---------------------------------------------------------------------------- the check


@dataclasses.dataclass
class Report:
    undeclared: list[str]
    transitive: dict[str, str]  # module -> "dist (via chain), first at file:line"


def check(root: Path, patterns, allowed, *, guarded_allowed=None, needs_function: bool = False) -> Report:
    """Imports of ``patterns`` under ``root`` whose distribution ``allowed`` (a mapping as
    :meth:`Declared.of` gives) lacks.

    Guarded imports are left out unless ``guarded_allowed`` is given: then they must be in
    ``allowed`` or in ``guarded_allowed``, and (``needs_function``) inside a function.
    """
    decl = declared(root / "pyproject.toml")
    rep = Report([], {})
    for imp in collect(root, patterns):
        if imp.module in sys.stdlib_module_names or imp.module == "__future__" or is_first_party(imp, root, decl):
            continue
        dists = distributions(imp.module)
        if imp.guarded and guarded_allowed is None:
            continue
        how = next((allowed[d] for d in dists if d in allowed and allowed[d] == ""), None)
        how = how if how is not None else next((allowed[d] for d in dists if d in allowed), None)
        if how is None and imp.guarded:
            how = next((guarded_allowed[d] for d in dists if d in guarded_allowed), None)
            if how is not None and needs_function and not imp.in_function:
                rep.undeclared.append(
                    f"{imp} ({'/'.join(dists)}): a package of an extra, imported at module level; import it "
                    f"inside the function that needs it, with a clear error naming the extra")
                continue
        if how is None:
            installed = "" if imp.module in _module_dists() else ", not installed here"
            rep.undeclared.append(f"{imp} (distribution {'/'.join(dists)}{installed})")
        elif how:
            rep.transitive.setdefault(imp.module, f"{'/'.join(dists)} via {how}, first at {imp.path}:{imp.line}")
    return rep


def _assert_declared(rep: Report, where: str, fix: str) -> None:
    if rep.transitive:
        warnings.warn(
            f"{where}: imported but not declared directly in pyproject.toml (they come as requirements of "
            "declared packages): " + "; ".join(f"{m} ({v})" for m, v in sorted(rep.transitive.items())),
            stacklevel=2)
    assert not rep.undeclared, (
        f"{where}: imports of packages that pyproject.toml does not declare (neither directly nor as a "
        f"requirement of a declared package); {fix}:\n  " + "\n  ".join(rep.undeclared)
        + ("\n(declared only as requirements of others, accepted: "
           + "; ".join(f"{m} ({v})" for m, v in sorted(rep.transitive.items())) + ")" if rep.transitive else ""))


def test_tests_import_only_the_base_dependencies_and_the_test_extra():
    decl = declared(REPO / "pyproject.toml")
    _assert_declared(check(REPO, TESTS, decl.of("test")), "tests/",
                     'add the package to the "test" extra ([project.optional-dependencies] in pyproject.toml), '
                     'or skip the test without it: pytest.importorskip("module", reason="...")')


def test_library_imports_only_the_base_dependencies():
    decl = declared(REPO / "pyproject.toml")
    _assert_declared(check(REPO, LIBRARY, decl.of(), guarded_allowed=decl.of(*decl.extras), needs_function=True),
                     "the library (pi2jax/, envs/, train.py)",
                     "add it to the base dependencies, or to an extra and import it only inside the function "
                     'that needs it, under try/except ImportError with a clear error ("pip install -e .[extra]")')


def test_tools_import_only_declared_packages():
    decl = declared(REPO / "pyproject.toml")
    _assert_declared(check(REPO, TOOLS, decl.of(*decl.extras)), "bench/, scripts/",
                     "add it to the base dependencies or to an extra")


def test_the_test_extra_includes_the_render_extra():
    """The suite renders on a fresh machine (where OpenGL works) instead of skipping."""
    decl = declared(REPO / "pyproject.toml")
    assert set(decl.extras["render"]) - set(decl.of("test")) == set()


# ---------------------------------------------------------------------------- the collector


PYPROJECT = """\
[project]
name = "demo"
dependencies = ["numpy", "matplotlib"]
[project.optional-dependencies]
test = ["pytest"{test}]
render = ["imageio", "imageio-ffmpeg"]
[tool.setuptools]
packages = ["demo", "demo.sub"]
"""

TEST_SOURCE = """\
import os
import numpy as np
import pytest
import helper                      # a sibling module of the tests
from demo.sub import thing         # first-party
from . import local                # relative
import imageio.v2 as imageio       # the render extra only
from PIL import Image              # pillow comes with matplotlib

try:
    import yaml                    # optional
except ImportError:
    yaml = None

def test_x():
    import scipy.stats             # undeclared, inside a function
    tifffile = pytest.importorskip("tifffile", reason="optional reader")
    import tifffile.tiff           # after importorskip
"""

LIBRARY_SOURCE = """\
import importlib
import imageio                     # an extra's package at module level

def encoder():
    try:
        import imageio.v2
        importlib.import_module("imageio_ffmpeg")
    except ImportError as e:
        raise RuntimeError("pip install -e .[render]") from e

def plain():
    import imageio                 # in a function, no clear error

try:
    import imageio                 # guarded, but at module level
except ImportError:
    imageio = None

def other():
    try:
        import not_declared_anywhere
    except ImportError:
        raise
"""


def _project(tmp_path: Path, test_extra: str = "") -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "pyproject.toml").write_text(PYPROJECT.format(test=test_extra))
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "helper.py").write_text("")
    (tmp_path / "tests" / "test_a.py").write_text(TEST_SOURCE)
    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "lib.py").write_text(LIBRARY_SOURCE)
    return tmp_path


def test_collector_flags_an_undeclared_import(tmp_path):
    root = _project(tmp_path)
    imps = collect(root, ["tests/*.py"])
    assert [(i.module, i.in_function, i.guarded) for i in imps if i.module in ("yaml", "scipy", "tifffile")] == [
        ("yaml", False, True), ("scipy", True, False), ("tifffile", True, True)]

    rep = check(root, ["tests/*.py"], declared(root / "pyproject.toml").of("test"))
    assert [u.split(" (")[0] for u in rep.undeclared] == [
        "tests/test_a.py:7: import imageio", "tests/test_a.py:16: import scipy"], rep.undeclared
    assert "matplotlib" in rep.transitive["PIL"]  # accepted, but reported
    with pytest.raises(AssertionError, match=r"(?s)tests/test_a.py:7: import imageio.*PIL"), \
            pytest.warns(UserWarning, match=r"PIL \(pillow via matplotlib -> pillow"):
        _assert_declared(rep, "tests/", "add it")

    # declared through the project's own extra: accepted
    root2 = _project(tmp_path / "b", test_extra=', "demo[render]", "scipy"')
    rep = check(root2, ["tests/*.py"], declared(root2 / "pyproject.toml").of("test"))
    assert rep.undeclared == []


def test_collector_holds_the_library_to_the_base_dependencies(tmp_path):
    root = _project(tmp_path)
    decl = declared(root / "pyproject.toml")
    assert decl.first_party >= {"demo"}
    rep = check(root, ["demo/*.py"], decl.of(), guarded_allowed=decl.of(*decl.extras), needs_function=True)
    lines = sorted(int(u.split(":")[1]) for u in rep.undeclared)
    # module level (2), in a function without a clear error (12), guarded at module level (15),
    # guarded but in no extra (21); encoder()'s imports (6, 7) are fine
    assert lines == [2, 12, 15, 21], rep.undeclared
