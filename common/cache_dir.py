"""Where passive-teleop keeps what it can rebuild: distance grids, compiled modules.

``$TELEOP_CACHE_DIR`` if set (``off`` turns every cache off), else systemd's
``$CACHE_DIRECTORY`` (a unit's ``CacheDirectory=``, deploy/systemd), else
``$XDG_CACHE_HOME/passive-teleop``, else ``~/.cache/passive-teleop``; no home: no cache.

Standalone on purpose (stdlib only, no package imports): ``tools/native.py`` loads it by path,
before the packages can be imported.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "TELEOP_CACHE_DIR"


def cache_dir() -> Path | None:
    """The cache's directory, or None when caching is off."""
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip().lower() in ("", "off") else Path(env)
    systemd = os.environ.get("CACHE_DIRECTORY", "").split(":")[0]
    if systemd:
        return Path(systemd)
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        base = Path(xdg) if xdg else Path.home() / ".cache"
    except RuntimeError:  # no home (a service user without one): no cache
        return None
    return base / "passive-teleop"
