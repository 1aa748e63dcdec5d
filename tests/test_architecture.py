"""The house's layers and import directions (docs/architecture.md), read from the package's own source with ast.

Every ``import`` and ``from ... import`` in ``alpha5_planner/`` (at module level or inside a
function: a lazy import is still a dependency) is resolved to the *module* it reaches
(``task.pick``, ``collision.model``, ``planning.core``; a package's ``__init__`` when it names the
package, the submodule when it names one: ``from .fields import _kernels``). Every module sits in
one row of :data:`LAYERS` (the table of docs/architecture.md, which a test here reads back); an
import may reach its own row or a lower one, never a higher one. A failure names the file and line.

The checks are plain functions of an import list, so each is also run on a synthetic list it must
refuse (a check that cannot fail checks nothing).
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "alpha5_planner"
DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"

#: The layers, lowest first: (row, the modules or rooms in it). A name is a module
#: (``task.pick_replay``) or a room (``task``: every module under it); the longest name that
#: covers a module decides its row. ``__init__`` is the package's own facade: it names the rooms
#: in strings and imports none of them, so anything may use it (``__version__``).
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("numbers, errors, the facade", ("params", "exceptions", "__init__")),
    ("the arm's description, trajectories", ("urdf", "trajectory")),
    ("the serial bridge", ("bridge",)),
    ("the model", ("robot",)),
    ("kinematics", ("kinematics",)),
    ("the scene and its point clouds", ("scene",)),
    ("collision", ("collision",)),
    ("fields", ("fields",)),
    ("search", ("search",)),
    ("planning", ("planning",)),
    ("planners", ("planners",)),
    ("plots", ("plots",)),
    ("execution", ("execution",)),
    ("task", ("task",)),
    ("the task on the arm", ("task.pick_replay",)),
    ("on top", ("reactive", "thesis", "queries", "batch", "warmup", "viewer", "benchmark", "vehicle")),
    ("the command line", ("commands", "cli", "__main__")),
]

#: Import circles known and accepted (each is a set of modules): none since issue 23. A new
#: circle fails; so does a listed one that is gone (strike it from here).
KNOWN_CYCLES: list[frozenset[str]] = []

#: At most this many modules (``.py`` files) directly under ``alpha5_planner/``: packages are rooms.
MAX_TOP_LEVEL = 16


def _module_of(f: Path) -> str:
    return ".".join(f.relative_to(PKG).with_suffix("").parts)


def _resolve(dotted: str) -> str | None:
    """The module a dotted name under the package is: ``X`` if ``X.py``, ``X.__init__`` if a package."""
    p = PKG.joinpath(*dotted.split(".")) if dotted else PKG
    if dotted and p.with_suffix(".py").is_file():
        return dotted
    if (p / "__init__.py").is_file():
        return f"{dotted}.__init__" if dotted else "__init__"
    return None


def _imports() -> list[tuple[str, str, int, str, tuple[str, ...]]]:
    """(module, file, line, target module, names taken) for every import of the package in the package."""
    out = []
    for f in sorted(PKG.rglob("*.py")):
        mod = _module_of(f)
        pkg = mod.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.Import):
                found = [(a.name, ()) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg[: len(pkg) - (node.level - 1)]
                    name = ".".join(["alpha5_planner", *base, *(node.module.split(".") if node.module else [])])
                else:
                    name = node.module or ""
                found = [(name, tuple(a.name for a in node.names))]
            else:
                continue
            for name, names in found:
                if name != "alpha5_planner" and not name.startswith("alpha5_planner."):
                    continue
                under = name.split(".", 1)[1] if "." in name else ""
                subs = [_resolve(f"{under}.{n}" if under else n) for n in names]
                if names and all(subs):  # ``from .fields import _kernels``: the submodules themselves
                    out += [(mod, f.relative_to(PKG.parent).as_posix(), node.lineno, s, (n,)) for s, n in zip(subs, names)]
                else:
                    target = _resolve(under)
                    assert target is not None, f"{f}:{node.lineno}: cannot find the module {name}"
                    out.append((mod, f.relative_to(PKG.parent).as_posix(), node.lineno, target, names))
    return out


IMPORTS = _imports()
MODULES = sorted(_module_of(f) for f in PKG.rglob("*.py"))


def _row(module: str, layers=LAYERS) -> int | None:
    """The row of a module: the longest name of the table that is it or a room above it."""
    best, depth = None, -1
    for i, (_, names) in enumerate(layers):
        for n in names:
            if (module == n or module.startswith(n + ".")) and n.count(".") > depth:
                best, depth = i, n.count(".")
    return best


def _room(module: str) -> str:
    return module.split(".")[0]


def _fmt(bad) -> str:
    return "\n".join(f"{f}:{ln} ({m}) imports {t}" + (f" ({', '.join(n)})" if n else "") for m, f, ln, t, n in bad)


# -- the checks, as functions of an import list -------------------------------------------------------

def unclassified(modules, layers=LAYERS) -> list[str]:
    return [m for m in modules if _row(m, layers) is None]


def upward(imports, layers=LAYERS) -> list:
    return [e for e in imports if e[0] != e[3] and _row(e[3], layers) > _row(e[0], layers)]


def cycles(imports) -> list[frozenset[str]]:
    """The import circles: strongly connected sets of more than one module (Tarjan)."""
    graph = defaultdict(set)
    for m, _, _, t, _ in imports:
        if m != t:
            graph[m].add(t)
    index, low, stack, on, found, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def private_crossings(imports) -> list:
    """Imports of a ``_private`` name (or module) of another top-level room."""
    return [e for e in imports if _room(e[0]) != _room(e[3])
            and any(n.startswith("_") and not n.startswith("__") for n in e[4] + (e[3].rsplit(".", 1)[-1],)
                    if n != "__init__")]


# -- the package ---------------------------------------------------------------------------------------

def test_the_reader_sees_the_imports_it_must():
    """The rules are only as good as the reader: it sees the lazy, the relative and the submodule imports."""
    seen = {(m, t) for m, _, _, t, _ in IMPORTS}
    assert ("reactive.loop", "bridge.arm") in seen  # relative, module level
    assert ("commands.view", "viewer.__init__") in seen  # lazy, inside a function
    assert ("benchmark.runner", "planning.core") in seen  # two levels up inside a subpackage
    assert ("collision.__init__", "collision.model") in seen  # a submodule named in ``from . import model``
    assert ("task.pick", "params") in seen  # ``from .. import params as P``
    assert len(IMPORTS) > 100


def test_every_module_has_a_row():
    bad = unclassified(MODULES)
    assert not bad, f"modules in no row of LAYERS (tests/test_architecture.py, docs/architecture.md): {bad}"
    stale = [n for _, names in LAYERS for n in names if not any(m == n or m.startswith(n + ".") for m in MODULES)]
    assert not stale, f"LAYERS names modules that do not exist: {stale}"


def test_no_import_runs_upward():
    bad = upward(IMPORTS)
    assert not bad, "imports that reach a higher row of LAYERS:\n" + _fmt(bad)


def test_no_new_import_circle_and_no_stale_known_one():
    found = set(cycles(IMPORTS))
    new = [sorted(c) for c in found if c not in KNOWN_CYCLES]
    assert not new, f"import circles (lazy imports count): {new}"
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"circles no longer there, strike them from KNOWN_CYCLES: {gone}"


def test_no_private_name_crosses_a_room():
    bad = private_crossings(IMPORTS)
    assert not bad, "private names taken from another room (make them public in their owner):\n" + _fmt(bad)


def test_the_top_level_keeps_few_modules():
    top = sorted(f.stem for f in PKG.glob("*.py"))
    assert len(top) <= MAX_TOP_LEVEL, f"{len(top)} modules at the top of alpha5_planner/ (at most {MAX_TOP_LEVEL}): {top}"


def layers_picture(layers=LAYERS) -> str:
    """The picture of docs/architecture.md (between its picture markers), drawn from ``layers``: one
    box per row, the top row first, a room (a package) written ``name/``; imports run down the arrow."""
    def shown(n):
        return n + "/" if (PKG / n.replace(".", "/")).is_dir() else n
    rows = [(f"{i:2d}  {title}", "  ".join(shown(n) for n in names)) for i, (title, names) in enumerate(layers)][::-1]
    left = max(len(r[0]) for r in rows)
    width = max(left + 2 + len(r[1]) for r in rows) + 2
    out = ["   imports reach their own row or lower ones, never a higher one",
           "  │ ┌" + "─" * width + "┐"]
    for k, (head, mods) in enumerate(rows):
        out.append("  │ │ " + f"{head:<{left}}  {mods}".ljust(width - 1) + "│")
        if k < len(rows) - 1:
            out.append("  │ ├" + "─" * width + "┤")
    out.append("  ▼ └" + "─" * width + "┘")
    return "\n".join(out)


def _doc_picture(text: str) -> str:
    block = text.split("<!-- picture:begin -->", 1)[1].split("<!-- picture:end -->", 1)[0]
    return block.strip().removeprefix("```text").removesuffix("```").strip("\n")


def test_the_picture_of_the_docs_is_drawn_from_the_layers():
    """docs/architecture.md's picture of the layers is what :func:`layers_picture` draws from LAYERS
    (which the table test above ties to the doc's table and the code): redraw it with
    ``python tests/test_architecture.py --write-picture``."""
    assert _doc_picture(DOC.read_text()) == layers_picture(), (
        "docs/architecture.md's picture of the layers is not the one LAYERS gives; "
        "run: python tests/test_architecture.py --write-picture")


def test_the_layer_table_of_the_docs_is_this_one():
    """docs/architecture.md's layer table (between its two markers) lists the same rows, in order."""
    text = DOC.read_text()
    block = text.split("<!-- layers:begin -->", 1)[1].split("<!-- layers:end -->", 1)[0]
    rows = []
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].isdigit():
            rows.append((cells[1], tuple(re.findall(r"`([^`]+)`", cells[2]))))
    assert rows == LAYERS, "docs/architecture.md's layer table differs from LAYERS in tests/test_architecture.py"


