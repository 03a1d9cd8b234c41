"""docs/architecture.md against the code: every library module is in its layer table, no
import goes up a layer, the scenes import no program, and the docs' engine example runs.

Imports are read with ``ast`` from the source (module level and inside functions)."""

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "architecture.md"


def _layers() -> dict[str, int]:
    """Each path of the doc's table (a file or a folder ending in /) -> its layer."""
    out = {}
    for line in DOC.read_text().splitlines():
        m = re.match(r"\| (\d) [\w ]+ \| (.+?) \| ", line)
        if m:
            for ref in re.findall(r"`([^`]+)`", m.group(2)):
                out[ref] = int(m.group(1))
    return out


LAYERS = _layers()


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(path: Path) -> int | None:
    rel = path.relative_to(ROOT).as_posix()
    if rel in LAYERS:
        return LAYERS[rel]
    folders = [(ref, n) for ref, n in LAYERS.items() if ref.endswith("/") and rel.startswith(ref)]
    return max(folders, key=lambda r: len(r[0]))[1] if folders else None


LIBRARY = {_module(p): p for p in sorted((ROOT / "pi2jax").rglob("*.py"))}


def _imports(path: Path, name: str):
    """(line, imported module) of every import of a module of ``LIBRARY`` in ``path``."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                pkg = pkg[: len(pkg) - node.level + 1]
                base = ".".join(pkg + ([base] if base else []))
            subs = [f"{base}.{a.name}" for a in node.names]
            yield from ((node.lineno, m) for m in (subs if any(s in LIBRARY for s in subs) else [base]))


def test_the_table_names_every_library_module_and_nothing_else():
    unmapped = [m for m, p in LIBRARY.items() if _layer(p) is None]
    assert not unmapped, f"docs/architecture.md: put these modules in a layer: {unmapped}"
    missing = [ref for ref in LAYERS if not (ROOT / ref).exists()]
    assert not missing, f"docs/architecture.md names what is not in the tree: {missing}"


def test_no_library_import_goes_up_a_layer():
    up = []
    for name, path in LIBRARY.items():
        mine = _layer(path)
        for line, target in _imports(path, name):
            if target in LIBRARY and target != name and _layer(LIBRARY[target]) > mine:
                up.append(f"{path.relative_to(ROOT)}:{line}: {name} (layer {mine}) imports {target} "
                          f"(layer {_layer(LIBRARY[target])})")
    assert not up, "\n".join(up)


def test_the_scenes_import_no_program():
    bad = []
    for path in sorted((ROOT / "envs").rglob("*.py")):
        for line, target in _imports(path, "envs." + _module(path).split(".", 1)[-1]):
            if target.split(".")[0] in ("scripts", "bench", "train", "pi2jax_cli", "examples", "paper"):
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {target}")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path):
    """The rule can fail: a core module importing the trainer, at module level or in a function."""
    fake = tmp_path / "dmp.py"
    fake.write_text("from pi2jax import trainer\n\ndef f():\n    from . import run_dir\n    import pi2jax.cli\n")
    core = _layer(LIBRARY["pi2jax.dmp"])
    found = [t for _, t in _imports(fake, "pi2jax.dmp") if t in LIBRARY and _layer(LIBRARY[t]) > core]
    assert found == ["pi2jax.trainer", "pi2jax.run_dir", "pi2jax.cli"]


def test_the_docs_engine_example_registers_an_engine():
    code = re.search(r"```python\n(# my_engine.py.*?)```", DOC.read_text(), re.S).group(1)
    check = code + "\nassert engines.BACKENDS[0].name == 'my-native'\nprint('ok')\n"
    out = subprocess.run([sys.executable, "-c", check], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
