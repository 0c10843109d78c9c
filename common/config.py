"""Frozen, validated parameter dataclasses loaded from TOML.

Every numeric field of a parameter dataclass may carry an allowed range (see :func:`param`).
``__post_init__`` of those classes calls :func:`validate`, so an instance can never hold a value
outside its range. :func:`load` reads a TOML file into a dataclass tree and reports problems as
:class:`~common.errors.ConfigError` naming the file, the line, the key, the value and the range.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from common.errors import ConfigError

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class Range:
    """Allowed interval of a numeric parameter; open ends exclude the bound."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, value: float) -> bool:
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return not (self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi))

    def __str__(self) -> str:
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{left}{lo}, {hi}{right}"


def param(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    doc: str = "",
) -> Any:
    """A dataclass field with a default, an allowed range and a one-line doc (with units)."""
    rng = Range(lo, hi, lo_open, hi_open)
    return dataclasses.field(default=default, metadata={"range": rng, "doc": doc})


def validate(obj: Any, where: str = "") -> None:
    """Check every ranged numeric field of dataclass ``obj``; raise ConfigError if one is bad."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        rng: Range | None = f.metadata.get("range")
        key = f"{where}{f.name}"
        if isinstance(value, bool) or rng is None:
            continue
        if isinstance(value, int | float):
            if not math.isfinite(value):
                raise ConfigError(f"{key} = {value!r} is not a finite number (allowed {rng})")
            if not rng.contains(value):
                raise ConfigError(f"{key} = {value!r} is out of range (allowed {rng})")


def _key_line(text: str, table: str, key: str) -> int | None:
    """Best-effort line number (1-based) of ``key`` inside TOML table ``table`` ('' = root)."""
    current = ""
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line.startswith("[") and line.endswith("]"):
            current = line.strip("[]").strip()
            continue
        if current == table and line.split("=", 1)[0].strip() == key and "=" in line:
            return number
    return None


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _coerce(tp: Any, value: Any, key: str) -> Any:
    """Convert a TOML value to the annotated field type, or raise ConfigError."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _coerce(args[0], value, key)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} = {value!r} must be a number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} = {value!r} must be an integer")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r} must be true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r} must be a string")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key} = {value!r} must be an array")
        targs = typing.get_args(tp)
        if len(targs) == 2 and targs[1] is Ellipsis:
            return tuple(_coerce(targs[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(targs) != len(value):
            raise ConfigError(f"{key} = {value!r} must have {len(targs)} elements")
        pairs = enumerate(zip(targs, value, strict=True))
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in pairs)
    return value


def from_mapping(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from a (nested) mapping; unknown keys are an error."""
    if not _is_dataclass_type(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"unknown key {where}{unknown[0]!s} (known keys: {', '.join(sorted(names))})"
        )
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        tp = hints[name]
        key = f"{where}{name}"
        if _is_dataclass_type(tp):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{key} must be a table")
            kwargs[name] = from_mapping(tp, value, f"{key}.")
        else:
            kwargs[name] = _coerce(tp, value, key)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # Validation inside the constructor names the field with its own short prefix;
        # restate it with the full dotted path of the file so the line can be found.
        msg = str(exc)
        token = msg.split(" ", 1)[0]
        leaf = token.rsplit(".", 1)[-1]
        if leaf in names and token != f"{where}{leaf}":
            raise ConfigError(f"{where}{leaf}{msg[len(token) :]}") from exc
        raise


def load(path: str | Path, cls: type[T]) -> T:
    """Read TOML file ``path`` into dataclass ``cls``; errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from exc
    try:
        return from_mapping(cls, data)
    except ConfigError as exc:
        msg = str(exc).removeprefix("unknown key ")
        key = msg.split(" ", 1)[0].split("[", 1)[0]
        line = _find_key_line(text, key)
        where = f"{path}:{line}" if line else str(path)
        raise ConfigError(f"{where}: {exc}") from exc


def _find_key_line(text: str, dotted: str) -> int | None:
    """Line of a dotted key; falls back to shorter table paths (validation prefixes differ)."""
    parts = dotted.split(".")
    for start in range(len(parts)):
        sub = parts[start:]
        line = _key_line(text, ".".join(sub[:-1]), sub[-1])
        if line:
            return line
    return None


def with_overrides(obj: T, **changes: Any) -> T:
    """A copy of frozen dataclass ``obj`` with ``changes`` applied (and validated again)."""
    return dataclasses.replace(obj, **changes)  # type: ignore[type-var]


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def to_toml(obj: Any, table: str = "") -> str:
    """A TOML document of dataclass ``obj`` (every field, its range and doc as comments).

    ``load(path, type(obj))`` reads it back to an equal object; ``teleop slave --print-config``
    uses it to show every parameter with its default.
    """
    lines: list[str] = []
    nested: list[tuple[str, Any]] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            nested.append((f.name, value))
            continue
        if value is None:
            continue
        note = f.metadata.get("doc", "")
        rng = f.metadata.get("range")
        comment = "  # " + "; ".join(x for x in (note, f"allowed {rng}" if rng else "") if x)
        lines.append(f"{f.name} = {_toml_value(value)}{comment if comment.strip(' #') else ''}")
    out = "\n".join(lines)
    for name, value in nested:
        sub = f"{table}.{name}" if table else name
        body = to_toml(value, sub)
        out += f"\n\n[{sub}]\n{body}" if not body.startswith("\n") else f"\n\n[{sub}]{body}"
    return out.strip("\n") + "\n" if not table else out
