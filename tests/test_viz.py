"""The recorder, the figures and ``twin view``: what the files hold, read back with rerun's own reader."""

from __future__ import annotations

import json
import math
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fixtures.demo import CircleRun, run_circle
from matplotlib.image import imread

from twin import cli
from twin.errors import ConfigError
from twin.params import ROBOTINO4
from twin.robot.sim import Twin
from twin.runlog import TIMESERIES, RunLog
from twin.viz import figures, read_recording, read_scalars, record_runs, write_run_outputs
from twin.viz.recorder import TIMELINE, defer_sigint, wheel_frame

ROOT = Path(__file__).resolve().parents[1]
CFG = CircleRun(duration=2.0)
RUN_FIGURES = (figures.FIG09, figures.FIG10, figures.FIG11, figures.FIG12)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray], dict[str, Path]]:
    """A 2 s closed-loop twin run written to a run folder, then its recording and figures."""
    d = tmp_path_factory.mktemp("run")
    cols = run_circle(d, CFG)
    outputs = write_run_outputs(d, RunLog.load(d))
    return d, cols, outputs


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


# ------------------------------------------------------------------------------------------ recording
def test_rrd_holds_the_expected_entities_and_every_sample(run):
    d, cols, outputs = run
    n = len(cols["t"])
    assert n == round(CFG.duration / 0.01)
    info = read_recording(outputs["run.rrd"])
    expected = {
        "/world/floor",
        "/world/robot",
        "/world/robot/body",
        "/world/robot/bumper",
        "/world/robot/ir",
        "/world/robot/cmd/linear",
        "/world/robot/cmd/angular",
        "/world/path/reference",
        "/world/path/truth",
        "/world/path/estimate",
        "/world/plan",
        *(f"/world/robot/wheel{k}/spin" for k in (1, 2, 3)),
        *(f"/world/robot/wheel{k}/spin/rollers" for k in (1, 2, 3)),
        *(f"/plots/{a}/{kind}" for a in ("x", "y", "theta") for kind in ("reference", "truth", "estimate")),
        *(f"/plots/error/{a}" for a in ("x", "y", "theta")),
        *(f"/plots/wheel{k}/{s}" for k in (1, 2, 3) for s in ("reference", "measured")),
        "/plots/mpc/solve_time",
        "/plots/mpc/status",
    }
    assert expected <= set(info.entities), expected - set(info.entities)
    assert info.samples == n
    for e in ("/world/robot", "/world/robot/wheel2/spin", "/plots/x/truth", "/plots/wheel3/measured"):
        assert info.rows[e] == n, e
    n_plans = len(np.load(d / "plans.npz")["t"])
    assert n_plans == math.ceil(n / round(CFG.plan_period / 0.01))
    assert info.rows["/world/plan"] == info.rows["/plots/mpc/solve_time"] == n_plans


def test_rerun_cli_verifies_the_file(run):
    _, _, outputs = run
    r = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(outputs["run.rrd"])],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr[-2000:]


def test_rrd_values_are_the_logs_values(run):
    _, cols, outputs = run
    t, x = read_scalars(outputs["run.rrd"], "/plots/x/truth")
    np.testing.assert_array_equal(x, cols["x_true"])  # f64 scalars: exact
    np.testing.assert_allclose(t, cols["t"], atol=1e-9)  # the timeline is in whole nanoseconds
    _, w = read_scalars(outputs["run.rrd"], "/plots/wheel1/measured")
    np.testing.assert_array_equal(w, cols["w1_meas"])
    _, e = read_scalars(outputs["run.rrd"], "/plots/error/theta")
    d_theta = cols["theta_true"] - cols["theta_ref"]
    expected = np.arctan2(np.sin(d_theta), np.cos(d_theta))
    np.testing.assert_allclose(e, expected, atol=1e-12)
    _, st = read_scalars(outputs["run.rrd"], "/plots/mpc/solve_time")
    np.testing.assert_allclose(st, cols["solve_time"][np.isfinite(cols["solve_time"])] * 1e3, rtol=1e-12)


