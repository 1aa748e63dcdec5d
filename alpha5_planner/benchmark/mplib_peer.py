"""The mplib peer (mplib 0.2.1: C++ OMPL RRT-Connect + FCL), run in a worker process in its own venv.

mplib bundles its own OMPL, FCL and Pinocchio and needs ``numpy < 2``, so it cannot share this
project's environment. :func:`setup_venv` creates a venv for it (``alpha5 bench --setup-mplib``);
:func:`find_python` finds it (``$ALPHA5_MPLIB_PYTHON``, else :func:`default_venv`), and the two
methods below talk to one worker process (:mod:`._mplib_worker`) over JSON lines:

- ``mplib``: the project-equivalent model, the same files the roboplan peer loads
  (:func:`~alpha5_planner.planners.roboplan_rrt.equivalent_urdf` /
  :func:`~alpha5_planner.planners.roboplan_rrt.equivalent_srdf`: one shape per link, capsules as
  cylinder + two spheres, the 3 mm margin split between arm and obstacles, the project's self
  pairs only), obstacles inflated by half the margin, half-spaces as 20 m boxes;
- ``mplib-as-is``: the shipped ``urdf/alpha5.urdf`` and ``urdf/alpha5.srdf``, obstacles as they are.

Both plan with mplib's RRT-Connect and its path simplification (``Planner.plan_qpos`` without the
time parametrisation); ``time_s`` is that call, measured in the worker. Their paths go through
``plan()``'s independent dense check like every other method's.
"""

from __future__ import annotations

import atexit
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import PlanningError
from ..planning.core import PlanResult, Problem, Status, resolve_options
from ..planners.roboplan_rrt import obstacle_specs

MPLIB_VERSION = "0.2.1"
_WORKER = Path(__file__).with_name("_mplib_worker.py")


def default_venv() -> Path:
    """Where ``--setup-mplib`` puts mplib's venv: ``$XDG_CACHE_HOME/alpha5_planner/mplib-0.2.1``."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "alpha5_planner" / f"mplib-{MPLIB_VERSION}"


HOW_TO_ENABLE = ("mplib runs in its own venv (it bundles OMPL/FCL/Pinocchio and needs numpy < 2): create it with "
                 "`alpha5 bench --setup-mplib`, or point ALPHA5_MPLIB_PYTHON at a Python that has mplib==0.2.1")


def find_python() -> Path | None:
    """The Python of mplib's venv, or None if there is none (``$ALPHA5_MPLIB_PYTHON`` wins)."""
    env = os.environ.get("ALPHA5_MPLIB_PYTHON")
    if env:
        return Path(env) if Path(env).exists() else None
    py = default_venv() / "bin" / "python"
    return py if py.exists() else None


def unavailable() -> str | None:
    """Why the mplib peers cannot run here (None if they can)."""
    py = find_python()
    if py is None:
        return "no mplib venv found; " + HOW_TO_ENABLE
    return None


def setup_venv(path: Path | None = None, log=print) -> Path:
    """Create mplib's venv at ``path`` (default :func:`default_venv`) and install mplib 0.2.1 and
    numpy < 2 there with pip; returns its Python. Raises :class:`PlanningError` with pip's output."""
    path = Path(path or default_venv())
    py = path / "bin" / "python"
    if not py.exists():
        log(f"mplib: creating a venv at {path}")
        subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    log(f"mplib: pip install mplib=={MPLIB_VERSION} 'numpy<2' into {path}")
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", f"mplib=={MPLIB_VERSION}", "numpy<2"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise PlanningError(f"pip could not install mplib {MPLIB_VERSION} into {path}:\n{r.stderr[-2000:]}")
    out = subprocess.run([str(py), "-c", "import mplib; print(mplib.__version__)"], capture_output=True, text=True)
    if out.returncode != 0:
        raise PlanningError(f"mplib does not import in {path}:\n{out.stderr[-2000:]}")
    log(f"mplib: {out.stdout.strip()} ready in {path}")
    return py


