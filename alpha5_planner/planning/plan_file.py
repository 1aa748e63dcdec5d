"""The plan file (``alpha5 plan --out``, :meth:`~.result.PlanResult.to_json`) read back and checked
before anything replays it: :func:`check_plan_file`.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import TrajectoryError
from .result import Status

def check_plan_file(path, *, require_success: bool = True) -> dict:
    """Read and check a plan file (``alpha5 plan --out``, :meth:`PlanResult.to_json`).

    Returns the document, with ``path`` as a list. Raises :class:`TrajectoryError` for a file that
    is missing, not UTF-8, not JSON, without a (N, 4) finite ``path``, or (``require_success``)
    whose ``success`` is anything but ``true``: a plan that did not succeed, or that does not say
    so, is never replayed.
    """
    import json
    from pathlib import Path

    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except IsADirectoryError:
        raise TrajectoryError(f"{path} is a folder, not a plan file") from None
    except OSError as e:
        raise TrajectoryError(f"cannot read plan file {path}: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise TrajectoryError(f"plan file {path} is not UTF-8 text (byte {e.start}); a plan file is JSON") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise TrajectoryError(f"plan file {path} is not valid JSON: {e}") from None
    if not isinstance(doc, dict) or "path" not in doc:
        raise TrajectoryError(f"plan file {path}: a plan JSON has a 'path' list of [base, shoulder, elbow, wrist] joint vectors")
    raw = doc["path"]
    if not isinstance(raw, list) or not all(isinstance(w, list) for w in raw):
        raise TrajectoryError(f"plan file {path}: 'path' must be a list of waypoints, each a list of 4 numbers (radians)")
    for i, w in enumerate(raw):  # JSON numbers only: "1.5" and true are not joint values
        for j, v in enumerate(w):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TrajectoryError(
                    f"plan file {path}: 'path' waypoint {i} value {j} is {json.dumps(v)}; joint values are JSON numbers (radians)"
                )
    try:
        q = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"plan file {path}: 'path' must be a list of 4 numbers per waypoint (radians)") from None
    if q.ndim != 2 or q.shape[1] != 4 or len(q) == 0 or not np.all(np.isfinite(q)):
        raise TrajectoryError(f"plan file {path}: 'path' must be N >= 1 finite waypoints of 4 values (radians), got shape {q.shape}")
    if require_success and doc.get("success") is False:
        raise TrajectoryError(f"plan file {path}: the plan did not succeed (status {doc.get('status')!r}); refusing to replay it")
    if require_success and doc.get("success") is not True:
        got = "missing" if "success" not in doc else repr(doc["success"])
        raise TrajectoryError(
            f"plan file {path}: 'success' is {got} (status {doc.get('status')!r}); only a plan with \"success\": true is replayed"
        )
    failed = {st.value for st in Status if st is not Status.SUCCESS}  # a planner's own word for failing
    if require_success and "status" in doc and (not isinstance(doc["status"], str) or doc["status"] in failed):
        raise TrajectoryError(
            f"plan file {path}: 'status' is {json.dumps(doc['status'])} but 'success' is true; a plan that succeeded has "
            f"\"status\": \"{Status.SUCCESS.value}\" (or none), never one of {', '.join(sorted(failed))}: "
            "refusing a file that contradicts itself"
        )
    return doc
