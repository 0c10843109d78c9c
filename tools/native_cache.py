"""Compiled modules kept on disk between builds, keyed by everything the build reads.

The mypyc build (``tools/native.py build``) is most of a fresh clone's set-up: 40-50 s of a
2-core box, on the critical path before any test runs. Its output depends only on the
packages' sources (mypy reads all of them, not only the compiled ones), the build's own code,
pyproject.toml (mypy's settings), the interpreter, mypy, setuptools and the C compiler. So a
build stores what it produced under the SHA-256 of all of those, in ``native/<key>/`` of the
cache directory (``common/cache_dir.py``: ``$TELEOP_CACHE_DIR``, ``off`` for none), and a
build whose key is there copies the files into place instead — a second clone, a git
worktree, a rebuild after ``make clean`` (not CI: ``.ci/run`` gets a new HOME each time).
Anything else is another key and a real build.

A stored entry lists each file's SHA-256; an entry with a file missing or changed is removed
and the build runs. The newest :data:`KEEP` entries are kept (5-6 MB each). A cache that
cannot be written costs a warning, never the build.

Standalone on purpose (stdlib only): the build runs before the packages can be imported.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.metadata
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Iterable
from pathlib import Path

FORMAT = "native-build 1"
"""Bumped if an entry's layout changes."""
KEEP = 3
"""Entries kept (the newest used)."""
INDEX = "index.json"


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "none"


def compiler() -> str:
    """The C compiler's command and its ``--version`` line ("" if it cannot be run)."""
    cc = os.environ.get("CC") or str(sysconfig.get_config_var("CC") or "cc")
    try:
        out = subprocess.run(
            [shlex.split(cc)[0], "--version"], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.SubprocessError, IndexError):
        return ""
    return f"{cc}\n{out.stdout.splitlines()[0] if out.stdout else ''}"


def key(root: Path, inputs: Iterable[Path]) -> str | None:
    """The SHA-256 of the build's ``inputs`` (paths under ``root``) and of its toolchain, or
    None if there is no C compiler to name (then nothing is cached)."""
    cc = compiler()
    if not cc:
        return None
    h = hashlib.sha256(FORMAT.encode())
    toolchain = [
        sys.version,
        sys.implementation.cache_tag or "",
        importlib.machinery.EXTENSION_SUFFIXES[0],
        platform.machine(),
        cc,
        *(os.environ.get(v, "") for v in ("CFLAGS", "CPPFLAGS", "LDFLAGS")),
        *(f"{d} {_version(d)}" for d in ("mypy", "setuptools")),
    ]
    h.update("\n".join(toolchain).encode())
    for path in sorted(set(inputs)):
        h.update(b"\0" + str(path.relative_to(root)).encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def restore(root: Path, entry: Path) -> list[Path] | None:
    """Copy entry's files into ``root``; the paths written, or None (and the entry removed)
    if the entry is missing, incomplete or changed. Nothing is written unless all verify."""
    try:
        index = json.loads((entry / INDEX).read_text(encoding="utf-8"))
        files: dict[str, str] = index["files"]
        if index.get("format") != FORMAT or not files:
            raise ValueError(f"not a {FORMAT} entry")
        for rel, digest in files.items():
            if _sha256(entry / rel) != digest:
                raise ValueError(f"{rel} changed since it was stored")
    except FileNotFoundError:
        if entry.exists():
            shutil.rmtree(entry, ignore_errors=True)
        return None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        print(f"native: build cache entry {entry} unusable ({exc}); removing it")
        shutil.rmtree(entry, ignore_errors=True)
        return None
    written = []
    for rel in files:
        dest = root / rel
        tmp = dest.with_name(dest.name + ".tmp")
        shutil.copy2(entry / rel, tmp)
        os.replace(tmp, dest)
        written.append(dest)
    os.utime(entry)  # the newest used is kept longest
    return written


def store(root: Path, folder: Path, k: str, files: Iterable[Path]) -> Path | None:
    """Keep ``files`` (paths under ``root``) as entry ``k`` of ``folder``; the entry, or
    None (with a warning) if it cannot be written. Older entries beyond :data:`KEEP` go."""
    base = folder / "native"
    try:
        base.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=base))
        try:
            index: dict[str, str] = {}
            for path in files:
                rel = str(path.relative_to(root))
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, tmp / rel)
                index[rel] = _sha256(tmp / rel)
            doc = {"format": FORMAT, "files": index}
            (tmp / INDEX).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
            entry = base / k
            if entry.exists():
                shutil.rmtree(entry)
            os.replace(tmp, entry)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        prune(base)
    except OSError as exc:
        print(f"native: cannot keep the build in {base} ({exc}); the next build compiles again")
        return None
    return entry


def prune(base: Path, keep: int = KEEP) -> None:
    """Remove all but the ``keep`` most recently used entries of ``base``."""
    entries = [p for p in base.iterdir() if p.is_dir() and not p.name.startswith(".")]
    entries.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for old in entries[keep:]:
        shutil.rmtree(old, ignore_errors=True)
