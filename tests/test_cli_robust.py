"""The command line against bad input and signals, as real subprocesses of ``twin``.

Bad input (the cases of a fault audit: tracebacks, a hang, silent defaults, silent overwrites): exit code 2,
one line on stderr naming the value, no traceback, nothing written. Signals: SIGTERM ends ``twin run``,
``twin sweep``, ``twin faults`` and ``twin calibrate`` as Ctrl-C does: what finished is written and says
interrupted, nothing is half-written, exit code 143 (128 + SIGTERM).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from twin.experiments.sweep import read_table

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
BIG = str(10**30)
FAULTS = ["faults", "--kinds", "locked", "--wheels", "1", "--onsets", "1", "--seeds", "0"]
FAULTS += ["--references", "circle", "--duration", "2", "--free-runs", "0", "--workers", "1"]
"""A one-run campaign: what a bad option must stop before it runs."""
SIGTERM_EXIT = 128 + signal.SIGTERM


def _twin(*args: str, cwd: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "twin.cli", *args], cwd=cwd, env=ENV, capture_output=True, text=True,
        timeout=timeout,
    )  # fmt: skip


def _start(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "twin.cli", *args], cwd=cwd, env=ENV, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip


def _log_csv(path: Path, n: int = 300, dt: float = 0.05, odometry_x=None) -> Path:
    """A drive log the calibration accepts: 0.2 m/s straight ahead, odometry that follows it."""
    t = np.arange(n) * dt
    x = 0.2 * t if odometry_x is None else odometry_x(0.2 * t)
    rows = [f"{float(t[i])!r},0.2,0.0,0.0,{float(x[i])!r},0.0,0.0" for i in range(n)]
    path.write_text("t,vx_cmd,vy_cmd,omega_cmd,x_odom,y_odom,theta_odom\n" + "\n".join(rows) + "\n")
    return path


def _cut_config(tmp: Path) -> str:
    """A run folder's config.toml cut short at a table boundary: what is left is valid TOML."""
    p = _twin(
        "run", "--plant", "kinematic", "--duration", "0.5", "--no-record", "--out", str(tmp / "r"), cwd=tmp
    )
    assert p.returncode == 0, p.stderr
    text = (tmp / "r" / "config.toml").read_text()
    return text[: text.index("[robot.odometry]")]


def _case(name: str, tmp: Path) -> tuple[list[str], list[str]]:
    """(arguments, words the one-line error must hold) of bad-input case ``name``, its files in ``tmp``."""
    f = tmp / "existing.txt"
    f.write_text("not a folder\n")
    full = tmp / "full"
    full.mkdir()
    (full / "keep.txt").write_text("someone's data\n")
    log = _log_csv(tmp / "drive.csv")
    cfg = tmp / "c.toml"
    if name == "faults-out-proc":
        return [*FAULTS, "--out", "/proc/x"], ["/proc/x"]
    if name == "faults-out-file":
        return [*FAULTS, "--out", str(f)], [str(f), "existing file"]
    if name == "faults-out-not-writable":
        return [*FAULTS, "--out", "/proc/self", "--force"], ["/proc/self", "not writable"]
    if name == "faults-out-not-empty":
        return [*FAULTS, "--out", str(full)], [str(full), "--force"]
    if name == "faults-workers":
        return [*FAULTS, "--workers", BIG], ["--workers", BIG, "1024"]
    if name == "faults-free-runs":
        return [*FAULTS, "--free-runs", BIG], ["--free-runs", BIG, "10000"]
    if name == "faults-duration":
        return [*FAULTS, "--duration", "nan"], ["--duration", "nan"]
    if name == "calibrate-out-proc":
        return ["calibrate", str(log), "--out", "/proc/x"], ["/proc", "not writable"]
    if name == "calibrate-out-unrelated-file":
        return ["calibrate", str(log), "--out", str(f)], [str(f), "--force"]
    if name == "calibrate-binary-csv":
        (tmp / "b.csv").write_bytes(bytes(range(256)) * 4)
        return ["calibrate", str(tmp / "b.csv")], ["b.csv", "binary"]
    if name == "calibrate-non-utf8-csv":
        (tmp / "b.csv").write_bytes(log.read_bytes().replace(b"vy_cmd", b"vy_\xe9cmd"))
        return ["calibrate", str(tmp / "b.csv")], ["b.csv", "UTF-8"]
    if name == "calibrate-empty-csv":
        (tmp / "b.csv").write_text("")
        return ["calibrate", str(tmp / "b.csv")], ["b.csv", "empty"]
    if name == "calibrate-odometry-1e308":
        bad = _log_csv(tmp / "b.csv", odometry_x=lambda x: np.where(np.arange(len(x)) == 100, 1e308, x))
        return ["calibrate", str(bad)], ["x_odom", "1e+308", "1000"]
    if name == "config-non-utf8":
        cfg.write_bytes(b"[run]\nduration = 1.0 # \xff\xfe\n")
        return ["run", "--config", str(cfg), "--no-record"], [str(cfg), "UTF-8"]
    if name == "config-binary":
        cfg.write_bytes(b"\x00\x01\x02[run]")
        return ["run", "--config", str(cfg), "--no-record"], [str(cfg), "binary"]
    if name == "config-empty":
        cfg.write_text("")
        return ["run", "--config", str(cfg), "--no-record"], [str(cfg), "empty"]
    if name == "config-comments-only":
        cfg.write_text("# [run]\n# duration = 1.0\n\n")
        return ["run", "--config", str(cfg), "--no-record"], [str(cfg), "no settings"]
    if name == "config-truncated":
        cfg.write_text(_cut_config(tmp))
        return ["run", "--config", str(cfg), "--no-record"], [str(cfg), "truncated"]
    if name == "world-non-utf8":
        cfg.write_bytes(b"bounds = [0, 0, 4, 4] # \xff\n")
        return ["run", "--world", str(cfg), "--no-record"], [str(cfg), "UTF-8"]
    if name == "profile-empty":
        cfg.write_text("\n")
        return ["run", "--profile", str(cfg), "--no-record"], [str(cfg), "empty"]
    if name == "run-period":
        return ["run", "--period", "1e308", "--no-record"], ["period", "1e+308", "3600"]
    if name == "run-period-long":
        return ["run", "--period", "1e5", "--no-record"], ["period", "100000", "3600"]
    if name == "serve-fault-onset":
        return ["serve", "--port", "0", "--duration", "1", "--fault", "locked:1@1e308"], ["locked:1@1e308"]
    if name == "run-out-not-empty":
        return ["run", "--duration", "1", "--no-record", "--out", str(full)], [str(full), "--force"]
    if name == "drive-out-not-empty":
        return ["drive", "--duration", "0.1", "--out", str(full)], [str(full), "--force"]
    if name == "sweep-out-not-empty":
        return ["sweep", "--set", "run.duration=1", "--out", str(full)], [str(full), "--force"]
    if name == "identify-out-not-empty":
        return ["identify-motor", "--duration", "0.1", "--out", str(full)], [str(full), "--force"]
    if name == "export-urdf-over-other-file":
        return ["export-urdf", "--out", str(f)], [str(f), "--force"]
    raise AssertionError(name)


