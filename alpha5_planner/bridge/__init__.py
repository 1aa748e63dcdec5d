"""The serial bridge to the arm: Reach protocol, transport, emulator, streaming, safety, recording.

Layers, each usable alone (see ``docs/bridge.md``)::

    protocol   packets <-> bytes, the stream reader (pure, no I/O)
    transport  pyserial's serial_for_url, a reader thread, request/response, half duplex
    emulator   the arm on a pseudo-terminal or TCP port, with fault injection
    arm        the Arm the host talks to: BridgeArm (over a transport), SimulatedArm (in-process)
    arm_info   what the arm says about itself: its own limits, status, firmware, heartbeats, bus budget
    streamer   a timed trajectory at a fixed rate with velocity feed-forward
    safety     refuse before sending; hold and standby when anything goes wrong
    recording  the CSV written as it goes, .npz/.mat exports, tracking error and plot

The planning core never imports this package; names here load on first use.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Packet": "protocol", "PacketID": "protocol", "Mode": "protocol", "PacketReader": "protocol",
    "encode_packet": "protocol", "decode_packet": "protocol",
    "Transport": "transport",
    "Emulator": "emulator", "EmulatorProcess": "emulator", "Faults": "emulator",
    "Arm": "arm", "BridgeArm": "arm", "SimulatedArm": "arm", "read_positions": "arm",
    "read_arm": "arm_info", "ArmReport": "arm_info", "check_against_arm": "arm_info", "bus_budget": "arm_info",
    "stream": "streamer", "StreamConfig": "streamer", "StreamResult": "streamer",
    "SafetyGuard": "safety", "hold_and_standby": "safety", "refuse_unsafe": "safety",
    "CsvRecorder": "recording", "Recording": "recording", "load_recording": "recording",
    "tracking_error": "recording", "plot_tracking": "recording", "save_npz": "recording", "save_mat": "recording",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in set(_EXPORTS.values()):  # the layers themselves: a5.bridge.recording.load_recording
        value = importlib.import_module(f"{__name__}.{name}")
        globals()[name] = value
        return value
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'alpha5_planner.bridge' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
