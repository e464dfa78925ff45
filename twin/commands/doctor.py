"""``twin doctor``: is this machine ready for the twin? One line per check, ``--json`` one object.

- versions: Python, twin and the stack (MuJoCo, NumPy, SciPy, OSQP, rerun-sdk, shapely, pyarrow,
  matplotlib, Pillow; dask, distributed, OpenCV when installed), each against the range the installed
  twin declares (`importlib.metadata`), as the modules report themselves once imported;
- offscreen rendering (``/cam0``): one small frame of the twin's scene from the robot's camera, rendered
  in a child process with the ``MUJOCO_GL`` in effect, or ``egl`` when it is unset (MuJoCo fixes its GL
  backend at import); on failure it says what to install;
- the rerun viewer: the ``rerun`` binary installed with rerun-sdk runs and matches the SDK's version,
  whether a native window could open here (a display, the native viewer built in) or else the web
  viewer can be served (``twin view RUN --web``); no window is opened;
- the real-time factor: a short rollout of the twin (`twin.robot.sim.Twin`, 10 ms control periods), simulated
  time over wall time.

Every check is essential (exit code 1 when one fails, naming it): a missing or out-of-range package, no
offscreen rendering, no viewer at all, a twin slower than real time (``twin serve`` could not keep it).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from twin._validate import in_range
from twin.cli import Summary, _version

STACK = (
    ("mujoco", "mujoco", "mujoco"),
    ("numpy", "numpy", "numpy"),
    ("scipy", "scipy", "scipy"),
    ("osqp", "osqp", "osqp"),
    ("rerun-sdk", "rerun", "rerun-sdk"),
    ("shapely", "shapely", "shapely"),
    ("pyarrow", "pyarrow", "pyarrow"),
    ("matplotlib", "matplotlib", "matplotlib"),
    ("pillow", "PIL", "pillow"),
)
"""Required packages: (name shown, module imported, distribution whose declared range applies)."""
OPTIONAL = (
    ("dask", "dask", "dask"),
    ("distributed", "distributed", "distributed"),
    ("opencv", "cv2", "opencv-python"),
)
"""Packages used when installed (``twin sweep --dask``; OpenCV by nothing in twin, reported for users)."""
DURATION_RANGE = (0.1, 60.0)
"""Simulated seconds the real-time rollout may take, ``--duration``."""
RENDER_TIMEOUT = 120.0
"""Seconds the rendering child may take (imports, model, GL context, one frame) on a loaded machine."""
VIEWER_TIMEOUT = 30.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--duration",
        type=float,
        default=2.0,
        help="simulated seconds of the real-time rollout, {:g}..{:g} (default 2)".format(*DURATION_RANGE),
    )


def _declared() -> dict[str, Any]:
    """The installed twin's requirements by distribution name (packaging's `Requirement`s)."""
    try:
        from importlib.metadata import PackageNotFoundError, requires

        from packaging.requirements import Requirement
    except ImportError:  # no packaging: versions are reported without their ranges
        return {}
    try:
        reqs = requires("twin") or []
    except PackageNotFoundError:  # a source tree that was never installed
        return {}
    out: dict[str, Any] = {}
    for text in reqs:
        r = Requirement(text)
        out.setdefault(r.name.lower(), r)
        for extra in r.extras:  # dask[distributed]: distributed comes with dask's range
            out.setdefault(extra.lower(), None)
    return out


def _package(name: str, module: str, dist: str, declared: dict[str, Any], essential: bool) -> dict[str, Any]:
    info: dict[str, Any] = {"version": None, "required": None, "essential": essential, "problem": None}
    req = declared.get(dist)
    if req is not None and str(req.specifier):
        info["required"] = str(req.specifier)
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        if essential:
            info["problem"] = f"{name} is not installed ({e}); pip install -e . installs it"
        return info
    except Exception as e:  # a broken install: importing it fails for another reason
        info["problem"] = f"{name} fails to import: {type(e).__name__}: {e}"
        return info
    v = getattr(mod, "__version__", None)
    if v is None:
        from importlib.metadata import version

        v = version(dist)
    info["version"] = str(v)
    if req is not None and info["required"] and not req.specifier.contains(info["version"], prereleases=True):
        info["problem"] = f"{name} {info['version']} is outside twin's range {info['required']}"
    return info


def check_versions() -> dict[str, Any]:
    declared = _declared()
    base = {"required": None, "essential": True, "problem": None}
    packages: dict[str, dict[str, Any]] = {
        "python": {"version": platform.python_version(), **base},
        "twin": {"version": _version(), **base},
    }
    for name, module, dist in STACK:
        packages[name] = _package(name, module, dist, declared, essential=True)
    for name, module, dist in OPTIONAL:
        packages[name] = _package(name, module, dist, declared, essential=False)
    problems = [p["problem"] for p in packages.values() if p["problem"]]
    shown = []
    for name, p in packages.items():
        if p["version"] is not None:
            shown.append(f"{name} {p['version']}")
        elif p["essential"] or p["problem"]:
            shown.append(f"{name} MISSING")
    missing = [n for n, p in packages.items() if not p["essential"] and p["version"] is None]
    text = ", ".join(shown) + (f"; not installed (optional): {', '.join(missing)}" if missing else "")
    if problems:
        text += "; " + "; ".join(problems)
    return {"ok": not problems, "message": text, "packages": packages, "problems": problems}


def check_render() -> dict[str, Any]:
    """One small frame from the robot's camera, rendered in a child process (`twin.robot.camera.selftest`)."""
    import twin

    env = dict(os.environ)
    in_effect = env.get("MUJOCO_GL", "").strip()
    env["MUJOCO_GL"] = in_effect or "egl"
    root = str(Path(twin.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    code = "import json; from twin.robot.camera import selftest; print(json.dumps(selftest()))"
    try:
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              timeout=RENDER_TIMEOUT)  # fmt: skip
    except subprocess.TimeoutExpired:
        res: dict[str, Any] = {"ok": False, "error": f"no frame within {RENDER_TIMEOUT:g} s"}
    else:
        lines = proc.stdout.strip().splitlines()
        try:
            res = json.loads(lines[-1])
        except (IndexError, json.JSONDecodeError):
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1][:300]
            res = {"ok": False, "error": f"the rendering process failed (exit {proc.returncode}): {tail}"}
    res["backend"] = env["MUJOCO_GL"]
    res["mujoco_gl_set"] = bool(in_effect)
    if res.get("ok"):
        how = f"MUJOCO_GL={env['MUJOCO_GL']}"
        how += "" if in_effect else " (unset here: export MUJOCO_GL=egl for twin serve's /cam0)"
        gpu = f", {res['renderer']}" if res.get("renderer") else ""
        res["message"] = f"ok: {how}{gpu}, first frame in {res.get('seconds', math.nan):.2f} s"
    else:
        from twin.robot.camera import GL_HINT

        err = res.get("error", "unknown error")
        hint = "" if GL_HINT in err else f"; {GL_HINT}"
        res["message"] = f"FAILED with MUJOCO_GL={env['MUJOCO_GL']}: {err}{hint}"
    return res


