"""Obstacle avoidance in the closed loop on the physical twin (`twin.avoidance.layers`): stop and
resume, MPC half-planes around a box on the paper's lemniscate, the lab task through the planner, moving
obstacles and a second robot. Distances are ground truth from the world's geometry (`World.clearance`,
body radius subtracted); contacts are the twin's own count of robot-body contacts with the world."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from twin.errors import ConfigError
from twin.experiments.config import ExperimentConfig
from twin.experiments.record import run_experiment
from twin.params import ROBOTINO4
from twin.worlds import Box, MovingObstacle, World, load_world, world_to_dict

R = ROBOTINO4.body_radius
NO_NOISE = {"estimator.noise": 0.0}


@dataclass(frozen=True)
class Appearing(MovingObstacle):
    """A box that stands at ``at`` from ``t_on`` to ``t_off`` [s] and far away otherwise."""

    at: tuple[float, float] = (0.0, 0.0)
    t_on: float = 0.0
    t_off: float = math.inf

    def position(self, t: float) -> np.ndarray:
        if self.t_on <= t < self.t_off:
            return np.array(self.at)
        return np.array([self.at[0], 10.0 if t < self.t_on else -10.0])


def test_stops_before_a_box_that_appears_and_resumes_when_it_goes():
    # line (1, 1) -> (4, 1) at 0.3 m/s; at t = 2 s a box appears with its face 0.5 m ahead of the
    # reference's body (the robot tracks within 1 cm), and is removed at t = 7 s
    t_on, t_off = 2.0, 7.0
    face = 1.0 + 0.3 * t_on + R + 0.5
    box = Appearing(Box((0.0, 0.0), (0.1, 0.3), height=0.4), ((0.0, 0.0), (1.0, 0.0)), 1.0,
                    at=(face + 0.1, 1.0), t_on=t_on, t_off=t_off)
    world = World("appear", (0.0, 0.0, 5.0, 2.0), moving=(box,))
    cfg = ExperimentConfig().with_overrides(NO_NOISE | {
        "reference.kind": "line", "reference.params": {"start": [1.0, 1.0], "end": [4.0, 1.0], "speed": 0.3},
        "avoidance.mode": "stop", "run.duration": 16.0,
    })
    res = run_experiment(cfg, world=world)
    s, log = res.summary, res.log
    t, x = log["t"], log["x_true"]
    gap = face - x - R  # true gap between the body and the box face
    present = (t >= t_on) & (t < t_off)
    assert s["collisions"] == 0 and s["contact_steps"] == 0
    assert s["stops"] == 1
    # stopped without contact, 4.5 cm standoff by the Sharp reading (its 4 cm minimum just below)
    assert 0.0 < gap[present].min() <= 0.05
    still = present & (t > t_off - 2.0)
    assert np.ptp(x[still]) < 0.005  # held still while the box stood there
    x_stop = x[still][-1]
    moved = t[(t >= t_off) & (x > x_stop + 0.01)]
    assert moved.size and moved[0] - t_off < 1.0  # going again within 1 s after the box went
    assert s["reached_goal"] and s["final_goal_error"] < 0.05  # and the path finished at (4, 1)
    assert s["avoidance"]["reference_delay"] == pytest.approx(s["avoidance"]["stopped_time"])


def _lemniscate(box: bool, mode: str):
    obstacles = [{"shape": "box", "center": list(BOX), "half_size": [0.1, 0.1], "height": 0.4}] if box else []
    w = {"name": "paper", "bounds": [0, 0, 5, 2], "start": [2.4, 1.0, 0.6747], "obstacles": obstacles}
    return run_experiment(ExperimentConfig().with_overrides(NO_NOISE | {"world": w, "avoidance.mode": mode}))


BOX = (3.08, 0.49)
"""A box on the paper's lemniscate (the reference passes its centre at t = 20 s)."""


@pytest.mark.slow
def test_mpc_half_planes_pass_a_box_on_the_lemniscate_without_stopping():
    free, boxed = _lemniscate(False, "off"), _lemniscate(True, "mpc")
    s = boxed.summary
    assert s["stops"] == 0 and s["avoidance"]["stopped_time"] == 0.0  # the stop layer never fired
    assert s["collisions"] == 0 and s["min_clearance"] >= 0.05
    assert s["fallback"]["solved"] == s["mpc_steps"]  # every applied command came from a solved QP
    log, ref = boxed.log, free.log
    d = np.hypot(log["x_ref"] - BOX[0], log["y_ref"] - BOX[1])
    err = np.hypot(log["x_true"] - log["x_ref"], log["y_true"] - log["y_ref"])
    err_free = np.hypot(ref["x_true"] - ref["x_ref"], ref["y_true"] - ref["y_ref"])
    assert d.min() < 0.05  # the reference runs through the box,
    assert err[np.argmin(d)] > R + 0.1 + 0.05  # so the robot had to leave it to go round
    away = d > 1.0
    # away from the box it tracks as without it (free run: ~7e-6 m² on these samples)
    assert np.mean(err[away] ** 2) <= 1.5 * np.mean(err_free[away] ** 2) + 1e-5
    assert s["reached_goal"]


def _lab_run(mode: str, moving: bool):
    w = world_to_dict(load_world("lab"))["world"]
    if moving:
        # a box crossing the path's east leg (y ≈ 3.1) northwards at 0.3 m/s when the robot gets there,
        # and a second Robotino crossing it southwards at 0.07 m/s further on
        w["moving"] = [{"shape": "box", "half_size": [0.1, 0.1], "height": 0.4,
                        "path": [[1.6, 2.35], [1.6, 3.8]], "speed": 0.3, "start_time": 8.0}]
        line = {"start": [2.3, 3.75], "end": [2.3, 2.4], "speed": 0.07}
        w["robots"] = [{"trajectory": "line", "options": line}]
    cfg = ExperimentConfig().with_overrides(NO_NOISE | {"world": w, "reference.kind": "plan",
                                                        "avoidance.mode": mode})
    return run_experiment(cfg).summary


