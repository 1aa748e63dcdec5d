"""The emulator's optional motor-like position loop (``MotorController``): deadband with hysteresis,
stiction, speed saturation and acceleration limit, on the emulated joints; the ideal loop stays the
default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge import protocol as pr
from alpha5_planner.bridge.emulator import ArmModel, Emulator, MotorController, as_controller, default_devices
from alpha5_planner.exceptions import BridgeError

D = np.radians
Q0 = D([5.0, 90.0, 125.0, 0.0])
MOTOR = MotorController()  # the defaults: gain 30 /s, accel 10 rad/s^2, deadband 0.2, restart 0.5 deg, stiction 2 deg/s


def _model(controller=MOTOR):
    devs = default_devices(Q0)
    return ArmModel(devs, now=0.0, controller=controller), devs


def _run(model, d, t0, seconds, dt=0.002):
    """Advance in steps of ``dt``; returns the time and the (t, position, velocity) samples."""
    out, t = [], t0
    for _ in range(int(round(seconds / dt))):
        t += dt
        model.advance(t)
        out.append((t, d.position, d.velocity))
    return t, np.array(out)


def test_ideal_is_the_default_and_names_are_checked():
    assert ArmModel(default_devices(Q0)).controller is None
    assert as_controller("ideal") is None and as_controller(None) is None
    assert as_controller("motor") == MotorController()
    with pytest.raises(BridgeError, match="ideal, motor"):
        as_controller("pid")
    with pytest.raises(BridgeError, match="restart"):
        MotorController(deadband=D(1.0), restart=D(0.5))
    with pytest.raises(BridgeError, match="gain"):
        MotorController(gain=0.0)
    with pytest.raises(BridgeError, match="stiction_speed"):
        MotorController(stiction_speed=-1.0)


def test_deadband_holds_a_small_step():
    """A step of reference smaller than ``restart`` does not move a joint that has settled."""
    model, devs = _model()
    d = devs[0x04]
    x0 = d.position
    model.handle(pr.position_packet(0x04, x0 + D(0.4)), 0.0)  # 0.4 deg < restart 0.5 deg
    _, s = _run(model, d, 0.0, 1.0)
    assert np.all(s[:, 2] == 0.0) and d.position == x0
    # the ideal loop moves the same joint to the new reference
    ideal, idevs = _model(None)
    ideal.handle(pr.position_packet(0x04, x0 + D(0.4)), 0.0)
    _run(ideal, idevs[0x04], 0.0, 1.0)
    assert idevs[0x04].position == pytest.approx(x0 + D(0.4), abs=D(0.01))


def test_hysteresis_restarts_beyond_restart_and_stops_inside_the_deadband():
    model, devs = _model()
    d = devs[0x03]
    x0 = d.position
    model.handle(pr.position_packet(0x03, x0 + D(0.6)), 0.0)  # beyond restart: it moves
    t, s = _run(model, d, 0.0, 1.0)
    assert s[:, 2].max() > 0
    err = x0 + D(0.6) - d.position
    assert d.velocity == 0.0 and d.motor_off
    assert 0 <= err < MOTOR.deadband  # stopped inside the deadband, short of the target, no overshoot
    assert np.all(s[:, 1] <= x0 + D(0.6) + 1e-12)
    # a further step that leaves the error below restart: still off
    model.handle(pr.position_packet(0x03, x0 + D(0.6) + MOTOR.restart - err - D(0.05)), t)
    t, s = _run(model, d, t, 0.5)
    assert np.all(s[:, 2] == 0.0)
    # one that takes the error beyond restart: on again
    model.handle(pr.position_packet(0x03, d.position + MOTOR.restart + D(0.05)), t)
    t, s = _run(model, d, t, 0.5)
    assert s[:, 2].max() > 0 and d.motor_off


def test_saturation_at_the_velocity_limit_in_force():
    model, devs = _model()
    d = devs[0x05]
    x0 = d.position
    model.handle(pr.position_packet(0x05, x0 + 1.0), 0.0)
    _, s = _run(model, d, 0.0, 1.5)
    v = s[:, 2]
    assert v.max() == pytest.approx(P.V_MAX[0], rel=1e-9)  # saturated at the rated speed
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], v]))) <= MOTOR.accel * 0.002 + 1e-12)  # acceleration limit
    # a custom VELOCITY_LIMITS caps it lower
    model2, devs2 = _model()
    model2.handle(pr.limits_packet(0x05, pr.PacketID.VELOCITY_LIMITS, 0.2, -0.2), 0.0)
    model2.handle(pr.position_packet(0x05, devs2[0x05].position + 1.0), 0.0)
    _, s2 = _run(model2, devs2[0x05], 0.0, 1.5)
    assert s2[:, 2].max() == pytest.approx(0.2, rel=1e-6)  # float32 on the wire
    # and it still ends inside the deadband, not beyond the target
    _run(model, d, 1.5, 3.0)
    assert 0 <= x0 + 1.0 - d.position < MOTOR.deadband and d.velocity == 0.0


def test_stiction_below_the_minimum_speed_it_does_not_move():
    # no deadband, so only stiction acts: commands gain * error below 2 deg/s do not move the joint
    c = MotorController(deadband=0.0, restart=0.0)
    model, devs = _model(c)
    d = devs[0x04]
    x0 = d.position
    small = 0.9 * c.stiction_speed / c.gain  # 0.06 deg of error: 1.8 deg/s of command
    model.handle(pr.position_packet(0x04, x0 + small), 0.0)
    _run(model, d, 0.0, 1.0)
    assert d.position == x0 and d.velocity == 0.0
    # a larger error moves it, and it stops once gain * error is below the stiction speed
    model.handle(pr.position_packet(0x04, x0 + D(1.0)), 1.0)
    _, s = _run(model, d, 1.0, 1.0)
    moving = s[:, 2][s[:, 2] != 0.0]
    assert len(moving) and np.abs(moving).min() >= c.stiction_speed - c.accel * 0.002 - 1e-12
    left = x0 + D(1.0) - d.position
    assert d.velocity == 0.0 and 0 <= left <= c.stiction_speed / c.gain + 1e-9


def test_jaws_and_velocity_mode_keep_their_models():
    model, devs = _model()
    j = devs[P.JAW_DEVICE_ID]
    model.handle(pr.position_packet(P.JAW_DEVICE_ID, j.position + 0.2), 0.0)  # 0.2 mm: the ideal loop moves it
    _run(model, j, 0.0, 1.0)
    assert j.position == pytest.approx(0.2, abs=1e-3)
    d = devs[0x02]
    model.handle(pr.Packet(0x02, pr.PacketID.VELOCITY, pr.encode_floats(0.01)), 1.0)  # below the stiction speed
    _run(model, d, 1.0, 0.5)
    assert d.velocity == pytest.approx(0.01)


def test_emulator_takes_the_controller():
    with Emulator(initial_q=Q0, controller="motor") as emu:
        assert emu.model.controller == MotorController()
    with Emulator(initial_q=Q0) as emu:
        assert emu.model.controller is None
    with pytest.raises(BridgeError, match="controller"):
        Emulator(initial_q=Q0, controller="fast")


def test_alpha5_emulate_controller_motor(capsys):
    """``alpha5 emulate --controller motor``: over the line, a small step is held, a larger one moves."""
    import time

    from alpha5_planner.bridge.emulator import EmulatorProcess
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.cli import main

    def position(tr, dev):
        return tr.request_many([(dev, (pr.PacketID.POSITION,))], timeout=0.5)[0][pr.PacketID.POSITION].floats()[0]

    args = ["--pty", "--initial-q", "5", "90", "125", "0", "--deg", "--controller", "motor", "--motor-restart", "1.0"]
    with EmulatorProcess(args) as emu:
        with Transport(emu.path) as tr:
            x0 = position(tr, 0x04)
            tr.send(pr.position_packet(0x04, x0 + D(0.8)))  # below the 1 deg restart given: held
            time.sleep(0.4)
            assert position(tr, 0x04) == pytest.approx(x0, abs=1e-6)
            tr.send(pr.position_packet(0x04, x0 + D(1.5)))  # beyond it: moves, stops inside the deadband
            time.sleep(0.6)
            assert 0 <= x0 + D(1.5) - position(tr, 0x04) < MOTOR.deadband + 1e-6
    assert main(["emulate", "--pty", "--duration", "0.1", "--controller", "motor", "--motor-deadband", "2",
                 "--motor-restart", "1", "--deg"]) == 2
    assert "restart" in capsys.readouterr().err
