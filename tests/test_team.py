"""Several Robotinos in one MuJoCo model (`twin.robot.fleet`, `twin.experiments.team`): per-robot handles on
one
physics, robots that see and hit each other, and the packaged follow and rendezvous scenarios."""

import json
import re

import numpy as np
import pytest

from twin.cli import main
from twin.errors import ConfigError
from twin.experiments import ExperimentConfig
from twin.experiments.team import (
    build_team,
    corridor_arrivals,
    corridor_data,
    load_team,
    run_team,
    scenario_path,
    team_config,
)
from twin.robot.fleet import Fleet, Member
from twin.robot.sim import Twin


def test_a_robot_in_a_fleet_moves_as_a_twin_of_its_own():
    # the other robot 3 m away touches nothing of the first: the same physics, bit for bit
    fleet = Fleet([Member("a"), Member("b")], control_period=0.05)
    a, b = fleet.twins
    a.reset((0.0, 0.0, 0.3))
    b.reset((3.0, 0.0, 0.0))
    alone = Twin(control_period=0.05)
    alone.reset((0.0, 0.0, 0.3))
    for k in range(30):
        tw = [0.3, 0.1 * np.sin(k / 5), 0.4]
        a.step_twist(tw)
        alone.step_twist(tw)
        b.step_twist([0.0, 0.0, 0.0])
    assert a.pose() == alone.pose()
    assert np.array_equal(a.wheel_speeds(), alone.wheel_speeds())
    assert a.odometry() == alone.odometry()
    assert np.hypot(*b.pose().as_array()[:2] - [3.0, 0.0]) < 1e-6  # b held still meanwhile
    assert a.time == b.time == pytest.approx(1.5)


def test_robots_see_each_other_in_ir_and_laser_and_collide():
    fleet = Fleet([Member("a"), Member("b")], control_period=0.05)
    a, b = fleet.twins
    a.reset((0.0, 0.0, 0.0))
    b.reset((0.62, 0.0, np.pi))  # facing each other, bodies 0.16 m apart
    ir_a, ir_b = a.distances(), b.distances()
    assert ir_a[0] < 0.25 and ir_b[0] < 0.25  # sensor 1 looks ahead, at the other robot's bumper
    assert np.all(ir_a[2:8] > 0.39)  # the sensors facing away see nothing (0.41 m)
    # the laser sits on the top plate 0.31 m up, above another Robotino's 0.29 m: it sees over it
    scan = a.scan()
    assert np.all(np.isinf(scan.ranges[np.abs(scan.angles) < 0.05]))
    assert fleet.robot_contacts() == 0
    touched = False
    for _ in range(40):  # a drives into b
        a.step_twist([0.3, 0.0, 0.0])
        b.step_twist([0.0, 0.0, 0.0])
        touched |= fleet.robot_contacts() > 0
        assert fleet.separations()[0] > 2 * 0.23 - 0.01  # bodies do not pass through each other
    assert touched and b.bumper()


def test_fleet_errors_name_the_value():
    with pytest.raises(ConfigError, match="given twice"):
        Fleet([Member("a"), Member("a")])
    with pytest.raises(ConfigError, match="robot name '1x'"):
        Fleet([Member("1x")])
    with pytest.raises(ConfigError, match="no robot 'c'"):
        Fleet([Member("a")])["c"]
    data = {
        "robots": [
            {"name": "a", "reference": {"x0": [1.0, 1.0, 0.0]}},
            {"name": "b", "reference": {"x0": [1.2, 1.0, 0.0]}},
        ]
    }
    with pytest.raises(ConfigError, match=r"start 0\.200 m apart"):
        build_team(team_config(data))
    with pytest.raises(ConfigError, match=r"robots\[1\] \(b\): .*controller\.horizon"):
        team_config({"robots": [{"name": "a"}, {"name": "b", "controller": {"horizon": 0}}]})
    with pytest.raises(ConfigError, match=r"scenario\.kind"):
        team_config({"scenario": {"kind": "dance"}, "robots": [{"name": "a"}]})


