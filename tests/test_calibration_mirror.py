"""Calibration end to end through real HTTP: a served twin with parameters the fit does not know plays the
robot (``twin serve --profile``), ``twin mirror`` drives it on two references in real time, ``twin
calibrate`` fits one mirror folder and is checked on the other (the issue's synthetic ground truth).

The robot differs from the nominal twin in every wheel's rolling radius (3-5 %), in its odometry's
per-wheel radii (3-5 %) and wheel distance L (6 %), and in its roller-floor friction (0.7 against 0.9),
which the fit is not told of. The fitting run goes out 2.2 m, back and out again on a path that turns
through 165° twice, with the heading blended over 6.4 s (turn rate 0.45 rad/s) while the robot already
heads on: the body moves sideways, backwards and forwards while it turns, which separates wheel 2's radii
from L (on a drive along the path tangent, vy ≈ 0 and wheel 2 turns only with the heading, so its odometry
radius and L are nearly one direction: measured error there up to 0.6 of the deviation). The held-out run
is a circle at a constant heading. Both runs are in real time; the served twin's open-loop sensitivity to
a few ms of command timing (a replay of the robot's own parameters differs from it by 2-20 mm over 15 s)
is the noise the fit works against.

The served twin runs in its own process (`fixtures.served`): served from a thread of this process it
shares the interpreter lock with the mirror, and under load its physics fell 0.34 s behind the wall clock
(a real robot's embedded controller does not), which took odometry_radius2 to 0.33 of its deviation. On
the earlier, 15 s fitting run (out and back once) beside two busy loops the fit's own σ of
odometry_radius2 reached 0.14 of its deviation and its error 0.15-0.28 (the bound is 0.2); the second leg
gives wheel 2 more to show. Measured with it beside two busy loops: every parameter within 0.027 and 0.093
of its deviation (two runs); idle the 15 s run gave 0.064, the held-out position RMSE 11.5 cm → 2.5 mm
(46×; the bound is 5×).
"""

from __future__ import annotations

import json

import pytest
from fixtures.served import served

from twin.calibration import fit as F
from twin.cli import main
from twin.experiments.config import resolve
from twin.experiments.mirror import run_mirror
from twin.experiments.profiles import load_profile, robot_of

ROBOT = {
    "radius_scale1": 1.04,
    "radius_scale2": 0.95,
    "radius_scale3": 1.03,
    "odometry_radius1": 0.063,
    "odometry_radius2": 0.057,
    "odometry_radius3": 0.062,
    "odometry_wheel_distance": 0.172,
}
"""The served robot's parameters (what the fit must find)."""

PROFILE = """
[[robot.wheels]]
radius_scale = 1.04
roller_friction = 0.7
[[robot.wheels]]
radius_scale = 0.95
roller_friction = 0.7
[[robot.wheels]]
radius_scale = 1.03
roller_friction = 0.7

[robot.odometry]
wheel_radii = [0.063, 0.057, 0.062]
wheel_distance = 0.172
"""

RUNS = {
    "out_and_back": {
        "reference.kind": "waypoints",
        "reference.params.points": [[1.0, 0.7], [3.2, 0.7], [1.0, 1.3], [3.0, 1.6]],
        "reference.params.speed": 0.3,
        "reference.params.turn_rate": 0.45,
        "run.duration": 23.0,
    },
    "circle": {
        "reference.kind": "circle",
        "reference.params.period": 20.0,
        "reference.params.heading": "constant",
        "run.duration": 12.0,
    },
}


@pytest.mark.slow
def test_calibration_from_mirror_runs_on_a_served_robot_recovers_it(tmp_path, capsys):
    robot_file = tmp_path / "robot.toml"
    robot_file.write_text(PROFILE)
    for name, ov in RUNS.items():
        cfg = resolve(None, ov, base={"estimator.source": "odometry", "estimator.noise": 0.0})
        # the robot on its own process, as a real robot has its own computer
        with served("--profile", str(robot_file)) as srv:
            res = run_mirror(srv.url, cfg, tmp_path / name, record=False)
        assert res.fault is None and res.truth_available
        # the whole run (a loop that falls behind restarts its cadence, so a loaded machine stretches it)
        assert res.duration >= ov["run.duration"] - 0.5

    fitted = tmp_path / "fitted.toml"
    argv = ["calibrate", str(tmp_path / "out_and_back"), "--holdout", str(tmp_path / "circle")]
    # the served twin runs its wheel loops every 10 ms
    assert main([*argv, "--pid-period", "0.01", "--out", str(fitted), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    est = out["estimates"]
    assert set(est) == set(ROBOT)  # the default fit: per-wheel and odometry radii, L
    for name, true in ROBOT.items():
        dev = abs(true - F.FITTABLE[name].nominal)
        assert abs(est[name]["value"] - true) <= 0.2 * dev, (name, est[name]["value"], true)
    before, after = out["holdout_before"][0], out["holdout_after"][0]
    assert before["truth_position"] > 0.03  # the nominal twin is centimetres off the robot
    assert after["truth_position"] * 5 <= before["truth_position"], (before, after)
    assert after["odometry_position"] * 5 <= before["odometry_position"], (before, after)
    # the written profile is the fitted robot, for twin run / serve / mirror --profile
    got, _ = robot_of(load_profile(fitted))
    for name in ROBOT:
        assert F.get_value(got, name) == pytest.approx(est[name]["value"], rel=1e-9)
