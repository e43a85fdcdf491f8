"""DESIGN.md §2: who may import whom, down to the rooms of sim_bridge and protocol. The
firmware never sees the simulator."""

from __future__ import annotations

import ast

import pytest
from helpers import ROOT

OURS = {"protocol", "firmware_py", "sim_bridge", "groundstation", "asr_swarm"}
# A room is a package or a subpackage; a file belongs to the longest room that holds it.
ALLOWED = {
    "protocol": {"protocol"},  # the wire formats never depend on how they are carried
    "protocol.transport": {"protocol", "protocol.transport"},
    "firmware_py": {"firmware_py", "protocol", "protocol.transport"},
    "sim_bridge": {"sim_bridge"},
    "sim_bridge.world": {"sim_bridge.world", "protocol", "protocol.transport"},
    "sim_bridge.acoustic": {
        "sim_bridge.acoustic",
        "sim_bridge.world",  # the water's sound speed
        "protocol",
        "protocol.transport",
    },
    "sim_bridge.mission": {
        "sim_bridge.mission",
        "firmware_py",  # the search methods' names, to refuse a bad --method up front
        "protocol",
        "protocol.transport",
    },
    "sim_bridge.study": {
        "sim_bridge.study",
        "sim_bridge.acoustic",
        "sim_bridge.world",
        "firmware_py",
        "protocol",
    },
    "groundstation": {"groundstation", "protocol", "protocol.transport"},
    "asr_swarm": set(),  # the command line dispatches to every package
}
ROOMS = sorted(ALLOWED, key=len, reverse=True)


def room_of(module: str) -> str:
    return next(r for r in ROOMS if module == r or module.startswith(r + "."))


def module_of(path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(path):
    """(line, module) for every import of ours, the ``from a import b`` of a submodule
    ``b`` counted as ``a.b``."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                pkg = ROOT.joinpath(*sub.split("."))
                is_module = pkg.is_dir() or pkg.with_suffix(".py").exists()
                yield node.lineno, sub if is_module else node.module


def files_of(room: str):
    base = ROOT.joinpath(*room.split("."))
    return [p for p in sorted(base.rglob("*.py")) if room_of(module_of(p)) == room]


@pytest.mark.parametrize("room", sorted(ALLOWED))
def test_each_room_imports_only_what_it_may(room):
    files = files_of(room)
    assert files, f"no files in {room}: the table names a room that is gone"
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {mod}"
        for p in files
        for line, mod in imports_of(p)
        if mod.split(".")[0] in OURS and room != "asr_swarm" and room_of(mod) not in ALLOWED[room]
    ]
    assert not bad, "\n".join(bad)


def test_every_package_is_in_the_table():
    """A new subpackage has to be given its rule: none falls silently under its parent."""
    packages = {
        module_of(p)
        for top in OURS
        for p in (ROOT / top).rglob("__init__.py")
        if "tests" not in p.parts
    }
    rooms = set(ALLOWED)
    # search/, control/... are parts of the firmware's one room, not rooms of their own
    parts_of_a_room = {"firmware_py", "groundstation", "protocol.acoustic", "protocol.scenario"}
    missing = {
        p
        for p in packages
        if p not in rooms
        and not any(p.startswith(r + ".") or p == r for r in parts_of_a_room)
        and room_of(p) in {"sim_bridge", "protocol"}
    }
    assert not missing, f"packages without a rule: {sorted(missing)}"


def test_firmware_never_imports_sim_bridge_even_lazily():
    # ast.walk above already sees imports inside functions; this also catches importlib
    hits = [
        str(p.relative_to(ROOT))
        for p in (ROOT / "firmware_py").rglob("*.py")
        if "sim_bridge" in p.read_text()
    ]
    assert not hits, hits
