"""The mypyc build's cache (tools/native_cache.py): same inputs, same files back; anything
changed, a real build."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[2]


def load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        f"_{name}_under_test", REPO / "tools" / f"{name}.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


nc = load("native_cache")


def clone(root: Path, files: dict[str, str]) -> list[Path]:
    out = []
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
        out.append(p)
    return out


SOURCES = {"common/a.py": "x: int = 1\n", "slave/b.py": "def f() -> int:\n    return 2\n"}


def test_two_clones_of_the_same_sources_share_a_key_and_any_change_is_another(
    tmp_path: Path,
) -> None:
    one = clone(tmp_path / "one", SOURCES)
    two = clone(tmp_path / "two", SOURCES)
    k = nc.key(tmp_path / "one", one)
    assert k is not None and len(k) == 64
    assert nc.key(tmp_path / "two", two) == k  # the clone's place is not in the key
    (tmp_path / "two/slave/b.py").write_text("def f() -> int:\n    return 3\n")
    assert nc.key(tmp_path / "two", two) != k
    extra = clone(tmp_path / "one", {"lab/c.py": "y = 0\n"})
    assert nc.key(tmp_path / "one", one + extra) != k  # a new module mypy reads
    renamed = clone(tmp_path / "three", {"common/z.py": SOURCES["common/a.py"],
                                          "slave/b.py": SOURCES["slave/b.py"]})  # fmt: skip
    assert nc.key(tmp_path / "three", renamed) != k


def test_the_toolchain_is_in_the_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    files = clone(tmp_path, SOURCES)
    k = nc.key(tmp_path, files)
    monkeypatch.setenv("CFLAGS", "-O0")
    assert nc.key(tmp_path, files) != k
    monkeypatch.delenv("CFLAGS")
    monkeypatch.setattr(nc, "_version", lambda dist: "0.0-other")
    assert nc.key(tmp_path, files) != k
    monkeypatch.setattr(nc, "compiler", lambda: "")
    assert nc.key(tmp_path, files) is None  # no compiler to name: nothing cached


def built(root: Path) -> list[Path]:
    return clone(root, {"common/_g__mypyc.so": "runtime" * 100, "slave/b.so": "ext" * 50})


def test_a_stored_build_comes_back_byte_for_byte_in_another_tree(tmp_path: Path) -> None:
    files = built(tmp_path / "one")
    entry = nc.store(tmp_path / "one", tmp_path / "cache", "k1", files)
    assert entry == tmp_path / "cache" / "native" / "k1"
    (tmp_path / "two/common").mkdir(parents=True)
    (tmp_path / "two/slave").mkdir(parents=True)
    written = nc.restore(tmp_path / "two", entry)
    assert written is not None
    assert sorted(p.relative_to(tmp_path / "two") for p in written) == sorted(
        p.relative_to(tmp_path / "one") for p in files
    )
    for p in files:
        assert (tmp_path / "two" / p.relative_to(tmp_path / "one")).read_bytes() == p.read_bytes()


@pytest.mark.parametrize("damage", ["changed", "missing", "index"])
def test_a_damaged_entry_writes_nothing_and_is_removed(tmp_path: Path, damage: str) -> None:
    entry = nc.store(tmp_path / "one", tmp_path / "cache", "k1", built(tmp_path / "one"))
    assert entry is not None
    if damage == "changed":
        (entry / "slave/b.so").write_text("truncated")
    elif damage == "missing":
        (entry / "common/_g__mypyc.so").unlink()
    else:
        (entry / nc.INDEX).write_text(json.dumps({"format": "other", "files": {}}))
    (tmp_path / "two/common").mkdir(parents=True)
    (tmp_path / "two/slave").mkdir(parents=True)
    assert nc.restore(tmp_path / "two", entry) is None
    assert not entry.exists()
    assert not any(p.is_file() for p in (tmp_path / "two").rglob("*"))


def test_no_entry_is_no_restore(tmp_path: Path) -> None:
    assert nc.restore(tmp_path, tmp_path / "cache" / "native" / "absent") is None


def test_only_the_newest_entries_are_kept(tmp_path: Path) -> None:
    files = built(tmp_path / "one")
    for i in range(nc.KEEP + 2):
        entry = nc.store(tmp_path / "one", tmp_path / "cache", f"k{i}", files)
        assert entry is not None
        os.utime(entry, (1000.0 + i, 1000.0 + i))  # stored one after another
    nc.prune(tmp_path / "cache" / "native")
    kept = sorted(p.name for p in (tmp_path / "cache" / "native").iterdir())
    assert kept == [f"k{i}" for i in range(2, nc.KEEP + 2)]


def test_a_cache_that_cannot_be_written_costs_a_warning_not_the_build(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache's directory should be")
    assert nc.store(tmp_path / "one", blocker, "k1", built(tmp_path / "one")) is None
    assert "cannot keep the build" in capsys.readouterr().out


def test_the_build_keys_every_package_source_and_its_own_code() -> None:
    tool = load("native")
    inputs = {p.relative_to(REPO).as_posix() for p in tool.build_inputs()}
    assert {"pyproject.toml", "tools/native.py", "tools/native_cache.py"} <= inputs
    assert "tools/fast_init.py" in inputs
    for pkg in tool.PACKAGES:  # mypy reads them all, compiled or not
        assert {p.relative_to(REPO).as_posix() for p in (REPO / pkg).rglob("*.py")} <= inputs


def test_a_build_restores_what_a_build_of_the_same_inputs_kept_and_writes_its_manifest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """tools/native.py's build on a copy of this tree: the first compiles (here: writes dummy
    extensions) and keeps them, the second copies them back without compiling, with a
    manifest the packages' import check accepts. (CI never reaches this path itself: its
    HOME, and so the cache, is new at every run.)"""
    import importlib.machinery

    root = tmp_path / "tree"
    skip = shutil.ignore_patterns("__pycache__", "*.so", "_native.json")
    tool = load("native")
    for pkg in tool.PACKAGES:
        shutil.copytree(REPO / pkg, root / pkg, ignore=skip)
    for rel in tool.BUILD_CODE:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, root / rel)
    spec = importlib.util.spec_from_file_location("_native_of_copy", root / "common/native.py")
    assert spec is not None and spec.loader is not None
    native = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(native)
    monkeypatch.setattr(tool, "ROOT", root)
    monkeypatch.setenv("TELEOP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.syspath_prepend(str(REPO / "tools"))  # the build imports native_cache
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    group = root / (native.GROUP.replace(".", "/") + "__mypyc" + suffix)

    def fake_compile(_: ModuleType) -> None:
        group.write_bytes(b"runtime")
        for m in native.MODULES:
            native.source(m).with_suffix(suffix).write_bytes(m.encode())
        tool.write_manifest(native)

    monkeypatch.setattr(tool, "compile_all", fake_compile)
    tool.build(native)
    assert "as built before" not in capsys.readouterr().out
    assert len(list((tmp_path / "cache" / "native").iterdir())) == 1  # kept under its key

    def no_compile(_: ModuleType) -> None:
        raise AssertionError("compiled although the cache had this build")

    monkeypatch.setattr(tool, "compile_all", no_compile)
    tool.build(native)
    assert "as built before, from the build cache" in capsys.readouterr().out
    assert group.read_bytes() == b"runtime"
    for m in native.MODULES:
        assert [p.read_bytes() for p in native.extensions(m)] == [m.encode()]
    assert all(native.stale(pkg, thorough=True) == [] for pkg in tool.PACKAGES)
    (root / "slave" / "sim.py").write_text("X = 2\n")  # another input: another key, a build
    with pytest.raises(AssertionError, match="compiled although"):
        tool.build(native)
