"""Distance grids kept on disk, so a daemon does not rebuild the grid of a map it has seen.

Building a map's :class:`~common.world.grid.DistanceGrid` is most of a slave's start-up
(the grid itself, plus importing ``scipy.ndimage`` for it; ``python -m bench.bench_startup``).
The node values depend only on the obstacles, the spacing, the pad and the code that computes
them, so they are stored in one ``.npy`` file per SHA-256 of all of those: a changed map, a
changed parameter or a changed ``grid.py`` / ``obstacles.py`` is another key and a fresh build.

Where: :func:`common.cache_dir.cache_dir` (``$TELEOP_CACHE_DIR``, ``off`` for none, else the
unit's or the user's cache directory). The cache can never make a start fail: a file that
cannot be read (truncated, another shape) is rebuilt and replaced, and a directory that
cannot be written is skipped with one warning. Daemons that start together may both build;
each writes a temporary file and renames it into place, so a reader sees a whole file or
none.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from common.cache_dir import ENV as ENV  # re-exported: the cache's switch
from common.cache_dir import cache_dir as cache_dir
from common.world.grid import DistanceGrid
from common.world.obstacles import Obstacles

log = logging.getLogger(__name__)

FORMAT = b"distance-grid 1"
"""Bumped if the file's layout changes (the code that computes the values is in the key)."""
_SOURCES = ("grid.py", "obstacles.py")
_warned: set[str] = set()


def key(obstacles: Obstacles, spacing: float, pad: float) -> str | None:
    """The cache key of a grid, or None if the code that computes it cannot be read."""
    h = hashlib.sha256(FORMAT)
    here = Path(__file__).parent
    try:
        for name in _SOURCES:
            h.update((here / name).read_bytes())
    except OSError:
        return None
    for a in (obstacles.segments, obstacles.squares, obstacles.boxes):
        h.update(repr(a.shape).encode())
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    h.update(repr((float(obstacles.half_size), float(spacing), float(pad))).encode())
    return h.hexdigest()


def distance_grid(obstacles: Obstacles, spacing: float, pad: float) -> DistanceGrid:
    """The distance grid of ``obstacles``: from the cache if it has it, else built and kept."""
    folder = cache_dir()
    k = key(obstacles, spacing, pad) if folder is not None else None
    if folder is None or k is None:
        return DistanceGrid(obstacles, spacing, pad)
    path = folder / f"grid-{k}.npy"
    try:
        values = np.load(path, allow_pickle=False)
        return DistanceGrid(obstacles, spacing, pad, values)
    except FileNotFoundError:
        pass
    except (OSError, ValueError, EOFError) as exc:
        log.info("distance grid cache: %s unreadable (%s); building it again", path, exc)
    grid = DistanceGrid(obstacles, spacing, pad)
    _store(folder, path, grid)
    return grid


def _store(folder: Path, path: Path, grid: DistanceGrid) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".tmp", dir=folder)
        try:
            with os.fdopen(fd, "wb") as f:
                np.save(f, grid.values, allow_pickle=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        if str(folder) not in _warned:
            _warned.add(str(folder))
            log.warning(
                "distance grid cache: cannot write %s (%s); grids are built at every start "
                "(set %s to another directory, or to 'off')",
                folder,
                exc,
                ENV,
            )
