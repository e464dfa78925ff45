"""What the README promises about the command line: ``--set`` reaches every key with the documented
precedence (defaults <- profile <- --config <- --set <- the named options given), ``--profile`` on the
commands that build a robot, start poses checked against the world, and the housekeeping (broken pipes,
did-you-mean, default output places, progress, the quick fault preset)."""

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from twin.cli import main

CHEAP = ["--plant", "kinematic", "--duration", "1", "--no-record"]
"""A cheap run: the paper's kinematic plant for 1 s, no recording."""

# dotted key: (value given with --set, what config.toml holds for it, named option, its value in config.toml)
NAMED = {
    "controller.kind": ('"nominal"', "nominal", ["--controller", "robust"], "robust"),
    "robot.plant": ('"kinematic"', "kinematic", ["--plant", "kinematic"], "kinematic"),
    "reference.kind": ('"circle"', "circle", ["--trajectory", "line"], "line"),
    "controller.ts": ("0.2", 0.2, ["--ts", "0.3"], 0.3),
    "controller.horizon": ("10", 10, ["--horizon", "7"], 7),
    "pid.period": ("0.02", 0.02, ["--pid-period", "0.01"], 0.01),
    "estimator.noise": ("0.5", 0.5, ["--noise", "off"], 0.0),
    "estimator.distribution": ('"gaussian"', "gaussian", ["--noise-distribution", "uniform"], "uniform"),
    "estimator.source": ('"odometry"', "odometry", ["--estimate", "truth"], "truth"),
    "run.duration": ("1.5", 1.5, ["--duration", "1"], 1.0),
    "run.seed": ("7", 7, ["--seed", "3"], 3),
    "reference.x0": ("[2.0, 1.0, 0.5]", [2.0, 1.0, 0.5], ["--x0", "2.1", "1.1", "0.4"], [2.1, 1.1, 0.4]),
    "reference.params.period": ("30", 30.0, ["--period", "40"], 40.0),
}


def _config_value(run_dir, key):
    data = tomllib.loads((run_dir / "config.toml").read_text())
    for part in key.split("."):
        data = data[part]
    return data


def _cheap_without(key):
    """CHEAP without the named option of ``key`` (so only --set decides it); the plant stays kinematic."""
    args = list(CHEAP)
    if key == "run.duration":
        args[2:4] = []
    if key == "robot.plant":
        args[0:2] = []
    return args


@pytest.mark.parametrize("key", sorted(NAMED))
def test_set_reaches_config_toml_and_a_named_option_given_wins(key, tmp_path, capsys):
    text, expect, named, named_expect = NAMED[key]
    base = _cheap_without(key)
    assert main(["run", *base, "--set", f"{key}={text}", "--out", str(tmp_path / "set")]) == 0
    assert _config_value(tmp_path / "set", key) == pytest.approx(expect)
    # the named option given wins over --set (robot.plant: --set asks for the twin, --plant keeps it cheap)
    over = '"twin"' if key == "robot.plant" else "3" if key == "run.duration" else text
    assert main(["run", *base, "--set", f"{key}={over}", *named, "--out", str(tmp_path / "named")]) == 0
    assert _config_value(tmp_path / "named", key) == pytest.approx(named_expect)
    capsys.readouterr()