def test_no_component_is_both_static_and_on_the_timeline(run):
    """In rerun a static value hides every timed value of the same component: a moving part logged that
    way would stand still in the viewer."""
    from rerun.chunk import RrdReader

    _, _, outputs = run
    static, timed = set(), set()
    for c in RrdReader(outputs["run.rrd"]).stream():
        rb = c.to_record_batch()
        data = {f.name for f in rb.schema if (f.metadata or {}).get(b"rerun:kind") == b"data"}
        (static if c.is_static else timed).update((c.entity_path, name) for name in data)
    assert ("/world/robot/ir", "Arrows3D:vectors") in timed
    assert ("/world/robot/ir", "Arrows3D:origins") in static
    assert static & timed == set()


def test_partial_columns_keep_only_their_finite_samples(tmp_path):
    t = np.arange(50) * 0.1
    x = np.where(t < 2.0, np.nan, t)
    log = RunLog({"t": t, "x_odom": x, "y_odom": 0 * t, "theta_odom": 0 * t})
    path = record_runs(tmp_path / "r.rrd", {"": log})
    info = read_recording(path)
    assert info.rows["/plots/x/odometry"] == int(np.isfinite(x).sum()) == 30
    assert info.rows["/plots/y/odometry"] == 50
    assert info.rows["/world/robot"] == 30  # the robot is drawn only where its whole pose is known
    assert not any(e.startswith("/plots/error") for e in info.entities)  # no reference, no error


