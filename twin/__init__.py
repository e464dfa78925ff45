"""twin: a physics digital twin of the Festo Robotino 4 (MuJoCo), with the multilayer control stack of
Villalba-Aguilera et al. (2025) running on it and an adapter to the real robot's REST API.

The layers, in the paper's vocabulary (each a place in the package):

- shared types: `twin.types` (`Pose2D`, `Readings`, …), no MuJoCo, no OSQP
- robot parameters and kinematics: `ROBOTINO4`, `twin.kinematics`
- the physical twin: `twin.robot.sim.Twin` (MuJoCo model and data); the robot face `twin.robot.Robot`,
  the simulated robots `twin.robot.plants.TwinRobot`
- path planning: `twin.planning.make_reference`
- high-level control (MPC on OSQP): `twin.control.make_mpc`, `MPCConfig`
- low-level control (wheel-speed PID): `twin.control.pid.WheelPID`
- state estimation: `twin.estimation.injected`
- experiments: `ExperimentConfig`, `build` (→ a step-wise `Experiment`), `run_experiment`
- hardware (REST client and server): `twin.hardware`
- visual logs: `twin.viz`

Importing ``twin`` is light (numpy only); the layers import MuJoCo and OSQP when used.
"""

from twin import kinematics
from twin.errors import ConfigError, TwinError
from twin.experiments import Experiment, ExperimentConfig, RunResult, build, run_experiment
from twin.params import ROBOTINO4, RobotParams
from twin.robot import Robot
from twin.types import Obstacle, Pose2D, Readings, SensorReadings

__all__ = [
    "ROBOTINO4",
    "ConfigError",
    "Experiment",
    "ExperimentConfig",
    "Obstacle",
    "Pose2D",
    "Readings",
    "Robot",
    "RobotParams",
    "RunResult",
    "SensorReadings",
    "TwinError",
    "build",
    "kinematics",
    "run_experiment",
]
__version__ = "0.1.0"