# -- the rooms' own rules ----------------------------------------------------------------------------------

def _edges(src=None, dst=None):
    return [e for e in IMPORTS if (src is None or _room(e[0]) in src) and (dst is None or _room(e[3]) in dst)
            and _room(e[3]) != _room(e[0])]


def test_the_bridge_needs_only_the_numbers_the_errors_and_trajectories():
    # "__init__": ``import alpha5_planner`` to find the package's folder (the emulator subprocess)
    bad = [e for e in _edges(src={"bridge"}) if _room(e[3]) not in {"params", "exceptions", "trajectory", "__init__"}]
    assert not bad, "the bridge reaches beyond params, exceptions and trajectory:\n" + _fmt(bad)


def test_the_viewer_is_a_leaf_only_commands_import_it():
    bad = [e for e in _edges(dst={"viewer"}) if _room(e[0]) != "commands"]
    assert not bad, "the viewer is imported from inside the package:\n" + _fmt(bad)


def test_the_viewer_imports_only_what_its_row_names():
    """Its row of docs/architecture.md: the model, the scene, collision, trajectories, the jaws'
    shapes of ``task.pick``, the plan file's reader in ``planning``, and of the bridge only
    ``bridge.recording`` (the recording format's reader)."""
    rooms = {"params", "robot", "kinematics", "scene", "collision", "trajectory", "exceptions", "task", "planning"}
    bad = [e for e in _edges(src={"viewer"}) if _room(e[3]) not in rooms and e[3] != "bridge.recording"]
    assert not bad, "the viewer imports beyond its row:\n" + _fmt(bad)
    bad = [e for e in _edges(src={"viewer"}, dst={"task"}) if e[3] != "task.pick"]
    assert not bad, "the viewer takes more of the task than the pick's shapes:\n" + _fmt(bad)


