"""Mirror runs: the control stack drives the robot at a URL while an in-process twin gets the same commands.

`MirroredRobot` is a `twin.robot.Robot` made of two: a `RobotinoClient` (the robot, in real time) and a
`twin.plants.TwinRobot` (the twin, simulated). The control stack (`twin.loop.run_closed_loop`) closes its
loop on the *robot's* odometry; every command it sends goes to the robot and, at the same time on the
robot's clock (to the twin's 10 ms control period), to the twin, which runs open loop beside it. So the
two differ only by what differs between them: physics, parameters, timing.

A mirror run folder (see `mirror`):

    mirror.json             settings, timing (round trips), fault if any, the comparison, the layout below
    mirror.rrd              one rerun recording, twin and real side by side (`twin.viz.record_runs`)
    real/                   the run as the control stack saw it (`twin.loop` run folder: config.toml,
                            timeseries.csv at the PID period, plans.npz, summary.json); x_odom… is the
                            robot's odometry as received, x_true… its ground truth if the robot offers
                            one (`twin serve`'s /twin/truth, like a lab's motion capture), else NaN
    real/odometry/          every odometry reading as received (timeseries.csv): t (receive time),
                            t_send, rtt [s], seq, x_odom, y_odom, theta_odom (run frame), vx_odom, vy_odom,
                            omega_odom, x_raw, y_raw, rot_raw (as the robot sent them)
    real/commands/          every omnidrive request: t (send time), rtt [s], vx_cmd, vy_cmd, omega_cmd, ok
    real/truth/             ground truth as received (only with /twin/truth): t, x_true, y_true, theta_true,
                            sim_time, seq
    twin/                   the twin every 10 ms (timeseries.csv): t, x_true…, x_odom…, vx_cmd…, w1_ref…,
                            w1_meas…, wheel1_angle…

Each of these folders is a run folder (`twin.runlog.RunLog.load`), so ``twin compare`` takes any two.

All times are on the robot's clock [s] from the start of the run (the client's monotonic clock).
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import requests

from twin.control.pid import WheelPID
from twin.errors import ConfigError
from twin.hardware import protocol
from twin.hardware.client import RobotFault, RobotinoClient
from twin.hardware.compare import compare_logs
from twin.hardware.protocol import ProtocolError
from twin.loop import run_closed_loop
from twin.plants import TwinRobot
from twin.runlog import RunLog, RunWriter
from twin.serialize import jsonable
from twin.sim import Pose2D, Twin

TWIN_PERIOD = 0.01
"""Control period of the in-process twin in [s] (the same as `twin serve`'s)."""

TWIN_COLUMNS = (
    ["t", "x_true", "y_true", "theta_true", "x_odom", "y_odom", "theta_odom", "vx_cmd", "vy_cmd", "omega_cmd"]
    + [f"w{i}_ref" for i in (1, 2, 3)]
    + [f"w{i}_meas" for i in (1, 2, 3)]
    + [f"wheel{i}_angle" for i in (1, 2, 3)]
)
ODOMETRY_COLUMNS = [
    "t", "t_send", "rtt", "seq", "x_odom", "y_odom", "theta_odom", "vx_odom", "vy_odom", "omega_odom",
    "x_raw", "y_raw", "rot_raw",
]  # fmt: skip
COMMAND_COLUMNS = ["t", "rtt", "vx_cmd", "vy_cmd", "omega_cmd", "ok"]
TRUTH_COLUMNS = ["t", "x_true", "y_true", "theta_true", "sim_time", "seq"]


def _compose(origin: np.ndarray, base: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``origin ∘ base⁻¹ ∘ pose`` for planar poses (x, y, θ): re-expresses ``pose`` so ``base`` maps to
    ``origin``; θ stays continuous."""
    c0, s0 = math.cos(base[2]), math.sin(base[2])
    dx, dy = pose[0] - base[0], pose[1] - base[1]
    lx, ly = c0 * dx + s0 * dy, -s0 * dx + c0 * dy
    c, s = math.cos(origin[2]), math.sin(origin[2])
    return np.array([origin[0] + c * lx - s * ly, origin[1] + s * lx + c * ly, origin[2] + pose[2] - base[2]])


@dataclass(frozen=True)
class TruthSample:
    """One ``/twin/truth`` reading: client receive time [s], pose [m, m, rad], sim time [s], seq."""

    t_recv: float
    pose: np.ndarray
    sim_time: float
    seq: int


class TruthTracker:
    """Polls a served twin's ``/twin/truth`` (motion capture, in effect) in a thread; absent on a real robot.

    A failed or invalid answer ends the tracking quietly (truth columns become NaN); it is no reason to
    stop the robot, the client watches the link.
    """

    def __init__(self, client: RobotinoClient, rate: float = 50.0) -> None:
        self.client = client
        self.period = 1.0 / rate
        self._session = requests.Session()
        self._samples: list[TruthSample] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None

    def _poll(self) -> TruthSample | None:
        t_send = self.client.time()
        try:
            r = self._session.get(
                f"{self.client.url}{protocol.TRUTH}",
                params={"sid": self.client.sid},
                timeout=(self.client.timeout / 2, self.client.timeout),
            )
            if r.status_code != 200:
                self.error = f"HTTP {r.status_code}"
                return None
            d = protocol.loads(r.content, protocol.TRUTH)
            if not isinstance(d, dict):
                raise ProtocolError("shape", f"{protocol.TRUTH} must be an object")
            pose = protocol._numbers(d.get("pose"), 3, "truth pose")
            sim_time = float(protocol._numbers([d.get("time")], 1, "truth time")[0])
            seq = int(protocol._numbers([d.get("seq")], 1, "truth seq")[0])
        except (requests.RequestException, ProtocolError) as e:
            self.error = f"{type(e).__name__}: {e}"
            return None
        s = TruthSample(0.5 * (t_send + self.client.time()), pose, sim_time, seq)
        with self._lock:
            self._samples.append(s)
        return s

    def probe(self) -> bool:
        """True when the robot answers ``/twin/truth`` with a valid pose."""
        return self._poll() is not None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="truth-tracker", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            if self._poll() is None:
                break

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._session.close()

    def latest(self) -> TruthSample | None:
        with self._lock:
            return self._samples[-1] if self._samples else None

    def drain(self, start: int) -> list[TruthSample]:
        with self._lock:
            return self._samples[start:]


class MirroredRobot:
    """The robot at the client's URL with the twin shadowing it, behind one `twin.robot.Robot` face.

    Args:
        client: A connected `RobotinoClient` (the robot).
        twin: The in-process twin (a `twin.plants.TwinRobot` on a `twin.sim.Twin` stepping every 10 ms).
        out: Mirror run folder for ``real/odometry``, ``real/commands``, ``real/truth`` and ``twin``
            (None: keep in memory only).
        tracker: Ground truth of the robot if it offers one.
    """

    def __init__(self, client: RobotinoClient, twin: Any, out: Path | None = None,
                 tracker: TruthTracker | None = None) -> None:  # fmt: skip
        self.client = client
        self.twin = twin
        self.tracker = tracker
        self.dt = float(twin.plant.control_period)
        self._origin = np.zeros(3)
        self._base = client.odometry().as_array()
        self._truth_base: np.ndarray | None = None
        self._t0 = client.time()
        self._cmd = np.zeros(3)
        self.commands: list[tuple[float, np.ndarray]] = []
        self._writers: dict[str, RunWriter] = {}
        self._counts = {"odometry": 0, "commands": 0, "truth": 0}
        if out is not None:
            self._writers["twin"] = RunWriter(Path(out) / "twin", list(TWIN_COLUMNS))
            self._writers["odometry"] = RunWriter(Path(out) / "real" / "odometry", ODOMETRY_COLUMNS)
        self._out = Path(out) if out is not None else None
        self.twin_rows: list[dict[str, float]] = []

    # ----------------------------------------------------------------------------------- Robot face
    def reset(self, pose: Pose2D | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Start the run here: the robot's current odometry maps to ``pose``; the twin is reset to it."""
        p = pose.as_array() if isinstance(pose, Pose2D) else np.asarray(pose, dtype=float)
        self._origin = p.copy()
        self._base = self.client.odometry().as_array()
        if self.tracker is not None:
            s = self.tracker.latest()
            self._truth_base = None if s is None else s.pose.copy()
        self.twin.reset(tuple(p))
        self._t0 = self.client.time()
        self.client.restart_cadence()

    def command(self, twist: np.ndarray) -> None:
        """Send ``twist`` [m/s, m/s, rad/s] to the robot and, at the same robot-clock time, to the twin."""
        self.client.command(twist)
        t = self.time()
        self._catch_up(t)
        self._cmd = np.asarray(twist, dtype=float).copy()
        self.twin.command(self._cmd)
        self.commands.append((t, self._cmd.copy()))
        self._drain()

    def advance(self, duration: float) -> None:
        """Let ``duration`` [s] pass on the robot (real time); the twin follows on the next call."""
        self.client.advance(duration)
        self._catch_up(self.time())

    def odometry(self) -> Pose2D:
        """The robot's odometry as received, in the run frame."""
        p = _compose(self._origin, self._base, self.client.odometry().as_array())
        return Pose2D(*p.tolist())

    def time(self) -> float:
        """Robot clock since `reset` in [s]."""
        return self.client.time() - self._t0

    def stop(self) -> None:
        """Zero to both (never raises)."""
        self.client.stop()
        try:
            self.twin.stop()
        except Exception:
            pass

    def telemetry(self) -> dict[str, float]:
        """The robot's side of a run-log row (odometry as received; truth if offered, else NaN)."""
        o = self.odometry()
        row = {"x_odom": o.x, "y_odom": o.y, "theta_odom": o.theta}
        tr = self.real_truth()
        if tr is not None:
            row.update(x_true=tr.x, y_true=tr.y, theta_true=tr.theta)
        return row

    # ------------------------------------------------------------------------------------- extras
    def real_truth(self) -> Pose2D | None:
        """The robot's ground truth in the run frame, if it offers one."""
        if self.tracker is None:
            return None
        s = self.tracker.latest()
        if s is None:
            return None
        if self._truth_base is None:
            self._truth_base = s.pose.copy()
        return Pose2D(*_compose(self._origin, self._truth_base, s.pose).tolist())

    def finish(self) -> dict[str, int]:
        """Bring the twin up to the robot's clock, write what is left and close the files."""
        self._catch_up(self.time())
        self._record_twin()
        self._drain()
        self._write_truth_and_commands()
        for w in self._writers.values():
            w.close()
        return dict(self._counts)

    def _catch_up(self, t: float) -> None:
        # the twin steps in 10 ms periods; a command lands on the period boundary nearest its send time
        # (a row at t holds the state at t and the command applied from t, as in the control stack's log)
        while self.twin.time() + 0.5 * self.dt <= t:
            self._record_twin()
            self.twin.advance(self.dt)

    def _record_twin(self) -> None:
        plant = self.twin.plant
        p, o = plant.pose(), plant.odometry()
        row = {"t": self.twin.time(), "x_true": p.x, "y_true": p.y, "theta_true": p.theta,
               "x_odom": o.x, "y_odom": o.y, "theta_odom": o.theta,
               "vx_cmd": self._cmd[0], "vy_cmd": self._cmd[1], "omega_cmd": self._cmd[2]}  # fmt: skip
        ref, meas, ang = self.twin.wheel_reference(), plant.wheel_speeds(), plant.wheel_angles()
        for i in range(3):
            row[f"w{i + 1}_ref"] = float(ref[i])
            row[f"w{i + 1}_meas"] = float(meas[i])
            row[f"wheel{i + 1}_angle"] = float(ang[i])
        self.twin_rows.append(row)
        if "twin" in self._writers:
            self._writers["twin"].write(row)

    def _drain(self) -> None:
        w = self._writers.get("odometry")
        for s in self.client.drain_samples():
            self._counts["odometry"] += 1
            if w is None:
                continue
            p = _compose(self._origin, self._base, s.pose.as_array())
            w.write({"t": s.t_recv - self._t0, "t_send": s.t_send - self._t0, "rtt": s.rtt, "seq": s.seq,
                     "x_odom": p[0], "y_odom": p[1], "theta_odom": p[2],
                     "vx_odom": s.twist[0], "vy_odom": s.twist[1], "omega_odom": s.twist[2],
                     "x_raw": s.raw.x, "y_raw": s.raw.y, "rot_raw": s.raw.rot})  # fmt: skip

    def _write_truth_and_commands(self) -> None:
        if self._out is None:
            return
        cmds = self.client.commands_sent()
        self._counts["commands"] = len(cmds)
        with RunWriter(self._out / "real" / "commands", COMMAND_COLUMNS) as w:
            for c in cmds:
                w.write({"t": c.t_send - self._t0, "rtt": c.rtt, "vx_cmd": c.twist[0], "vy_cmd": c.twist[1],
                         "omega_cmd": c.twist[2], "ok": float(c.ok)})  # fmt: skip
        if self.tracker is None or self._truth_base is None:
            return
        samples = self.tracker.drain(0)
        self._counts["truth"] = len(samples)
        with RunWriter(self._out / "real" / "truth", TRUTH_COLUMNS) as w:
            for s in samples:
                p = _compose(self._origin, self._truth_base, s.pose)
                w.write({"t": s.t_recv - self._t0, "x_true": p[0], "y_true": p[1], "theta_true": p[2],
                         "sim_time": s.sim_time, "seq": s.seq})  # fmt: skip


def rtt_stats(values: list[float]) -> dict[str, float]:
    """p50 / p99 / max of round-trip times in [s]."""
    if not values:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
    a = np.asarray(values)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
            "n": len(a)}  # fmt: skip


@dataclass(frozen=True)
class MirrorResult:
    """Outcome of a mirror run.

    Attributes:
        run_dir: The mirror run folder.
        duration: Robot-clock time the run lasted in [s].
        fault: The client's fault record if the link failed (the run ended there), else None.
        interrupted: Ended by Ctrl-C.
        truth_available: The robot offered ground truth (`twin serve`'s /twin/truth).
        comparison: Twin-vs-real metrics by compared signal (``true``, ``odom``), as dicts.
        odometry_rtt: Round-trip times of the odometry requests [s] (p50, p99, max, n).
        command_rtt: Round-trip times of the omnidrive requests [s].
        counts: Readings and requests recorded (odometry, commands, truth).
        loop_summary: The control stack's own summary (``real/summary.json``).
        recording: The rerun recording written, or None.
    """

    run_dir: Path
    duration: float
    fault: Any
    interrupted: bool
    truth_available: bool
    comparison: dict[str, dict[str, Any]]
    odometry_rtt: dict[str, float]
    command_rtt: dict[str, float]
    counts: dict[str, int]
    loop_summary: dict[str, Any]
    recording: Path | None


def make_twin(cfg: Any, perturbation: Any = None) -> Any:
    """The in-process twin of a mirror run: `TwinRobot` on a `Twin` stepping every 10 ms, its wheel loops
    (``cfg``'s gains) updated every 10 ms too, exactly as `twin serve` runs its twin: a command takes
    effect at the next 10 ms step. (``cfg.pid_period`` stays the control stack's command and log cadence.)"""
    plant = Twin(control_period=TWIN_PERIOD, perturbation=perturbation)
    pid = WheelPID(TWIN_PERIOD, cfg.pid_gains(), limit=plant.wheel_speed_limit)
    return TwinRobot(plant, pid)


def run_mirror(
    url: str,
    cfg: Any,
    out: str | Path,
    *,
    sid: str = "twin-mirror",
    twin_perturbation: Any = None,
    record: bool = True,
    show_progress: bool = False,
) -> MirrorResult:
    """Run the control stack ``cfg`` (a `twin.config.RunConfig`, estimate = odometry) against the robot at
    ``url`` with the twin mirroring it; write the mirror run folder ``out`` (see the module docstring).

    A link fault ends the run early (the client has already stopped the robot); Ctrl-C too. In both cases
    everything recorded so far is kept and the outputs are still written.
    """
    run_dir = Path(out)
    run_dir.mkdir(parents=True, exist_ok=True)
    twin = make_twin(cfg, twin_perturbation)
    fault = None
    interrupted = False
    client = RobotinoClient(url, sid=sid)
    with client:
        tracker: TruthTracker | None = TruthTracker(client)
        if tracker.probe():
            tracker.start()
        else:
            tracker.stop()
            tracker = None
        mirrored = MirroredRobot(client, twin, run_dir, tracker)
        try:
            run_closed_loop(cfg, robot=mirrored, out=run_dir / "real", show_progress=show_progress)
        except RobotFault as e:
            fault = e.fault
        except KeyboardInterrupt:
            interrupted = True
        finally:
            duration = mirrored.time()
            mirrored.stop()
            counts = mirrored.finish()
            if tracker is not None:
                tracker.stop()
    odo_rtt = rtt_stats([s.rtt for s in client.samples()])
    cmd_rtt = rtt_stats([c.rtt for c in client.commands_sent() if c.ok])

    comparison: dict[str, dict[str, Any]] = {}
    recording = None
    real_log = RunLog.load(run_dir / "real")
    twin_log = RunLog.load(run_dir / "twin")
    for signal in ("true", "odom") if tracker is not None else ("odom",):
        try:
            comparison[signal] = compare_logs(twin_log, real_log, signal=signal)[0].as_dict()
        except ConfigError as e:  # too short a run to compare: say so, keep the data
            comparison[signal] = {"error": str(e)}
    if record and len(real_log) > 1 and len(twin_log) > 1:
        from twin.viz import record_runs

        recording = record_runs(run_dir / "mirror.rrd", {"twin": twin_log, "real": real_log})
    summary_path = run_dir / "real" / "summary.json"
    loop_summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    result = MirrorResult(
        run_dir=run_dir,
        duration=duration,
        fault=fault,
        interrupted=interrupted,
        truth_available=tracker is not None,
        comparison=comparison,
        odometry_rtt=odo_rtt,
        command_rtt=cmd_rtt,
        counts=counts,
        loop_summary=loop_summary,
        recording=recording,
    )
    (run_dir / "mirror.json").write_text(json.dumps(jsonable(mirror_report(result, url)), indent=2) + "\n")
    return result


def mirror_report(result: MirrorResult, url: str) -> dict[str, Any]:
    """What ``mirror.json`` holds (and ``twin mirror --json`` prints)."""
    f = result.fault
    return {
        "robot": url,
        "run_dir": str(result.run_dir),
        "duration": result.duration,
        "fault": None
        if f is None
        else {"kind": f.kind, "time": f.time, "detail": f.detail, "endpoint": f.endpoint},
        "interrupted": result.interrupted,
        "truth_available": result.truth_available,
        "comparison": result.comparison,
        "odometry_rtt": result.odometry_rtt,
        "command_rtt": result.command_rtt,
        "counts": result.counts,
        "mse_real": result.loop_summary.get("mse"),
        "mse_real_odometry": result.loop_summary.get("mse_odometry"),
        "recording": None if result.recording is None else str(result.recording),
        "layout": {
            "real": "the control stack's run on the robot (twin.loop run folder)",
            "real/odometry": "every odometry reading as received (t = receive time, t_send, rtt, seq, pose)",
            "real/commands": "every omnidrive request (t = send time, rtt, twist, ok)",
            "real/truth": "the robot's ground truth as received, if it offers one",
            "twin": "the in-process twin every 10 ms under the same commands",
        },
    }
