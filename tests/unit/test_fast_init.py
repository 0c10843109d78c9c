"""The written-out ``__init__`` of the per-tick frozen dataclasses (common/native.py, FAST_INIT).

Each is checked against the ``__init__`` that ``dataclasses`` generates for the same class
statement without it (built here from the source, interpreted): same arguments, same defaults,
every field set to its own argument. So a field added to one of these classes and forgotten in
its ``__init__`` (or a swapped pair, or a changed default) fails here, compiled or not.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import sys
import types
import typing
from typing import Any

import pytest

from common import native
from common.messages import Cmd, Feedback, Scan, State
from common.passivity import Admittance, Impedance, Port
from master.core import MasterPassivity, MasterTick
from master.device import DeviceSample
from master.mapping import MappedCommand
from slave.control import ControlOutput, Lookahead, Reference
from slave.dynamics import PlantState
from slave.messages_out import Mode
from slave.sim import Command, Tick
from slave.supervisor import Decision
from slave.target import TargetState
from slave.virtual_obstacle import VirtualObstacleOutput, VirtualObstacleState

FAST_INIT = (
    PlantState, MappedCommand, DeviceSample, Cmd, Feedback, State, Scan,
    Port, Impedance, Admittance, MasterTick, MasterPassivity, Lookahead, Reference,
    ControlOutput, Mode, Command, Tick, Decision, TargetState, VirtualObstacleState,
    VirtualObstacleOutput,
)  # fmt: skip
"""Every class whose ``__init__`` is written out (all built on every tick)."""


def reference(cls: type) -> type:
    """``cls`` as ``dataclasses`` builds it from its source with the written-out init removed."""
    module = sys.modules[cls.__module__]
    path = native.source(cls.__module__)
    node = copy.deepcopy(native.class_source(cls))  # shared node: edit a copy
    inits = [s for s in node.body if isinstance(s, ast.FunctionDef) and s.name == "__init__"]
    assert inits, f"{cls.__name__} has no written-out __init__ any more: drop it from FAST_INIT"
    node.body = [s for s in node.body if s not in inits]
    namespace = dict(vars(module))
    exec(compile(ast.Module([node], []), str(path), "exec"), namespace)
    ref: type = namespace[cls.__name__]
    return ref


def value(tp: Any, i: int) -> Any:
    """A value of type ``tp`` that differs from those made for other ``i``."""
    if tp is bool:
        return i % 2 == 0
    if tp is int:
        return 100 + i
    if tp is float:
        return 0.5 + i
    if tp is str:
        return f"s{i}"
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        return value(next(a for a in args if a is not type(None)), i)
    if dataclasses.is_dataclass(tp):
        assert isinstance(tp, type)
        a, kw = arguments(reference(tp) if tp in FAST_INIT else tp, with_defaults=True)
        return tp(*a, **kw)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return tuple(value(args[0], i * 10 + k) for k in range(3))
    if origin is tuple:
        return tuple(value(a, i * 10 + k) for k, a in enumerate(args))
    if origin is dict:
        return {f"k{i}": value(args[1], i)}
    raise TypeError(f"no test value for {tp!r}")


def arguments(ref: type, with_defaults: bool) -> tuple[list[Any], dict[str, Any]]:
    """Positional and keyword arguments for every field (or only the required ones)."""
    hints = typing.get_type_hints(ref)
    args: list[Any] = []
    kwargs: dict[str, Any] = {}
    for i, f in enumerate(dataclasses.fields(ref)):
        has_default = f.default is not dataclasses.MISSING
        if has_default and not with_defaults:
            continue
        v = value(hints[f.name], i)
        if f.kw_only:
            kwargs[f.name] = v
        else:
            args.append(v)
    return args, kwargs


@pytest.mark.parametrize("cls", FAST_INIT, ids=lambda c: c.__name__)
def test_written_out_init_sets_every_field_like_the_generated_one(cls: type) -> None:
    ref = reference(cls)
    assert [f.name for f in dataclasses.fields(cls)] == [f.name for f in dataclasses.fields(ref)]
    for with_defaults in (True, False):
        args, kwargs = arguments(ref, with_defaults)
        got, want = cls(*args, **kwargs), ref(*args, **kwargs)
        assert dataclasses.asdict(got) == dataclasses.asdict(want), (cls, with_defaults)


@pytest.mark.parametrize("cls", FAST_INIT, ids=lambda c: c.__name__)
def test_written_out_init_requires_what_the_generated_one_requires(cls: type) -> None:
    ref = reference(cls)
    args, kwargs = arguments(ref, with_defaults=False)
    for i in range(len(args)):
        with pytest.raises(TypeError):
            ref(*args[:i], **kwargs)
        with pytest.raises(TypeError):
            cls(*args[:i], **kwargs)
    for name in kwargs:
        rest = {k: v for k, v in kwargs.items() if k != name}
        with pytest.raises(TypeError):
            ref(*args, **rest)
        with pytest.raises(TypeError):
            cls(*args, **rest)


@pytest.mark.parametrize("cls", FAST_INIT, ids=lambda c: c.__name__)
def test_instances_stay_frozen(cls: type) -> None:
    args, kwargs = arguments(reference(cls), with_defaults=True)
    obj = cls(*args, **kwargs)
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(obj, name, getattr(obj, name))
