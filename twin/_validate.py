"""Boundary checks shared by the package: each raises ConfigError naming the value and the valid range."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import ConfigError


def finite_float(name: str, value: Any) -> float:
    """``value`` as a finite float."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {v}")
    return v


def positive(name: str, value: Any) -> float:
    """``value`` as a finite float > 0."""
    v = finite_float(name, value)
    if v <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {v}")
    return v


def non_negative(name: str, value: Any) -> float:
    """``value`` as a finite float >= 0."""
    v = finite_float(name, value)
    if v < 0.0:
        raise ConfigError(f"{name} must be >= 0, got {v}")
    return v


def in_range(name: str, value: Any, lo: float, hi: float) -> float:
    """``value`` as a finite float in [lo, hi]."""
    v = finite_float(name, value)
    if not lo <= v <= hi:
        raise ConfigError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def positive_int(name: str, value: Any) -> int:
    """``value`` as an int >= 1."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value}")
    return int(value)


def finite_vector(name: str, value: Any, size: int) -> np.ndarray:
    """``value`` as a float array of shape (size,) with finite entries."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be {size} numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise ConfigError(f"{name} must be {size} numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def finite_floats(name: str, value: Any, size: int) -> list[float]:
    """`finite_vector` as a list of Python floats; a float array of shape (size,) is checked without
    numpy's per-call overhead (its sum is finite exactly when every entry is, barring overflow near 1e308,
    which then takes `finite_vector`'s path and its message)."""
    if type(value) is np.ndarray and value.shape == (size,) and value.dtype == np.float64:
        out = value.tolist()
        if math.isfinite(sum(out)):
            return out
    return finite_vector(name, value, size).tolist()


def choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """``value`` as one of ``choices``."""
    options = list(choices)
    if value not in options:
        raise ConfigError(f"{name} must be one of {', '.join(options)}; got {value!r}")
    return str(value)


def multiple_of(name: str, value: float, base: float, base_name: str) -> int:
    """The integer ``n`` with ``value = n · base`` (to 1e-9 relative), or ConfigError."""
    value = finite_float(name, value)
    n = round(value / base)
    if n < 1 or abs(n * base - value) > 1e-9 * max(value, base):
        raise ConfigError(f"{name} = {value} s must be an integer multiple (>= 1) of {base_name} = {base} s")
    return int(n)


