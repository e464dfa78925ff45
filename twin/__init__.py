"""twin: a physics digital twin of the Festo Robotino 4 (MuJoCo), with the multilayer control stack of
Villalba-Aguilera et al. (2025) running on it and an adapter to the real robot's REST API."""

from twin.errors import ConfigError, TwinError
from twin.params import ROBOTINO4, RobotParams
from twin.sim import Obstacle, Perturbation, Pose2D, SensorReadings, Twin

__all__ = [
    "ROBOTINO4",
    "ConfigError",
    "Obstacle",
    "Perturbation",
    "Pose2D",
    "RobotParams",
    "SensorReadings",
    "Twin",
    "TwinError",
]
__version__ = "0.1.0"
