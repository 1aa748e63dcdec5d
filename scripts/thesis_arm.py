#!/usr/bin/env python3
"""The thesis's chapter 5.5 on the emulated arm: its way of driving the arm against the project's.

For the thesis's two paths that reached the goal (the free path of 4.3/4.4, 212 set points here,
215 in the thesis; the moved-obstacle path of 4.4, 671 here, 681 in the thesis) it starts the
emulator (``alpha5_planner.bridge.emulator``) on a real pseudo-terminal with the arm at the path's
start, and moves the arm along the path

- the thesis's way (:func:`alpha5_planner.thesis.drive.threshold_drive`): each set point sent as
  a POSITION reference, switched when the measured joints are within a threshold of it, for
  several thresholds (the thesis does not give its own) and loop rates;
- the project's way (:func:`alpha5_planner.bridge.streamer.stream`): the timed trajectory
  (``planning.timed_trajectory``) streamed at 50 Hz with velocity feed-forward, of the thesis's
  path as it is, and of the same path after the project's smoothing
  (``planners.smoothing.smooth``, seed 0, on the real arm's collision model);

and reports the final error (when the thesis's loop ended, and after holding), the time taken and
the stop-and-go count, with figures like the thesis's 5.48-5.51. It also runs the joint-reference
test of section 3.1. Writes docs/thesis-reproduction/arm/results.{md,json} and PNGs.

With ``--controller motor`` the emulator's rotary joints run the motor-like position loop
(``bridge.emulator.MotorController``: deadband with hysteresis, stiction) instead of the ideal
proportional one, and the results go to docs/thesis-reproduction/arm/motor/. Every run also
samples the emulator's joints directly at 200 Hz (``thesis_drive.JointProbe``): the stop-and-go
count is given from the driver's own samples (one a tick, what the thesis recorded) and from
those (what the arm did between the driver's ticks; there a stop is the speed below 0.5 deg/s,
the arm standing still, not a deep ripple).

Usage: python scripts/thesis_arm.py [--out DIR] [--thresholds DEG ...] [--rates HZ ...]
                                    [--controller ideal|motor] [--timeout S] [--quick]

  --out DIR          output folder (default docs/thesis-reproduction/arm, or arm/motor)
  --thresholds DEG   switching thresholds to try, degrees (default 0.5 2 5)
  --rates HZ         loop rates of the threshold drive (default 50 10)
  --controller C     the emulator's position loop: ideal (default) or motor
  --timeout S        give a threshold run up to S seconds to reach the last set point (default 180)
  --quick            the free path only, one threshold, one rate
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from alpha5_planner.bridge.emulator import Emulator  # noqa: E402
from alpha5_planner.bridge.session import ExecutionSession  # noqa: E402
from alpha5_planner.bridge.streamer import StreamConfig  # noqa: E402
from alpha5_planner.execution import checker  # noqa: E402
from alpha5_planner.bridge.transport import Transport  # noqa: E402
from alpha5_planner.exceptions import FeedbackLostError  # noqa: E402
from alpha5_planner.planning import plan, timed_trajectory  # noqa: E402
from alpha5_planner.robot import load_robot  # noqa: E402
from alpha5_planner.scene import Scene, thesis_scene  # noqa: E402
from alpha5_planner.thesis.drive import JointProbe, joint_reference_test, stop_and_go, threshold_drive  # noqa: E402

D = np.radians
PATH_44 = ((5, 90, 125, 0), (5, 195, 66, 0))
OBSTACLE_MOVED = (-0.23, -0.02, 0.293)


class ListRecorder:
    """Keeps the streamer's samples in memory (``append(t, cmd, meas)``)."""

    def __init__(self):
        self.t, self.cmd, self.meas = [], [], []

    @property
    def samples(self) -> int:
        return len(self.t)

    def append(self, t, cmd, meas):
        self.t.append(float(t))
        self.cmd.append(np.array(cmd, dtype=float))
        self.meas.append(np.array(meas, dtype=float))


CONTROLLER = "ideal"  # set by --controller
TIMEOUT = 180.0  # set by --timeout
#: At 200 Hz a stop is the joint speed (norm, over 15 ms) below this [rad/s]: standing, not rippling.
STOPPED = math.radians(0.5)


