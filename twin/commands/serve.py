"""``twin serve``: the twin on the network, answering the Robotino 4 REST API in real time.

Any client written for the robot (curl, MATLAB, ROS 2 REST nodes, `twin mirror --robot URL`) drives the
served twin unchanged; see `twin.hardware.server` for the endpoints and the rules (watchdog, limits).
``--profile NAME|FILE`` gives it a robot's parameters (per-wheel radius, friction, torque, the odometry
model, the floor: a profile from ``twin calibrate`` or a named one such as ``lab``); the perturbation options
act on top of it, so it can play a "different" real robot. ``--robots N`` serves N twins, one port each
(``--port``, ``--port`` + 1, ...), each in its own process (its own interpreter and CPU time: one robot's
clients cannot slow another's physics); a single robot is served in this process. Ctrl-C (or SIGTERM)
stops it cleanly and prints how well the physics kept real time. ``--fault KIND[=VALUE]:WHEEL@T`` breaks a
wheel T seconds after start, and ``POST /twin/fault`` breaks, perturbs or heals one at run time
(`twin.hardware.faults`). Binding anything but loopback prints a warning: anyone on that network can
drive it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

from twin._validate import in_range
from twin.cli import Summary
from twin.errors import ConfigError
from twin.hardware.protocol import MAX_SERVE_TIME
from twin.hardware.server import ROUTES, TIME_FACTOR_RANGE, TWIN_ROUTES, RealTimeStats, TwinServer
from twin.params import ROBOTINO4, RobotParams
from twin.robot.sim import Perturbation

MAX_DURATION = MAX_SERVE_TIME
"""Longest ``--duration`` in [s] (a week; without it the twin serves until stopped)."""
MAX_ROBOTS = 16
"""Most twins one command serves."""
FRICTION_RANGE = (0.01, 5.0)
"""Sliding friction coefficients accepted for floor and rollers."""
MAX_START = 100.0
"""Largest |x|, |y| of the start pose in [m]."""
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, loopback only)")
    p.add_argument("--port", type=int, default=8080, help="TCP port, 0 = any free one (default 8080)")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help=f"stop after this long in [s], at most {MAX_DURATION:g} (default: until Ctrl-C)",
    )
    p.add_argument(
        "--robots", type=int, default=1, help=f"serve this many twins, one port each (1..{MAX_ROBOTS})"
    )
    p.add_argument(
        "--shared-world",
        action="store_true",
        help="the --robots N robots in one world and one physics (they see and bump into each other), "
        "robot i at --start (or the world's start) + i m along x, facing +x",
    )
    p.add_argument(
        "--time-factor",
        type=float,
        default=1.0,
        help="simulated seconds per wall second, {:g}..{:g} (default 1)".format(*TIME_FACTOR_RANGE),
    )
    p.add_argument(
        "--profile",
        metavar="NAME|FILE",
        help="robot profile: a named one such as 'lab', or a TOML file from twin calibrate "
        "(default: the nominal robot)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="robot.KEY=VALUE",
        help="set a key of the served robot's [robot] table over the profile, e.g. --set robot.floor=0.6 "
        "(TOML value; repeatable; the perturbation options below win)",
    )
    _perturbation_arguments(p)


def _perturbation_arguments(p: argparse.ArgumentParser) -> None:
    """The served robot's perturbations over its profile, its faults, sensors and live stream."""
    p.add_argument(
        "--floor-friction", type=float, default=None, help="floor's sliding friction (over the profile's)"
    )
    p.add_argument(
        "--roller-friction",
        type=float,
        default=None,
        help="sliding friction of every wheel's rollers (over the profile's)",
    )
    p.add_argument(
        "--wheel-radius-scale",
        type=float,
        default=1.0,
        help="factor on the wheels' envelope radius (times the profile's per-wheel scale)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND[=VALUE]:WHEEL@T",
        help="a wheel fault T [s] after start (repeatable): locked, free, weak=F (F in (0, 1)), worn=F "
        "(F in (0, 0.5)); e.g. locked:2@5, weak=0.5:1@10. At run time: POST /twin/fault",
    )
    p.add_argument(
        "--world", metavar="NAME|FILE", help="lab, box, clutter:SEED or a world TOML (default: a bare floor)"
    )
    p.add_argument(
        "--laser", action="store_true", help="serve the laser scanner on /data/scan0 (683 beams, 10 Hz)"
    )
    p.add_argument(
        "--start",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "THETA"),
        help="start pose of the served twin in [m, m, rad]",
    )
    from twin.live_target import add_live_argument

    add_live_argument(p)
    p.epilog = (
        f"Robot routes: {', '.join(ROUTES)}. Twin-only: {', '.join(TWIN_ROUTES)}. "
        "No command for 200 ms stops the twin; twists beyond the wheel speed limit are scaled down. "
        "/cam0 needs an OpenGL backend: MUJOCO_GL=egl twin serve (headless: apt-get install libegl1 "
        "libegl-mesa0 libgl1-mesa-dri)."
    )