def test_table2_mse_alone_and_beside_a_parked_robot():
    # the paper's run (error on) with a second robot parked 2 m from the lemniscate (y = 1.8 m at most)
    from twin.experiments.record import run_experiment

    alone = run_experiment(ExperimentConfig()).summary["mse"]
    data = {
        "robots": [
            {"name": "paper"},
            {"name": "parked", "role": "parked", "reference": {"x0": [2.4, 3.8, 0.0]}},
        ]
    }
    team = build_team(team_config(data)).run()
    s = team.summary()
    beside = s["robots"][0]["mse"]
    for k in ("x", "y", "theta"):
        assert beside[k] == pytest.approx(alone[k], rel=0.02), k
    assert np.hypot(*(np.array(s["robots"][1]["final_pose"][:2]) - [2.4, 3.8])) < 1e-3
    assert s["collisions"] == 0


def test_same_seed_same_team_run():
    cfg = load_team(scenario_path("follow"), {"run.duration": 8.0})
    s1 = build_team(cfg).run().summary()
    s2 = build_team(cfg).run().summary()
    s1.pop("timing"), s2.pop("timing")
    assert s1 == s2
    other = (
        build_team(load_team(scenario_path("follow"), {"run.duration": 8.0, "run.seed": 5})).run().summary()
    )
    assert other["robots"][1]["mse"] != s1["robots"][1]["mse"]  # the seed reaches every robot's error


def test_follow_without_noise_keeps_the_distance():
    _, s = run_team(load_team(scenario_path("follow"), {"estimator.noise": 0.0}))
    f = s["follow"]
    assert f["distance_error_rms"] <= 0.03 and f["distance_error_max"] <= 0.08, f
    assert s["min_centre_distance"] >= 0.5 and s["collisions"] == 0
    # the leader tracks the lemniscate as well as it does alone (README Table 2, error off)
    lead = s["robots"][0]["mse"]
    assert lead["x"] == pytest.approx(2.64e-5, rel=0.02) and lead["y"] == pytest.approx(1.67e-5, rel=0.02)


def test_follow_with_the_papers_error_keeps_off_the_leader():
    # the paper's ±5 cm in every 10 Hz message: taken one by one, the messages' zigzag lengthened the trail
    # ~2×, so "0.8 m along it" was 0.45 m behind the leader and the robots touched within 6 s (0.36 m RMS)
    _, s = run_team(load_team(scenario_path("follow"), {"run.duration": 20.0}))
    assert s["collisions"] == 0 and s["min_centre_distance"] >= 0.5, s["min_centre_distance"]
    # each robot's own tracking under the paper's error is ~4 cm RMS (README Table 2: MSE ~8e-4 m² per axis)
    assert s["follow"]["distance_error_rms"] <= 0.15, s["follow"]


def test_a_follow_run_shorter_than_the_settle_has_no_figures_rather_than_a_crash(capsys):
    assert main(["run", "--scenario", "follow", "--set", "run.duration=3", "--no-record", "--json"]) == 0
    f = json.loads(capsys.readouterr().out)["follow"]
    assert f["distance_error_rms"] is None and f["distance_error_max"] is None and f["from_t"] == 5.0


def test_rendezvous_side_by_side_and_together(tmp_path, capsys):
    out = tmp_path / "r"
    # no recording or figures: what is checked is the summary (tests/test_team_outputs.py checks a team's)
    assert main(["run", "--scenario", "rendezvous", "--noise", "off", "--out", str(out), "--no-record",
                 "--json"]) == 0  # fmt: skip
    s = json.loads(capsys.readouterr().out)
    r = s["rendezvous"]
    assert max(r["position_error"]) <= 0.02 and max(r["heading_error"]) <= np.radians(2.0), r
    assert r["arrival_gap"] <= 1.0 and s["collisions"] == 0
    assert s["min_separation"] > 0.0  # the bodies never touch, 5 cm apart at the end
    assert [x["name"] for x in s["robots"]] == ["tray", "gripper"]
    # the run folder's config.toml reruns the same run
    again = tmp_path / "again"
    rerun = ["run", "--config", str(out / "config.toml"), "--out", str(again), "--no-record", "--json"]
    assert main(rerun) == 0
    s2 = json.loads(capsys.readouterr().out)
    assert s2["robots"] == s["robots"] and s2["rendezvous"] == s["rendezvous"]


