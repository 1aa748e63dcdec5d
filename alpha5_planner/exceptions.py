"""The project's exceptions: one family, each carrying what was wrong and what is allowed."""

from __future__ import annotations


class Alpha5Error(Exception):
    """Base class of every error raised by alpha5_planner."""


class ConfigurationError(Alpha5Error, ValueError):
    """A joint vector of the wrong shape, non-finite, or outside the joint limits."""


class FrameNotFoundError(Alpha5Error, KeyError):
    """A frame name that the robot model does not have."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0]) if self.args else ""


class SceneError(Alpha5Error, ValueError):
    """A scene or obstacle description that is malformed (unknown type, missing field, ...)."""


class ObstacleNotFoundError(SceneError, KeyError):
    """An obstacle name that the scene does not have."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class IKError(Alpha5Error):
    """Inverse kinematics found no solution (unreachable target, or none inside the limits)."""


class PlanningError(Alpha5Error, ValueError):
    """A planning query that cannot be posed: start or goal invalid, bad options."""


class TrajectoryError(Alpha5Error, ValueError):
    """A path or trajectory that cannot be parameterised, or violates limits."""


class ExecutionError(TrajectoryError):
    """The setpoints that would be sent break a limit, a speed, or touch the scene or the arm itself."""


class ProtocolError(Alpha5Error):
    """Base of the serial protocol's decoding errors."""


class BridgeError(Alpha5Error):
    """The serial bridge could not talk to the arm, or stopped it for safety."""


class PacketError(ProtocolError, ValueError):
    """A packet that cannot be encoded: an id outside 0..255, or a payload too long."""


class CobsError(ProtocolError):
    """A received frame whose COBS byte stuffing is invalid."""


class LengthError(ProtocolError):
    """A received frame whose LENGTH byte does not match its size (or flags an unsupported version)."""


class CrcError(ProtocolError):
    """A received frame whose CRC-8 does not match its contents."""


class BridgeTimeoutError(BridgeError, TimeoutError):
    """A device did not answer a request within the timeout, after every retry."""


class FeedbackLostError(BridgeError):
    """Position feedback stopped for longer than the streaming timeout; the arm was stopped."""


class ViewerError(Alpha5Error, ValueError):
    """Bad input to the viewer (a malformed plan or recording file, a bad option)."""


class HardwareFaultError(BridgeError):
    """A device reported a HARDWARE_STATUS error flag; the run was stopped."""


class TrackingLostError(BridgeError):
    """The measured arm left the band around its setpoints for too long; the arm was stopped."""


class ImplausibleFeedbackError(FeedbackLostError):
    """The arm's position replies stayed implausible (non-finite, out of travel, too fast, stale)."""


class BackstopError(BridgeError):
    """The arm's own keep-out volumes could not be installed: it does not hold what was sent."""


class ArmCollisionError(BridgeError):
    """The arm's kinematics controller raised its collision flag (a keep-out volume); the run was stopped."""
