"""The distance-grid cache: same grid as a build, rebuilt when unreadable, never fatal."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.world import grid_cache
from common.world.grid import DistanceGrid
from common.world.mapfile import load_map, shipped_maps
from common.world.obstacles import Obstacles

ROOT = Path(__file__).resolve().parents[2]
SPACING, PAD = 0.05, 1.0


@pytest.fixture
def obstacles() -> Obstacles:
    return Obstacles.from_map(load_map(shipped_maps()["triangle"]))


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv(grid_cache.ENV, str(folder))
    return folder


def only_file(folder: Path) -> Path:
    (path,) = folder.iterdir()
    return path


def test_a_cached_grid_is_the_built_one_and_is_read_back(obstacles: Obstacles, cache: Path):
    built = DistanceGrid(obstacles, SPACING, PAD)
    first = grid_cache.distance_grid(obstacles, SPACING, PAD)
    np.testing.assert_array_equal(first.values, built.values)
    path = only_file(cache)
    assert path.suffix == ".npy" and not list(cache.glob("*.tmp"))
    # what the next start gets comes from that file: mark it and see the mark
    marked = built.values.copy()
    marked[0, 0] = 123.0
    np.save(path, marked)
    again = grid_cache.distance_grid(obstacles, SPACING, PAD)
    assert again.values[0, 0] == 123.0
    assert (again.nx, again.ny, again.x0, again.y0) == (built.nx, built.ny, built.x0, built.y0)


@pytest.mark.parametrize(
    "damage",
    [
        lambda p: p.write_bytes(p.read_bytes()[:100]),  # truncated
        lambda p: p.write_bytes(b"not a numpy file at all"),
        lambda p: np.save(p, np.zeros((3, 4), dtype=np.float32)),  # another shape
        lambda p: np.save(p, np.zeros(1, dtype=object), allow_pickle=True),  # a pickle
    ],
    ids=["truncated", "garbage", "wrong-shape", "pickle"],
)
def test_an_unreadable_file_is_rebuilt_and_replaced(obstacles: Obstacles, cache: Path, damage):
    built = DistanceGrid(obstacles, SPACING, PAD)
    grid_cache.distance_grid(obstacles, SPACING, PAD)
    path = only_file(cache)
    damage(path)
    got = grid_cache.distance_grid(obstacles, SPACING, PAD)
    np.testing.assert_array_equal(got.values, built.values)
    np.testing.assert_array_equal(np.load(path, allow_pickle=False), built.values)


def test_the_key_is_the_obstacles_the_parameters_and_the_code(
    obstacles: Obstacles, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    k = grid_cache.key(obstacles, SPACING, PAD)
    assert k == grid_cache.key(Obstacles.from_map(load_map(shipped_maps()["triangle"])), 0.05, 1.0)
    office = Obstacles.from_map(load_map(shipped_maps()["office"]))
    others = {
        grid_cache.key(office, SPACING, PAD),
        grid_cache.key(obstacles, 0.02, PAD),
        grid_cache.key(obstacles, SPACING, 1.5),
    }
    assert k not in others and len(others) == 3
    code = tmp_path / "grid_v2.py"  # the code that computes the values changes
    code.write_text("# one version\n")
    monkeypatch.setattr(grid_cache, "_SOURCES", ("grid.py", str(code)))
    before = grid_cache.key(obstacles, SPACING, PAD)
    code.write_text("# another version\n")
    assert grid_cache.key(obstacles, SPACING, PAD) not in (before, k)


def test_off_writes_nothing(obstacles: Obstacles, tmp_path: Path, monkeypatch):
    monkeypatch.setenv(grid_cache.ENV, "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert grid_cache.cache_dir() is None
    grid_cache.distance_grid(obstacles, SPACING, PAD)
    assert not list(tmp_path.iterdir())


def test_the_default_place_is_the_services_or_the_users_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    monkeypatch.delenv(grid_cache.ENV, raising=False)
    monkeypatch.setenv("CACHE_DIRECTORY", f"{tmp_path}/unit:{tmp_path}/other")  # systemd's
    assert grid_cache.cache_dir() == tmp_path / "unit"
    monkeypatch.delenv("CACHE_DIRECTORY")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert grid_cache.cache_dir() == tmp_path / "passive-teleop"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert grid_cache.cache_dir() == tmp_path / "home" / ".cache" / "passive-teleop"


def test_an_unwritable_cache_still_gives_the_grid_and_warns_once(
    obstacles: Obstacles, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog
):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(grid_cache.ENV, str(blocker / "cache"))  # under a file: cannot exist
    monkeypatch.setattr(grid_cache, "_warned", set())
    built = DistanceGrid(obstacles, SPACING, PAD)
    with caplog.at_level(logging.WARNING, logger=grid_cache.__name__):
        for _ in range(2):
            got = grid_cache.distance_grid(obstacles, SPACING, PAD)
            np.testing.assert_array_equal(got.values, built.values)
    warnings = [r for r in caplog.records if "cannot write" in r.getMessage()]
    assert len(warnings) == 1 and grid_cache.ENV in warnings[0].getMessage()


def test_a_start_with_the_grid_cached_does_not_import_scipy_ndimage(tmp_path: Path):
    """What the cache saves a daemon: the grid build and scipy.ndimage's import."""
    code = (
        "import sys\n"
        "from common.world.mapfile import load_map, shipped_maps\n"
        "from slave.world import World\n"
        "World(load_map(shipped_maps()['office']))\n"
        "print('scipy.ndimage' in sys.modules)\n"
    )
    env = dict(os.environ, **{grid_cache.ENV: str(tmp_path)})

    def run() -> str:
        res = subprocess.run(
            [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
        )
        assert res.returncode == 0, res.stderr
        return res.stdout.strip()

    assert run() == "True"  # built: the transform was needed
    assert run() == "False"  # read back