def robot_of_args(args: argparse.Namespace) -> tuple[RobotParams, Perturbation]:
    """The served robot: the profile's parameters (nominal without one) and floor friction, with the
    perturbation options on top (``--roller-friction`` replaces every wheel's, ``--wheel-radius-scale``
    multiplies each wheel's scale, ``--floor-friction`` replaces the floor's)."""
    lo, hi = FRICTION_RANGE
    ff = None if args.floor_friction is None else in_range("--floor-friction", args.floor_friction, lo, hi)
    rf = None if args.roller_friction is None else in_range("--roller-friction", args.roller_friction, lo, hi)
    s = in_range("--wheel-radius-scale", args.wheel_radius_scale, 0.5, 2.0)
    params, floor = ROBOTINO4, None
    sets = getattr(args, "set", None) or []
    if getattr(args, "profile", None) is not None or sets:
        from twin.commands.run import parse_set
        from twin.experiments.profiles import load_profile, robot_of
        from twin.schema import set_dotted

        profile = load_profile(args.profile) if getattr(args, "profile", None) is not None else {}
        for key, value in parse_set(sets).items():
            if not key.startswith("robot."):
                raise ConfigError(f"twin serve --set takes the served robot's robot.* keys, got {key!r}")
            set_dotted(profile, key, value)
        params, floor = robot_of(profile)
    if rf is not None:  # a wheel's own roller friction wins over the robot's: set it on every wheel
        params = replace(params, wheels=tuple(replace(w, roller_friction=rf) for w in params.wheels))
    return params, Perturbation(floor_friction=floor if ff is None else ff, roller_friction=rf,
                                wheel_radius_scale=s)  # fmt: skip


@dataclass(frozen=True)
class _Served:
    """The served robots' options, validated: what every served twin is built from."""

    duration: float | None
    start: tuple[float, float, float]
    factor: float
    params: RobotParams
    perturbation: Perturbation
    world: Any
    schedule: list[tuple[float, dict[str, Any]]]


def run(args: argparse.Namespace) -> Summary:
    o = _served_options(args)
    out = sys.stderr if args.json else sys.stdout
    if args.host not in LOOPBACK:
        _warn_not_loopback(args.host)
    from twin.live_target import parse_live

    target = parse_live(getattr(args, "live", None))
    if args.robots > 1 and not getattr(args, "shared_world", False):
        if target is not None:
            raise ConfigError(
                "--live streams robots served from this process: with --robots N give --shared-world, "
                "or stream one robot (--robots 1)"
            )
        return _serve_processes(args, out, o.duration)
    servers = _shared_servers(args, o) if getattr(args, "shared_world", False) else _separate_servers(args, o)
    # with a GL backend asked for, the first frame is made now, before the physics keeps real time and
    # before the address is announced: a client that connects on the announcement is answered at once
    gl = os.environ.get("MUJOCO_GL", "").strip()
    camera = [s.prepare_camera() for s in servers] if gl else None
    interrupted, live_stats = _serve_until_stopped(servers, o, target, out, gl, camera)
    return _stopped_summary(args, servers, interrupted, camera, live_stats)


