"""Every module says what it is and which chapter teaches it; every public name has a docstring,
and a ``Parameters`` section, where there is one, names only arguments of the signature."""
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "vsa").rglob("*.py"))


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_module_docstring_names_an_existing_chapter(path):
    doc = ast.get_docstring(ast.parse(path.read_text()))
    assert doc and doc.splitlines()[0].strip(), f"{path}: no docstring"
    if path.name in ("__init__.py", "__main__.py") and path.parent.name != "vsa":
        return
    chapters = re.findall(r"``book/([\w.-]+\.ipynb)``", doc)
    assert chapters or path.name == "__main__.py", f"{path}: names no book chapter"
    for ch in chapters:
        assert (ROOT / "book" / ch).exists(), f"{path}: book/{ch} does not exist"


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_public_names_are_documented_with_their_own_arguments(path):
    tree = ast.parse(path.read_text())
    nodes = [n for top in tree.body for n in ([top] + (top.body if isinstance(top, ast.ClassDef) else []))]
    for node in nodes:
        if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) or node.name.startswith("_"):
            continue
        doc = ast.get_docstring(node)
        assert doc, f"{path}:{node.lineno} {node.name} has no docstring"
        if isinstance(node, ast.FunctionDef):
            m = re.search(r"Parameters\n-+\n(.*?)(\n\n[A-Z][a-z]+\n-+|\Z)", doc, flags=re.S)
            if m:
                args = {a.arg for a in node.args.args + node.args.kwonlyargs}
                args |= {f"**{node.args.kwarg.arg}" if node.args.kwarg else "", node.args.vararg.arg
                         if node.args.vararg else ""}
                for name in re.findall(r"^(\**\w+)(?:,\s*(\w+))*\s*:", m.group(1), flags=re.M):
                    for n in filter(None, name):
                        assert n in args or n.lstrip("*") in args, f"{path}:{node.lineno} {node.name}: {n}"
