"""Session-wide settings for every test (unit and integration)."""

from __future__ import annotations

import os
import socket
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


@pytest.fixture
def closed_port() -> Iterator[int]:
    """A loopback port bound but not listening, for the test's duration: a connection to it
    is refused, and no other process can start listening there (a port only found free,
    ``free_port``, could be taken by another test's process before it is used)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        yield int(s.getsockname()[1])