def check_viewer() -> dict[str, Any]:
    """Whether the rerun viewer can show a recording here: natively or in a browser (nothing is opened)."""
    from twin.viz.viewer import display_problem, rerun_executable

    exe = rerun_executable()
    res: dict[str, Any] = {"command": exe, "version": None, "native": False, "web": False, "display": None}
    try:
        import rerun

        sdk = str(rerun.__version__)
    except Exception as e:
        return {**res, "ok": False, "message": f"FAILED: rerun-sdk does not import ({type(e).__name__}: {e})"}
    try:
        proc = subprocess.run([*exe, "--version"], capture_output=True, text=True, timeout=VIEWER_TIMEOUT,
                              stdin=subprocess.DEVNULL)  # fmt: skip
        out = proc.stdout.strip()
    except (OSError, subprocess.TimeoutExpired) as e:
        return {**res, "ok": False, "message": f"FAILED: the rerun binary {' '.join(exe)} does not run ({e})"}
    m = re.match(r"rerun(?:-cli)?\s+(\S+)\s*(?:\(([^)]*)\))?", out)
    if proc.returncode != 0 or m is None:
        tail = (proc.stderr.strip().splitlines() or [out or "no output"])[-1][:200]
        return {**res, "ok": False, "message": f"FAILED: {' '.join(exe)} --version: {tail}"}
    features = set((m.group(2) or "").split())
    res["version"] = m.group(1)
    res["display"] = display_problem()
    res["native"] = "native_viewer" in features and res["display"] is None
    res["web"] = "web_viewer" in features
    where = f"rerun {res['version']} ({exe[-1] if len(exe) == 1 else ' '.join(exe)})"
    if res["version"] != sdk:
        res["ok"] = False
        res["message"] = f"FAILED: {where} differs from rerun-sdk {sdk}: it cannot read the SDK's recordings"
        return res
    res["ok"] = res["native"] or res["web"]
    if res["native"]:
        how = "a window can open (twin view RUN)" + ("; --web serves a browser" if res["web"] else "")
    elif res["web"]:
        why = res["display"] or "the binary has no native viewer"
        how = f"{why}, so no window here; twin view RUN --web serves it to a browser on 127.0.0.1"
    else:
        how = f"no window ({res['display'] or 'no native viewer built in'}) and no web viewer built in"
    res["message"] = f"{'ok' if res['ok'] else 'FAILED'}: {where}: {how}"
    return res


