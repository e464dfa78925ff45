"""Run-time wheel faults and perturbations on the served twin: the ``/twin/fault`` hook of ``twin serve``.

`wheel_fault_hook` is a `twin.hardware.server.TwinServer` ``fault_hook``; the server calls it between
physics steps (with the twin's step lock held), so a change never races a MuJoCo step. Bodies
(``wheel`` is 1, 2 or 3, as the robot numbers its motors):

    {"kind": "locked", "wheel": w}                 the wheel brakes (`twin.robot.sim.Twin.set_fault`)
    {"kind": "free", "wheel": w}                   no motor torque, the wheel rolls
    {"kind": "weak", "wheel": w, "value": F}       torque limit × F, F in (0, 1)
    {"kind": "worn", "wheel": w, "value": F}       rolling radius − F × radius, F in (0, 0.5)
    {"kind": "perturb", "wheel": w, "radius_scale": s, "roller_friction": mu, "torque_limit": T, "kv": k}
                                                   any of the four (`twin.params.WheelParams`, same ranges)
    {"kind": "clear"} or {"kind": "clear", "wheel": w}
                                                   heal the wheel(s) and undo their perturbations: the
                                                   served robot as it started (its profile)

Sensor faults (`twin.faults.kinds.SENSOR_KINDS`: encoder_stuck, encoder_noise, gyro_bias, ir_dead) go to
the served drive's wheel PID and readings (`twin.robot.plants.TwinRobot.set_sensor_fault`).

Every answer is the new state: ``{"kind", "wheel", "faults": [3 × {locked, free, weak, worn}], "wheels":
[3 × {radius_scale, roller_friction, torque_limit, kv}]}``. A bad body is a `ConfigError` (the server
answers 400 with it) naming the field and its valid range.

`scheduled_faults` turns ``--fault KIND[=VALUE]:WHEEL@T`` specs (`twin.faults.kinds.parse_fault`) into
(T, body) pairs for `TwinServer.schedule_fault`.
"""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any

from twin.errors import ConfigError
from twin.faults.kinds import SENSOR_KINDS, VALUE_RANGES, WHEEL_KINDS, check_fault, parse_fault
from twin.hardware.protocol import MAX_SERVE_TIME
from twin.params import WheelParams

PERTURB_FIELDS = tuple(f.name for f in fields(WheelParams))
"""Wheel parameters ``perturb`` changes: radius_scale, roller_friction, torque_limit, kv."""
HOOK_KINDS = (*WHEEL_KINDS, "perturb", "clear", *SENSOR_KINDS)
"""The ``/twin/fault`` kinds this hook serves (sensor kinds only on a drive that models them)."""
WHERE = "/twin/fault"


def _wheel(body: dict[str, Any], optional: bool = False) -> int | None:
    w = body.get("wheel")
    if w is None and optional:
        return None
    if isinstance(w, bool) or not isinstance(w, int) or w not in (1, 2, 3):
        what = "takes a wheel 1, 2 or 3 (or none)" if optional else "needs a wheel 1, 2 or 3"
        raise ConfigError(f"{WHERE}: {body['kind']} {what}, got {w!r}")
    return w


def _keys(body: dict[str, Any], allowed: tuple[str, ...]) -> None:
    extra = sorted(set(body) - set(allowed))
    if extra:
        raise ConfigError(
            f"{WHERE}: {body['kind']} takes {', '.join(allowed[1:]) or 'nothing else'}; "
            f"unknown key(s) {', '.join(extra)}"
        )


def validate(body: Any) -> dict[str, Any]:
    """``body`` checked against the bodies in the module docstring (ConfigError naming the field)."""
    if not isinstance(body, dict) or not isinstance(body.get("kind"), str):
        raise ConfigError(f'{WHERE} body must be an object with a "kind", got {body!r}')
    kind = body["kind"]
    if kind not in HOOK_KINDS:
        raise ConfigError(f"{WHERE}: unknown fault kind {kind!r}; valid: {', '.join(HOOK_KINDS)}")
    if kind == "clear":
        _keys(body, ("kind", "wheel"))
        _wheel(body, optional=True)
        return dict(body)
    if kind == "perturb":
        _keys(body, ("kind", "wheel", *PERTURB_FIELDS))
        _wheel(body)
        given = {k: body[k] for k in PERTURB_FIELDS if k in body}
        if not given:
            raise ConfigError(f"{WHERE}: perturb needs at least one of {', '.join(PERTURB_FIELDS)}")
        for k, v in given.items():
            if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{WHERE}.{k} must be a number, got {v!r}")
        WheelParams.from_dict(given, path=WHERE)  # ranges, in the message as "/twin/fault.kv must be ..."
        return dict(body)
    takes_value = kind in VALUE_RANGES
    _keys(body, ("kind", "wheel", "value") if takes_value else ("kind", "wheel"))
    if kind in SENSOR_KINDS:
        v = body.get("value")
        check_fault(kind, body.get("wheel"), 0.0, v, WHERE)
        return dict(body)
    w = _wheel(body)
    v = body.get("value")
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
        raise ConfigError(f'{WHERE}: "value" must be a number, got {v!r}')
    check_fault(kind, w, 0.0, None if v is None else float(v), WHERE)
    return dict(body)


def state(server: Any) -> dict[str, Any]:
    """The served twin's wheel faults and wheel parameters now."""
    tw = server.twin
    return {
        "faults": [asdict(f) for f in tw.faults()],
        "wheels": [asdict(tw.wheel(i)) for i in range(3)],
    }


def wheel_fault_hook(server: Any, body: dict[str, Any]) -> dict[str, Any]:
    """Apply one ``/twin/fault`` body (module docstring) to ``server``'s twin; called between steps."""
    body = validate(body)
    tw = server.twin
    kind = body["kind"]
    w = body.get("wheel")
    if kind == "clear":
        i = None if w is None else w - 1
        tw.clear_faults(i)
        tw.restore_wheel(i)
        if w is None:
            server.drive.clear_sensor_faults()
    elif kind in SENSOR_KINDS:
        v = body.get("value")
        server.drive.set_sensor_fault(kind, None if w is None else w - 1, None if v is None else float(v))
    elif kind == "perturb":
        tw.set_wheel(w - 1, **{k: float(body[k]) for k in PERTURB_FIELDS if k in body})
    else:
        v = body.get("value")
        tw.set_fault(w - 1, kind, None if v is None else float(v))
    return {"kind": kind, "wheel": w, **state(server)}


MAX_ONSET = MAX_SERVE_TIME
"""Latest onset T of a scheduled fault in [s] of simulated time: the longest ``twin serve``."""


def scheduled_faults(specs: list[str]) -> list[tuple[float, dict[str, Any]]]:
    """``--fault KIND[=VALUE][:WHEEL]@T`` options as (T [s], ``/twin/fault`` body) pairs, onset order:
    wheel and sensor faults alike; T in [0, `MAX_ONSET`]."""
    out = []
    for text in specs:
        f = parse_fault(text)
        if not 0.0 <= f["t"] <= MAX_ONSET:
            raise ConfigError(f"--fault {text!r}: onset T must be in [0, {MAX_ONSET:g}] s, got {f['t']:g}")
        body = {"kind": f["kind"]}
        if "wheel" in f:
            body["wheel"] = f["wheel"]
        if "value" in f:
            body["value"] = f["value"]
        out.append((float(f["t"]), validate(body)))
    return sorted(out, key=lambda tb: tb[0])
