"""Every Python code block of the README and docs/*.md runs verbatim, each in a fresh interpreter
in a temporary folder holding a copy of ``examples/`` (so ``examples/tank.toml`` resolves as from a
clone's root). A block that needs hardware, a browser or a live server is marked in the doc by an
HTML comment on the line before it, ``<!-- no-test: why -->``, and listed in ``SKIPPED`` here,
so a block can be skipped only on purpose."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
MARK = re.compile(r"<!--\s*no-test:\s*(.*?)-->\s*$")

#: (doc, index of the Python block in that doc) of every block marked ``<!-- no-test: ... -->``
SKIPPED = {("docs/viewer.md", 1)}


def blocks():
    out = []
    for doc in DOCS:
        text = doc.read_text()
        for i, m in enumerate(FENCE.finditer(text)):
            before = text[: m.start()].rstrip("\n").splitlines()
            mark = MARK.search(before[-1]) if before else None
            out.append((str(doc.relative_to(ROOT)), i, m.group(1), mark.group(1).strip() if mark else None))
    return out


def test_the_marked_blocks_are_exactly_the_listed_ones():
    marked = {(doc, i) for doc, i, _, why in blocks() if why is not None}
    assert marked == SKIPPED
    assert len(blocks()) >= 4


@pytest.mark.parametrize("doc,index,code,why", blocks(), ids=lambda v: str(v) if not isinstance(v, str) or len(v) < 40 else "")
def test_code_block_runs_verbatim(doc, index, code, why, tmp_path):
    if why is not None:
        pytest.skip(f"{doc} block {index} is marked no-test: {why}")
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"{doc} block {index} failed:\n{r.stderr[-3000:]}"


TOML_FENCE = re.compile(r"^```toml\n(.*?)^```", re.S | re.M)
STL = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 10 0 0\nvertex 0 10 0\nendloop\nendfacet\nendsolid t\n"


def test_every_toml_example_of_the_scene_doc_loads(tmp_path):
    from alpha5_planner.scene import OBSTACLE_TYPES, Scene

    text = (ROOT / "docs" / "scenes.md").read_text()
    (tmp_path / "bracket.stl").write_text(STL)
    import numpy as np

    np.save(tmp_path / "scan.npy", np.random.default_rng(0).uniform([0.2, 0.2, 0.0], [0.3, 0.3, 0.1], (300, 3)))
    kinds = set()
    examples = TOML_FENCE.findall(text)
    assert len(examples) >= 7
    for i, toml in enumerate(examples):
        f = tmp_path / f"example{i}.toml"
        f.write_text(toml)
        scene = Scene.from_toml(f)
        assert len(scene) >= 1
        kinds |= {o.kind for o in scene}
    assert kinds == set(OBSTACLE_TYPES)  # every type has an example
    for field in ("name", "type", "position", "rpy", "radius", "length", "size", "normal", "offset", "file", "scale",
                  "velocity", "until"):
        assert f"| `{field}` |" in text  # every field is in the table


def test_every_public_name_and_module_resolves_in_a_fresh_process():
    """``a5.planning.timed_trajectory`` works in a process that never called ``a5.plan`` (it used to
    exist only as a side effect of that import), and so does every name in ``__all__``."""
    code = ("import alpha5_planner as a5\n"
            "assert callable(a5.planning.timed_trajectory) and callable(a5.trajectory.check_limits)\n"
            "bad = [n for n in a5.__all__ if getattr(a5, n, None) is None]\n"
            "assert not bad, bad\n"
            "assert {'planning', 'trajectory', 'collision', 'scene', 'viewer', 'bridge', 'plots'} <= set(a5.SUBMODULES)\n"
            "assert callable(a5.bridge.recording.load_recording) and callable(a5.viewer.Viewer)\n")
    r = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
