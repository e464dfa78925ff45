"""Monte Carlo sweeps (`twin.experiments.sweep`, ``twin sweep``): the same rows on 1 worker, N workers and
a real `distributed.LocalCluster`; a SIGKILLed worker's run retried, every run exactly once; a rerun after
Ctrl-C runs only the missing runs; a friction sweep on the physical twin; bad axes as one-line errors.

Real worker processes and a real Dask cluster on 127.0.0.1; short runs on the paper's kinematic plant
where the physics is not the point."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twin.cli import main
from twin.errors import ConfigError
from twin.experiments.config import ExperimentConfig
from twin.experiments.sweep import (
    JOURNAL_FILE,
    Axis,
    Sweep,
    aggregate,
    deterministic,
    format_seeds,
    load_journal,
    parse_axis,
    parse_seeds,
    read_table,
    run_key,
    run_sweep,
)

ROOT = Path(__file__).resolve().parents[1]
KINEMATIC = {"robot.plant": "kinematic", "run.duration": 3.0}


def _sweep(duration: float = 3.0, seeds: str = "0-2") -> Sweep:
    base = ExperimentConfig().with_overrides({**KINEMATIC, "run.duration": duration})
    axes = (Axis("controller.horizon", (3, 8)), Axis("estimator.noise", (0.5, 1.0)))
    return Sweep(base, axes, parse_seeds(seeds))


# ----------------------------------------------------------------------------------- parsing
def test_axis_and_seed_parsing():
    assert parse_axis("controller.horizon=5,10,20") == Axis("controller.horizon", (5, 10, 20))
    assert parse_axis("controller.kind=lpv,nominal") == Axis("controller.kind", ("lpv", "nominal"))
    assert parse_axis("controller.q=[1,1,1],[5,5,1]").values == ([1, 1, 1], [5, 5, 1])
    assert parse_axis("robot.friction=0.1..0.9") == Axis("robot.friction", low=0.1, high=0.9)
    assert parse_seeds("0-4,10,3") == (0, 1, 2, 3, 4, 10)
    assert parse_seeds(" 7 ") == (7,)
    seeds = (0, 1, 2, 3, 7, 9, 10)
    assert parse_seeds(format_seeds(seeds)) == seeds
    for bad in ("", "5-2", "-1", "a", "0-99999999999"):
        with pytest.raises(ConfigError, match="--seeds"):
            parse_seeds(bad)


def test_run_key_is_the_config_hash():
    s = _sweep()
    runs = s.runs()
    assert len(runs) == 2 * 2 * 3 and len({r.key for r in runs}) == len(runs)
    # the key depends on the resolved config only: the same run built another way has the same key
    same = ExperimentConfig().with_overrides(
        {**KINEMATIC, "controller.horizon": 3, "estimator.noise": 0.5, "run.seed": 0}
    )
    assert runs[0].key == run_key(same)
    assert run_key(same.with_overrides({"run.seed": 1})) == runs[1].key


def test_random_samples_are_seeded_and_in_range():
    base = ExperimentConfig().with_overrides(KINEMATIC)
    axes = (Axis("robot.odometry.wheel_distance", low=0.17, high=0.19), Axis("controller.horizon", (3, 5)))
    a = Sweep(base, axes, (0, 1), samples=20, sample_seed=4).combinations()
    assert a == Sweep(base, axes, (0,), samples=20, sample_seed=4).combinations()
    assert a != Sweep(base, axes, (0,), samples=20, sample_seed=5).combinations()
    radii = [p["robot.odometry.wheel_distance"] for p in a]
    assert all(0.17 <= r <= 0.19 for r in radii) and len(set(radii)) == 20
    assert {p["controller.horizon"] for p in a} == {3, 5}
    assert len(Sweep(base, axes, (0, 1), samples=20, sample_seed=4).runs()) == 40


def test_aggregate_counts_failures_and_box_violations():
    rows = [
        {
            "run": "a",
            "k.v": 1,
            "failed": False,
            "error": None,
            "mse.xy": 1.0,
            "constraints.position_violation": 0.0,
        },
        {
            "run": "b",
            "k.v": 1,
            "failed": False,
            "error": None,
            "mse.xy": 3.0,
            "constraints.position_violation": 0.1,
        },
        {"run": "c", "k.v": 2, "failed": True, "error": "boom"},
        {
            "run": "d",
            "k.v": 2,
            "failed": False,
            "error": None,
            "mse.xy": 5.0,
            "constraints.position_violation": 0.0,
        },
    ]
    agg = aggregate(rows, [Axis("k.v", (1, 2))], ("mse.xy",))
    one, two = agg["axes"]["k.v"]
    assert (one["runs"], one["failure_rate"], one["box_violation_rate"]) == (2, 0.0, 0.5)
    assert one["mse.xy"]["mean"] == 2.0 and one["mse.xy"]["max"] == 3.0
    assert (two["runs"], two["failure_rate"], two["box_violation_rate"]) == (2, 0.5, 0.0)
    assert two["mse.xy"]["mean"] == 5.0  # the failed run has no figure to average
    assert agg["all"]["runs"] == 4 and agg["all"]["failure_rate"] == 0.25


def test_a_partial_last_journal_line_is_skipped_and_appending_goes_on(tmp_path):
    from twin.experiments.sweep import Journal

    path = tmp_path / JOURNAL_FILE
    path.write_text(json.dumps({"run": "a", "index": 0}) + "\n" + '{"run": "b", "ind')  # killed mid-line
    assert set(load_journal(path)) == {"a"}
    j = Journal(path)
    j.write({"run": "c", "index": 2})
    j.close()
    assert set(load_journal(path)) == {"a", "c"}


# -------------------------------------------------------------------------------- bad axes
@pytest.mark.parametrize(
    ("axis", "needle"),
    [
        ("controller.horizn=5,10", "controller.horizn"),
        ("robot.massss=1", "robot.massss"),
        ("controller.horizon=", "controller.horizon has no values"),
        ("controller.horizon=5,0", "controller.horizon must be an integer in [1, 200]"),
        ("robot.friction=0.5,-0.1", "robot.friction must be a number in (0, 5]"),
        ("controller.kind=lpv,pid", "controller.kind must be one of"),
        ("robot.friction=0.1..0.9", "robot.friction is a range"),
        ("robot.friction=0.9..0.1", "robot.friction: a range needs LO < HI"),
        ("run.seed=1,2", "run.seed: give seeds with --seeds"),
    ],
)
def test_bad_axes_are_one_line_errors_naming_the_key(axis, needle, capsys, tmp_path):
    code = main(["sweep", "--set", axis, "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("twin sweep: error: ")
    assert needle in err
    assert not (tmp_path / "s").exists()  # nothing ran


def test_bad_sweep_file_names_the_key(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\nseeds = "0-1"\n[sweep.axes]\n"controller.ts" = []\n')
    assert main(["sweep", "--config", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "controller.ts has no values" in capsys.readouterr().err


# ------------------------------------------------------------------------- engines agree
def _rows(res):
    return [deterministic(r) for r in res.rows]


def test_same_rows_on_one_worker_n_workers_and_a_local_dask_cluster(tmp_path):
    s = _sweep()
    one = run_sweep(s, tmp_path / "one", workers=1, figures=False)
    two = run_sweep(s, tmp_path / "two", workers=2, figures=False)
    dsk = run_sweep(s, tmp_path / "dask", workers=2, dask=True)
    assert one.total == 12 and one.ran == 12 and one.failed == 0
    assert [r["index"] for r in one.rows] == list(range(12))
    assert _rows(one) == _rows(two) == _rows(dsk)
    # the comparison has teeth: the seed and the noise axis change the figures
    mse = [r["mse.x"] for r in one.rows]
    assert len(set(mse)) == 12
    # the Parquet file holds the same rows, in plan order
    table = read_table(tmp_path / "dask" / "results.parquet")
    assert [deterministic(r) for r in table] == [
        {k: v for k, v in deterministic(r).items() if k in table[0]} for r in dsk.rows
    ]
    assert (tmp_path / "dask" / "fig_sweep_mse.png").stat().st_size > 5000
    # a rerun into a finished folder runs nothing
    again = run_sweep(s, tmp_path / "one", workers=2, figures=False)
    assert (again.ran, again.skipped) == (0, 12) and _rows(again) == _rows(one)


def test_a_killed_worker_s_run_is_retried_and_every_run_is_there_once(tmp_path):
    s = _sweep(duration=8.0, seeds="0-2")
    killed: list[int] = []

    def running(pid):
        # a worker computing a run is runnable ("R"); one waiting for its next task sleeps on its pipe
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "R"
        except OSError:
            return False

    def kill_a_busy_worker(row):
        if killed:
            return
        others = [p for p in mp.active_children() if p.pid != row["worker_pid"] and p.is_alive()]
        busy = [p for p in others if running(p.pid)]
        if busy:  # else both finished together: try again at the next row
            os.kill(busy[0].pid, signal.SIGKILL)
            killed.append(busy[0].pid)

    res = run_sweep(s, tmp_path / "k", workers=2, figures=False, on_row=kill_a_busy_worker)
    assert killed and res.retried >= 1
    assert res.ran == res.total == 12 and res.failed == 0
    lines = (tmp_path / "k" / JOURNAL_FILE).read_text().splitlines()
    keys = [json.loads(x)["run"] for x in lines]
    assert sorted(keys) == sorted(r.key for r in s.runs())  # every run exactly once
    assert len(read_table(tmp_path / "k" / "results.parquet")) == 12


def test_a_killed_dask_worker_s_runs_are_rerun_by_the_cluster(tmp_path):
    s = _sweep(duration=6.0, seeds="0-2")
    killed: list[int] = []

    def kill_the_reporting_worker(row):
        if not killed:  # it holds further tasks (Dask assigns them ahead): the scheduler must re-run them
            os.kill(row["worker_pid"], signal.SIGKILL)
            killed.append(row["worker_pid"])

    res = run_sweep(s, tmp_path / "kd", workers=2, dask=True, figures=False, on_row=kill_the_reporting_worker)
    assert killed and res.ran == res.total == 12 and res.failed == 0
    journal = [json.loads(x) for x in (tmp_path / "kd" / JOURNAL_FILE).read_text().splitlines()]
    assert sorted(r["run"] for r in journal) == sorted(r.key for r in s.runs())
    assert killed[0] not in {r["worker_pid"] for r in journal[1:]}  # later runs ran on other processes


def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path):
    base = ExperimentConfig().with_overrides(KINEMATIC)
    s = Sweep(base, (Axis("reference.params.period", (-5.0, 45.0)),), (0, 1))
    res = run_sweep(s, tmp_path / "f", workers=1, figures=False)
    bad = [r for r in res.rows if r["reference.params.period"] == -5.0]
    good = [r for r in res.rows if r["reference.params.period"] == 45.0]
    assert len(bad) == len(good) == 2
    assert all(r["failed"] and "period" in r["error"] and "\n" not in r["error"] for r in bad)
    assert all(not r["failed"] and r["error"] is None and r["mse.x"] > 0 for r in good)
    by_value = {g["value"]: g["failure_rate"] for g in res.aggregate["axes"]["reference.params.period"]}
    assert by_value == {-5.0: 1.0, 45.0: 0.0}


# ------------------------------------------------------------------------------ Ctrl-C
def _cli(*args):
    return [sys.executable, "-m", "twin.cli", "sweep", *args]


def test_a_rerun_after_ctrl_c_finishes_only_the_missing_runs(tmp_path):
    out = tmp_path / "c"
    args = ["--set", "robot.plant=kinematic", "--set", "run.duration=20.0", "--set", "controller.horizon=3,5"]
    args += ["--seeds", "0-5", "--workers", "1", "--out", str(out), "--no-figures"]
    env = {**os.environ, "CI": "1"}
    proc = subprocess.Popen(_cli(*args), cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    journal = out / JOURNAL_FILE
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.is_file() and len(load_journal(journal)) >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    first = load_journal(journal)
    assert 2 <= len(first) < 12
    table = {r["run"] for r in read_table(out / "results.parquet")}
    # Ctrl-C keeps what finished (a row the interrupt caught half-recorded is in the table, rerun later)
    assert set(first) <= table and len(table) <= len(first) + 1

    done = subprocess.run(_cli(*args, "--json"), cwd=ROOT, env=env, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    s = json.loads(done.stdout)
    assert (s["skipped"], s["ran"], s["total"]) == (len(first), 12 - len(first), 12)
    rows = load_journal(journal)
    assert len(rows) == 12 and all(rows[k] == first[k] for k in first)  # finished runs left as they were
    assert len((journal).read_text().splitlines()) == 12  # nothing run twice
    assert sorted(r["index"] for r in read_table(out / "results.parquet")) == list(range(12))


# --------------------------------------------------------------------------- the physics
def test_tracking_error_rises_as_friction_falls_on_the_physical_twin(tmp_path):
    """On the MuJoCo twin (noise off, 12 s of the lemniscate), lower roller-floor friction lets the wheels
    slip under the MPC's accelerations: each wheel carries about 65 N, so at μ = 0.05 it has about 3 N of
    traction, the order of the force the Δu-limited commands need. The position MSE must rise as friction
    falls, by well over a factor of 3 from μ = 0.9 (the model's rollers) to 0.05."""
    base = ExperimentConfig().with_overrides({"run.duration": 12.0, "estimator.noise": 0.0})
    s = Sweep(base, (Axis("robot.friction", (0.05, 0.15, 0.9)),), (0,))
    res = run_sweep(s, tmp_path / "mu", workers=2)
    assert res.failed == 0
    mse = {r["robot.friction"]: r["mse.xy"] for r in res.rows}
    assert mse[0.05] > mse[0.15] > mse[0.9]
    assert mse[0.05] > 3 * mse[0.9]
    assert mse[0.9] < 1e-3  # with full traction it tracks (noise off): a few mm of error


def test_a_sweep_reusing_compiled_models_gives_the_rows_of_fresh_builds(tmp_path):
    """Workers copy the compiled model of an earlier run of the same robot (`twin.robot.sim.reusing_models`):
    two frictions (two models) x two seeds on the twin plant, each worker meeting each model twice, must
    give the rows of a sweep that builds every model, to the last bit of every figure."""
    base = ExperimentConfig().with_overrides({"run.duration": 2.0})
    s = Sweep(base, (Axis("robot.friction", (0.3, 0.9)),), (0, 1))
    reused = run_sweep(s, tmp_path / "reused", workers=1, figures=False)
    fresh = run_sweep(s, tmp_path / "fresh", workers=1, figures=False, reuse_models=False)
    assert reused.failed == fresh.failed == 0
    assert _rows(reused) == _rows(fresh)
    assert len({r["mse.x"] for r in reused.rows}) == 4  # friction and seed change the figures


def test_a_twin_from_the_model_cache_is_a_fresh_twin():
    """A cached model is kept as compiled: a twin that changed its own model at run time (faults, a new
    radius) leaves the next twin's copy as a fresh build's, bit for bit after driving both."""
    import numpy as np

    from twin.robot import sim

    def drive(tw):
        tw.reset((1.0, 1.0, 0.0))
        for k in range(40):
            tw.step(np.array([5.0, -3.0, 1.0]) * (1 if k < 20 else -1))
        return tw.data.qpos.copy()

    with sim.reusing_models():
        first = sim.Twin(control_period=0.05)
        first.set_fault(1, "weak", 0.5)
        first.set_fault(2, "locked")
        first.set_wheel(0, radius_scale=0.9)
        changed = drive(first)
        cached = sim.Twin(control_period=0.05)
    assert cached.model is not first.model
    fresh = sim.Twin(control_period=0.05)
    assert np.array_equal(drive(cached), drive(fresh))
    assert not np.array_equal(changed, drive(fresh))  # the faults did change the first twin's physics


def test_cli_csv_results_and_kept_run_folders_agree(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["sweep", "--set", "robot.plant=kinematic", "--set", "run.duration=2.0", "--seeds", "3,4"]
    argv += ["--workers", "1", "--format", "csv", "--keep-runs", "--out", str(out), "--json"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["total"], s["ran"], s["failed"]) == (2, 2, 0)
    assert s["aggregate"]["all"]["runs"] == 2
    table = read_table(out / "results.csv")
    assert [int(r["seed"]) for r in table] == [3, 4]
    for r in table:
        summary = json.loads((out / "runs" / r["run"] / "summary.json").read_text())
        assert float(r["mse.x"]) == pytest.approx(summary["mse"]["x"], rel=1e-12)
        assert summary["seed"] == int(r["seed"])
