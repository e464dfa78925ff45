"""``--live [URL|web]``: the option and its value, without importing rerun (`twin --help` stays fast).

The stream itself is `twin.viz.live`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from twin.errors import ConfigError

SPAWN, WEB, URL = "spawn", "web", "url"
SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")

_URL_RE = re.compile(r"(rerun(\+https?)?)://(?P<host>[^/:]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})/proxy")


@dataclass(frozen=True)
class LiveTarget:
    """Where a live stream goes: ``mode`` is `URL` (``url`` given), `SPAWN` (a local viewer) or `WEB`."""

    mode: str
    url: str | None = None


def parse_live(text: str | None) -> LiveTarget | None:
    """``--live``'s value: None (not given), ``spawn`` (given without a value), ``web`` or a proxy URL."""
    if text is None:
        return None
    t = text.strip()
    if t in ("", SPAWN):
        return LiveTarget(SPAWN)
    if t == WEB:
        return LiveTarget(WEB)
    m = _URL_RE.fullmatch(t)
    if m is None or not 1 <= int(m["port"]) <= 65535:
        raise ConfigError(
            f"--live must be a rerun gRPC URL (rerun+http://HOST:PORT/proxy, PORT 1-65535; schemes "
            f"{', '.join(SCHEMES)}), 'web', or nothing (a local viewer); got {text!r}"
        )
    return LiveTarget(URL, t)


def add_live_argument(p: Any) -> None:
    """``--live [URL|web]`` on a command."""
    p.add_argument(
        "--live",
        nargs="?",
        const=SPAWN,
        default=None,
        metavar="URL|web",
        help="stream to a rerun viewer as it runs: a gRPC URL (rerun+http://HOST:PORT/proxy, e.g. a viewer "
        "or `rerun --serve-grpc`), 'web' (host rerun's web viewer on 127.0.0.1 and print its address), "
        "or nothing (open a local viewer; needs a display). The run never waits for the viewer: a slow "
        "one misses samples (counted in the summary)",
    )


