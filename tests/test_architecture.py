"""The house's import directions (docs/architecture.md), read from the package's own source with ast.

Every ``import`` and ``from ... import`` in ``alpha5_planner/`` (at module level or inside a
function: a lazy import is still a dependency) is resolved to the *room* it reaches: the first name
under ``alpha5_planner`` (``planning``, ``bridge``, ``reactive``, ...). The rules below are the
table of docs/architecture.md; a new import that runs the wrong way fails here, naming the file
and the line.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "alpha5_planner"

#: The planning core: the model, the scene, collision, fields, search, planners, planning,
#: trajectories, plots. It imports none of the rooms built on top of it.
CORE = {"params", "urdf", "robot", "kinematics", "scene", "motion_bounds", "collision", "fields", "search", "planners",
        "planning", "trajectory", "exceptions", "plots"}
#: Rooms on top of the core, which the core never imports.
ABOVE_CORE = {"bridge", "reactive", "viewer", "benchmark", "batch", "queries", "commands", "cli"}


def _room(dotted: str) -> str:
    """The room of ``alpha5_planner.X.Y``: X if it is a module or package there, else the package itself."""
    parts = dotted.split(".")
    if len(parts) < 2:
        return "__init__"
    name = parts[1]
    if (PKG / f"{name}.py").exists() or (PKG / name / "__init__.py").exists():
        return name
    return "__init__"  # a name defined in alpha5_planner/__init__.py (``from . import __version__``)


def _imports():
    """(room, file, line, target dotted name) for every import of an alpha5_planner module in the package."""
    out = []
    for f in sorted(PKG.rglob("*.py")):
        rel = f.relative_to(PKG.parent).with_suffix("")
        mod = ".".join(rel.parts)
        pkg = mod[: -len(".__init__")] if mod.endswith(".__init__") else mod.rsplit(".", 1)[0]
        room = _room(mod if not mod.endswith(".__init__") else pkg) if mod != "alpha5_planner.__init__" else "__init__"
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                    if node.module:
                        targets = [".".join(base + [node.module])]
                    else:
                        targets = [".".join(base + [a.name]) for a in node.names]
                else:
                    targets = [node.module]
            for t in targets:
                if t == "alpha5_planner" or t.startswith("alpha5_planner."):
                    out.append((room, f.relative_to(PKG.parent).as_posix(), node.lineno, t))
    return out


IMPORTS = _imports()


def _edges(src=None, dst=None):
    return [(r, f, ln, t) for r, f, ln, t in IMPORTS
            if (src is None or r in src) and (dst is None or _room(t) in dst) and _room(t) != r]


def _fmt(bad) -> str:
    return "\n".join(f"{f}:{ln} ({r}) imports {t}" for r, f, ln, t in bad)


def test_the_reader_sees_the_imports_it_must():
    """The rules below are only as good as the reader: it sees the lazy and the relative imports it must."""
    seen = {(r, _room(t)) for r, _, _, t in IMPORTS}
    # relative, module level (reactive/loop.py: from ..bridge.arm import ...)
    assert ("reactive", "bridge") in seen
    # lazy, inside a function (commands/view.py: from ..viewer import ...)
    assert ("commands", "viewer") in seen
    # two levels up inside a subpackage (benchmark/runner.py: from ..planning import ...)
    assert ("benchmark", "planning") in seen
    assert len(IMPORTS) > 100


@pytest.mark.parametrize("room", sorted(CORE))
def test_the_core_never_imports_the_rooms_above_it(room):
    bad = _edges(src={room}, dst=ABOVE_CORE | {"__main__"})
    assert not bad, "the planning core imports upward:\n" + _fmt(bad)


def test_the_bridge_needs_only_the_numbers_the_errors_and_trajectories():
    bad = _edges(src={"bridge"}, dst=None)
    # "__init__": ``import alpha5_planner`` to find the package's folder (the emulator subprocess)
    bad = [e for e in bad if _room(e[3]) not in {"params", "exceptions", "trajectory", "__init__"}]
    assert not bad, "the bridge reaches beyond params, exceptions and trajectory:\n" + _fmt(bad)


def test_the_viewer_is_a_leaf_only_commands_import_it():
    bad = _edges(src=None, dst={"viewer"})
    bad = [e for e in bad if e[0] != "commands"]
    assert not bad, "the viewer is imported from inside the package:\n" + _fmt(bad)


def test_the_viewer_imports_only_what_its_row_names():
    """Its row of docs/architecture.md: the model, the scene, collision, trajectories, the jaws'
    shapes of ``pick``, the plan file's reader in ``planning``, and of the bridge only
    ``bridge.recording`` (the recording format's reader)."""
    rooms = {"params", "robot", "kinematics", "scene", "collision", "trajectory", "exceptions", "task", "planning"}
    bad = [e for e in _edges(src={"viewer"}) if _room(e[3]) not in rooms and e[3] != "alpha5_planner.bridge.recording"]
    assert not bad, "the viewer imports beyond its row:\n" + _fmt(bad)


def test_only_the_cli_side_imports_the_benchmark():
    """commands/ and cli/ only: batch names its packaged scenes through ``queries``, a room below both."""
    bad = [e for e in _edges(src=None, dst={"benchmark"}) if e[0] not in {"commands", "cli"}]
    assert not bad, "the benchmark is imported from below it:\n" + _fmt(bad)


def test_the_packaged_scenes_and_queries_stand_on_the_core_alone():
    """``queries`` (the packaged scenes, the fixed queries and their generator) imports the core only,
    so batch and the benchmark can both use it."""
    bad = [e for e in _edges(src={"queries"}) if _room(e[3]) not in CORE]
    assert not bad, "queries imports beyond the core:\n" + _fmt(bad)


def test_reactive_is_driven_only_from_the_commands():
    bad = [e for e in _edges(src=None, dst={"reactive"}) if e[0] != "commands"]
    assert not bad, "reactive is imported from inside the package:\n" + _fmt(bad)
    below = _edges(src={"reactive"}, dst={"viewer", "benchmark", "batch", "commands", "cli"})
    assert not below, "reactive imports a room it must not:\n" + _fmt(below)


def test_nothing_imports_the_commands_but_the_cli_registry():
    # cli.py loads commands by name (importlib), so no module imports commands/ directly
    bad = [e for e in _edges(src=None, dst={"commands"})]
    assert not bad, _fmt(bad)