def test_only_the_cli_side_imports_the_benchmark():
    """commands/ and cli only: batch names its packaged scenes through ``queries``, a room below both."""
    bad = [e for e in _edges(dst={"benchmark"}) if _room(e[0]) not in {"commands", "cli"}]
    assert not bad, "the benchmark is imported from below it:\n" + _fmt(bad)


def test_the_packaged_scenes_and_queries_stand_on_the_planning_core_alone():
    """``queries`` imports nothing above the planners, so batch and the benchmark can both use it."""
    top = _row("planners")
    bad = [e for e in _edges(src={"queries"}) if _row(e[3]) > top]
    assert not bad, "queries imports beyond the planning core:\n" + _fmt(bad)


def test_reactive_is_driven_only_from_the_commands():
    bad = [e for e in _edges(dst={"reactive"}) if _room(e[0]) != "commands"]
    assert not bad, "reactive is imported from inside the package:\n" + _fmt(bad)
    below = _edges(src={"reactive"}, dst={"viewer", "benchmark", "batch", "commands", "cli"})
    assert not below, "reactive imports a room it must not:\n" + _fmt(below)


def test_nothing_imports_the_commands_but_the_cli_registry():
    # cli.py loads commands by name (importlib), so no module imports commands/ directly
    bad = _edges(dst={"commands"})
    assert not bad, _fmt(bad)


