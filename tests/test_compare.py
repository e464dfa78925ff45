"""`twin compare`: metrics against known, constructed deviations; folder handling and clear errors."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from twin.cli import main
from twin.errors import ConfigError
from twin.experiments.metrics import compare_figures, compare_logs, load_pair, time_lag
from twin.runlog import RunLog, RunWriter

DT = 0.01


def _path(t: np.ndarray) -> np.ndarray:
    """A figure-of-eight: x, y [m] and heading [rad] along the tangent (continuous)."""
    x = 2.5 + 2.0 * np.sin(0.4 * t)
    y = 1.0 + 0.8 * np.sin(0.8 * t)
    th = np.unwrap(np.arctan2(0.64 * np.cos(0.8 * t), 0.8 * np.cos(0.4 * t)))
    return np.column_stack([x, y, th])


def _log(poses: np.ndarray, t: np.ndarray, prefix: str = "odom", truth: np.ndarray | None = None) -> RunLog:
    cols = {"t": t, f"x_{prefix}": poses[:, 0], f"y_{prefix}": poses[:, 1], f"theta_{prefix}": poses[:, 2]}
    if truth is not None:
        cols.update(x_true=truth[:, 0], y_true=truth[:, 1], theta_true=truth[:, 2])
    return RunLog(cols)


T = np.arange(0, 10.0 + DT / 2, DT)


def test_identical_runs_have_zero_deviation_and_zero_lag():
    p = _path(T)
    c, _ = compare_logs(_log(p, T), _log(p, T))
    assert c.signal == "odom"
    assert all(v == 0.0 for v in c.rmse.values()) and c.final_error["position"] == 0.0
    assert c.time_lag == pytest.approx(0.0, abs=1e-9)
    assert c.lag_correlation == pytest.approx(1.0)
    assert c.distance > 4.0


def test_constant_offset_gives_that_rmse_and_max():
    p = _path(T)
    q = p + np.array([0.03, -0.01, 0.02])
    c, _ = compare_logs(_log(p, T), _log(q, T))
    assert c.rmse["x"] == pytest.approx(0.03, rel=1e-9)
    assert c.rmse["y"] == pytest.approx(0.01, rel=1e-9)
    assert c.rmse["theta"] == pytest.approx(0.02, rel=1e-9)
    assert c.max_deviation["x"] == pytest.approx(0.03, rel=1e-9)
    assert c.final_error["y"] == pytest.approx(-0.01, rel=1e-9)
    assert c.final_error["position"] == pytest.approx(math.hypot(0.03, 0.01), rel=1e-9)
    assert c.drift_per_metre == pytest.approx(c.final_error["position"] / c.distance)
    # a constant offset does not shift the velocities: no lag
    assert c.time_lag == pytest.approx(0.0, abs=DT / 10)


@pytest.mark.parametrize("lag", [0.0, 0.05, 0.2, -0.13, 0.237])
def test_time_lag_is_recovered_by_cross_correlation(lag):
    p = _path(T)
    q = _path(T - lag)  # b(t) = a(t - lag): b is behind by `lag`
    c, _ = compare_logs(_log(p, T), _log(q, T))
    assert c.time_lag == pytest.approx(lag, abs=0.2 * DT)
    assert c.lag_correlation > 0.99


def test_theta_deviation_is_wrapped():
    p = _path(T)
    q = p.copy()
    q[:, 2] = p[:, 2] + 2 * math.pi + 0.01  # same heading one turn on, plus 0.01 rad
    c, _ = compare_logs(_log(p, T), _log(q, T))
    assert c.rmse["theta"] == pytest.approx(0.01, rel=1e-6)
    # wrapped readings (-π, π] compare like continuous ones
    r = p.copy()
    r[:, 2] = np.arctan2(np.sin(p[:, 2] + 0.01), np.cos(p[:, 2] + 0.01))
    c2, _ = compare_logs(_log(p, T), _log(r, T))
    assert c2.max_deviation["theta"] == pytest.approx(0.01, rel=1e-6)


def test_headings_crossing_pi_give_no_180_degree_jumps_in_metrics_or_figure():
    """A robot turning through ±π on both runs, B 0.02 rad ahead of A, each logged wrapped to (-π, π]
    (as a real robot's odometry is), on different sample grids: Δθ stays 0.02 rad everywhere."""
    ta = np.arange(0, 8.0 + DT / 2, DT)
    tb = np.arange(0.004, 8.0, 0.02)
    pose = lambda t, dth: np.column_stack(  # noqa: E731
        [np.cos(t), np.sin(t), np.arctan2(np.sin(2.5 + 0.6 * t + dth), np.cos(2.5 + 0.6 * t + dth))]
    )
    a, b = pose(ta, 0.0), pose(tb, 0.02)
    assert np.any(np.abs(np.diff(a[:, 2])) > 6.0)  # the logged headings do jump from +π to -π
    c, al = compare_logs(_log(a, ta), _log(b, tb))
    assert c.rmse["theta"] == pytest.approx(0.02, rel=1e-6)
    assert c.max_deviation["theta"] == pytest.approx(0.02, rel=1e-6)
    assert c.final_error["theta"] == pytest.approx(0.02, rel=1e-6)
    (dtheta,) = compare_figures(c, al)["error"].axes[2].get_lines()[:1]
    assert np.allclose(dtheta.get_ydata(), math.degrees(0.02), atol=1e-6)  # drawn in degrees, no jumps


def test_drift_per_metre_of_a_scaled_straight_run():
    t = np.arange(0, 4.0 + DT / 2, DT)
    a = np.column_stack([0.5 * t, np.zeros_like(t), np.zeros_like(t)])
    b = a * np.array([1.05, 1.0, 1.0])  # 5 % longer wheels: 5 cm per metre
    c, _ = compare_logs(_log(a, t), _log(b, t))
    assert c.distance == pytest.approx(2.0, rel=1e-9)
    assert c.final_error["position"] == pytest.approx(0.10, rel=1e-9)
    assert c.drift_per_metre == pytest.approx(0.05, rel=1e-9)


def test_different_sample_times_are_resampled():
    p = _path(T)
    tb = np.arange(0.003, 9.5, 0.02)  # coarser, offset grid, shorter
    c, al = compare_logs(_log(p, T), _log(_path(tb), tb))
    assert al.t[0] == pytest.approx(0.003) and al.t[-1] <= tb[-1] + 1e-12
    # only interpolation error remains (path curvature over 0.02 s)
    assert max(c.rmse["x"], c.rmse["y"]) < 1e-4


def test_truth_preferred_when_both_have_it_else_odometry():
    p = _path(T)
    off = p + np.array([0.05, 0.0, 0.0])
    both = compare_logs(_log(p, T, truth=p), _log(p, T, truth=off))[0]
    assert both.signal == "true" and both.rmse["x"] == pytest.approx(0.05)
    one = compare_logs(_log(p, T, truth=p), _log(p, T))[0]
    assert one.signal == "odom" and one.rmse["x"] == 0.0
    with pytest.raises(ConfigError, match="x_true"):
        compare_logs(_log(p, T), _log(p, T), signal="true")


def test_time_lag_undefined_without_motion():
    t = np.arange(0, 1, DT)
    still = np.zeros((len(t), 3))
    lag, corr = time_lag(t, still, still)
    assert math.isnan(lag) and math.isnan(corr)


def test_time_lag_of_a_single_move_is_a_number_not_a_nan():
    # one step at the end: the overlaps one sample either side have no variation (no correlation there), so
    # the peak at lag 0 has no parabola through its neighbours; it used to give NaN (-inf - -inf)
    t = np.arange(10) * 0.1
    a = np.zeros((10, 3))
    a[-1, :2] = 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lag, corr = time_lag(t, a, a.copy(), max_lag=0.1)
    assert lag == 0.0 and corr == pytest.approx(1.0)


def _write(dirpath, poses, t, prefix="odom"):
    with RunWriter(dirpath, ["t", f"x_{prefix}", f"y_{prefix}", f"theta_{prefix}"]) as w:
        for ti, p in zip(t, poses, strict=True):
            w.write({"t": ti, f"x_{prefix}": p[0], f"y_{prefix}": p[1], f"theta_{prefix}": p[2]})


def test_cli_on_a_mirror_folder_and_on_two_runs(tmp_path, capsys):
    p = _path(T)
    run = tmp_path / "mirror"
    _write(run / "twin", p, T)
    _write(run / "real", p + np.array([0.02, 0.0, 0.0]), T)
    assert main(["compare", str(run), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["names"] == ["twin", "real"]
    assert out["rmse"]["x"] == pytest.approx(0.02)
    report = json.loads((run / "compare.json").read_text())
    assert report["rmse"] == out["rmse"]
    for f in out["figures"].values():
        data = open(f, "rb").read()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    # two run folders
    assert main(["compare", str(run / "twin"), str(run / "real")]) == 0
    text = capsys.readouterr().out
    assert "RMSE" in text and "2.00 cm" in text
    assert (run / "twin" / "compare-real" / "compare.json").is_file()


def test_clear_errors_for_missing_and_malformed_folders(tmp_path, capsys):
    with pytest.raises(ConfigError, match="does not exist"):
        load_pair(tmp_path / "nope", None)
    single = tmp_path / "single"
    _write(single, _path(T), T)
    with pytest.raises(ConfigError, match="single run"):
        load_pair(single, None)
    with pytest.raises(ConfigError, match="does not exist"):
        load_pair(single, tmp_path / "nope")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "timeseries.csv").write_text("t,x_odom,y_odom,theta_odom\n0,1,2,3\n0.1,abc,2,3\n")
    with pytest.raises(ConfigError, match="not a number"):
        load_pair(single, bad)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ConfigError, match=r"timeseries\.csv is missing"):
        load_pair(single, empty)
    late = tmp_path / "late"
    _write(late, _path(T), T + 100.0)
    a, b, _, _ = load_pair(single, late)
    with pytest.raises(ConfigError, match="do not overlap"):
        compare_logs(a, b)
    nocols = tmp_path / "nocols"
    with RunWriter(nocols, ["t", "foo"]) as w:
        for ti in T[:10]:
            w.write({"t": ti, "foo": 1.0})
    a, b, _, _ = load_pair(single, nocols)
    with pytest.raises(ConfigError, match="no usable"):
        compare_logs(a, b)
    # through the CLI: one line, exit code 2, no traceback
    assert main(["compare", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "Traceback" not in err


def test_compare_out_writes_over_its_own_report_but_not_into_a_folder_of_other_files(tmp_path, capsys):
    p = _path(T)
    run = tmp_path / "mirror"
    _write(run / "twin", p, T)
    _write(run / "real", p, T)
    out = tmp_path / "cmp"
    args = ["compare", str(run), "--no-figures", "--out", str(out)]
    assert main(args) == 0
    assert main(args) == 0  # its own earlier report: written over without --force
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("someone's data\n")
    capsys.readouterr()
    assert main(["compare", str(run), "--no-figures", "--out", str(other)]) == 2
    err = capsys.readouterr().err
    assert str(other) in err and "--force" in err and not (other / "compare.json").exists()
    assert main(["compare", str(run), "--no-figures", "--out", str(other), "--force"]) == 0
    assert (other / "keep.txt").read_text() == "someone's data\n" and (other / "compare.json").is_file()
