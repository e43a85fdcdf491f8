"""DESIGN.md §2: who may import whom. The firmware never sees the simulator."""

from __future__ import annotations

import ast

import pytest
from conftest import ROOT

OURS = {"protocol", "firmware_py", "sim_bridge", "groundstation", "asr_swarm"}
ALLOWED = {
    "protocol": {"protocol"},
    "firmware_py": {"firmware_py", "protocol"},
    "sim_bridge": {"sim_bridge", "protocol", "firmware_py"},
    "groundstation": {"groundstation", "protocol"},
    "asr_swarm": OURS,  # the command line dispatches to every package
}


def imports_of(path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module.split(".")[0]


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_what_it_may(package):
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {mod}"
        for p in sorted((ROOT / package).rglob("*.py"))
        for line, mod in imports_of(p)
        if mod in OURS and mod not in ALLOWED[package]
    ]
    assert not bad, "\n".join(bad)


def test_firmware_never_imports_sim_bridge_even_lazily():
    # ast.walk above already sees imports inside functions; this also catches importlib
    hits = [
        str(p.relative_to(ROOT))
        for p in (ROOT / "firmware_py").rglob("*.py")
        if "sim_bridge" in p.read_text()
    ]
    assert not hits, hits