def test_the_scene_and_planning_know_nothing_of_the_task():
    """The scene keeps the task's tables as plain data (the task room reads them: ``task.scene_fish``), and ``plan()``
    lets a workspace goal plan itself: neither imports ``task``, not even inside a function."""
    bad = _edges(src={"scene", "planning", "collision", "robot", "urdf", "kinematics"}, dst={"task"})
    assert not bad, _fmt(bad)


def test_the_inverse_kinematics_live_in_kinematics_alone():
    """One room for the IK: no class or function named ``*IK`` / ``*_ik`` is defined outside
    ``kinematics``, and goals, cartesian and pick take ``PointIK`` from there."""
    defined = []
    for f in sorted(PKG.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.ClassDef, ast.FunctionDef)) and re.search(r"(IK|_ik)$", node.name):
                defined.append((_module_of(f), node.name))
    assert defined and all(m == "kinematics" for m, _ in defined), [d for d in defined if d[0] != "kinematics"]
    users = {m for m, _, _, t, names in IMPORTS if "PointIK" in names and t == "kinematics"}
    assert {"task.goals", "task.cartesian", "task.pick"} <= users, users


# -- each check can fail ---------------------------------------------------------------------------------

def _fake(src, dst, names=()):
    return (src, f"alpha5_planner/{src.replace('.', '/')}.py", 1, dst, tuple(names))


def test_the_checks_refuse_a_synthetic_bad_house():
    assert unclassified(["scene", "task.pick", "newroom.thing"]) == ["newroom.thing"]
    assert _row("task.pick_replay") > _row("task.pick") > _row("planning.core") > _row("scene")
    assert _row("scene.pointcloud") == _row("scene") < _row("collision.model")
    up = _fake("scene", "task.pick", ["Fish"])
    assert upward([up, _fake("task.pick", "scene")]) == [up]
    assert "alpha5_planner/scene.py:1 (scene) imports task.pick (Fish)" in _fmt(upward([up]))
    assert cycles([_fake("a", "b"), _fake("b", "c"), _fake("c", "a"), _fake("c", "d")]) == [frozenset("abc")]
    assert cycles([_fake("a", "b"), _fake("b", "c")]) == []
    priv = _fake("task.goals", "planning.core", ["_invalid"])
    same_room = _fake("task.reach", "task.pick", ["_scene_with"])
    private_module = _fake("warmup", "fields._kernels", ["_kernels"])
    assert private_crossings([priv, same_room, _fake("task.goals", "planning.core", ["plan"]), private_module]) == [
        priv, private_module]


def test_a_wrong_table_is_caught_on_the_real_imports():
    """A table that misses a row leaves modules unclassified; one that puts the scene above collision
    finds collision.model's import of the scene upward."""
    assert "params" in unclassified(MODULES, LAYERS[1:])
    rows = [r[0] for r in LAYERS]
    i, j = rows.index("the scene and its point clouds"), rows.index("collision")
    swapped = list(LAYERS)
    swapped[i], swapped[j] = swapped[j], swapped[i]
    assert any(e[0] == "collision.model" and _room(e[3]) == "scene" for e in upward(IMPORTS, swapped))


def test_the_picture_changes_with_the_layers():
    moved = [LAYERS[1], LAYERS[0], *LAYERS[2:]]
    assert layers_picture(moved) != layers_picture()
    pic = layers_picture()
    assert pic.index("the command line") < pic.index("numbers, errors") and "collision/" in pic and " params " in pic + " "


if __name__ == "__main__":  # python tests/test_architecture.py --write-picture: redraw the doc's picture
    import sys

    if sys.argv[1:] != ["--write-picture"]:
        sys.exit("usage: python tests/test_architecture.py --write-picture")
    text = DOC.read_text()
    head, rest = text.split("<!-- picture:begin -->", 1)
    _old, tail = rest.split("<!-- picture:end -->", 1)
    DOC.write_text(f"{head}<!-- picture:begin -->\n```text\n{layers_picture()}\n```\n<!-- picture:end -->{tail}")
    print(f"wrote the picture of {len(LAYERS)} rows into {DOC}")
