"""The experiment configuration: the paper's defaults, every field's TOML round trip and bad-value error
(naming its dotted path), precedence defaults < TOML < overrides, cross-field rules."""

import dataclasses
import math
import tomllib

import pytest

from twin.errors import ConfigError
from twin.experiments.config import PAPER_X0, ExperimentConfig, load_toml, resolve
from twin.schema import Section, Spec


def _fields(cls, prefix=""):
    """(dotted key, Spec) of every leaf field, list sections as their first item."""
    for f in dataclasses.fields(cls):
        spec: Spec = f.metadata["spec"]
        key = f"{prefix}{f.name}"
        if spec.kind == "section":
            yield from _fields(spec.cls, key + ".")
        elif spec.kind == "sections":
            yield from _fields(spec.cls, key + "[0].")
        else:
            yield key, spec, f.default


def _container(key):
    """Overrides that make the list item of ``key`` exist (robot.wheels needs all three)."""
    if key.startswith("robot.wheels[0]."):
        return {"robot.wheels": [{}, {}, {}]}
    if key.startswith("world.obstacles[0]."):
        return {"world.obstacles": [{}]}
    return {}


def _valid_other(spec, default):
    """A valid value different from the default."""
    if spec.kind == "choice":
        return next(c for c in spec.choices if c != default)
    if spec.kind == "bool":
        return not default
    if spec.kind == "table":
        return {"period": 50.0}
    if spec.kind == "vector":
        lo = spec.lo if spec.lo is not None else -1.0
        hi = spec.hi if spec.hi is not None else 2.0
        v = lo + 0.37 * (min(hi, lo + 10.0) - lo)
        return [v] * (spec.size or 2)
    lo = spec.lo if spec.lo is not None else 0.0
    hi = spec.hi if spec.hi is not None else lo + 10.0
    v = lo + 0.37 * (min(hi, lo + 10.0) - lo)
    return (
        round(v)
        if spec.kind == "int" and round(v) != default
        else (v if spec.kind == "float" else round(v) + 1)
    )


def _bad(spec):
    if spec.kind == "choice":
        return "no-such-choice"
    if spec.kind == "bool":
        return "yes"
    if spec.kind == "table":
        return 3
    if spec.kind == "vector":
        return [1.0] * ((spec.size or 2) + 1) if spec.size else "x"
    if spec.hi is not None:
        return spec.hi + 1.0 if spec.kind == "float" else int(spec.hi) + 1
    if spec.lo is not None:
        return spec.lo - 1.0 if spec.kind == "float" else int(spec.lo) - 1
    return "not a number"


FIELDS = list(_fields(ExperimentConfig))
# fields whose valid values depend on others (checked in their own tests below)
_LINKED = {
    "controller.ts",
    "pid.period",
    "controller.x_min",
    "controller.x_max",
    "run.duration",
    "controller.q",
    # a fault's kind, wheel and value are valid only together (tests/test_faults.py)
    "faults[0].kind",
    "faults[0].t",
    "faults[0].value",
    # a string of its own forms (tests/test_energy.py::test_r_schedule_forms_and_bad_input)
    "controller.r_schedule",
}


def test_every_field_is_declared_with_a_spec():
    keys = [k for k, _, _ in FIELDS]
    assert len(keys) == len(set(keys)) and len(keys) >= 40
    assert {"controller.horizon", "robot.wheels[0].torque_limit", "estimator.noise", "run.seed"} <= set(keys)