def test_lab_corner_to_storage_station_through_the_planner():
    s = _lab_run("stop", moving=False)
    assert s["collisions"] == 0 and s["min_clearance"] > 0.05
    assert s["reached_goal"] and s["final_goal_error"] < 0.05
    assert s["goal"][:2] == pytest.approx([3.2, 3.15])
    assert s["stops"] == 0 and s["time_to_goal"] <= s["duration"]


@pytest.mark.parametrize("mode", ["stop", "mpc"])
def test_a_moving_box_and_a_second_robot_cross_the_path_without_contact(mode):
    s = _lab_run(mode, moving=True)
    assert s["collisions"] == 0 and s["contact_steps"] == 0 and s["min_clearance"] > 0.0
    assert s["stops"] >= 1  # they did get in the way
    assert s["reached_goal"]


@pytest.mark.parametrize("sensors", ["ir", "laser"])
def test_replans_around_a_box_the_map_lacks(sensors):
    # a box on the planned path that is not on the planner's map (a "moving" obstacle that stands still)
    w = world_to_dict(load_world("lab"))["world"]
    w["moving"] = [{"shape": "box", "half_size": [0.15, 0.15], "height": 0.4,
                    "path": [[0.5, 1.8], [0.5, 1.801]], "speed": 0.001}]
    cfg = ExperimentConfig().with_overrides(NO_NOISE | {
        "world": w, "reference.kind": "plan", "avoidance.mode": "replan", "avoidance.sensors": sensors,
    })
    s = run_experiment(cfg).summary
    assert s["avoidance"]["replans"] >= 1 and s["avoidance"]["replan_failures"] == 0
    assert s["collisions"] == 0 and s["min_clearance"] > 0.0 and s["reached_goal"]
    if sensors == "laser":  # seen from metres away: replanned before the stop layer had to act
        assert s["stops"] == 0 and s["min_clearance"] > 0.05


def test_bad_avoidance_setups_are_one_line_errors():
    for over, match in (
        ({"reference.kind": "plan"}, "needs a world"),
        ({"world": {"load": "nope"}}, "not a built-in"),
        ({"avoidance.mode": "replan"}, "needs a world and a goal"),
        ({"robot.plant": "kinematic", "avoidance.mode": "stop"}, "kinematic"),
        ({"world": {"load": "lab"}, "reference.kind": "plan", "reference.goal": [3.2, 3.75, 0.0]},
         "inside or too close"),
        ({"world": {"bounds": [0, 0, 4, 4], "start": [1, 1], "obstacles": [{"shape": "cone"}]}}, "shape"),
    ):
        with pytest.raises(ConfigError, match=match) as e:
            run_experiment(ExperimentConfig().with_overrides(over))
        assert "\n" not in str(e.value)


def test_cli_world_goal_avoid_prints_the_outcome_and_reruns_bit_for_bit(tmp_path, capsys):
    import json

    from twin.cli import main

    args = ["run", "--world", "lab", "--goal", "3.2", "3.15", "1.5708", "--avoid", "stop", "--noise", "off",
            "--no-record"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    text = capsys.readouterr().out
    assert "world lab: 0 collisions" in text and "goal (3.20, 3.15, 1.57): reached in" in text
    assert "avoidance stop: 0 stops" in text and "(bounds 0..4, 0..4)" in text
    first = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert {"collisions", "min_clearance", "reached_goal", "time_to_goal", "stops"} <= set(first)
    # the run folder's config holds the world inline: it reruns without the name, to the same state
    cfg = tmp_path / "a" / "config.toml"
    assert "load" not in cfg.read_text() and "[[world.walls]]" in cfg.read_text()
    assert main(["run", "--config", str(cfg), "--no-record", "--out", str(tmp_path / "b"), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["final_pose"] == first["final_pose"] and again["duration"] == first["duration"]
    assert main(["run", "--world", "lab", "--goal", "3.2", "3.75"]) == 2  # inside the storage station
    assert "inside or too close" in capsys.readouterr().err


def test_the_recording_draws_the_world_and_moves_its_obstacles(tmp_path):
    from twin.viz.recorder import read_recording, record_runs

    box = {"shape": "box", "half_size": [0.1, 0.1], "path": [[3.0, 0.2], [3.0, 1.8]], "speed": 0.3}
    w = {"bounds": [0, 0, 5, 2], "start": [1.0, 1.0, 0.0], "moving": [box],
         "obstacles": [{"shape": "cylinder", "center": [2.0, 1.6], "radius": 0.1}],
         "robots": [{"trajectory": "line", "options": {"start": [4.5, 0.3], "end": [4.5, 1.7]}}]}
    cfg = ExperimentConfig().with_overrides(NO_NOISE | {
        "world": w, "reference.kind": "line", "reference.params": {"start": [1.0, 1.0], "end": [1.5, 1.0]},
    })
    res = run_experiment(cfg, out=tmp_path)
    info = read_recording(record_runs(tmp_path / "run.rrd", {"": res.log}))  # world from config.toml
    assert {"/world/map/static", "/world/map/moving0", "/world/map/robot0"} <= set(info.entities)
    assert info.rows["/world/map/moving0"] == len(res.log)  # one pose per sample
