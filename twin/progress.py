"""Progress bars that show on a terminal and stay quiet in CI or when output is piped."""

from __future__ import annotations

import os
import sys
from typing import Any

from tqdm import tqdm


def progress(total: float, desc: str, unit: str = "s", **kwargs: Any) -> tqdm:
    """A tqdm bar on stderr, disabled unless stderr is a terminal and CI is not set."""
    quiet = bool(os.environ.get("CI")) or not sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, disable=quiet, leave=False, file=sys.stderr, **kwargs)
