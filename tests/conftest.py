"""Session-wide settings for every test (unit and integration)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from common.world.grid_cache import ENV as GRID_CACHE_ENV


@pytest.fixture(scope="session", autouse=True)
def grid_cache_of_this_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Distance grids (common/world/grid_cache.py) cached for this run only, in its temporary
    directory, shared by the xdist workers and the daemons they start: a run neither reads
    the user's ~/.cache nor writes to it, and starts cold, as a fresh machine does."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    before = os.environ.get(GRID_CACHE_ENV)
    os.environ[GRID_CACHE_ENV] = str(shared / "grid-cache")
    yield
    if before is None:
        os.environ.pop(GRID_CACHE_ENV, None)
    else:
        os.environ[GRID_CACHE_ENV] = before
