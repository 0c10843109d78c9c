"""The per-tick modules compiled ahead of time with mypyc, and the guard against stale builds.

The 1 kHz code of both daemons (plant, laser, perception, control, the simulated Omni, the
mapping, the force renderer, the passivity layer) is plain typed Python. ``make`` compiles the
modules in :data:`MODULES` with mypyc (``tools/native.py``) into C extensions next to their
sources (git-ignored); Python then imports the extension instead of the ``.py``. The code is
the same, the interpreter overhead is gone: the lockstep runner runs about 1.8x faster
(``python -m bench.bench_scenarios``, docs/scenarios.md).

An extension built from an older version of its source would run the old code, silently. So
the build records each source's SHA-256 in :data:`MANIFEST`, and each package's
``__init__`` calls :func:`check`, which refuses to import a package whose extensions no
longer match their sources. A tree with no extensions (a plain ``pip install``, or after
``make clean-native``) runs interpreted and is not checked.

Standalone on purpose (stdlib only, no package imports): ``tools/native.py`` loads it by path,
before the packages can be imported.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.machinery
import json
import sys
from pathlib import Path
from typing import Final

MODULES: Final = (
    "common.delay_shim",
    "common.fastmath",
    "lab.lockstep",
    "common.messages",
    "common.passivity",
    "common.passivity_control",
    "common.world.grid",
    "common.world.robot",
    "lab.passivity_log",
    "master.core",
    "master.device",
    "master.force_render",
    "master.sim.goal_operator",
    "master.mapping",
    "master.messages_out",
    "master.sim.operator",
    "master.sim.route",
    "master.sim.omni",
    "master.status",
    "master.step",
    "slave.channel_end",
    "slave.control",
    "slave.dynamics",
    "slave.energy",
    "slave.field_energy",
    "slave.laser",
    "slave.lookahead",
    "slave.messages_out",
    "slave.perception",
    "slave.potential",
    "slave.intake",
    "slave.sim",
    "slave.step",
    "slave.supervisor",
    "slave.sweep",
    "slave.tank",
    "slave.target",
    "slave.virtual_obstacle",
    "slave.world",
)
"""Modules compiled by ``make native`` (each imported by the lockstep runner or a daemon's tick).

Not here: everything off the tick. (``common.messages`` is compiled too: the recorder
reads the field docs of its JSON schemas from the ``.py`` beside the extension.)

The build compiles a copy of these modules in which every per-tick frozen dataclass has its
``__init__`` written out (``tools/fast_init.py``; the sources stay plain dataclasses).

mypyc compiles ``functools.cached_property`` as a plain property that re-runs on every access
(python/mypy PR 21611); ``slave.world`` used one and got a new pymunk space per access, so
listed modules must not use it (``tests/unit/test_native.py`` checks).
"""
GROUP: Final = "common._native"
"""mypyc group name: the shared runtime library is ``common/_native__mypyc*.so``."""
ROOT: Final = Path(__file__).resolve().parent.parent
"""The directory that holds the ``common``, ``master`` and ``slave`` packages."""
MANIFEST: Final = ROOT / "common" / "_native.json"
"""Written by the build: per module, the SHA-256 and the [mtime_ns, size] of the source it was
compiled from (the stamp makes the import-time check a stat per module, :func:`stale`)."""


def source(module: str) -> Path:
    return ROOT / (module.replace(".", "/") + ".py")


@functools.cache
def class_source(cls: type) -> ast.ClassDef:
    """The class statement of ``cls``, parsed (once) from the ``.py`` source of its module.

    What a compiled class no longer says about itself: ``inspect.getsource`` finds nothing
    beside an extension, and mypyc keeps neither the docstring nor the item types of the
    annotations (``tuple[float, float]`` reads as ``type``). The node is shared: do not
    modify it. Raises OSError or SyntaxError if the source cannot be read, LookupError if it
    has no such class.
    """
    path = source(cls.__module__)
    for node in ast.parse(path.read_text(encoding="utf-8"), str(path)).body:
        if isinstance(node, ast.ClassDef) and node.name == cls.__name__:
            return node
    raise LookupError(f"{path}: no class {cls.__name__} in the source")


def extensions(module: str) -> list[Path]:
    """The compiled extension files of ``module`` present next to its source."""
    src = source(module)
    return [
        p
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
        if (p := src.with_name(src.stem + suffix)).exists()
    ]


def source_hash(module: str) -> str:
    return hashlib.sha256(source(module).read_bytes()).hexdigest()


def source_stamp(module: str) -> list[int]:
    """``[mtime_ns, size]`` of the module's source: what the import-time check compares."""
    st = source(module).stat()
    return [st.st_mtime_ns, st.st_size]


def _manifest() -> dict[str, dict[str, object]]:
    """``{module: {"sha256": ..., "stamp": [mtime_ns, size]}}`` as the build wrote it."""
    try:
        data = json.loads(MANIFEST.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def built_modules(package: str) -> list[str]:
    """Every module of ``package`` (and its subpackages) with an extension file beside its
    source, listed or not (an extension left from an older :data:`MODULES` would still be
    imported)."""
    suffixes = sorted(importlib.machinery.EXTENSION_SUFFIXES, key=len, reverse=True)
    runtime = GROUP.rpartition(".")[2] + "__mypyc"
    found = set()
    folder = ROOT / package
    for p in folder.rglob("*.so") if folder.is_dir() else ():
        suffix = next((x for x in suffixes if p.name.endswith(x)), None)
        if suffix is not None and not p.name.startswith(runtime):
            rel = p.relative_to(ROOT).with_name(p.name[: -len(suffix)])
            found.add(".".join(rel.parts))
    return sorted(found)


def stale(package: str, *, thorough: bool = False) -> list[str]:
    """Modules of ``package`` whose extension was not built from their current source.

    By default a source whose modification time and size are those the build recorded is
    taken as unchanged (a stat, no read: the check runs at every import of the package); a
    differing stamp is settled by the source's hash, so a touched but unchanged file passes.
    ``thorough`` hashes every source (``tools/native.py status``)."""
    modules = built_modules(package)
    built = _manifest() if modules else {}
    return [m for m in modules if _changed(m, built.get(m), thorough)]


def _changed(module: str, entry: object, thorough: bool) -> bool:
    """Whether ``module``'s source differs from the build's ``entry`` (see :func:`stale`)."""
    if not source(module).exists() or not isinstance(entry, dict):
        return True
    if not thorough and entry.get("stamp") == source_stamp(module):
        return False
    return bool(entry.get("sha256") != source_hash(module))


def check(package: str) -> None:
    """Refuse (ImportError) to import ``package`` if a compiled module of it is stale."""
    bad = stale(package)
    if bad:
        files = ", ".join(str(extensions(m)[0].relative_to(ROOT)) for m in bad)
        raise ImportError(
            f"compiled module(s) {', '.join(bad)} no longer match their source ({files}): "
            "run `make native` to rebuild them, or `make clean-native` to run the "
            "interpreted sources"
        )


def compiled() -> list[str]:
    """The modules of :data:`MODULES` that this process imported as compiled extensions."""
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    return [
        m
        for m in MODULES
        if (mod := sys.modules.get(m)) is not None
        and str(getattr(mod, "__file__", "")).endswith(suffixes)
    ]