def output_dir(name: str, path: Any, *, force: bool = False, resume_marker: str | None = None) -> Path:
    """A folder results can be written to, created if missing; ConfigError (one line, naming the option
    and the path) when it is an existing file, cannot be created or written, or already holds files:
    nothing is overwritten unless ``force`` (the user's ``--force``), or the folder holds
    ``resume_marker`` (a file that says it is this command's own folder, to be resumed)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{name} must be a folder, but {str(p)!r} is an existing file")
    if p.is_dir() and not force and not (resume_marker is not None and (p / resume_marker).is_file()):
        try:
            taken = sorted(c.name for c in p.iterdir())
        except OSError as e:
            raise ConfigError(f"{name}: folder {str(p)!r} cannot be read: {e.strerror or e}") from None
        if taken:
            shown = ", ".join(taken[:3]) + (", ..." if len(taken) > 3 else "")
            raise ConfigError(
                f"{name} {str(p)!r} already holds files ({shown}); give --force to write over them, "
                "or another folder"
            )
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{name}: cannot create folder {str(p)!r}: {e.strerror or e}") from None
    writable_folder(name, p)
    return p


def missing_dirs(path: Any) -> list[Path]:
    """The folders `output_dir` would create for ``path``, outermost first."""
    p, out = Path(path).absolute(), []
    while not p.exists() and p != p.parent:
        out.append(p)
        p = p.parent
    return out[::-1]


def remove_if_empty(dirs: list[Path]) -> None:
    """Remove ``dirs`` (from `missing_dirs`, before they were created) that are still empty, innermost
    first: a command that failed before writing anything leaves no folder behind."""
    for d in reversed(dirs):
        try:
            d.rmdir()
        except OSError:
            return


def writable_folder(name: str, folder: Path) -> None:
    """ConfigError unless a file can be created in ``folder`` (tried for real: permissions, read-only
    mounts and /proc alike, also for root)."""
    import tempfile

    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".twin-write-test-")
    except OSError as e:
        raise ConfigError(f"{name}: folder {str(folder)!r} is not writable: {e.strerror or e}") from None
    os.close(fd)
    os.unlink(tmp)


MAX_TEXT_FILE = 256 * 1024 * 1024
"""Largest text input file read (configuration, world, profile, log CSV) in [bytes]."""


def read_text(what: str, path: Any, max_bytes: int = MAX_TEXT_FILE) -> str:
    """The text of a UTF-8 file (a BOM allowed); ConfigError (one line, naming ``what`` and the path) when
    it is missing, a folder, unreadable, larger than ``max_bytes``, empty (nothing but white space),
    binary (a NUL byte) or not UTF-8."""
    p = Path(path)
    where = f"{what} {str(p)!r}"
    if not p.exists():
        raise ConfigError(f"{where} does not exist")
    if p.is_dir():
        raise ConfigError(f"{where} is a folder, not a file")
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise ConfigError(f"{where} is {size} bytes; at most {max_bytes} are read")
        data = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"{where} cannot be read: {e.strerror or e}") from None
    nul = data.find(b"\0")
    if nul >= 0:
        raise ConfigError(f"{where} is binary (a NUL byte at {nul}), not a text file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        bad = data[e.start : e.start + 1]
        raise ConfigError(f"{where} is not UTF-8 text (byte {bad!r} at {e.start})") from None
    if not text.strip():
        raise ConfigError(f"{where} is empty")
    return text


WRITTEN_HEADS = ("# twin run configuration", "# twin sweep plan", "# twin calibrate")
"""First lines of the TOML files twin writes (a run's config.toml, a sweep's sweep.toml, a profile)."""
END_MARK = "# end of file (twin wrote it whole)"
"""Last line of the TOML files twin writes: a file that starts with a `WRITTEN_HEADS` line and lacks it
was cut short (a copy or a disk that failed), even where what is left is valid TOML."""


def written_toml(head: str, text: str) -> str:
    """TOML ``text`` framed as twin writes it: ``head`` (starting with one of `WRITTEN_HEADS`) on top as
    comment lines, `END_MARK` last."""
    top = "".join(f"# {line}\n".replace("# # ", "# ") for line in head.splitlines())
    return top + text + ("" if text.endswith("\n") or not text else "\n") + END_MARK + "\n"


def read_toml(what: str, path: Any) -> dict[str, Any]:
    """The data of a TOML file (`read_text`'s checks, then valid TOML with at least one key, and, for a
    file twin wrote, its `END_MARK`); a one-line ConfigError naming ``what`` and the path otherwise."""
    import tomllib

    text = read_text(what, path)
    if text.startswith(WRITTEN_HEADS) and text.rstrip().rsplit("\n", 1)[-1] != END_MARK:
        raise ConfigError(
            f"{what} {str(path)!r} is truncated: twin wrote it (first line {text.splitlines()[0][:40]!r}) "
            f"but its last line {END_MARK!r} is missing"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{what} {str(path)!r} is not valid TOML: {e}") from None
    if not data:
        raise ConfigError(f"{what} {str(path)!r} holds no settings (only comments or white space)")
    return data


def timestamped_dir(parent: Path, prefix: str = "") -> Path:
    """A new folder name ``parent/<prefix><YYYYmmdd-HHMMSS>`` (``-2``, ``-3``… when taken); not created."""
    from datetime import datetime

    base = Path(parent) / (prefix + datetime.now().strftime("%Y%m%d-%H%M%S"))
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out
