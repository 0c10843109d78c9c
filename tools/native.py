"""Build (or remove) the mypyc-compiled per-tick modules listed in common/native.py.

Usage: python tools/native.py build [--no-cache] | clean | sources | status [--quiet]

``build`` compiles common.native.MODULES in place (C extensions next to the sources, one
shared runtime library common/_native__mypyc*.so) and records each source's SHA-256 in
common/_native.json, which the packages check on import. A build of sources, settings and
toolchain built before on this machine copies that build's output from the cache instead
(tools/native_cache.py; ``--no-cache`` compiles anyway, ``TELEOP_CACHE_DIR=off`` never
caches). ``clean`` removes exactly those
files, and any extension left from an earlier module list. ``sources`` prints the source
paths (the Makefile's dependencies); ``status`` says which modules are compiled and current
(exit 1 unless all are). Building needs mypy (the test extra) and a C compiler; running the
result needs neither.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("common", "master", "slave", "lab")


def load_native(name: str = "native") -> ModuleType:
    """common/<name>.py, loaded by path (the packages may refuse to import while stale)."""
    spec = importlib.util.spec_from_file_location(f"_teleop_{name}", ROOT / f"common/{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


BUILD_CODE = ("pyproject.toml", "tools/native.py", "tools/fast_init.py", "tools/native_cache.py")
"""What the build reads besides the packages' sources (mypy's settings, the build itself)."""


def build_inputs() -> list[Path]:
    """Every file the build's output depends on: mypy analyses all the packages' sources."""
    return [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")] + [
        ROOT / f for f in BUILD_CODE
    ]


def built_files(native: ModuleType) -> list[Path]:
    """The files a build leaves in the tree (the manifest aside)."""
    group = native.GROUP.replace(".", "/")
    runtime = sorted((ROOT / group).parent.glob(Path(group).name + "__mypyc*"))
    return runtime + [p for m in native.MODULES for p in native.extensions(m)]


def write_manifest(native: ModuleType) -> None:
    manifest = {
        m: {"sha256": native.source_hash(m), "stamp": native.source_stamp(m)}
        for m in native.MODULES
    }
    native.MANIFEST.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")


def clean(native: ModuleType) -> list[Path]:
    modules = {m for pkg in PACKAGES for m in native.built_modules(pkg)} | set(native.MODULES)
    removed = [p for m in sorted(modules) for p in native.extensions(m)]
    group = native.GROUP.replace(".", "/")
    removed += sorted((ROOT / group).parent.glob(Path(group).name + "__mypyc*"))
    removed += [native.MANIFEST] if native.MANIFEST.exists() else []
    for p in removed:
        p.unlink()
    return removed


def compile_in_parallel(jobs: int) -> None:
    """Make distutils compile the C files of one extension on ``jobs`` threads.

    distutils compiles the sources of an extension one after another (``--parallel`` only
    spreads whole extensions), and mypyc puts every module of a group in one extension: with
    ``multi_file`` that is 50 C files compiled serially on one core. gcc runs as a child
    process, so threads are enough.
    """
    from concurrent.futures import ThreadPoolExecutor

    from setuptools._distutils import ccompiler

    def compile_(  # the signature of CCompiler.compile
        self: ccompiler.CCompiler,
        sources: list[str],
        output_dir: str | None = None,
        macros: list[object] | None = None,
        include_dirs: list[str] | None = None,
        debug: bool = False,
        extra_preargs: list[str] | None = None,
        extra_postargs: list[str] | None = None,
        depends: list[str] | None = None,
    ) -> list[str]:
        macros, objects, extra_postargs, pp_opts, build = self._setup_compile(  # type: ignore[attr-defined]
            output_dir, macros, include_dirs, sources, depends, extra_postargs
        )
        cc_args = self._get_cc_args(pp_opts, debug, extra_preargs)  # type: ignore[attr-defined]

        def one(obj: str) -> None:
            src, ext = build[obj]
            self._compile(obj, src, ext, cc_args, extra_postargs, pp_opts)  # type: ignore[attr-defined]

        with ThreadPoolExecutor(max(1, jobs)) as pool:
            list(pool.map(one, objects))
        return list(objects)

    ccompiler.CCompiler.compile = compile_  # type: ignore[method-assign,assignment]


def build_copy(native: ModuleType, src: Path) -> dict[str, list[str]]:
    """Copy the packages (and the mypy settings of pyproject.toml) to ``src``, the compiled
    modules with their frozen dataclasses' ``__init__`` written out (tools/fast_init.py);
    return the classes transformed, by module."""
    from fast_init import with_fast_inits

    compiled = {native.source(m) for m in native.MODULES}
    done: dict[str, list[str]] = {}
    src.mkdir(parents=True, exist_ok=True)
    shutil.copy2(ROOT / "pyproject.toml", src / "pyproject.toml")
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out = src / path.relative_to(ROOT)
            out.parent.mkdir(parents=True, exist_ok=True)
            text = path.read_text(encoding="utf-8")
            if path in compiled:
                text, classes = with_fast_inits(text, str(path))
                if classes:
                    done[str(path.relative_to(ROOT))] = classes
            out.write_text(text, encoding="utf-8")
    return done


def build(native: ModuleType, use_cache: bool = True) -> None:
    """Restore the build of these inputs from the cache, or compile it (and keep it there)."""
    import native_cache

    t0 = time.monotonic()
    clean(native)
    folder = load_native("cache_dir").cache_dir() if use_cache else None
    k = native_cache.key(ROOT, build_inputs()) if folder is not None else None
    if folder is None or k is None:
        compile_all(native)
        return
    entry = folder / "native" / k
    if native_cache.restore(ROOT, entry) is not None:  # every stored file verified
        write_manifest(native)
        print(
            f"native: {len(native.MODULES)} modules as built before, from the build cache "
            f"{entry} in {time.monotonic() - t0:.2f} s (same sources, settings and toolchain; "
            "`python tools/native.py build --no-cache` compiles them)"
        )
        return
    compile_all(native)
    native_cache.store(ROOT, folder, k, built_files(native))


def compile_all(native: ModuleType) -> None:
    """Compile MODULES into a tree without extensions (:func:`clean` first)."""
    from mypyc.build import mypycify  # the build needs mypy; running the result does not
    from setuptools import Distribution

    t0 = time.monotonic()
    paths = [str(native.source(m).relative_to(ROOT)) for m in native.MODULES]
    print(f"native: compiling {len(paths)} modules with mypyc (a C compiler runs; about a minute)")
    with tempfile.TemporaryDirectory(prefix="teleop-native-") as tmp:
        src = Path(tmp) / "src"
        transformed = build_copy(native, src)
        n = sum(len(v) for v in transformed.values())
        print(f"native: {n} frozen dataclasses get a compiled __init__ (tools/fast_init.py)")
        os.chdir(src)
        # multi_file: one C file per module instead of one for the whole group, so gcc gets
        # small units it optimises faster, and they compile in parallel (compile_in_parallel)
        ext = mypycify(
            paths, opt_level="3", group_name=native.GROUP, target_dir=f"{tmp}/c", multi_file=True
        )
        group_dir = f"{tmp}/c/{native.GROUP.rpartition('.')[0].replace('.', '/')}"
        for e in ext:  # mypyc writes the group's headers beside its package, not at the top
            e.include_dirs.append(group_dir)
        compile_in_parallel(os.cpu_count() or 1)
        dist = Distribution({"name": "teleop-native", "ext_modules": ext})
        dist.script_args = [
            "-q",
            "build_ext",
            "--inplace",
            "--build-temp",
            f"{tmp}/obj",
            "--parallel",
            str(os.cpu_count() or 1),
        ]
        dist.parse_command_line()
        dist.run_commands()
        os.chdir(ROOT)
        suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
        for pkg in PACKAGES:
            for built in (src / pkg).rglob("*"):
                if built.name.endswith(suffixes):
                    shutil.move(built, ROOT / built.relative_to(src))
    write_manifest(native)
    missing = [m for m in native.MODULES if not native.extensions(m)]
    if missing:
        sys.exit(f"native: the build produced no extension for {', '.join(missing)}")
    print(f"native: {len(paths)} modules compiled in {time.monotonic() - t0:.0f} s")


def main(argv: list[str]) -> int:
    native = load_native()
    cmd = argv[0] if argv else "status"
    if cmd == "build":
        build(native, use_cache="--no-cache" not in argv)
        # Freeing mypy's object graph at interpreter exit takes seconds, and nothing is left
        # to clean up: leave at once.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    elif cmd == "clean":
        for p in clean(native):
            print(f"native: removed {p.relative_to(ROOT)}")
    elif cmd == "sources":
        print(" ".join(str(native.source(m).relative_to(ROOT)) for m in native.MODULES))
    elif cmd == "status":
        stale = {m for pkg in PACKAGES for m in native.stale(pkg, thorough=True)}
        built = [m for m in native.MODULES if native.extensions(m) and m not in stale]
        if "--quiet" not in argv:
            for m in native.MODULES:
                state = "stale" if m in stale else "compiled" if m in built else "source"
                print(f"{m:28s} {state}")
            for m in sorted(stale - set(native.MODULES)):
                print(f"{m:28s} stale (no longer listed: `make native` removes it)")
        print(
            f"native: {len(built)} of {len(native.MODULES)} per-tick modules compiled and "
            f"current, {len(stale)} stale"
        )
        return 1 if stale or len(built) < len(native.MODULES) else 0
    else:
        print(__doc__, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
