"""Batch experiments on any ``concurrent.futures.Executor``, resumable.

A :class:`Task` is one planning query (start, goal, scene, method, options). Its ``key`` is a
SHA-256 of its content and its ``seed`` is derived from that key, so a task plans the same way
wherever it runs: in this process, in a local process pool, or on a Dask cluster::

    tasks = [Task.make(q0, q1, scene="clutter", method="pf", options={"gains": g}) for g in gains]
    results = run_batch(tasks, "out/sweep.jsonl")                      # a local process pool
    results = run_batch(tasks, "out/sweep.jsonl", executor=client.get_executor())  # Dask

:func:`run_batch` appends one JSON line per finished task to ``results_path`` (flushed at once)
and, on a rerun, skips the tasks whose key is already in the file: an interrupted sweep loses at
most the tasks that were running. A line cut short by a kill is dropped when the file is reopened.
Results come back in task order. Timings differ from run to run and machine to machine; they
live under ``"timing"`` in each record, and :func:`canonical` drops them to compare runs.

Scenes: a packaged benchmark scene name (``free``, ``tank_corner``, ``clutter``), a TOML path, or
a scene inline as JSON text (:func:`scene_spec`), so sweeps over obstacle positions need no files.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .exceptions import PlanningError

#: Fields of a result record that depend on the machine and the moment, not on the task.
TIMING_KEYS = ("timing",)


def _canon_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


@dataclass(frozen=True)
class Task:
    """One planning task. Build with :meth:`make`.

    Attributes:
        q_start, q_goal: joint vectors [rad] as tuples of 4 floats.
        scene: packaged scene name, TOML path, or inline JSON scene text (see the module docstring).
        method: a method name of :data:`alpha5_planner.planning.PLANNERS`.
        options: the planner's option overrides, as canonical JSON text (dict via :attr:`options_dict`).
        repeat: index of a repetition of the same query (a different seed per repetition).
        tags: free labels carried into the result (e.g. sweep coordinates), canonical JSON text;
            part of the identity.
        keep_path: store the path in the result record.
    """

    q_start: tuple[float, ...]
    q_goal: tuple[float, ...]
    scene: str
    method: str
    options: str = "{}"
    repeat: int = 0
    tags: str = "{}"
    keep_path: bool = False

    @classmethod
    def make(cls, q_start, q_goal, scene: str, method: str, options: dict | None = None, *,
             repeat: int = 0, tags: dict | None = None, keep_path: bool = False) -> "Task":
        qs = tuple(float(v) for v in np.asarray(q_start, dtype=float).ravel())
        qg = tuple(float(v) for v in np.asarray(q_goal, dtype=float).ravel())
        if len(qs) != 4 or len(qg) != 4:
            raise PlanningError(f"a task needs 4 joint values per configuration, got {len(qs)} and {len(qg)}")
        if not isinstance(scene, str) or not scene:
            raise PlanningError(f"scene must be a packaged scene name, a TOML path or JSON text, got {scene!r}")
        return cls(qs, qg, scene, str(method), _canon_json(_plain(options or {})), int(repeat),
                   _canon_json(_plain(tags or {})), bool(keep_path))

    @property
    def options_dict(self) -> dict:
        return json.loads(self.options)

    @property
    def tags_dict(self) -> dict:
        return json.loads(self.tags)

    def identity(self) -> dict:
        """What the task is (everything but ``keep_path``), as plain JSON data."""
        return {
            "q_start": list(self.q_start), "q_goal": list(self.q_goal), "scene": self.scene,
            "method": self.method, "options": self.options_dict, "repeat": self.repeat, "tags": self.tags_dict,
        }

    @property
    def key(self) -> str:
        """SHA-256 hex digest of the canonical JSON of :meth:`identity` (stable across processes)."""
        return hashlib.sha256(_canon_json(self.identity()).encode()).hexdigest()

    @property
    def seed(self) -> int:
        """The planner's seed: the first 8 bytes of :attr:`key` (never Python's ``hash()``)."""
        return int(self.key[:16], 16) % (2**63)


def scene_spec(scene) -> str:
    """A :class:`~alpha5_planner.scene.Scene` as inline JSON text for :attr:`Task.scene`."""
    return _canon_json(_plain(scene.to_dict()))


@lru_cache(maxsize=1)
def _robot():
    from .robot import load_robot

    return load_robot()


def load_task_scene(spec: str):
    """The :class:`Scene` of a task's ``scene`` field (a fresh object each call)."""
    from .queries import SCENE_NAMES, load_scene
    from .scene import Scene

    if spec.lstrip().startswith("{"):
        return Scene.from_dict(json.loads(spec))
    if spec in SCENE_NAMES:
        return load_scene(spec)
    return Scene.from_toml(spec)


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def run_task(task: Task) -> dict:
    """Plan one task in this process and return its result record (plain JSON data).

    Record: ``key``, ``task`` (its identity), ``seed``, ``status``, ``success``, ``message``,
    ``iterations``, ``path_length`` [rad], ``min_clearance`` [m] (the smaller of
    ``obstacle_clearance`` and ``self_clearance`` [m], on the real arm), ``smoothness`` [1/rad],
    ``final_error`` [rad], optionally ``path``, and ``timing`` (``plan_s``, ``total_s``).
    """
    from .planners import smoothing
    from .planning.core import plan

    t0 = time.perf_counter()
    robot = _robot()
    scene = load_task_scene(task.scene)
    res = plan(robot, scene, np.array(task.q_start), np.array(task.q_goal), method=task.method,
               options=task.options_dict or None, seed=task.seed, on_invalid="status")
    rec = {
        "key": task.key,
        "task": task.identity(),
        "seed": task.seed,
        "status": res.status.value,
        "success": bool(res.success),
        "message": res.message,
        "iterations": int(res.iterations),
        "path_length": float(res.path_length()),
        "min_clearance": _finite(res.min_clearance),
        "obstacle_clearance": _finite(res.obstacle_clearance),
        "self_clearance": _finite(res.self_clearance),
        "smoothness": float(smoothing.smoothness(res.path)) if len(res.path) > 1 else 0.0,
        "final_error": _finite(float(np.linalg.norm(res.path[-1] - np.array(task.q_goal)))),
        "n_states": int(len(res.path)),
    }
    if task.keep_path:
        rec["path"] = np.asarray(res.path, dtype=float).tolist()
    rec["timing"] = {"plan_s": float(res.time_s), "wait_s": float(res.wait_s), "total_s": time.perf_counter() - t0,
                     **{k: float(v) for k, v in res.timings.items()}}
    return rec