CASES = [
    "faults-out-proc", "faults-out-file", "faults-out-not-writable", "faults-out-not-empty", "faults-workers",
    "faults-free-runs", "faults-duration", "calibrate-out-proc", "calibrate-out-unrelated-file",
    "calibrate-binary-csv", "calibrate-non-utf8-csv", "calibrate-empty-csv", "calibrate-odometry-1e308",
    "config-non-utf8", "config-binary", "config-empty", "config-comments-only", "config-truncated",
    "world-non-utf8", "profile-empty", "run-period", "run-period-long", "serve-fault-onset",
    "run-out-not-empty", "drive-out-not-empty", "sweep-out-not-empty", "identify-out-not-empty",
    "export-urdf-over-other-file",
]  # fmt: skip


@pytest.mark.parametrize("name", CASES)
def test_bad_input_is_a_one_line_error_naming_the_value(tmp_path, name):
    args, words = _case(name, tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    p = _twin(*args, cwd=tmp_path, timeout=60.0)  # a hang (--free-runs 10**30) fails here
    err = p.stderr.strip()
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr and len(err.splitlines()) == 1, err
    assert err.startswith(f"twin {args[0]}: error: ")
    for w in words:
        assert w in err, (w, err)
    after = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    assert after == before  # nothing written, nothing overwritten


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into any folder whatever its mode")
def test_a_folder_without_write_permission_is_a_one_line_error(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        p = _twin(*FAULTS, "--out", str(ro), cwd=tmp_path)
    finally:
        ro.chmod(0o700)
    assert p.returncode == 2 and "not writable" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_force_writes_into_a_folder_that_holds_files_and_keeps_the_others(tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("someone's data\n")
    p = _twin("drive", "--duration", "0.2", "--out", str(full), "--force", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (full / "keep.txt").read_text() == "someone's data\n"
    rows = (full / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 20  # header + 0.2 s of 10 ms steps


def test_a_sweep_resumes_in_its_own_folder_without_force(tmp_path):
    args = ["sweep", "--set", "run.duration=0.5", "--set", "robot.plant=kinematic", "--seeds", "0-1"]
    args += ["--workers", "1", "--no-figures", "--out", str(tmp_path / "sw"), "--json"]
    first = _twin(*args, cwd=tmp_path)
    again = _twin(*args, cwd=tmp_path)
    assert first.returncode == 0 and again.returncode == 0, again.stderr
    assert json.loads(first.stdout)["ran"] == 2
    assert json.loads(again.stdout)["skipped"] == 2 and json.loads(again.stdout)["ran"] == 0


def test_calibrate_writes_over_its_own_profile_and_over_another_file_only_with_force(tmp_path):
    # a 3-s log (the calibration takes 2 s and up): what is checked is which files a fit may write over
    log = _log_csv(tmp_path / "drive.csv", n=60, odometry_x=lambda x: 1.02 * x)
    prof, other = tmp_path / "robot.toml", tmp_path / "notes.txt"
    other.write_text("my notes\n")
    fit = ["calibrate", str(log), "--fit", "odometry_radius"]
    assert _twin(*fit, "--out", str(prof), cwd=tmp_path).returncode == 0
    assert _twin(*fit, "--out", str(prof), cwd=tmp_path).returncode == 0  # its own: no --force needed
    assert _twin(*fit, "--out", str(other), cwd=tmp_path).returncode == 2
    assert other.read_text() == "my notes\n"
    assert _twin(*fit, "--out", str(other), "--force", cwd=tmp_path).returncode == 0
    assert other.read_text().startswith("# twin calibrate")


# ------------------------------------------------------------------------------------------- signals
def _wait_for(cond, timeout: float, proc: subprocess.Popen) -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, f"ended before the signal: {proc.communicate()}"
        assert time.monotonic() < end, "the command never got going"
        time.sleep(0.1)


def _lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.is_file() else 0


def _terminate(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[int, str]:
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=timeout)
    end = time.monotonic() + 3.0
    while True:  # no worker left behind in its process group (a fork server ends once it sees EOF)
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        assert time.monotonic() < end, "processes of the command outlived it"
        time.sleep(0.1)
    return proc.returncode, err


def test_sigterm_ends_twin_run_with_its_files_written_and_marked_interrupted(tmp_path):
    out = tmp_path / "run"
    proc = _start("run", "--duration", "300", "--no-record", "--out", str(out), cwd=tmp_path)
    _wait_for(lambda: _lines(out / "timeseries.csv") > 100, 60.0, proc)  # 1 s of 10 ms rows flushed
    rc, err = _terminate(proc)
    assert rc == SIGTERM_EXIT, err
    assert "interrupted" in err and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and 1.0 <= summary["duration"] < 300.0
    with np.load(out / "plans.npz") as z:  # one plan per MPC instant run, 0.5 s apart
        assert len(z["t"]) >= 2 and z["states"].shape[1:] == (6, 3)
    rows = _lines(out / "timeseries.csv") - 1
    assert rows >= 100


def test_sigterm_ends_twin_sweep_keeping_the_finished_runs(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", "--set", "run.duration=10", "--seeds", "0-39", "--workers", "2", "--no-figures"]
    proc = _start(*args, "--out", str(out), cwd=tmp_path)
    _wait_for(lambda: _lines(out / "rows.jsonl") >= 2, 120.0, proc)
    rc, err = _terminate(proc)
    assert rc == SIGTERM_EXIT, err
    kept = _lines(out / "rows.jsonl")
    assert 2 <= kept < 40
    assert len(read_table(out / "results.parquet")) == kept
    assert json.loads((out / "aggregate.json").read_text())


def test_sigterm_ends_twin_faults_scoring_and_writing_the_finished_runs(tmp_path):
    out = tmp_path / "f"
    args = ["faults", "--kinds", "locked", "--wheels", "1,2,3", "--onsets", "2", "--seeds", "0,1,2,3"]
    args += ["--references", "circle", "--duration", "8", "--free-runs", "0", "--workers", "2"]
    proc = _start(*args, "--out", str(out), cwd=tmp_path)
    _wait_for(lambda: _lines(out / "runs.jsonl") >= 2, 120.0, proc)
    rc, err = _terminate(proc)
    assert rc == SIGTERM_EXIT, err
    campaign = json.loads((out / "campaign.json").read_text())
    runs = len(campaign["runs"])
    assert campaign["summary"]["interrupted"] is True
    assert 2 <= runs < 28 and runs == _lines(out / "runs.jsonl")


def test_sigterm_ends_twin_calibrate_without_a_half_written_profile(tmp_path):
    # a 300 s log: each replay of it takes seconds, so the default fit is surely still going at 4 s
    # (a 20 s log was fitted within 4 s on an idle machine)
    log = _log_csv(tmp_path / "drive.csv", n=6000, odometry_x=lambda x: 1.02 * x)
    prof = tmp_path / "robot.toml"
    proc = _start("calibrate", str(log), "--out", str(prof), cwd=tmp_path)
    time.sleep(4.0)  # imported and fitting
    assert proc.poll() is None
    rc, err = _terminate(proc)
    assert rc == SIGTERM_EXIT and "no profile written" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drive.csv"]
