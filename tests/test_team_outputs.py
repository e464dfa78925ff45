"""A team run's folder (`twin.experiments.team.run_team`, `twin.viz.team`): each robot's time series,
the figures and the rerun recording with every robot, and an interrupted run keeping what it wrote."""

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from twin.cli import main
from twin.experiments.team import corridor_data, run_team, team_config
from twin.params import ROBOTINO4
from twin.runlog import RunLog
from twin.viz import figures
from twin.viz.recorder import read_recording
from twin.viz.team import SCENARIO_FIGURES, XY_FIGURE

RADIUS = ROBOTINO4.bumper_radius  # [m], every robot of the team


def _passing(duration: float = 8.0) -> dict:
    """Two robots passing each other in lanes 0.6 m apart (3 m corridor, 0.3 m/s each): the closest
    approach is halfway, at about 4 s, not at the end of the run."""
    data, _ = corridor_data(0, length=3.0, width=1.6)
    data["scenario"] = {"cooperative": False}
    data["run"]["duration"] = duration
    for r, y in zip(data["robots"], (0.5, 1.1), strict=True):
        p = r["reference"]["params"]
        p["start"][1] = p["end"][1] = y
        r["reference"]["x0"][1] = y
        p["speed"] = 0.3
    return data


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def passing(tmp_path_factory):
    out = tmp_path_factory.mktemp("team") / "run"
    cfg = team_config(_passing())
    _, summary = run_team(cfg, out)
    return out, cfg, summary


def test_each_robot_csv_holds_its_true_path_and_the_closest_approach(passing):
    out, cfg, summary = passing
    logs = {m.name: RunLog.load(out / "robots" / m.name) for m in cfg.members}
    a, b = logs["east"], logs["west"]
    assert len(a) == len(b) > 100  # 8 s of PID periods
    assert np.array_equal(a["t"], b["t"])
    d = np.hypot(a["x_true"] - b["x_true"], a["y_true"] - b["y_true"])
    # the closest approach in the middle of the run (both lanes 0.6 m apart, passing at ~4 s)
    assert 2.0 < a["t"][np.argmin(d)] < 6.0
    assert abs((d.min() - 2 * RADIUS) - summary["min_separation"]) < 1e-3
    assert 0.55 < d.min() < 0.65
    for m, r in zip(cfg.members, summary["robots"], strict=True):
        log = logs[m.name]
        # the robot's last sampled pose: one PID period before the final pose the summary gives
        assert np.hypot(log["x_true"][-1] - r["final_pose"][0], log["y_true"][-1] - r["final_pose"][1]) < 0.01
    assert summary["outputs"][:2] == ["robots/east/timeseries.csv", "robots/west/timeseries.csv"]


def test_team_figures_are_real_pngs(passing):
    out, _, summary = passing
    assert XY_FIGURE in summary["outputs"]
    assert _png_size(out / XY_FIGURE) == figures.SIZE_PX
    assert (out / XY_FIGURE).stat().st_size > 20_000  # drawn lines, a legend: not an empty canvas


def test_the_recording_has_every_robot(passing):
    out, cfg, _ = passing
    info = read_recording(out / "run.rrd")
    for m in cfg.members:
        log = RunLog.load(out / "robots" / m.name)
        assert info.rows[f"/world/{m.name}/robot"] == len(log)
        assert any(e.startswith(f"/plots/{m.name}/") for e in info.entities)


def test_scenario_figure_and_no_record_through_the_cli(tmp_path, capsys):
    out = tmp_path / "rv"
    args = ["run", "--scenario", "rendezvous", "--set", "run.duration=3", "--noise", "off", "--out", str(out)]
    assert main([*args, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    name = SCENARIO_FIGURES["rendezvous"]
    assert {name, XY_FIGURE, "run.rrd"} <= set(data["outputs"])
    assert _png_size(out / name) == figures.SIZE_PX
    bare = tmp_path / "bare"
    assert main(["run", "--scenario", "rendezvous", "--set", "run.duration=1", "--out", str(bare)]) == 0
    text = capsys.readouterr().out
    assert "team_xy.png" in text
    assert main([*args[:-1], str(bare), "--force", "--no-record", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert not (bare / "run.rrd").exists() or "run.rrd" not in data["outputs"]
    assert data["outputs"] == ["robots/tray/timeseries.csv", "robots/gripper/timeseries.csv"]
    # a team run streams live (tests/test_live.py); a bad target is a one-line error before it runs
    assert main(["run", "--scenario", "rendezvous", "--live", "viewer", "--out", str(tmp_path / "l")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--live must be a rerun gRPC URL" in err[0] and "'viewer'" in err[0]
    assert not (tmp_path / "l").exists()


class _CtrlC:
    reads = None

    def __init__(self, at: float) -> None:
        self.at = at

    def on_sample(self, s):
        if s.t >= self.at:
            raise KeyboardInterrupt

    def on_step(self, record):
        pass

    def on_finish(self, experiment):
        pass


def test_an_interrupted_team_run_keeps_what_it_wrote(tmp_path):
    out = tmp_path / "cut"
    cfg = team_config(_passing())
    with pytest.raises(KeyboardInterrupt):
        run_team(cfg, out, on_build=lambda team, _: team.experiments[1].add_observer(_CtrlC(2.0)))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    for m in cfg.members:
        log = RunLog.load(out / "robots" / m.name)
        assert 1.9 < log["t"][-1] <= 2.0 + 1e-9
        assert json.loads((out / "robots" / m.name / "summary.json").read_text())["interrupted"] is True
    east = RunLog.load(out / "robots" / "east")
    assert read_recording(out / "run.rrd").rows["/world/east/robot"] == len(east) > 30
    assert _png_size(out / XY_FIGURE) == figures.SIZE_PX