def _served_options(args: argparse.Namespace) -> _Served:
    """Parse and validate the served robots' options (count, ports, duration, start, time factor, robot,
    world, scheduled faults): a bad one is a `ConfigError` before anything is built."""
    if not 1 <= args.robots <= MAX_ROBOTS:
        raise ConfigError(f"--robots must be in [1, {MAX_ROBOTS}], got {args.robots}")
    if not 0 <= args.port <= 65535 or (args.port and args.port + args.robots - 1 > 65535):
        raise ConfigError(
            f"--port must be in [0, {65536 - args.robots}] for {args.robots} robots, got {args.port}"
        )
    duration = None if args.duration is None else in_range("--duration", args.duration, 0.01, MAX_DURATION)
    start = (
        in_range("--start X", args.start[0], -MAX_START, MAX_START),
        in_range("--start Y", args.start[1], -MAX_START, MAX_START),
        in_range("--start THETA", args.start[2], -1e3, 1e3),
    )
    factor = in_range("--time-factor", args.time_factor, *TIME_FACTOR_RANGE)
    params, perturbation = robot_of_args(args)
    world = None
    if args.world is not None:
        from twin.worlds import load_world

        world = load_world(args.world)
        given = tuple(args.start) != (0.0, 0.0, 0.0)
        if not given:  # no --start: where the world starts the robot
            start = tuple(world.start.as_array().tolist())
        world.check_start(start, "--start" if given else "world.start")
    from twin.hardware.faults import scheduled_faults

    schedule = scheduled_faults(list(getattr(args, "fault", []) or []))
    return _Served(duration, start, factor, params, perturbation, world, schedule)


def _warn_not_loopback(host: str) -> None:
    """Warn on stderr that a twin bound beyond loopback can be driven by anyone who reaches it."""
    print(
        f"twin serve: WARNING: listening on {host}, not loopback: anyone who can reach this address "
        "can drive the twin (and anything that trusts it). Use --host 127.0.0.1 unless you mean it.",
        file=sys.stderr,
        flush=True,
    )


def _shared_servers(args: argparse.Namespace, o: _Served) -> list[TwinServer]:
    """``--shared-world``: the N servers of one world, robot i at the start + i m along x, facing +x."""
    from twin.hardware.faults import wheel_fault_hook
    from twin.hardware.server import shared_world_servers

    start = o.start
    poses = [(start[0] + i, start[1], 0.0 if i else start[2]) for i in range(args.robots)]
    if o.world is not None:
        for i, pose in enumerate(poses[1:], start=1):
            o.world.check_start(pose, f"robot {i}'s start")
    servers = shared_world_servers(
        args.robots,
        args.host,
        [args.port + i for i in range(args.robots)] if args.port else None,
        params=o.params,
        perturbation=o.perturbation,
        start_poses=poses,
        time_factor=o.factor,
        fault_hook=wheel_fault_hook,
        world=o.world,
        laser=args.laser,
    )
    for s in servers:
        for t, body in o.schedule:
            s.schedule_fault(t, body)
    return servers


def _separate_servers(args: argparse.Namespace, o: _Served) -> list[TwinServer]:
    """The N servers of separate worlds in this process, one port each; a failed one stops those built."""
    from twin.hardware.faults import wheel_fault_hook

    servers: list[TwinServer] = []
    try:
        for i in range(args.robots):
            port = args.port + i if args.port else 0
            servers.append(
                TwinServer(
                    args.host,
                    port,
                    params=o.params,
                    perturbation=o.perturbation,
                    start_pose=o.start,
                    time_factor=o.factor,
                    fault_hook=wheel_fault_hook,
                    world=o.world,
                    laser=args.laser,
                )
            )
            for t, body in o.schedule:
                servers[-1].schedule_fault(t, body)
    except ConfigError:
        for s in servers:
            s.stop()
        raise
    return servers