class SerialExecutor(cf.Executor):
    """Runs each task in this process (timings free of pool overhead). :func:`run_batch` runs
    its tasks one by one on it, writing each record as it finishes; ``submit`` runs at once."""

    def submit(self, fn, /, *args, **kwargs):
        f: cf.Future = cf.Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - handed to the caller through the future
            f.set_exception(e)
        return f


def read_results(path) -> list[dict]:
    """Every complete record of a result file (a line cut short by a kill is skipped)."""
    path = Path(path)
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and "key" in rec:
            out.append(rec)
    return out


def canonical(records: Iterable[dict]) -> list[str]:
    """Records without their timings, as sorted canonical JSON lines (to compare two runs)."""
    return sorted(_canon_json({k: v for k, v in r.items() if k not in TIMING_KEYS}) for r in records)


def _repair(path: Path) -> None:
    """Cut a trailing partial line (from a killed writer) so appends start on a fresh line."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    data = path.read_bytes()
    if data.endswith(b"\n"):
        return
    cut = data.rfind(b"\n") + 1
    with open(path, "r+b") as f:
        f.truncate(cut)


def run_batch(
    tasks: Sequence[Task],
    results_path=None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    *,
    workers: int | None = None,
    on_result: Callable[[int, dict], None] | None = None,
    desc: str = "tasks",
) -> list[dict]:
    """Run ``tasks`` on ``executor``; append each record to ``results_path`` as it finishes.

    Args:
        tasks: the tasks; duplicates (same key) run once.
        results_path: a JSON-lines file, created if missing; tasks whose key is already in it are
            skipped (resume). None: keep results in memory only.
        executor: any ``concurrent.futures.Executor`` (a Dask ``Client.get_executor()`` too);
            default a ``ProcessPoolExecutor(workers)``, shut down at the end.
        progress: a tqdm progress bar.
        on_result: called as ``on_result(index, record)`` after each new record is written; an
            exception raised there stops the batch (the records written so far stay).
    Returns:
        one record per task, in task order.
    """
    from tqdm import tqdm

    tasks = list(tasks)
    for t in tasks:
        if not isinstance(t, Task):
            raise PlanningError(f"run_batch takes Task objects, got {type(t).__name__}")
    keys = [t.key for t in tasks]
    done: dict[str, dict] = {}
    path = Path(results_path) if results_path is not None else None
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        _repair(path)
        for rec in read_results(path):
            done.setdefault(rec["key"], rec)
    pending: dict[str, Task] = {}
    for k, t in zip(keys, tasks):
        if k not in done and k not in pending:
            pending[k] = t
    index = {k: i for i, k in reversed(list(enumerate(keys)))}
    own = executor is None and pending
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=workers)
    bar = tqdm(total=len(set(keys)), initial=len(set(keys)) - len(pending), desc=desc, disable=not progress, unit="task")
    fh = open(path, "a") if path is not None else None
    futures: dict[cf.Future, str] = {}
    try:
        if isinstance(executor, SerialExecutor):  # one at a time, each written as it finishes
            finished = ((k, run_task(t)) for k, t in pending.items())
        else:
            futures = {executor.submit(run_task, t): k for k, t in pending.items()}
            finished = ((futures[f], f.result()) for f in cf.as_completed(futures))
        for k, rec in finished:
            done[k] = rec
            if fh is not None:
                fh.write(json.dumps(rec, allow_nan=True) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            bar.update(1)
            if on_result is not None:
                on_result(index[k], rec)
    finally:
        for f in futures:
            f.cancel()
        bar.close()
        if fh is not None:
            fh.close()
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    return [done[k] for k in keys]


def dask_executor(address: str):
    """A ``concurrent.futures`` executor on the Dask cluster at ``address`` (and its client).

    Raises :class:`PlanningError` with the install hint when ``distributed`` is missing.
    """
    try:
        from distributed import Client
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise PlanningError("Dask is not installed; install it with `pip install distributed`") from e
    client = Client(address)
    return client.get_executor(), client