def run_threshold(path, threshold, rate, hold=2.0):
    with Emulator(initial_q=path[0], controller=CONTROLLER) as emu:
        url = emu.start_pty()
        with Transport(url) as tr, JointProbe(emu) as probe:
            r = threshold_drive(tr, path, threshold, rate_hz=rate, hold=hold, timeout=TIMEOUT)
    # the motion up to the thesis's end of recording (last set point within the threshold)
    upto = r.t <= (r.t_end if r.reached_end else r.t[-1])
    pt, pq = probe.t, probe.q
    pupto = pt <= (r.t_end if r.reached_end else r.t[-1])
    return r, {
        "t": r.t, "q_meas": r.q_meas, "q_ref": r.q_ref, "probe_t": pt, "probe_q": pq,
        "stops": stop_and_go(r.t[upto], r.q_meas[upto]),
        "stops_probe": stop_and_go(pt[pupto], pq[pupto], stopped=STOPPED),
        "reached": bool(r.reached_end),
        "samples": int(upto.sum()),
        "time_s": float(r.t_end if r.reached_end else float("nan")),
        # not reached (stalled): the error when the run gave up
        "error_at_end_deg": float(np.degrees(np.linalg.norm(r.error_at_end if r.reached_end else r.final_error))),
        "error_at_end_joints_deg": np.degrees(r.error_at_end if r.reached_end else r.final_error).round(3).tolist(),
        "final_error_deg": float(np.degrees(np.linalg.norm(r.final_error))),
        "missed": r.missed,
    }


def run_stream(robot, scene, path):
    traj, how = timed_trajectory(robot, scene, path)
    rec = ListRecorder()
    with Emulator(initial_q=path[0], controller=CONTROLLER) as emu:
        url = emu.start_pty()
        with ExecutionSession(url, command="thesis_arm") as session, JointProbe(emu) as probe:  # the one execution path
            res = session.stream(traj, config=StreamConfig(), recorder=rec, check=checker(robot, scene))
    t, qm, qc = np.array(rec.t), np.array(rec.meas), np.array(rec.cmd)
    pt, pq = probe.t, probe.q
    return res, {
        "t": t, "q_meas": qm, "q_ref": qc, "probe_t": pt, "probe_q": pq,
        "stops": stop_and_go(t, qm),
        "stops_probe": stop_and_go(pt, pq, stopped=STOPPED),
        "reached": True,
        "samples": len(t),
        "time_s": float(res.duration),
        "trajectory_s": float(traj.duration),
        "error_at_end_deg": float(np.degrees(np.linalg.norm(res.final_error))),
        "error_at_end_joints_deg": np.degrees(res.final_error).round(3).tolist(),
        "final_error_deg": float(np.degrees(np.linalg.norm(res.final_error))),
        "missed": res.missed,
        "timing": how,
    }


