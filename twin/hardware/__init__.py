"""The hardware layer: the Robotino 4 REST API, a fail-safe client for it, the twin serving it, mirror runs
(the same command stream to robot and twin) and twin-vs-real comparison."""

from twin.hardware.client import CommandRecord, Fault, OdometrySample, RobotFault, RobotinoClient
from twin.hardware.protocol import OdometryReading, PowerReading, ProtocolError, limit_twist
from twin.hardware.server import RealTimeStats, ServedState, TwinServer

__all__ = [
    "CommandRecord",
    "Fault",
    "OdometryReading",
    "OdometrySample",
    "PowerReading",
    "ProtocolError",
    "RealTimeStats",
    "RobotFault",
    "RobotinoClient",
    "ServedState",
    "TwinServer",
    "limit_twist",
]
