"""Profiles: a partial experiment configuration (``[robot]``, ``[[robot.wheels]]``, ``[robot.odometry]``,
maybe ``[pid]``) that describes one robot, merged under a command's own options (``--profile``).

Precedence: defaults ← profile ← ``--config FILE.toml`` ← command-line options. Named profiles live in
``twin/assets/profiles/<name>.toml`` (`PROFILES_DIR`); any other path is read as a file.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w

from twin._validate import END_MARK
from twin.errors import ConfigError
from twin.params import RobotParams

PROFILES_DIR = Path(__file__).resolve().parent.parent / "assets" / "profiles"
"""Where the named profiles are (``lab``, ...)."""


def profile_names() -> list[str]:
    """Names of the profiles shipped with the package."""
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def profile_path(name_or_path: str | Path) -> Path:
    """The file of a named profile, or ``name_or_path`` itself if it is a file."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    named = PROFILES_DIR / f"{name_or_path}.toml"
    if named.is_file() and p.suffix == "" and len(p.parts) == 1:
        return named
    raise ConfigError(
        f"profile {str(name_or_path)!r} is neither a file nor a named profile ({', '.join(profile_names())})"
    )


def load_profile(name_or_path: str | Path) -> dict[str, Any]:
    """The plain data of a profile (validated as a partial experiment config)."""
    from twin.experiments.config import ExperimentConfig, load_toml

    path = profile_path(name_or_path)
    data = load_toml(path, "profile")
    try:
        ExperimentConfig.from_dict(data)
    except ConfigError as e:
        raise ConfigError(f"profile {path.name}: {e}") from None
    return data


def resolve_with_profile(
    profile: str | Path | None,
    toml_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    base: Mapping[str, Any] | None = None,
) -> Any:
    """`twin.experiments.config.resolve` with a profile under the TOML file: defaults ← dotted ``base``
    (a command's own defaults) ← profile ← file ← ``overrides`` (None values ignored)."""
    from twin.experiments.config import resolve

    data = None if profile is None else load_profile(profile)
    return resolve(toml_path, overrides, base=base, profile=data)


def robot_of(profile: Mapping[str, Any]) -> tuple[RobotParams, float | None]:
    """The robot parameters and floor friction a profile describes (nominal where it says nothing)."""
    from twin.experiments.config import ExperimentConfig

    cfg = ExperimentConfig.from_dict(dict(profile))
    return cfg.robot.params(), cfg.robot.floor


def robot_config(profile: str | Path | None, config: str | Path | None = None) -> Any:
    """The ``[robot]`` section (`twin.experiments.config.RobotConfig`) a profile and a run configuration
    describe: defaults <- profile <- the configuration file (either may be None; both: the nominal robot).
    ``.params()`` and ``.floor`` give the robot's parameters and the floor friction."""
    from twin.experiments.config import resolve

    return resolve(config, profile=None if profile is None else load_profile(profile)).robot


def profile_of(params: RobotParams, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A profile with the per-wheel and odometry parameters and the centre-of-mass offset of ``params``
    on top of ``base``."""
    from twin.experiments.config import ExperimentConfig, RobotConfig, merge

    robot = RobotConfig(
        wheels=tuple(params.wheels), odometry=params.odometry, com_offset=params.com_offset
    ).to_dict()
    robot.pop("plant", None)
    data = merge(dict(base or {}), {"robot": robot})
    ExperimentConfig.from_dict(data)
    return data


WRITTEN_MARK = "# twin calibrate"
"""How the first line of a profile `twin calibrate` wrote starts (its header); such a file may be written
over without ``--force``."""


def check_profile_out(path: str | Path, force: bool = False) -> Path:
    """``path`` as the ``--out`` of a profile, checked before any work: a file (not a folder) in an
    existing folder where a file can be created, and, unless ``force``, either new or a profile `twin
    calibrate` wrote (`WRITTEN_MARK`); a one-line ConfigError naming the path otherwise."""
    from twin._validate import writable_folder

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"--out {str(path)!r} is a folder; give the profile's file name (e.g. robot.toml)")
    if not path.parent.is_dir():
        raise ConfigError(f"--out {str(path)!r}: folder {str(path.parent)!r} does not exist")
    writable_folder("--out", path.parent)
    if path.exists() and not force:
        try:
            with path.open("rb") as f:
                first = f.readline(200)
        except OSError as e:
            raise ConfigError(f"--out {str(path)!r} cannot be read: {e.strerror or e}") from None
        if not first.startswith(WRITTEN_MARK.encode()):
            raise ConfigError(
                f"--out {str(path)!r} exists and is not a profile twin calibrate wrote; give --force to "
                "overwrite it, or another file"
            )
    return path


def write_profile(path: str | Path, data: Mapping[str, Any], header: str = "") -> Path:
    """Write a profile TOML (``header`` as # comments on top); the file appears whole or not at all."""
    path = Path(path)
    if path.exists() and path.is_dir():
        raise ConfigError(f"--out {str(path)!r} is a folder, not a file")
    if not path.parent.is_dir():
        raise ConfigError(f"--out {str(path)!r}: folder {str(path.parent)!r} does not exist")
    text = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines())
    text += tomli_w.dumps(dict(data)) + (END_MARK + "\n" if text.startswith(WRITTEN_MARK) else "")
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as e:
        raise ConfigError(f"--out {str(path)!r} cannot be written: {e.strerror}") from None
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise ConfigError(f"--out {str(path)!r} cannot be written: {e.strerror}") from None
    return path