def one_run(robot, scene, path, th, rate):
    """One run on a fresh emulator: the threshold drive, or the streamer ("smooth": of the smoothed path)."""
    if th is None:
        _, row = run_stream(robot, scene, path)
        label = "project: the path timed and streamed, 50 Hz"
    elif th == "smooth":
        from alpha5_planner.collision import CollisionModel
        from alpha5_planner.planners.smoothing import smooth

        smoothed = smooth(path, CollisionModel(robot, scene), np.random.default_rng(0))
        smoothed = getattr(smoothed, "path", smoothed)
        _, row = run_stream(robot, scene, np.asarray(smoothed))
        row["smoothed_points"] = int(len(smoothed))
        label = "project: the path smoothed, timed and streamed, 50 Hz"
    else:
        _, row = run_threshold(path, D(th), rate)
        label = f"thesis: threshold {th:g} deg, {rate:g} Hz"
    return label, row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "thesis-reproduction" / "arm", help="output folder")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.5, 2.0, 5.0], help="switching thresholds [deg]")
    ap.add_argument("--rates", type=float, nargs="+", default=[50.0, 10.0], help="threshold-drive loop rates [Hz]")
    ap.add_argument("--controller", choices=("ideal", "motor"), default="ideal",
                    help="the emulator's position loop (motor: deadband with hysteresis, stiction)")
    ap.add_argument("--timeout", type=float, default=180.0, help="longest threshold run [s]")
    ap.add_argument("--quick", action="store_true", help="free path only, first threshold and rate")
    args = ap.parse_args(argv)
    global CONTROLLER, TIMEOUT
    CONTROLLER, TIMEOUT = args.controller, args.timeout
    if args.controller == "motor" and args.out == ap.get_default("out"):
        args.out = args.out / "motor"
    robot = load_robot()
    args.out.mkdir(parents=True, exist_ok=True)
    from alpha5_planner.thesis.plots import plot_arm_run

    paths = {"path 1 (free, figure 5.41)": (Scene(), "free"), "path 2 (moved obstacle, figure 5.46)": (thesis_scene(OBSTACLE_MOVED), "moved")}
    if args.quick:
        paths = dict(list(paths.items())[:1])
        args.thresholds, args.rates = args.thresholds[:1], args.rates[:1]
    rows = []
    jobs = ([(name, th, rate) for name in paths for rate in args.rates for th in args.thresholds]
            + [(name, None, None) for name in paths] + [(name, "smooth", None) for name in paths])
    planned = {}
    for name, (scene, slug) in paths.items():
        r = plan(robot, scene, D(PATH_44[0]), D(PATH_44[1]), method="thesis", options={"limits": "none"})
        assert r.success, r.message
        planned[name] = r.path
    runs: dict[str, dict] = {n: {} for n in paths}
    for name, th, rate in tqdm(jobs, desc="arm runs", unit="run"):
        for attempt in range(3):  # a loaded host can starve the link (FeedbackLostError): run again
            try:
                label, row = one_run(robot, paths[name][0], planned[name], th, rate)
                break
            except FeedbackLostError as e:
                tqdm.write(f"{name}, {th}, {rate}: {e} (attempt {attempt + 1} of 3)")
        else:
            raise SystemExit(f"{name}: feedback lost three times; the machine is too loaded for real-time runs")
        row["attempts"] = attempt + 1
        runs[name][label] = row
        rows.append({"path": name, "set_points": len(planned[name]), "driver": label,
                     **{k: v for k, v in row.items() if k not in ("t", "q_meas", "q_ref", "probe_t", "probe_q")}})
    for name, (scene, slug) in paths.items():
        goal = planned[name][-1]
        chosen = {k: v for k, v in runs[name].items() if "10 Hz" not in k}
        plot_arm_run(chosen, args.out / f"{slug}-50hz.png", goal=goal, title=f"{name}: {len(planned[name])} set points, 50 Hz loops")
        slow = {k: v for k, v in runs[name].items() if "10 Hz" in k}
        if slow:
            plot_arm_run(slow, args.out / f"{slug}-10hz.png", goal=goal, title=f"{name}: threshold drive at 10 Hz")
    # the joint-reference test of section 3.1
    for attempt in range(3):  # as above: a loaded host can starve the link
        try:
            with Emulator(initial_q=np.full(4, math.pi / 2), controller=CONTROLLER) as emu:
                with Transport(emu.start_pty()) as tr:
                    jt = joint_reference_test(tr)
            break
        except FeedbackLostError as e:
            tqdm.write(f"joint-reference test: {e} (attempt {attempt + 1} of 3)")
    else:
        raise SystemExit("joint-reference test: feedback lost three times; the machine is too loaded for real-time runs")
    plot_arm_run({"section 3.1 joint references": {"t": jt.t, "q_meas": jt.q_meas, "q_ref": jt.q_ref,
                                                  "stops": stop_and_go(jt.t, jt.q_meas)}},
                 args.out / "joint-reference-test.png", goal=np.full(4, math.pi), title="section 3.1: one joint at a time from pi/2 to pi")
    joint_test = {"reached": bool(jt.reached_end), "time_s": float(jt.t_end),
                  "final_error_deg": np.degrees(jt.final_error).round(4).tolist()}
    lines = [f"Emulator position loop: {CONTROLLER}.", "",
             "| path | set points | driver | time to the last set point [s] | error when the loop ended [deg] (per joint) | error after holding 2 s [deg] | stop-and-go (driver's samples / joints at 200 Hz) | samples |",
             "|---|---:|---|---:|---|---:|---:|---:|"]
    for r in rows:
        when = f"{r['time_s']:.2f}" if r["reached"] else f"not reached in {TIMEOUT:g}"
        lines.append(f"| {r['path']} | {r['set_points']} | {r['driver']} | {when} | {r['error_at_end_deg']:.2f} "
                     f"({', '.join(f'{x:.2f}' for x in r['error_at_end_joints_deg'])}) | {r['final_error_deg']:.3f} | {r['stops']} / {r['stops_probe']} | {r['samples']} |")
    lines.append("")
    lines.append(f"Section 3.1 joint-reference test: reached {joint_test['reached']}, {joint_test['time_s']:.2f} s, "
                 f"final error {joint_test['final_error_deg']} deg.")
    md = "\n".join(lines) + "\n"
    (args.out / "results.md").write_text(md)
    (args.out / "results.json").write_text(json.dumps({"runs": rows, "joint_reference_test": joint_test}, indent=1))
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