def _serve_until_stopped(servers: list[TwinServer], o: _Served, target: Any, out: Any, gl: str,
                         camera: list[str | None] | None) -> tuple[bool, Any]:  # fmt: skip
    """Start the servers (and the ``--live`` stream), announce them, serve until Ctrl-C, SIGTERM or
    ``--duration``, stop them; returns (interrupted, the live stream's stats or None)."""

    def _terminate(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    interrupted = False
    try:
        live = None if target is None else _open_live(target, servers, o.params, o.world, o.start)
    except BaseException:
        for s in servers:
            s.stop()
        raise
    for s in servers:
        s.start()
    if live is not None:
        live[1].start()
    urls = ", ".join(s.url for s in servers)
    print(f"twin serve: serving the twin on {urls} (Ctrl-C to stop)", file=out, flush=True)
    if camera is not None:
        why = next((w for w in camera if w is not None), None)
        note = f"renders (MUJOCO_GL={gl})" if why is None else f"UNAVAILABLE: {why}"
        print(f"  /cam0: the robot's camera {note}", file=out, flush=True)
    try:
        end = None if o.duration is None else time.monotonic() + o.duration
        while end is None or time.monotonic() < end:
            time.sleep(0.1 if end is None else max(0.0, min(0.1, end - time.monotonic())))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for s in servers:
            s.stop()
        live_stats = None
        if live is not None:
            live[1].stop()
            live_stats = live[0].close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return interrupted, live_stats


def _stopped_summary(args: argparse.Namespace, servers: list[TwinServer], interrupted: bool,
                     camera: list[str | None] | None, live_stats: Any) -> Summary:  # fmt: skip
    """The summary of a stopped serve: the first robot's real-time figures, every robot's, the faults."""
    server = servers[0]
    st = server.stats()
    data = {
        "url": server.url,
        "urls": [s.url for s in servers],
        "interrupted": interrupted,
        **asdict(st),
        "robots": [asdict(s.stats()) for s in servers],
        "perturbation": asdict(server.perturbation),
        "profile": args.profile,
        "wheels": [asdict(server.twin.wheel(i)) for i in range(3)],
        "odometry": asdict(server.twin.params.odometry),
        "faults": server.applied_faults,
        "camera": "not checked (MUJOCO_GL unset)" if camera is None else next((w for w in camera if w), "ok"),
        "live": None if live_stats is None else asdict(live_stats),
    }
    text = "\n".join(
        [
            f"twin serve: stopped after {st.wall_time:.2f} s wall, {st.sim_time:.2f} s simulated "
            f"({st.steps} steps of {server.dt * 1e3:g} ms)",
            f"  real time: lag now {st.lag * 1e3:.2f} ms, mean {st.mean_lag * 1e3:.2f} ms, "
            f"max {st.max_lag * 1e3:.2f} ms; {st.late_steps} steps late by > 1 period, {st.resyncs} resyncs",
            f"  requests: {st.requests} answered, {st.bad_requests} bad (4xx), {st.commands} commands "
            f"({st.limited_commands} limited), {st.watchdog_stops} watchdog stops",
            *(
                [f"  PHYSICS WARNINGS (MuJoCo): {', '.join(f'{k} × {n}' for k, n in warned.items())}"]
                if (warned := st.mujoco_warnings)
                else []
            ),
            *(
                f"  fault at {f['t']:g} s: {f['body']}" + (f" FAILED: {f['error']}" if "error" in f else "")
                for f in server.applied_faults
            ),
            *(_live_lines(live_stats) if live_stats is not None else []),
        ]
    )
    return Summary(text, data)


def _live_lines(stats: Any) -> list[str]:
    from twin.viz.live import summary_lines

    return summary_lines(stats)


def _open_live(target: Any, servers: list[TwinServer], params: RobotParams, world: Any,
               start: tuple[float, float, float]) -> tuple[Any, Any]:  # fmt: skip
    """``--live``: the stream (started before the physics) and the poller of the served states."""
    from twin.viz.live import (
        LiveSetup,
        LiveStream,
        ServedPoller,
        _Source,
        announce,
        start_target,
        world_table,
    )

    endpoint = start_target(target)
    names = [""] if len(servers) == 1 else [f"robot{i}" for i in range(len(servers))]
    reach = 2.0  # [m] of floor around the start without a world
    floor = [(start[0] - reach, start[1] - reach), (start[0] + reach, start[1] + reach)]
    if world is not None:
        x_lo, y_lo, x_hi, y_hi = world.bounds
        floor = [(x_lo, y_lo), (x_hi, y_hi)]
    from twin.viz.team import team_colors

    colors = team_colors(names) if len(names) > 1 else {}  # one robot: the recording's colours per kind
    sources = [_Source(n, list(ServedPoller.COLUMNS), color=colors.get(n)) for n in names]
    setup = LiveSetup(sources, params, world_table(world), floor, recording_id="serve")
    stream = LiveStream(endpoint, setup)
    announce(endpoint, "twin serve")
    return stream, ServedPoller(stream, servers, names)


ROBOT_START_TIMEOUT = 120.0
"""Seconds a robot's process may take to import and listen (a loaded machine)."""


def _child_argv(args: argparse.Namespace, port: int, duration: float | None) -> list[str]:
    """``twin serve`` options of one robot's process: the parent's, one robot on ``port``."""
    argv = [sys.executable, "-m", "twin.cli", "serve", "--json", "--robots", "1", "--host", args.host,
            "--port", str(port), "--time-factor", repr(float(args.time_factor)),
            "--wheel-radius-scale", repr(float(args.wheel_radius_scale)),
            "--start", *(repr(float(v)) for v in args.start)]  # fmt: skip
    for opt, v in (("--profile", args.profile), ("--world", args.world),
                   ("--floor-friction", args.floor_friction), ("--roller-friction", args.roller_friction),
                   ("--duration", duration)):  # fmt: skip
        if v is not None:
            argv += [opt, v if isinstance(v, str) else repr(float(v))]
    for f in getattr(args, "fault", []) or []:
        argv += ["--fault", f]
    for item in getattr(args, "set", []) or []:
        argv += ["--set", item]
    if args.laser:
        argv.append("--laser")
    return argv


def _serve_processes(args: argparse.Namespace, out: Any, duration: float | None) -> Summary:
    """``--robots N``: one ``twin serve`` process per robot (separate worlds, one port each); this process
    starts them, prints their URLs, stops them together (Ctrl-C, SIGTERM or ``--duration``) and sums up
    their summaries."""
    procs: list[subprocess.Popen] = []
    urls: list[str] = []

    def _terminate(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    # the robots are in sessions of their own, so a closed terminal (SIGHUP) reaches only this process:
    # it stops them like SIGTERM does
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _terminate) for sig in (signal.SIGTERM, signal.SIGHUP)}
    interrupted = False
    errors: list[str] = []
    try:
        try:
            for i in range(args.robots):
                port = args.port + i if args.port else 0
                # each in a session of its own: where the kernel shares CPU time out by session (autogroup,
                # as desktop Linux does) a robot's clients then eat only that robot's share
                procs.append(subprocess.Popen(_child_argv(args, port, duration), stdin=subprocess.DEVNULL,
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                              start_new_session=True, preexec_fn=_die_with_parent))
            for i, proc in enumerate(procs):  # fmt: skip
                urls.append(_child_url(proc, i))
            for i, proc in enumerate(procs):
                threading.Thread(target=_drain, args=(proc.stderr, errors, i), daemon=True).start()
            print(f"twin serve: serving {args.robots} twins, each in its own process, on {', '.join(urls)} "
                  "(Ctrl-C to stop)", file=out, flush=True)  # fmt: skip
            while any(p.poll() is None for p in procs):
                time.sleep(0.1)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
        summaries = []
        for i, p in enumerate(procs):
            try:
                text, _ = p.communicate(timeout=30)
                summaries.append(json.loads(text))
            except (subprocess.TimeoutExpired, json.JSONDecodeError, ValueError):
                p.kill()
                p.communicate()
                why = " ".join(errors[-3:]) or f"exit code {p.returncode}"
                raise ConfigError(f"robot {i}'s process ended without a summary: {why}") from None
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    stat_keys = RealTimeStats.__dataclass_fields__
    robots = [{k: v for k, v in d.items() if k in stat_keys} for d in summaries]
    first = summaries[0]
    data = {**first, "url": urls[0], "urls": urls, "interrupted": interrupted, "robots": robots,
            "processes": [p.pid for p in procs]}  # fmt: skip
    lines = [f"twin serve: {args.robots} twins stopped, each served from its own process"]
    for i, (u, r) in enumerate(zip(urls, robots, strict=True)):
        lines.append(
            f"  robot {i} {u}: {r['wall_time']:.2f} s wall, {r['sim_time']:.2f} s simulated; lag p99 "
            f"{r['lag_p99'] * 1e3:.2f} ms, max {r['max_lag'] * 1e3:.2f} ms, {r['late_steps']} late steps; "
            f"{r['requests']} requests, {r['commands']} commands, {r['watchdog_stops']} watchdog stops"
        )
    return Summary("\n".join(lines), data)


def _die_with_parent() -> None:
    """In a robot's process before it starts (Linux): SIGTERM when this process ends, even by SIGKILL."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the robots stop with --duration or by hand
        pass


def _child_url(proc: subprocess.Popen, i: int) -> str:
    """The URL a robot's process prints when it listens."""
    deadline = time.monotonic() + ROBOT_START_TIMEOUT
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        if " on http://" in line:
            return line.split(" on ")[1].split()[0].rstrip(",")
        if "WARNING" not in line and line.strip():  # (this process printed the warning already)
            raise ConfigError(f"robot {i}'s process: {line.strip()}")
    proc.wait(timeout=5)
    try:  # with --json the process says why on stdout
        why = json.loads(proc.stdout.read())["error"]
    except (ValueError, KeyError, TypeError):
        why = f"exit code {proc.returncode}"
    raise ConfigError(f"robot {i}'s process did not start: {why}")


def _drain(stream: Any, errors: list[str], i: int) -> None:
    for line in stream:
        if line.strip():
            errors.append(f"robot {i}: {line.strip()}")
