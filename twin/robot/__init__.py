"""The robot (paper Fig. 1's "hardware", simulated): one Robotino 4 that can be instantiated N times.

- `face`: the `Robot` protocol the control stack drives (the physical twin, the kinematic plant or the
  real robot's REST client all take local twist set points and report `twin.types.Readings`).
- `sim`: the physical twin, a MuJoCo Robotino 4 with roller omni wheels (`Twin`, `load_spec`).
- `fleet`: several robots in one MuJoCo model, each under its own name prefix (`Fleet`).
- `plants`: the plants behind the face (``twin`` physics or the paper's ``kinematic`` plant) with the
  wheel PID (`TwinRobot`).
- `sensors`: the nine Sharp IR sensors and the optional laser scanner.
- `camera`: the robot's camera rendered offscreen; `urdf`: the robot exported as URDF.
"""

from twin.robot.face import PLANTS, Robot

__all__ = ["PLANTS", "Robot"]
