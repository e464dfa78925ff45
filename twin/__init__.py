"""twin: a physics digital twin of the Festo Robotino 4 (MuJoCo), with the multilayer control stack of
Villalba-Aguilera et al. (2025) running on it and an adapter to the real robot's REST API.

The layers, in the paper's vocabulary (each a place in the package):

- robot parameters and kinematics: `ROBOTINO4`, `twin.kinematics`
- the physical twin: `Twin` (MuJoCo model and data), `Perturbation`, `Obstacle`
- path planning: `twin.planning.make_reference`
- high-level control (MPC on OSQP): `twin.control.make_mpc`, `MPCConfig`
- low-level control (wheel-speed PID): `twin.control.pid.WheelPID`
- plants and the robot face: `make_robot`, `TwinRobot`, `Robot`
- the closed loop of the paper's Fig. 3: `RunConfig`, `run_closed_loop`
- hardware (REST client and server): `twin.hardware`
- visual logs: `twin.viz`
"""

from twin import kinematics
from twin.config import RunConfig
from twin.control import MPCConfig, make_mpc
from twin.errors import ConfigError, TwinError
from twin.loop import run_closed_loop
from twin.params import ROBOTINO4, RobotParams
from twin.planning import make_reference
from twin.plants import TwinRobot, make_robot
from twin.robot import Robot
from twin.sim import Obstacle, Perturbation, Pose2D, SensorReadings, Twin

__all__ = [
    "ROBOTINO4",
    "ConfigError",
    "MPCConfig",
    "Obstacle",
    "Perturbation",
    "Pose2D",
    "Robot",
    "RobotParams",
    "RunConfig",
    "SensorReadings",
    "Twin",
    "TwinError",
    "TwinRobot",
    "kinematics",
    "make_mpc",
    "make_reference",
    "make_robot",
    "run_closed_loop",
]
__version__ = "0.1.0"