def test_wheel_frames_match_the_physics(tmp_path):
    """The recorder's transform chain robot -> wheelN -> spin reproduces MuJoCo's wheel frames."""
    tw = Twin()
    tw.reset((1.0, 0.5, 0.3))
    for _ in range(150):
        tw.step_twist(np.array([0.2, 0.1, 0.5]))
    pose, angles, frames = tw.pose(), tw.wheel_angles(), tw.body_frames()

    def rz(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    for n in (1, 2, 3):
        offset, rot = wheel_frame(ROBOTINO4, n)
        pos = np.array([pose.x, pose.y, ROBOTINO4.wheel_radius]) + rz(pose.theta) @ offset
        world_rot = rz(pose.theta) @ rot @ rz(angles[n - 1])
        # the base tilts a little on its rollers; the recorder draws it level
        np.testing.assert_allclose(pos, frames[f"wheel{n}"][0], atol=2e-3)
        np.testing.assert_allclose(world_rot, frames[f"wheel{n}"][1], atol=2e-2)


def test_two_runs_side_by_side_on_one_timeline(run, tmp_path):
    d, cols, _ = run
    twin_log = RunLog.load(d)
    # a robot-like log: odometry and commands only, on the robot's clock (starts at 100 s)
    real_cols = {k: twin_log[k] for k in ("x_odom", "y_odom", "theta_odom", "vx_cmd", "vy_cmd", "omega_cmd")}
    real = RunLog({"t": twin_log["t"] + 100.0, **real_cols})
    path = record_runs(tmp_path / "both.rrd", {"twin": twin_log, "real": real}, align_start=True)
    info = read_recording(path)
    n = len(twin_log)
    for name in ("twin", "real"):
        assert info.rows[f"/world/{name}/robot"] == n
        assert info.rows[f"/plots/{name}/x/odometry"] == n
    assert info.rows["/plots/twin/x/truth"] == n
    assert "/plots/real/x/truth" not in info.rows
    t_twin, _ = read_scalars(path, "/plots/twin/x/odometry")
    t_real, x_real = read_scalars(path, "/plots/real/x/odometry")
    np.testing.assert_allclose(t_real, t_twin, atol=1e-9)  # aligned start, one timeline
    np.testing.assert_array_equal(x_real, cols["x_odom"])
    from rerun.chunk import RrdReader

    timelines = {tuple(c.timeline_names) for c in RrdReader(path).stream() if not c.is_static}
    assert timelines == {(TIMELINE,)}


def test_each_run_is_drawn_with_its_own_robot(run, tmp_path):
    # one geometry per run by name (a team of robots with their own profiles): a robot with three IR
    # sensors has three IR plots, the nominal nine; a name the mapping lacks is drawn nominal
    from dataclasses import replace

    from twin.params import ROBOTINO4

    d, _, _ = run
    log = RunLog.load(d)
    three = replace(ROBOTINO4, distance_sensor_angles_deg=ROBOTINO4.distance_sensor_angles_deg[:3])
    path = record_runs(
        tmp_path / "two.rrd", {"a": log, "b": log, "c": log}, params={"a": ROBOTINO4, "b": three}
    )
    info = read_recording(path)
    for name, n in (("a", 9), ("b", 3), ("c", 9)):
        assert sum(e.startswith(f"/plots/{name}/ir/ir") for e in info.entities) == n, name


def test_bad_inputs_are_named(tmp_path):
    log = RunLog({"t": np.array([0.0, np.nan]), "x_odom": np.zeros(2)})
    with pytest.raises(ConfigError, match=r"'t'.*row 1"):
        record_runs(tmp_path / "a.rrd", {"": log})
    ok = RunLog({"t": np.zeros(1)})
    with pytest.raises(ConfigError, match="run name"):
        record_runs(tmp_path / "a.rrd", {"tw/in": ok})
    with pytest.raises(ConfigError, match="at least one"):
        record_runs(tmp_path / "a.rrd", {})
    with pytest.raises(ConfigError, match="not a readable rerun recording"):
        (tmp_path / "junk.rrd").write_bytes(b"not an rrd at all")
        read_recording(tmp_path / "junk.rrd")


# ---------------------------------------------------------------------------------------- determinism
def test_recording_leaves_the_simulation_bit_identical(tmp_path):
    """Same seeded run with and without the recorder: every column equal, and the log is not touched."""
    cfg = replace(CFG, duration=1.0, seed=7)
    plain = run_circle(None, cfg)
    recorded = run_circle(tmp_path, cfg)
    log = RunLog.load(tmp_path)
    before = {k: v.copy() for k, v in log.columns.items()}
    write_run_outputs(tmp_path, log)
    after = run_circle(None, cfg)  # and a run after recording in the same process
    for k in plain:
        if k == "solve_time":  # a wall-clock measurement, not a simulation result
            continue
        np.testing.assert_array_equal(recorded[k], plain[k], err_msg=k)
        np.testing.assert_array_equal(after[k], plain[k], err_msg=k)
        np.testing.assert_array_equal(log.columns[k], before[k], err_msg=k)
        np.testing.assert_array_equal(RunLog.load(tmp_path)[k], plain[k], err_msg=k)


def test_recording_leaves_the_closed_loop_bit_identical(tmp_path):
    """The paper's stack (twin.experiments) on the physical twin, seeded, with injected error: the run that
    is recorded and the run that is not give the same arrays, bit for bit."""
    from twin.experiments import ExperimentConfig, run_experiment

    cfg = ExperimentConfig().with_overrides(
        {"run.duration": 2.0, "run.seed": 3, "estimator.source": "odometry"}
    )
    plain = run_experiment(cfg)
    recorded = run_experiment(cfg, out=tmp_path)
    outputs = write_run_outputs(tmp_path, recorded.log)
    again = run_experiment(cfg)
    assert read_recording(outputs["run.rrd"]).samples == len(plain.log) > 0
    for k, v in plain.log.columns.items():
        if k == "solve_time":  # a wall-clock measurement, not a simulation result
            continue
        np.testing.assert_array_equal(recorded.log[k], v, err_msg=k)
        np.testing.assert_array_equal(again.log[k], v, err_msg=k)
    np.testing.assert_array_equal(recorded.log.plans, plain.log.plans)


# ------------------------------------------------------------------------------------------- Ctrl-C
_INTERRUPTED_RUN = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from twin.runlog import RunLog
    from twin.viz import write_run_outputs
    from fixtures.demo import CircleRun, run_circle

    d = Path(sys.argv[1])
    try:
        run_circle(d, CircleRun(duration=600.0))
    except KeyboardInterrupt:
        print("interrupted", flush=True)
    finally:
        write_run_outputs(d, RunLog.load(d))
    """
)


def test_sigint_leaves_a_readable_recording_of_what_ran(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    proc = subprocess.Popen(
        [sys.executable, "-c", _INTERRUPTED_RUN, str(tmp_path)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    csv = tmp_path / TIMESERIES
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if csv.is_file() and csv.read_text().count("\n") > 150:
            break
        if proc.poll() is not None:
            pytest.fail(f"run ended early: {proc.communicate()[1][-2000:]}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-2000:]
    assert "interrupted" in out
    log = RunLog.load(tmp_path)
    assert 150 <= len(log) < 60000
    info = read_recording(tmp_path / "run.rrd")
    assert info.samples == len(log)
    assert info.rows["/world/robot"] == len(log)
    assert not (tmp_path / "run.rrd.part").exists()
    for name in RUN_FIGURES:
        assert (tmp_path / name).stat().st_size > 10_000


def test_twin_run_interrupted_keeps_a_readable_recording(tmp_path):
    """The real thing: ``twin run`` (paper's scenario on the physical twin), Ctrl-C part way."""
    pytest.importorskip("twin.commands.run")
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    cmd = [sys.executable, "-m", "twin.cli", "run", "--duration", "600", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv = out / TIMESERIES
    deadline = time.monotonic() + 60
    while not (csv.is_file() and csv.read_text().count("\n") > 100):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"twin run ended or stalled: {proc.communicate()[1][-2000:]}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    log = RunLog.load(out)
    assert len(log) >= 100  # it was interrupted after the first 100 rows reached the file
    info = read_recording(out / "run.rrd")
    assert info.samples == len(log)
    assert info.rows["/world/robot"] == len(log)
    assert info.rows["/world/plan"] == len(log.plan_times) > 0
    for name in RUN_FIGURES:
        assert _png_size(out / name) == figures.SIZE_PX


def test_a_second_ctrl_c_waits_for_the_files(tmp_path):
    z = np.zeros(10)
    log = RunLog({"t": np.arange(10) * 0.1, "x_odom": np.arange(10.0), "y_odom": z, "theta_odom": z})
    with pytest.raises(KeyboardInterrupt):
        with defer_sigint():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)  # the signal arrives here and is held
            record_runs(tmp_path / "r.rrd", {"": log})
    assert read_recording(tmp_path / "r.rrd").samples == 10


# -------------------------------------------------------------------------------------------- figures
def test_run_figures_are_png_of_the_expected_size_with_content(run):
    d, _, outputs = run
    for name in RUN_FIGURES:
        path = outputs[name]
        assert path == d / name
        assert _png_size(path) == figures.SIZE_PX
        img = imread(path)
        assert img.shape[:2] == figures.SIZE_PX[::-1]
        gray = img[..., :3].mean(axis=2)
        assert gray.std() > 0.05, name  # more than a blank canvas
        assert (gray < 0.5).mean() > 0.005, name  # lines and text drawn


def test_figures_follow_the_columns(tmp_path):
    """A robot log without wheel speeds or a reference gets Figs. 9 and 10 only."""
    t = np.arange(100) * 0.05
    log = RunLog({"t": t, "x_odom": np.cos(t), "y_odom": np.sin(t), "theta_odom": t})
    out = figures.write_figures(tmp_path, log)
    assert set(out) == {figures.FIG09, figures.FIG10}


def test_motor_response_figure(tmp_path):
    t = np.arange(50) * 0.01
    set_point = np.where(t >= 0.05, 1000.0, 0.0)
    fitted = np.where(t >= 0.05, 1000.0 * (1.0 - np.exp(-(t - 0.05) / 0.05)), 0.0)
    measured = fitted[:, None] + np.random.default_rng(0).normal(0.0, 5.0, (50, 3))
    path = figures.motor_response(
        tmp_path / figures.FIG07, t, set_point, measured, fitted, fits=[(1.0, 0.05)] * 3
    )
    assert _png_size(path) == figures.SIZE_PX
    assert imread(path)[..., :3].std() > 0.05
    with pytest.raises(ConfigError, match="measured must have 50 samples"):
        figures.motor_response(tmp_path / "bad.png", t, set_point, measured[:10], fitted)


# ------------------------------------------------------------------------------------------ twin view
def _view(capsys, *args: str) -> tuple[int, dict]:
    code = cli.main(["view", *args, "--json"])
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_view_without_display_explains_and_describes(run, capsys, monkeypatch):
    d, cols, _ = run
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, data = _view(capsys, str(d))
    assert code == 1
    assert data["opened"] is False
    assert data["file"] == str((d / "run.rrd").resolve())
    assert data["samples"] == len(cols["t"])
    assert data["entities"] >= 40
    assert "no display" in data["error"] and data["command"] in data["error"]
    assert data["command"].startswith("rerun ") and data["command"].endswith("run.rrd")


@pytest.mark.skipif(sys.platform != "linux", reason="X display names are a Linux matter")
def test_view_reports_a_viewer_that_dies_at_once(run, capsys, monkeypatch):
    d, _, _ = run
    if Path("/tmp/.X11-unix/X4242").exists():
        pytest.skip("display :4242 exists here")
    monkeypatch.setenv("DISPLAY", ":4242")
    monkeypatch.setattr("twin.viz.viewer.SETTLE_S", 30.0)  # a loaded machine may start it slowly
    code, data = _view(capsys, str(d))
    assert code == 1
    assert "exited at once" in data["error"]


def test_view_makes_a_missing_recording_and_rejects_non_runs(run, tmp_path, capsys):
    d, cols, _ = run
    (tmp_path / TIMESERIES).write_bytes((d / TIMESERIES).read_bytes())
    code, data = _view(capsys, str(tmp_path), "--no-open")
    assert code == 0 and data["made_from_timeseries"] is True and data["samples"] == len(cols["t"])
    mirror = tmp_path / "mirror"
    mirror.mkdir()
    (mirror / "mirror.rrd").write_bytes((d / "run.rrd").read_bytes())
    code, data = _view(capsys, str(mirror), "--no-open")
    assert code == 0 and data["file"].endswith("mirror.rrd") and data["samples"] == len(cols["t"])
    assert cli.main(["view", str(tmp_path / "nothing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli.main(["view", str(empty)]) == 2
    assert "not a run folder" in capsys.readouterr().err


def _free_ports(n: int) -> list[int]:
    import socket

    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:  # all held open at once, so the ports differ
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def test_view_web_serves_on_loopback_until_ctrl_c(run):
    """Without a display, ``--web`` serves the recording to a browser on 127.0.0.1 and stops on Ctrl-C."""
    import urllib.request

    d, _, _ = run
    port, grpc = _free_ports(2)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, "-m", "twin.cli", "view", str(d), "--web", "--port", str(port)]
    proc = subprocess.Popen(
        [*cmd, "--grpc-port", str(grpc), "--json"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        status = None
        while time.monotonic() < deadline and status is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1) as r:
                    status = r.status
            except OSError:
                time.sleep(0.1)
        assert status == 200
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err[-2000:]
    data = json.loads(out)
    assert data["opened"] is True and data["web_port"] == port
    assert f"http://127.0.0.1:{port}/" in err
