"""The gallery's examples are well-formed sphinx-gallery scripts (``make docs`` runs them).

Running them takes minutes, so this suite only checks what a reader relies on: each compiles,
opens with a titled docstring, is cut into ``# %%`` cells with prose, imports only sklift, the
standard library and sklift's dependencies, reads no file outside the bundled and simulated
data, and names the origin of the bundled real data it uses.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("plot_*.py"))

# Top-level packages an example may import besides the standard library.
ALLOWED = {"sklift", "numpy", "pandas", "matplotlib", "sklearn", "scipy", "joblib", "torch"}

# Bundled data and the origin line their docstrings must carry.
ORIGINS = {
    "load_mouse3d": "github.com/talmolab/stac-mjx",
    "load_dannce_rig": "github.com/spoonsso/dannce",
}


def test_there_are_examples():
    assert (EXAMPLES / "README.rst").is_file()
    assert len(SCRIPTS) >= 7, [p.name for p in SCRIPTS]


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_example_is_a_gallery_script(path):
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    doc = ast.get_docstring(tree, clean=False)
    assert doc, f"{path.name} must open with a docstring: a title and an introduction"
    lines = doc.strip("\n").splitlines()
    assert len(lines) >= 3 and set(lines[1]) == {"="} and len(lines[1]) >= len(lines[0]), (
        f"{path.name}: the docstring's first line is the title, underlined with '='"
    )
    cells = re.findall(r"^# %%\n((?:#.*\n)+)", source, flags=re.MULTILINE)
    assert len(cells) >= 2, f"{path.name}: cut the script into '# %%' cells with prose"


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_example_imports_only_dependencies(path):
    tree = ast.parse(path.read_text())
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            roots.add(node.module.split(".")[0])
    extra = {r for r in roots - ALLOWED if r not in sys.stdlib_module_names}
    assert not extra, f"{path.name} imports {sorted(extra)}, which sklift does not depend on"


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_example_uses_bundled_or_simulated_data_only(path):
    source = path.read_text()
    assert "http://" not in source and "https://" not in source, f"{path.name} downloads"
    assert "shared/data" not in source, f"{path.name} reads data outside the package"
    doc = ast.get_docstring(ast.parse(source))
    for loader, origin in ORIGINS.items():
        if loader in source:
            assert origin in doc, f"{path.name} uses {loader}: name its origin ({origin})"


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_example_compiles(path):
    compile(path.read_text(), str(path), "exec")
