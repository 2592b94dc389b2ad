"""Where derived files live: ``$HIMEMVLN_CACHE``, else ``~/.cache/himemvln``.

One definition for every layer (splits, calibration walks, compiled encoder exports).
"""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "HIMEMVLN_CACHE"


def cache_root() -> Path:
    """``$HIMEMVLN_CACHE`` or ``~/.cache/himemvln``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "himemvln"