def check_realtime(duration: float) -> dict[str, Any]:
    """Simulated over wall time of the twin driven at a constant twist (physics and its Python layer)."""
    import numpy as np

    from twin.robot.sim import Twin

    twin = Twin()
    twin.reset((0.0, 0.0, 0.0))
    twist = np.array([0.3, 0.1, 0.5])  # a drive that rolls every wheel: contacts, rollers, motors at work
    for _ in range(5):  # warm-up: first calls allocate
        twin.step_twist(twist)
    n = max(1, round(duration / twin.control_period))
    t0 = time.perf_counter()
    for _ in range(n):
        twin.step_twist(twist)
    wall = time.perf_counter() - t0
    simulated = n * twin.control_period
    factor = simulated / wall if wall > 0 else math.inf
    ok = math.isfinite(factor) and factor >= 1.0
    line = (f"{simulated:g} s simulated in {wall:.3f} s wall: {factor:.1f}× real time "
            f"({n} periods of {twin.control_period * 1e3:g} ms, "
            f"{n * twin.n_substeps} physics steps)")  # fmt: skip
    if not ok:
        line = f"FAILED: {line}; slower than real time, twin serve and twin mirror cannot keep up"
    return {"ok": ok, "factor": factor, "simulated": simulated, "wall": wall,
            "steps": n * twin.n_substeps, "message": ("ok: " if ok else "") + line}  # fmt: skip


NAMES = {"versions": "versions", "render": "offscreen rendering", "viewer": "rerun viewer",
         "realtime": "real-time factor"}  # fmt: skip


def run(args: argparse.Namespace) -> Summary:
    duration = in_range("--duration", args.duration, *DURATION_RANGE)
    checks = {
        "versions": check_versions(),
        "render": check_render(),
        "viewer": check_viewer(),
        "realtime": check_realtime(duration),
    }
    failed = [k for k, c in checks.items() if not c["ok"]]
    names = ", ".join(NAMES[k] for k in failed)
    head = (
        f"twin doctor: all {len(checks)} checks pass"
        if not failed
        else f"twin doctor: {len(failed)} of {len(checks)} checks FAILED: {names}"
    )
    width = max(len(n) for n in NAMES.values())
    lines = [head, *(f"  {NAMES[k]:<{width}}  {c['message']}" for k, c in checks.items())]
    versions = {n: p["version"] for n, p in checks["versions"]["packages"].items()}
    data = {"ok": not failed, "failed": failed, "versions": versions, "render": checks["render"]["ok"],
            "realtime_factor": checks["realtime"]["factor"], "checks": checks}  # fmt: skip
    return Summary("\n".join(lines), data, exit_code=1 if failed else 0)