def test_scenario_cli_lists_and_errors(capsys):
    assert main(["run", "--scenario"]) == 0
    out = capsys.readouterr().out
    assert "follow" in out and "rendezvous" in out
    assert main(["run", "--scenario", "nope"]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("fault", [None, "locked:3@8"])
def test_handover_to_the_standby_robot(fault):
    # the scenario's locked wheel 2 at 12 s, and wheel 3 at 8 s (the command line's --fault replaces it)
    over = (
        {}
        if fault is None
        else {"faults": [__import__("twin.faults.kinds", fromlist=["x"]).parse_fault(fault)]}
    )
    cfg = load_team(scenario_path("handover"), over)
    _, s = run_team(cfg)
    h = s["handover"]
    assert h["t_fault"] == (12.0 if fault is None else 8.0)
    assert h["t_stopped"] is not None and h["t_stopped"] - h["t_fault"] <= 1.0, h
    assert h["by"] == "standby" and h["reached_goal"] and s["collisions"] == 0
    assert s["robots"][1]["goal_error"] < 0.05
    assert cfg.members[1].config.faults == ()  # the command line's fault goes to the worker alone


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(0, 20, 4))
def test_corridor_swap_with_cooperative_mpc(seed):
    # 5 of the head-on swap's 20 seeded variations, spread over them (the suite's time: ~10 s each); all 20
    # run in `python benchmarks/bench_robots.py --corridor 20` (20 of 20 without contact or deadlock)
    data, alone = corridor_data(seed)
    # in each of these the slower robot arrives at 0.99 × its time alone, and both then stand at their ends
    # 5 m apart: the run ends at 1.25 × that instead of corridor_data's 2 × (half the physics); an arrival
    # held up beyond it shows as inf here and fails, as a deadlock did at 2 ×
    data["run"]["duration"] = float(np.ceil(1.25 * alone))
    team = build_team(team_config(data)).run()
    s = team.summary()
    assert s["collisions"] == 0 and s["min_separation"] > 0.0, s  # no robot-robot nor wall contact
    assert max(corridor_arrivals(team, data)) <= 2 * alone  # no deadlock


def test_corridor_head_on_without_cooperation_collides():
    # the same swap with each MPC blind to the other: the robots run into each other (what the rows prevent)
    data, _ = corridor_data(0)
    data["scenario"]["cooperative"] = False
    data["run"]["duration"] = 20.0  # they meet and touch at 15.0 s (of corridor_data's 66 s)
    s = build_team(team_config(data)).run().summary()
    assert s["robot_collisions"] >= 1


@pytest.mark.slow
def test_follow_by_marker_keeps_the_distance_from_the_followers_camera_alone():
    """Issue 20, deliverable 6: the follow scenario with the leader's pose from the follower's camera (the
    marker on the leader's back), no estimation error: the follower keeps 0.8 m behind along the leader's
    path within 5 cm RMS after the first 5 s (the issue's bound), without touching it, and its trail comes
    from marker fixes (the communicated pose is not used)."""
    from twin.experiments.team import MarkerFollowReference, build_team, load_team, scenario_path

    cfg = load_team(
        scenario_path("follow"),
        {"scenario.leader_source": "marker", "estimator.noise": 0.0, "run.duration": 20.0},
    )
    assert cfg.scenario.leader_source == "marker"
    team = build_team(cfg)
    assert isinstance(team.follow, MarkerFollowReference)
    team.run()
    s = team.summary()
    assert s["collisions"] == 0
    assert s["follow"]["fixes"] > 0.9 * s["follow"]["frames"] > 0
    assert s["follow"]["distance_error_rms"] <= 0.05


@pytest.mark.parametrize(
    ("names", "said"),
    [(["a", "../x"], "robots[1].name must be 1-32 letters"), (["a", ""], "robots[1].name must"),
     (["a b", "c"], "robots[0].name must"), (["a", "a"], "robots[1].name 'a' is taken")],
)
def test_robot_names_are_folder_entity_and_prefix_safe(names, said):
    with pytest.raises(ConfigError, match=re.escape(said)):
        team_config({"robots": [{"name": n} for n in names]})


def test_leader_source_is_validated_in_one_line():
    from twin.experiments.team import load_team, scenario_path

    with pytest.raises(ConfigError, match="leader_source must be one of communicated, marker, got 'camera'"):
        load_team(scenario_path("follow"), {"scenario.leader_source": "camera"})
