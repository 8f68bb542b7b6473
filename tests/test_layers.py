"""The package's layers: every import, at module level or inside a function, points downward, no circles.

core (chapters 1-7) < fast, lab (siblings: neither imports the other) < plotting < the top
(experiment, sweep, cli, io, runmode). ``vsa/__init__.py`` is the face and imports from all.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "vsa"
TOP = ("experiment", "sweep", "cli", "__main__", "io", "runmode")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(name: str) -> tuple[int, str]:
    """(rank, group) of a vsa module; a module may import lower ranks and its own group."""
    parts = name.split(".")
    if len(parts) == 1:
        return 9, "face"
    group = parts[1]
    rank = {"core": 0, "fast": 1, "lab": 1, "plotting": 2}.get(group, 3 if group in TOP else None)
    assert rank is not None, f"{name}: in no layer"
    return rank, group if rank < 3 else "top"


def imports(path: Path) -> set[str]:
    """Every vsa module ``path`` imports, anywhere in the file."""
    here = module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "vsa"}
        elif isinstance(node, ast.ImportFrom):
            base = (package[:len(package) - node.level + 1] if node.level else [])
            mod = ".".join(base + ([node.module] if node.module else []))
            if mod.split(".")[0] != "vsa":
                continue
            found.add(mod)
            for a in node.names:      # "from . import plotting" imports a module
                if (ROOT.parent / (mod.replace(".", "/") + "/" + a.name)).is_dir() or \
                        (ROOT.parent / (mod.replace(".", "/") + "/" + a.name + ".py")).exists():
                    found.add(f"{mod}.{a.name}")
    return found


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


@pytest.mark.parametrize("name", [n for n in MODULES if n != "vsa"])
def test_imports_point_downward(name):
    rank, group = layer(name)
    for target in imports(MODULES[name]):
        t_rank, t_group = layer(target)
        assert t_rank < rank or t_group == group, f"{name} imports {target}: upward or sideways"


def test_no_import_circles():
    graph = {n: {t for t in imports(p) if t in MODULES and t != n} for n, p in MODULES.items() if n != "vsa"}
    graph = {n: {t for t in ts if t != "vsa"} for n, ts in graph.items()}
    state = {}

    def visit(n, path):
        state[n] = "open"
        for t in graph.get(n, ()):
            assert state.get(t) != "open", f"import circle: {' -> '.join(path + [t])}"
            if t not in state:
                visit(t, path + [t])
        state[n] = "done"

    for n in graph:
        if n not in state:
            visit(n, [n])


def test_the_checker_sees_relative_and_function_level_imports(tmp_path):
    assert "vsa.core.checks" in imports(ROOT / "lab" / "reference.py")
    assert layer("vsa.fast.cache") == (1, "fast") and layer("vsa.cli") == (3, "top")
