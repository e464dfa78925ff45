"""Run configuration: the paper's defaults, TOML < CLI precedence, validation naming the field."""

import math

import pytest

from twin.config import PAPER_X0, RunConfig, field_names, load_toml, resolve, to_toml
from twin.errors import ConfigError


def test_defaults_are_the_papers_scenario():
    c = RunConfig()
    assert (c.controller, c.plant, c.trajectory) == ("lpv", "twin", "lemniscate")
    assert (c.ts, c.horizon, c.resolved_pid_period) == (0.5, 5, pytest.approx(0.05))
    assert c.q == (1, 1, 1) and c.r == (0, 0, 0)
    assert c.u_max == (0.5,) * 3 and c.u_min == (-0.5,) * 3
    assert c.du_max == (0.25,) * 3 and c.du_min == (-0.25,) * 3
    assert c.x_min == (0, 0) and c.x_max == (5, 2)
    assert c.noise == 1.0 and c.estimate == "truth"
    assert PAPER_X0 == (2.4, 1.0, 0.6747)


def test_toml_overrides_defaults_and_cli_overrides_toml(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('controller = "nominal"\nhorizon = 7\nts = 1.0\n[trajectory_params]\nperiod = 60.0\n')
    c = resolve(f, {"horizon": 3, "seed": None, "trajectory_params": {"heading": "path"}})
    assert c.controller == "nominal" and c.ts == 1.0  # from the file
    assert c.horizon == 3  # the CLI wins
    assert c.seed == 0  # None = not given: the default stays
    assert c.trajectory_params == {"period": 60.0, "heading": "path"}  # tables merge


def test_resolved_config_round_trips_through_toml(tmp_path):
    c = RunConfig(
        controller="nominal", x0=(1.0, 0.5, 0.1), duration=12.5, noise=0.0, trajectory_params={"period": 50.0}
    )
    f = tmp_path / "config.toml"
    f.write_text(to_toml(c.to_dict()))
    assert resolve(f) == c


def test_unknown_toml_key_lists_the_valid_keys(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("horizon = 5\nhorizn = 6\n")
    with pytest.raises(ConfigError) as e:
        load_toml(f)
    msg = str(e.value)
    assert "'horizn'" in msg and "valid keys:" in msg
    assert all(k in msg for k in field_names())


def test_toml_syntax_error_and_missing_file(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("horizon = = 5\n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_toml(f)
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"horizon": 0}, r"^horizon must be an integer >= 1"),
        ({"horizon": 2.5}, r"^horizon must be an integer"),
        ({"ts": 0.52, "pid_period": 0.05}, r"^ts = 0.52 s must be an integer multiple .* pid_period"),
        ({"pid_period": 0.051, "ts": 0.51}, r"^pid_period = 0.051 s must be an integer multiple"),
        ({"ts": math.nan}, r"^ts must be finite"),
        ({"ts": -0.5}, r"^ts must be > 0"),
        ({"u_max": (0.5, 0.0, 0.5)}, r"^u_max\[1\] must be > 0"),
        ({"u_min": (-0.5, -0.5, 0.1)}, r"^u_min\[2\] must be < 0"),
        ({"du_max": (0.25, math.nan, 0.25)}, r"^du_max\[1\] must be finite"),
        ({"u_max": (0.5, 0.5)}, r"^u_max must be a list of 3 numbers"),
        ({"x_min": (0.0, 3.0)}, r"^x_min\[1\] must be < x_max\[1\]"),
        ({"controller": "pid"}, r"^controller must be one of lpv, nominal, robust; got 'pid'"),
        ({"plant": "gazebo"}, r"^plant must be one of twin, kinematic"),
        ({"trajectory": "spiral"}, r"^trajectory must be one of lemniscate, circle, line, waypoints"),
        ({"estimate": "gps"}, r"^estimate must be one of truth, odometry"),
        ({"noise": -1}, r"^noise must be >= 0"),
        ({"seed": -3}, r"^seed must be an integer >= 0"),
        ({"duration": 0}, r"^duration must be > 0"),
        ({"x0": (1.0, math.inf, 0.0)}, r"^x0\[1\] must be finite"),
        ({"q": (0, 0, 0)}, r"^q must have at least one weight > 0"),
    ],
)
def test_bad_values_name_the_field(changes, message):
    with pytest.raises(ConfigError, match=message):
        RunConfig(**changes)


def test_default_pid_period_error_says_where_it_comes_from():
    with pytest.raises(ConfigError, match=r"pid_period = 0.025 s .* defaults to ts / 10; set pid_period"):
        RunConfig(ts=0.25)
    assert RunConfig(ts=0.25, pid_period=0.05).resolved_pid_period == 0.05


def test_unknown_override_is_an_error():
    with pytest.raises(ConfigError, match=r"unknown option 'hp'; valid keys: controller"):
        resolve(None, {"hp": 5})