@pytest.mark.parametrize(
    ("key", "spec", "default"),
    [f for f in FIELDS if f[0] not in _LINKED],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_field_round_trips_through_toml(key, spec, default):
    value = _valid_other(spec, default)
    cfg = ExperimentConfig().with_overrides(_container(key) | {key: value})
    again = ExperimentConfig.from_dict(tomllib.loads(cfg.to_toml()))
    assert again == cfg
    assert again.to_dict() != ExperimentConfig().to_dict()  # the changed value survived


@pytest.mark.parametrize(("key", "spec", "default"), FIELDS, ids=lambda v: v if isinstance(v, str) else "")
def test_bad_value_names_the_dotted_path(key, spec, default):
    with pytest.raises(ConfigError) as e:
        ExperimentConfig().with_overrides(_container(key) | {key: _bad(spec)})
    msg = str(e.value)
    assert msg.startswith(key) and "\n" not in msg, msg


def test_defaults_are_the_papers_scenario():
    c = ExperimentConfig()
    assert (c.controller.kind, c.robot.plant, c.reference.kind) == ("lpv", "twin", "lemniscate")
    assert (c.controller.ts, c.controller.horizon, c.pid_period) == (0.5, 5, pytest.approx(0.05))
    assert c.controller.q == (1, 1, 1) and c.controller.r == (0, 0, 0)
    assert c.controller.u_max == (0.5,) * 3 and c.controller.u_min == (-0.5,) * 3
    assert c.controller.du_max == (0.25,) * 3 and c.controller.du_min == (-0.25,) * 3
    assert c.controller.x_min == (0, 0) and c.controller.x_max == (5, 2)
    assert c.estimator.noise == 1.0 and c.estimator.source == "truth"
    assert PAPER_X0 == (2.4, 1.0, 0.6747)


def test_toml_overrides_defaults_and_overrides_win(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('[controller]\nkind = "nominal"\nhorizon = 7\nts = 1.0\n[reference.params]\nperiod = 60.0\n')
    c = resolve(f, {"controller.horizon": 3, "run.seed": None, "reference.params.heading": "path"})
    assert c.controller.kind == "nominal" and c.controller.ts == 1.0  # from the file
    assert c.controller.horizon == 3  # the override wins
    assert c.run.seed == 0  # None = not given: the default stays
    assert c.reference.params == {"period": 60.0, "heading": "path"}  # tables merge


def test_unknown_keys_name_their_path_and_the_valid_ones(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[controller]\nhorizn = 6\n")
    with pytest.raises(
        ConfigError,
        match=r"^bad.toml: unknown key controller\.horizn \(did you mean controller\.horizon\?\); "
        r"valid keys in controller: ts, horizon",
    ):
        resolve(f)
    with pytest.raises(ConfigError, match=r"^unknown key mpc; valid keys: robot, world"):
        resolve(None, {"mpc": {}})
    with pytest.raises(ConfigError, match=r"^unknown key robot\.wheels\[1\]\.radius "
        r"\(did you mean robot\.wheels\[1\]\.radius_scale\?\); valid keys in robot"):
        resolve(None, {"robot.wheels": [{}, {"radius": 1.0}, {}]})


def test_toml_syntax_error_and_missing_file(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("[controller]\nhorizon = = 5\n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_toml(f)
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"controller.ts": 0.52, "pid.period": 0.05},
            r"^controller.ts = 0.52 s must be an integer multiple of pid.period",
        ),
        (
            {"pid.period": 0.051, "controller.ts": 0.51},
            r"^pid.period = 0.051 s must be an integer multiple of the physics",
        ),
        ({"controller.ts": 0.25}, r"^pid.period = 0.025 s .* \(pid.period defaults to controller.ts / 10\)"),
        ({"controller.ts": math.nan}, r"^controller.ts must be a number in \(0, 10\] s, got nan"),
        ({"controller.ts": 1e6}, r"^controller.ts must be a number in \(0, 10\] s"),
        ({"controller.horizon": 10**9}, r"^controller.horizon must be an integer in \[1, 200\]"),
        ({"controller.horizon": 2.5}, r"^controller.horizon must be an integer"),
        ({"controller.x_min": (0.0, 3.0)}, r"^controller.x_min\[1\] must be < controller.x_max\[1\]"),
        ({"controller.q": (0, 0, 0)}, r"^controller.q must have at least one weight > 0"),
        ({"controller.ts": 4.0, "pid.period": 0.002}, r"^controller.ts / pid.period must be <= 1000"),
        ({"run.duration": 0.2}, r"^run.duration must be >= controller.ts"),
        ({"run.duration": 1e6}, r"^run.duration must be a number in \(0, 3600\] s"),
        ({"estimator.noise": 1e308}, r"^estimator.noise must be a number in \[0, 100\]"),
        ({"reference.x0": (1.0, math.inf, 0.0)}, r"^reference.x0\[1\] must be a number"),
        ({"robot.wheels": [{}, {}]}, r"^robot.wheels must list no wheel or all three, got 2"),
        ({"controller.kind": "pid"},
         r"^controller.kind must be one of lpv, nominal, robust, nmpc; got 'pid'"),
    ],
)
def test_cross_field_rules_and_limits(changes, message):
    with pytest.raises(ConfigError, match=message):
        ExperimentConfig().with_overrides(changes)


def test_sections_are_frozen_and_validated_on_construction():
    c = ExperimentConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.controller.horizon = 7  # type: ignore[misc]
    assert isinstance(c.controller, Section)
    with pytest.raises(ConfigError, match=r"^controller.horizon must be an integer in \[1, 200\], got 0"):
        c.controller.replace(horizon=0)
