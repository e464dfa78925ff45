"""Opening a recording in the rerun viewer: natively where there is a display, in a browser otherwise.

Every server the viewer starts binds to 127.0.0.1 only.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from twin.errors import TwinError

BIND = "127.0.0.1"
SETTLE_S = 3.0
"""How long [s] `open_viewer` watches a new viewer for dying at once (no X server, no GPU)."""


class ViewerUnavailable(TwinError):
    """The viewer cannot open here (no display, or it died at once); the message says what to run instead."""


@dataclass(frozen=True)
class ViewerLaunch:
    """A started viewer: its process id and the command line that started it."""

    pid: int
    command: tuple[str, ...]


def rerun_executable() -> list[str]:
    """The rerun binary installed with rerun-sdk, found as its own launcher finds it.

    Started directly rather than through ``python -m rerun``: that launcher runs the binary as a child, which
    a terminate would orphan (still serving, still holding our pipes).
    """
    if override := os.environ.get("RERUN_CLI_PATH"):
        return [override]
    try:
        import rerun_cli
    except ImportError:
        return [sys.executable, "-m", "rerun"]
    base = Path(rerun_cli.__file__).parent
    candidates = [base / "Rerun.app" / "Contents" / "MacOS" / "Rerun", base / "rerun", base / "rerun.exe"]
    found = next((c for c in candidates if c.is_file()), None)
    return [str(found)] if found is not None else [sys.executable, "-m", "rerun"]


def rerun_command(path: Path, *extra: str) -> list[str]:
    """The command that opens ``path`` with the rerun installed next to this Python, bound to loopback."""
    return [*rerun_executable(), "--bind", BIND, *extra, str(path)]


def shell_hint(path: Path) -> str:
    """What a user types to open ``path`` on a machine with a display (rerun-sdk 0.41 installed)."""
    return f"rerun {shlex.quote(str(Path(path).resolve()))}"


def display_problem() -> str | None:
    """Why a native window cannot open here, or None if it looks possible."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def _error_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.lower().startswith("error")]
    return (errors or lines or ["no output"])[-1][:300]


def open_viewer(path: Path, *, settle: float | None = None) -> ViewerLaunch:
    """Start the native viewer on ``path`` in the background.

    Waits up to ``settle`` [s] (default `SETTLE_S`) to see whether it dies at once (e.g. no X server)
    and raises ViewerUnavailable with the reason and the command to use elsewhere.
    """
    path = Path(path)
    where = path.parent if path.name == "run.rrd" else path
    hint = (
        f"open it on a machine with a display: {shell_hint(path)}  "
        f"(or here, in a browser: twin view {shlex.quote(str(where))} --web)"
    )
    if (why := display_problem()) is not None:
        raise ViewerUnavailable(f"cannot open the rerun viewer: {why}; {hint}")
    cmd = rerun_command(path)
    with tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True
        )
        deadline = time.monotonic() + (SETTLE_S if settle is None else settle)
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                break
            time.sleep(0.05)
        if proc.poll() is not None and proc.returncode != 0:
            err.seek(0)
            why = f"exit code {proc.returncode}: {_error_line(err.read())}"
            raise ViewerUnavailable(f"the rerun viewer exited at once ({why}); {hint}")
    return ViewerLaunch(proc.pid, tuple(cmd))


def serve_web(path: Path, *, port: int = 9090, grpc_port: int = 9877) -> int:
    """Serve ``path`` to a browser at http://127.0.0.1:``port`` until Ctrl-C; returns rerun's exit code."""
    cmd = rerun_command(path, "--serve-web", "--web-viewer-port", str(port), "--port", str(grpc_port))
    url = f"http://{BIND}:{port}/?url=rerun%2Bhttp%3A%2F%2F{BIND}%3A{grpc_port}%2Fproxy"
    tunnel = f"ssh -L {port}:{BIND}:{port} -L {grpc_port}:{BIND}:{grpc_port} <this host>"
    print(f"serving {path} at {url} (loopback only; from elsewhere: {tunnel}); Ctrl-C stops", file=sys.stderr)
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
        return 0
