"""`twin run` and `twin identify-motor` from the command line: the paper's scenario by default, options over
TOML over defaults, one-line errors with exit code 2, --json, recording, Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twin.cli import main
from twin.runlog import RunLog

ROOT = Path(__file__).resolve().parents[1]


def test_no_arguments_is_the_papers_scenario(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--no-record"]) == 0  # default --out: runs/<timestamp>
    out = capsys.readouterr().out
    assert "LPV-MPC on the twin plant, lemniscate, Ts 0.5 s, Hp 5, PID 0.05 s" in out
    assert "6.1161e-05" in out and "5.5428e-05" in out and "1.1667e-06" in out  # Table 2 beside it
    (run_dir,) = (tmp_path / "runs").iterdir()
    s = json.loads((run_dir / "summary.json").read_text())
    assert (s["controller"], s["plant"], s["ts"], s["horizon"], s["noise"]) == ("lpv", "twin", 0.5, 5, 1.0)
    assert s["x0"] == [2.4, 1.0, 0.6747] and s["duration"] == 45.0
    assert not (run_dir / "run.rrd").exists()  # --no-record


def test_json_options_and_outputs(tmp_path, capsys):
    out = tmp_path / "r"
    args = ["run", "--plant", "kinematic", "--controller", "nominal", "--duration", "6", "--horizon", "8"]
    assert main([*args, "--noise", "off", "--seed", "3", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["controller"] == "nominal" and data["plant"] == "kinematic" and data["horizon"] == 8
    assert data["noise"] == 0.0 and data["seed"] == 3 and data["duration"] == 6.0
    assert set(data["mse"]) == {"x", "y", "theta"} and data["run_dir"] == str(out)
    names = {p.name for p in out.iterdir()}
    assert {"config.toml", "timeseries.csv", "plans.npz", "summary.json", "run.rrd"} <= names
    assert "run.rrd" in data["outputs"]
    assert len(RunLog.load(out)) == 6 * 20 + 1


def test_cli_overrides_toml(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text('[robot]\nplant = "kinematic"\n[controller]\nhorizon = 7\nts = 1.0\n[run]\nduration = 3.0\n')
    assert (
        main(
            [
                "run",
                "--config",
                str(f),
                "--horizon",
                "3",
                "--no-record",
                "--out",
                str(tmp_path / "o"),
                "--json",
            ]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert (data["plant"], data["horizon"], data["ts"], data["pid_period"]) == ("kinematic", 3, 1.0, 0.1)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--horizon", "0"], "controller.horizon must be an integer in [1, 200], got 0"),
        (["--horizon", "1e9"], "controller.horizon must be an integer in [1, 200], got 1000000000"),
        (["--horizon", "two"], "--horizon must be a number, got 'two'"),
        (
            ["--ts", "0.52", "--pid-period", "0.05"],
            "controller.ts = 0.52 s must be an integer multiple of pid.period = 0.05 s",
        ),
        (["--ts", "nan"], "controller.ts must be a number in (0, 10] s, got nan"),
        (["--ts", "1e6"], "controller.ts must be a number in (0, 10] s, got 1000000.0"),
        (["--noise", "1e308"], "estimator.noise must be a number in [0, 100], got 1e+308"),
        (["--controller", "pid"], "controller.kind must be one of lpv, nominal, robust, nmpc; got 'pid'"),
        (["--noise", "loud"], "--noise must be 'paper', 'off' or a scale in [0, 100], got 'loud'"),
        (["--x0", "1", "inf", "0"], "reference.x0[1] must be a number in [-1000, 1000]"),
        (["--period", "-4"], "reference.params: period [s] must be > 0"),
        (["--set", "controller.horizon"], "--set takes KEY=VALUE"),
        (["--set", "controller.hp=4"], "unknown key controller.hp; valid keys in controller: ts"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, capsys, args, message):
    assert main(["run", *args, "--plant", "kinematic", "--no-record", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("twin run: error: ") and message in err


def test_unknown_toml_key_from_the_cli(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text("[controller]\nu_maxx = [1, 1, 1]\n")
    assert main(["run", "--config", str(f), "--json"]) == 2
    data = json.loads(capsys.readouterr().out)
    assert data["error"].startswith(
        "bad.toml: unknown key controller.u_maxx (did you mean controller.u_max?); valid keys in controller"
    )


def test_keys_lists_every_configuration_key(capsys):
    assert main(["run", "--keys", "--json"]) == 0
    keys = {k["key"] for k in json.loads(capsys.readouterr().out)["keys"]}
    assert {"controller.horizon", "controller.kind", "robot.wheels[].torque_limit", "run.seed"} <= keys


def test_set_and_out_errors(tmp_path, capsys):
    # --set reaches any key; a run folder's config.toml reruns the run bit for bit
    out = tmp_path / "a"
    args = ["run", "--plant", "kinematic", "--duration", "3", "--no-record", "--json"]
    assert main([*args, "--set", "controller.r=[0.01, 0.01, 0.0]", "--out", str(out)]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["horizon"] == 5
    assert (
        main(
            [
                "run",
                "--config",
                str(out / "config.toml"),
                "--no-record",
                "--json",
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 0
    )
    again = json.loads(capsys.readouterr().out)
    assert again["mse"] == first["mse"] and again["final_pose"] == first["final_pose"]
    # an existing file as --out, an unwritable place: one-line errors
    (tmp_path / "file").write_text("x")
    assert main([*args, "--out", str(tmp_path / "file")]) == 2
    assert "--out must be a folder, but" in capsys.readouterr().out
    assert main([*args, "--out", "/proc/twin-run"]) == 2
    assert "--out: cannot create folder" in capsys.readouterr().out


def test_infeasible_start_stops_cleanly(tmp_path, capsys):
    args = ["run", "--plant", "kinematic", "--x0", "2.5", "-0.5", "0", "--noise", "off", "--no-record"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 1
    out = capsys.readouterr().out
    assert "STOPPED: the MPC found no solution from t = 0.00 s (OSQP: primal infeasible)" in out


def test_identify_motor(tmp_path, capsys):
    assert main(["identify-motor", "--out", str(tmp_path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert 0.95 <= data["K"] <= 1.05 and 0.04 <= data["tau_s"] <= 0.06
    assert data["paper"] == {"K": 1.0, "tau_s": 0.05} and data["loop"] == "pid" and data["plant"] == "twin"
    lines = (tmp_path / "samples.csv").read_text().splitlines()
    assert lines[0].startswith("t,set_rpm,m1_rpm") and len(lines) == 1 + data["samples"]
    assert json.loads((tmp_path / "summary.json").read_text())["K"] == data["K"]
    assert main(["identify-motor", "--out", str(tmp_path / "h"), "--loop", "motor"]) == 0
    assert "paper        1.0000    0.0500" in capsys.readouterr().out
    assert main(["identify-motor", "--rpm", "9000"]) == 2
    assert "step_rpm must be in [-3000.0, 3000.0]" in capsys.readouterr().err


def test_ctrl_c_keeps_the_data_and_the_recording(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [
        sys.executable,
        "-m",
        "twin.cli",
        "run",
        "--duration",
        "3000",
        "--out",
        str(out),
    ]
    # the physical twin: 3000 s of it take many minutes, so the run is surely still going when Ctrl-C comes
    # (the kinematic plant could finish it within the wait on a fast machine)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            f = out / "timeseries.csv"
            if f.is_file() and len(f.read_text().splitlines()) > 300:  # two flushed blocks of rows
                break
            time.sleep(0.1)
        assert proc.poll() is None, "the run ended before it was interrupted"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True
    log = RunLog.load(out)
    assert len(log) > 200 and s["samples"] >= len(log) - 1
    assert (out / "run.rrd").is_file() and (out / "run.rrd").stat().st_size > 0