def test_set_sits_between_config_and_the_named_options(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text('[robot]\nplant = "kinematic"\n[controller]\nhorizon = 7\nts = 1.0\n[run]\nduration = 2.0\n')
    base = ["run", "--config", str(f), "--no-record", "--json"]
    assert main([*base, "--set", "controller.horizon=9", "--out", str(tmp_path / "a")]) == 0
    assert json.loads(capsys.readouterr().out)["horizon"] == 9  # --set over the file
    assert main([*base, "--set", "controller.horizon=9", "--horizon", "4", "--out", str(tmp_path / "b")]) == 0
    assert json.loads(capsys.readouterr().out)["horizon"] == 4  # the named option over --set
    assert main([*base, "--out", str(tmp_path / "c")]) == 0
    assert json.loads(capsys.readouterr().out)["horizon"] == 7  # options not given leave the file's value


def test_set_sits_over_the_profile(tmp_path, capsys):
    # the lab profile's gyro_scale 0.993 under --set; an option left out keeps the profile's
    base = ["run", *CHEAP, "--profile", "lab"]
    assert main([*base, "--set", "robot.odometry.gyro_scale=0.98", "--out", str(tmp_path / "a")]) == 0
    assert _config_value(tmp_path / "a", "robot.odometry.gyro_scale") == 0.98
    assert main([*base, "--out", str(tmp_path / "b")]) == 0
    assert _config_value(tmp_path / "b", "robot.odometry.gyro_scale") == 0.993
    assert _config_value(tmp_path / "b", "robot.odometry.heading") == "gyro"
    capsys.readouterr()


def _cli(*argv, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "twin.cli", *argv], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", *CHEAP, "--set", "controller.horizon=0"],
         "controller.horizon must be an integer in [1, 200], got 0"),
        (["run", *CHEAP[:2], "--set", "run.duration=-1"],
         "run.duration must be a number in (0, 3600] s, got -1"),
        (["sweep", "--set", "controller.horizon=0", "--seeds", "0"],
         "controller.horizon must be an integer in [1, 200]"),
    ],
)  # fmt: skip
def test_a_bad_set_value_is_a_one_line_error_naming_the_key_and_its_range(argv, message, tmp_path):
    proc = _cli(*argv, "--out", str(tmp_path / "o"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert message in err
    assert not (tmp_path / "o").exists()  # nothing ran


# ------------------------------------------------------------------------------------------ housekeeping
@pytest.mark.parametrize("argv", [["run", "--keys"], ["run", "--keys", "--json"], ["--help"]])
def test_a_closed_stdout_is_no_traceback(argv):
    # the reader goes away before the command writes (``twin run --keys | head`` with a fast head)
    proc = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    proc.stdout.close()
    err = proc.stderr.read()
    code = proc.wait(timeout=60)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert code in (0, 141)  # 141 = 128 + SIGPIPE, as a shell tool whose reader left


def test_an_unknown_key_suggests_the_nearest(tmp_path, capsys):
    assert main(["run", *CHEAP, "--set", "controller.horizn=3", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "unknown key controller.horizn (did you mean controller.horizon?)" in err
    assert main(["run", *CHEAP, "--set", "estimater.noise=0", "--out", str(tmp_path / "o")]) == 2
    assert "(did you mean estimator?)" in capsys.readouterr().err


# ------------------------------------------------------------------------------------- --profile, --config
def test_drive_profile_lab_gives_the_lab_figures_the_readme_states(capsys):
    # golden values: the README's "The lab profile" paragraph (X 5.0 cm/m, Y 5.1 cm/m at 0.5 m/s, 2.0°
    # after 10 s at 0.5 rad/s), measured by twin.calibration.drift on the lab profile; ±0.3 as the brief
    # allows (the paper itself gives "about 5, 5 cm/m and 2°")
    assert main(["drive", "--profile", "lab", "--drift", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)["drift"]
    assert d["x_cm_per_m"] == pytest.approx(5.0, abs=0.3)
    assert d["y_cm_per_m"] == pytest.approx(5.1, abs=0.3)
    assert d["rotation_deg"] == pytest.approx(2.0, abs=0.3)
    # the README says which command gives them
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "twin drive --profile lab --drift" in readme


def test_drive_takes_the_robot_of_a_profile_or_a_config(tmp_path, capsys):
    # a 10 s turn at 0.5 rad/s: the lab's gyro reads 0.7 % short (gyro_scale 0.993), so its odometry
    # heading is 0.007 × 286.5° = 2.0° behind the truth; the nominal odometry (heading from the wheels)
    # is off by the 11.9° the README gives for the nominal twin's turn (sign: it over-reads)
    turn = ["drive", "--omega", "0.5", "--duration", "10", "--json"]
    assert main([*turn, "--profile", "lab"]) == 0
    lab = json.loads(capsys.readouterr().out)
    turned = math.degrees(lab["final_pose"]["theta"])
    assert math.degrees(lab["odometry_error"]["theta"]) == pytest.approx(-0.007 * turned, abs=0.05)
    f = tmp_path / "robot.toml"
    f.write_text((Path(__file__).resolve().parents[1] / "twin/assets/profiles/lab.toml").read_text())
    assert main([*turn, "--config", str(f)]) == 0
    assert json.loads(capsys.readouterr().out)["odometry_error"] == lab["odometry_error"]
    assert main(turn) == 0
    nominal = json.loads(capsys.readouterr().out)
    assert abs(math.degrees(nominal["odometry_error"]["theta"])) > 5.0
    assert main([*turn, "--profile", "nope"]) == 2
    assert "named profile" in capsys.readouterr().out  # --json: the error as JSON


def test_identify_motor_takes_the_robot_of_a_profile(tmp_path, capsys):
    # wheel 1's loop gain K = 0.9 in a profile: the step shows it (kinematic plant: K/(τs+1) exactly)
    f = tmp_path / "weak1.toml"
    f.write_text("[[robot.wheels]]\nloop_gain = 0.9\n[[robot.wheels]]\n[[robot.wheels]]\n")
    args = ["identify-motor", "--plant", "kinematic", "--json"]
    assert main([*args, "--profile", str(f), "--out", str(tmp_path / "a")]) == 0
    per = json.loads(capsys.readouterr().out)["per_motor"]
    assert [m["K"] for m in per] == pytest.approx([0.9, 1.0, 1.0], abs=0.005)


def _faults_args(*argv):
    from twin.cli import build_parser

    parser, _ = build_parser(only="faults")
    return parser.parse_args(["faults", *argv])


def test_faults_quick_preset_is_every_kind_on_every_wheel_once():
    from twin.commands.faults import campaign_cases
    from twin.experiments.campaign import CAMPAIGN_KINDS, case_config

    cases, refs = campaign_cases(_faults_args("--preset", "quick"))
    assert len(cases) == 35 and refs == ["lemniscate"]  # the count the README and --help give
    faulty = [c for c in cases if c.kind is not None and c.tolerance]
    wheel_kinds = [k for k, _ in CAMPAIGN_KINDS if k not in ("gyro_bias", "ir_dead")]
    assert {(c.kind, c.wheel) for c in faulty} == {(k, w) for k in wheel_kinds for w in (1, 2, 3)} | {
        ("gyro_bias", None)
    }
    assert sum(c.kind is None for c in cases) == 10 and {c.duration for c in cases} == {30.0}
    assert len(campaign_cases(_faults_args())[0]) == 280  # the full campaign of the README's table
    # an option given wins over the preset; --profile reaches every run's robot
    cases, _ = campaign_cases(_faults_args("--preset", "quick", "--duration", "20", "--profile", "lab"))
    assert {c.duration for c in cases} == {20.0}
    assert case_config(cases[0]).robot.odometry.gyro_scale == pytest.approx(0.993)


def test_faults_quick_preset_runs_and_finds_a_locked_wheel(tmp_path, capsys):
    # a cut of the preset through the CLI: wheel 2 locked at 10 s is found within the 0.3 s the campaign
    # asks of a locked wheel (twin.experiments.campaign.DELAY_TARGET)
    argv = ["faults", "--preset", "quick", "--kinds", "locked", "--wheels", "2", "--free-runs", "1"]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path), "--json"]) == 0
    k = json.loads(capsys.readouterr().out)["kinds"]["locked"]
    assert k["detection_rate"] == 1.0 and k["isolation_accuracy"] == 1.0 and k["delay_max_s"] <= 0.3
    assert main(["faults", "--preset", "short"]) == 2
    assert "--preset must be one of full, quick; got 'short'" in capsys.readouterr().err


def test_sweep_takes_a_profile_under_its_config(tmp_path):
    from twin.cli import build_parser
    from twin.commands.sweep import build_sweep

    parser, _ = build_parser(only="sweep")
    f = tmp_path / "base.toml"
    f.write_text("[robot.odometry]\nwheel_distance = 0.17\n")
    argv = ["sweep", "--profile", "lab", "--config", str(f), "--set", "controller.horizon=6"]
    args = parser.parse_args(argv)
    sweep = build_sweep(args)
    odo = sweep.base.robot.odometry
    assert sweep.runs()[0].config.controller.horizon == 6
    assert odo.gyro_scale == pytest.approx(0.993) and odo.wheel_distance == 0.17  # profile, then the file


# ------------------------------------------------------------------------------------------- start poses
# clutter:3 puts world.obstacles[7], a cylinder, 0.18 m from the paper's x0 (2.4, 1): closer than the
# robot's radius, twin.params.ROBOTINO4.body_radius = 0.2265 m (today it drove from inside it: 100 contacts)
def test_a_start_inside_an_obstacle_is_a_one_line_error_before_anything_runs(tmp_path):
    out = tmp_path / "o"
    proc = _cli("run", "--world", "clutter:3", "--avoid", "mpc", "--no-record", "--out", str(out))
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "start pose reference.x0 (unset: the paper's x0) = (2.400, 1.000) m overlaps" in err
    assert "world.obstacles[7] (cylinder)" in err and "needs 0.2265 m clearance" in err
    assert not out.exists()  # nothing ran, no folder left behind


def test_start_poses_are_checked_against_walls_obstacles_and_other_robots():
    from twin.errors import ConfigError
    from twin.experiments import ExperimentConfig
    from twin.experiments.loop import build
    from twin.params import ROBOTINO4
    from twin.worlds import world_from_dict

    r = ROBOTINO4.body_radius
    wall = {"start": [0.0, 2.0], "end": [5.0, 2.0], "thickness": 0.05}
    box = {"bounds": [0, 0, 5, 2], "start": [1.0, 1.0, 0.0], "walls": [wall]}
    line = {"kind": "line", "params": {"start": [1.0, 1.0], "end": [1.5, 1.0]}}
    base = {"reference.kind": "line", "reference.params": line["params"], "estimator.noise": 0.0}
    # 1 mm inside the wall's clearance: refused; 1 mm outside: built
    for y, ok in ((2.0 - 0.025 - r + 0.001, False), (2.0 - 0.025 - r - 0.001, True)):
        cfg = ExperimentConfig().with_overrides({**base, "world": box, "reference.x0": [1.0, y, 0.0]})
        if ok:
            build(cfg)
        else:
            msg = r"^start pose reference\.x0 = \(1\.000, 1\.750\) m overlaps world\.walls\[0\]"
            with pytest.raises(ConfigError, match=msg):
                build(cfg)
    # another robot standing where ours starts (its start at t = 0)
    other = {"trajectory": "line", "options": {"start": [1.2, 1.0], "end": [4.0, 1.0]}}
    cfg = ExperimentConfig().with_overrides({**base, "world": {**box, "robots": [other]}})
    with pytest.raises(ConfigError, match=r"overlaps world\.robots\[0\] \(where it starts\)"):
        build(cfg)
    # a world robot that starts inside a wall
    other = {"trajectory": "line", "options": {"start": [3.0, 1.95], "end": [4.0, 1.95]}}
    with pytest.raises(
        ConfigError,
        match=r"^world\.robots\[0\] starts at \(3\.000, 1\.950\) m, overlapping "
        r"world\.walls\[0\]",
    ):
        world_from_dict({**box, "robots": [other]})


def test_a_reference_through_an_obstacle_is_one_warning_line(tmp_path, capsys):
    # x0 free (1, 0.3) but the paper's lemniscate runs through clutter:3's cylinder 7 from its start
    argv = ["run", "--world", "clutter:3", "--x0", "1", "0.3", "0", "--duration", "1", "--no-record"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "WARNING" in ln]
    assert len(lines) == 1
    assert "the reference passes through world.obstacles[7] (cylinder) from t = 0.00 s" in lines[0]
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["world_warnings"] and "obstacles[7]" in s["world_warnings"][0]
    # the planner's path keeps its clearance: no warning
    assert main(["run", "--world", "lab", "--goal", "3.2", "3.15", "--noise", "off", "--duration", "1",
                 "--no-record", "--out", str(tmp_path / "b")]) == 0  # fmt: skip
    assert "WARNING" not in capsys.readouterr().out


# ------------------------------------------------------------------------------------------------- goal
def test_the_readmes_lab_example_reaches_its_goal_with_the_papers_error(tmp_path, capsys):
    # the README's command as it stands (the paper's injected error on, seed 0): the last sample is
    # 5.4 cm off (the MPC chases each step's ±5 cm error), the mean of the last 2 s 2.2 cm
    argv = ["run", "--world", "lab", "--goal", "3.2", "3.15", "1.5708", "--avoid", "stop", "--no-record"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "goal (3.20, 3.15, 1.57): reached in" in out and "world lab: 0 collisions" in out
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["reached_goal"] and s["goal_error"] < 0.03 and s["goal_window"] == 2.0
    assert s["goal_error"] < s["final_goal_error"]  # the mean sits nearer than the scattered last sample
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "twin run --world lab --goal 3.2 3.15 1.5708 --avoid stop" in readme
    assert "reached in" in readme and "NOT reached" not in readme


def test_the_goal_is_judged_on_the_window_mean_of_the_truth():
    import numpy as np

    from twin.avoidance.layers import goal_report

    # a robot that stands at (1, 1) from t = 3 s, its truth scattered by ±5 cm per axis every sample
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 5.0 + 1e-9, 0.05)
    xy = np.column_stack([np.clip(t / 3.0, 0, 1), np.clip(t / 3.0, 0, 1)])
    xy = xy + np.where(t[:, None] >= 3.0, rng.uniform(-0.05, 0.05, (len(t), 2)), 0.0)
    r = goal_report(t, xy, np.array([1.0, 1.0, 0.0]), 0.05)
    assert r["reached_goal"] and r["goal_error"] < 0.02
    assert 3.0 < r["time_to_goal"] < 4.5  # the trailing 2-s mean lags the arrival at 3 s
    # one that stops 10 cm short is not there, however quiet
    r = goal_report(t, xy * 0.9, np.array([1.0, 1.0, 0.0]), 0.05)
    assert not r["reached_goal"] and r["time_to_goal"] is None and r["goal_error"] > 0.1


# ------------------------------------------------------------------------------------ housekeeping, more
def _stderr_on_a_terminal(argv, env):
    """Run ``twin ARGV`` with stderr on a pseudo-terminal; returns (exit code, what stderr showed)."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal's size
    proc = subprocess.Popen([sys.executable, "-m", "twin.cli", *argv], stdout=subprocess.PIPE, stderr=slave,
                            env=env)  # fmt: skip
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    proc.stdout.read()
    return proc.wait(timeout=120), b"".join(chunks).decode(errors="replace")


def test_calibrate_shows_progress_on_a_terminal_and_is_quiet_in_ci(tmp_path):
    import os

    from twin.calibration import fit as F
    from twin.calibration.logs import excitation
    from twin.params import ROBOTINO4

    log = F.simulate_log(excitation("squares", 3.0), ROBOTINO4, name="sq").write_csv(tmp_path / "sq.csv")
    argv = ["calibrate", str(log), "--fit", "odometry_radius", "--json"]
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    code, shown = _stderr_on_a_terminal(argv, env)
    assert code == 0 and "twin calibrate (at most)" in shown and "replay" in shown
    code, shown = _stderr_on_a_terminal(argv, {**env, "CI": "1"})
    assert code == 0 and "twin calibrate" not in shown
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True, text=True, env=env,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0 and proc.stderr == ""  # stderr not a terminal: quiet


def test_calibrate_on_a_toml_file_says_what_it_takes(tmp_path):
    lab = Path(__file__).resolve().parents[1] / "twin/assets/profiles/lab.toml"
    renamed = tmp_path / "robot.txt"  # a profile under another name is recognised too
    renamed.write_text(lab.read_text())
    for path in (lab, renamed):
        proc = _cli("calibrate", str(path))
        err = proc.stderr.strip()
        assert proc.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
        assert "is a TOML file (a profile or a run configuration), not a log" in err
        assert "mirror run folders or log CSVs" in err and "--profile FILE.toml" in err


def test_export_urdf_writes_under_runs_by_default(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["export-urdf", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["path"] == str(Path("runs") / "robotino4.urdf") and data["links"] > 5
    assert (tmp_path / "runs" / "robotino4.urdf").read_text().startswith("<?xml")
    assert [p.name for p in tmp_path.iterdir()] == ["runs"]  # nothing in the working directory's root
    assert main(["export-urdf", "--out", str(tmp_path)]) == 2
    assert "is a folder; give a file" in capsys.readouterr().err
    assert main(["export-urdf"]) == 0  # an earlier export is written over without --force
    notes = tmp_path / "notes.urdf"
    notes.write_text("<robot name='mine'/>\n")
    assert main(["export-urdf", "--out", str(notes)]) == 2
    assert "--force" in capsys.readouterr().err and notes.read_text() == "<robot name='mine'/>\n"
    assert main(["export-urdf", "--out", str(notes), "--force"]) == 0
    assert notes.read_text().startswith("<?xml")


def test_what_commands_write_by_default_is_ignored_by_git():
    from twin.commands import export_urdf, run, sweep

    lines = (Path(__file__).resolve().parents[1] / ".gitignore").read_text().splitlines()
    for folder in (run.RUNS_DIR, sweep.SWEEPS_DIR, export_urdf.DEFAULT_OUT.parent):
        assert f"{folder}/" in lines, folder


def test_serve_set_reaches_the_served_robot_over_the_profile_and_its_processes():
    from twin.commands.serve import _child_argv, robot_of_args
    from twin.experiments.profiles import load_profile, robot_of

    args = _parse("serve",
        ["--profile", "lab", "--set", "robot.com_offset=[0.01, -0.02]", "--set", "robot.floor_friction=0.6"]
    )
    params, perturbation = robot_of_args(args)
    lab, _ = robot_of(load_profile("lab"))
    assert params.com_offset == (0.01, -0.02) and perturbation.floor_friction == 0.6
    assert params.wheels == lab.wheels  # the profile's wheels stay under the --set keys
    # --robots N: every robot's process gets the same --set items
    argv = _child_argv(args, 9000, None)
    assert argv.count("--set") == 2 and "robot.floor_friction=0.6" in argv


@pytest.mark.parametrize(
    ("item", "said"),
    [
        ("controller.horizon=10", "robot.* keys, got 'controller.horizon'"),
        ("robot.floor_friction=-1", "floor_friction"),
    ],
)
def test_serve_set_errors_name_the_key(item, said):
    from twin.commands.serve import robot_of_args
    from twin.errors import ConfigError

    with pytest.raises(ConfigError, match=said):
        robot_of_args(_parse("serve", ["--set", item]))


def test_mirror_set_sits_between_config_and_the_named_options():
    from twin.commands.mirror import _mirror_config

    argv = ["--robot", "http://127.0.0.1:1", "--set", "controller.horizon=7", "--set", "controller.ts=0.2"]
    cfg = _mirror_config(_parse("mirror", [*argv, "--ts", "0.4"]))
    assert cfg.controller.horizon == 7 and cfg.controller.ts == 0.4  # the named option given wins
    assert _mirror_config(_parse("mirror", argv)).controller.ts == 0.2
    assert cfg.estimator.source == "odometry"  # a robot has no ground truth: the mirror's default stays


def _parse(command, argv):
    from twin.cli import build_parser

    parser, _ = build_parser(command)
    return parser.parse_args([command, *argv])