class _Worker:
    def __init__(self, python: Path):
        self.proc = subprocess.Popen([str(python), str(_WORKER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, bufsize=1)
        atexit.register(self.close)

    def ask(self, req: dict) -> dict:
        if self.proc.poll() is not None:
            raise PlanningError(f"the mplib worker has exited (code {self.proc.returncode})")
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise PlanningError("the mplib worker closed its output")
        out = json.loads(line)
        if not out.get("ok"):
            raise PlanningError(f"mplib worker: {out.get('error')}")
        return out

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


_worker: _Worker | None = None
_files: dict[str, tuple[str, str]] = {}


def _get_worker() -> _Worker:
    global _worker
    if _worker is None or _worker.proc.poll() is not None:
        why = unavailable()
        if why:
            raise PlanningError(why)
        _worker = _Worker(find_python())
    return _worker


def model_files(kind: str, margin: float = 0.003) -> tuple[str, str]:
    """(URDF path, SRDF path) for ``kind`` "equivalent" (written to a temporary folder) or "as-is"."""
    key = f"{kind}:{margin}"
    if key not in _files:
        from ..robot import load_robot, urdf_path

        if kind == "equivalent":
            from ..planners.roboplan_rrt import equivalent_srdf, equivalent_urdf

            d = Path(tempfile.mkdtemp(prefix="alpha5-mplib-"))
            (d / "alpha5_equivalent.urdf").write_text(equivalent_urdf(margin))
            (d / "alpha5_equivalent.srdf").write_text(equivalent_srdf(load_robot()))
            _files[key] = (str(d / "alpha5_equivalent.urdf"), str(d / "alpha5_equivalent.srdf"))
        else:
            u = urdf_path()
            _files[key] = (str(u), str(u.parent / "alpha5.srdf"))
    return _files[key]


def collides(scene, qs, kind: str = "equivalent", margin: float = 0.003) -> list[bool]:
    """mplib's collision verdict at each configuration of ``qs`` (self and world), on the model
    ``kind`` with ``scene``'s obstacles: what its planner checks (for the agreement test)."""
    urdf, srdf = model_files(kind, margin)
    specs = obstacle_specs(scene, margin / 2 if kind == "equivalent" else 0.0)
    return _get_worker().ask({"op": "collides", "urdf": urdf, "srdf": srdf, "obstacles": specs,
                              "qs": np.asarray(qs, dtype=float).tolist()})["collides"]


@dataclass(frozen=True)
class MplibOptions:
    """Options of the mplib peers.

    Attributes:
        time_limit: RRT-Connect's budget [s] (mplib's ``planning_time``).
        range: RRT-Connect's step [rad] (mplib's ``rrt_range``, default 0.1).
        margin: clearance asked of the equivalent model [m], split between arm and obstacles.
        simplify: mplib's path simplification.
    """

    time_limit: float = 5.0
    range: float = 0.1
    margin: float = 0.003
    simplify: bool = True

    def __post_init__(self):
        if not (self.time_limit > 0 and self.range > 0 and self.margin >= 0):
            raise PlanningError("MplibOptions: time_limit and range must be > 0, margin >= 0")


def _plan(problem: Problem, options, rng, kind: str, method: str) -> PlanResult:
    o = resolve_options(MplibOptions, options)
    urdf, srdf = model_files(kind, o.margin)
    specs = obstacle_specs(problem.scene, o.margin / 2 if kind == "equivalent" else 0.0)
    seed = int(rng.integers(1, 2**31 - 1))
    out = _get_worker().ask({"op": "plan", "urdf": urdf, "srdf": srdf, "obstacles": specs,
                             "start": problem.q_start.tolist(), "goal": problem.q_goal.tolist(),
                             "time_limit": o.time_limit, "range": o.range, "seed": seed, "simplify": o.simplify})
    timings = {"setup": out["setup_s"], "rrtconnect": out["time_s"]}
    if out["path"] is None:
        return PlanResult(status=Status.NO_PATH, path=problem.q_start[None, :].copy(), iterations=0, time_s=out["time_s"],
                          method=method, message=f"mplib: {out['status']}", timings=timings)
    path = np.array(out["path"], dtype=float)
    return PlanResult(status=Status.SUCCESS, path=path, iterations=len(path), time_s=out["time_s"], method=method,
                      message=f"mplib {MPLIB_VERSION} RRT-Connect ({kind} model): {len(path)} states",
                      timings=timings, extras={"mplib_seed": seed})


def plan_mplib(problem: Problem, options, rng) -> PlanResult:
    """Method ``"mplib"``: mplib on the project-equivalent model (:class:`MplibOptions`)."""
    return _plan(problem, options, rng, "equivalent", "mplib")


def plan_mplib_as_is(problem: Problem, options, rng) -> PlanResult:
    """Method ``"mplib-as-is"``: mplib on the shipped URDF and SRDF (:class:`MplibOptions`)."""
    return _plan(problem, options, rng, "as-is", "mplib-as-is")
