"""The ``twin`` command line: one subcommand per module in ``twin/commands``.

`COMMANDS` names each command, its module and its one-line help; a command module defines
``add_arguments(parser)`` and ``run(args) -> Summary``. Only the module of the command given is imported
(``twin --help`` imports none), so start-up stays fast; a module imports its heavy layers (MuJoCo, OSQP,
rerun, matplotlib) inside ``run``. `main` adds ``--json`` to every command, prints the summary (human
text, or one JSON object on stdout), and turns the package's errors into a one-line message and exit
code 2, never a traceback. SIGTERM ends a command as Ctrl-C does (`twin.interrupts`): exit code 130
after Ctrl-C, 143 after SIGTERM.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from dataclasses import dataclass, field
from typing import Any

from twin.errors import TwinError
from twin.serialize import jsonable

COMMANDS = {
    "drive": "open-loop drive of the physical twin at a constant twist; prints truth vs odometry",
    "run": "run the paper's control stack (MPC -> J -> wheel PID) in closed loop; prints MSE vs the paper",
    "identify-motor": "identify the wheel loop (1000 rpm step, 10 ms samples, K/(τs+1) fit), paper §3.1.2",
    "view": "open a saved run's rerun recording (run.rrd) in the rerun viewer",
    "serve": "serve the twin over the Robotino REST API (omnidrive, odometry, bumper, ...) in real time",
    "mirror": "run the control stack on the robot at --robot URL, an in-process twin on the same commands",
    "sweep": "many seeded runs over axes of the config (grid or random), on worker processes or Dask",
    "compare": "twin-vs-real metrics (RMSE, max deviation, final error, drift per metre, lag) with figures",
    "calibrate": "fit the twin to recorded drives (mirror runs or log CSVs); writes a profile TOML",
    "export-urdf": "write the robot model as URDF (links, continuous joints, inertias, geometry)",
    "faults": "fault campaign: inject, diagnose, tolerate (kind x wheel x onset x seed); table and figure",
    "doctor": "check this machine: the stack's versions, offscreen rendering, rerun viewer, real-time factor",
}
"""Command name → one-line help; the module is ``twin.commands.<name with - as _>``."""


@dataclass
class Summary:
    """What a command reports: ``text`` for people, ``data`` for ``--json``; ``exit_code`` for the shell."""

    text: str
    data: dict[str, Any] = field(default_factory=dict)
    exit_code: int = 0


def _version() -> str:
    from twin.version import installed_version

    return installed_version()


def command_module(name: str) -> Any:
    """The module of the command called ``name``."""
    return importlib.import_module("twin.commands." + name.replace("-", "_"))


def build_parser(only: str | None = None) -> tuple[argparse.ArgumentParser, dict[str, Any]]:
    """The argument parser and the command modules by name; with ``only``, just that command's
    arguments are added (and its module imported)."""
    parser = argparse.ArgumentParser(prog="twin", description="Robotino 4 digital twin")
    parser.add_argument("--version", action="version", version=f"twin {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or name == only:
            mod = command_module(name)
            mod.add_arguments(p)
            p.add_argument(
                "--json", action="store_true", help="print the summary as one JSON object on stdout"
            )
            modules[name] = mod
    return parser, modules


SIGPIPE_EXIT = 141
"""Exit code when stdout's reader went away (``twin run --keys | head``): 128 + SIGPIPE, as a shell tool."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``twin`` console script; returns the exit code (`SIGPIPE_EXIT`, no traceback,
    when the reader of stdout closed it early)."""
    try:
        return _main(argv)
    except BrokenPipeError:
        # later writes (and the interpreter's flush at exit) go nowhere instead of raising again
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):  # stdout is not a file descriptor (captured in-process)
            pass
        return SIGPIPE_EXIT


def _main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser, modules = build_parser(only=first if first in COMMANDS else "")
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    from twin.interrupts import exit_code, signal_name, terminate_as_interrupt

    try:
        with terminate_as_interrupt():
            summary = modules[args.command].run(args)
    except TwinError as e:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(e)}))
        else:
            print(f"twin {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        if getattr(args, "json", False):
            print(json.dumps({"interrupted": True, "signal": signal_name(e)}))
        print(f"twin {args.command}: interrupted ({signal_name(e)})", file=sys.stderr)
        return exit_code(e)
    if args.json:
        print(json.dumps(jsonable(summary.data)), flush=True)
    else:
        print(summary.text, flush=True)
    return summary.exit_code


if __name__ == "__main__":
    sys.exit(main())
