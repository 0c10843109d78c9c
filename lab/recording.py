"""Run recordings: one directory per run holding ``run.mcap``, ``signals.csv``, ``summary.json``.

* ``run.mcap`` (opens in Foxglove): JSON channels ``/state``, ``/feedback``, ``/cmd``, ``/scan``
  (each message's wire fields, schemas generated from :mod:`common.messages`) and ``/events``
  (``kind``, ``detail``). ``log_time`` is the run clock ``t`` (simulated time for lockstep runs,
  monotonic time for live ones) in ns. A ``/state`` record may also carry ``device_force``
  (force rendered on the haptic device, N) and ``extra`` (named floats, e.g. passivity
  observer energies in J); replay drops both. The run ``meta`` is stored as metadata ``run``.
* ``signals.csv``: one row per recorded state, columns :data:`CSV_COLUMNS` then the ``extra``
  keys of the first state; floats written with ``repr`` (shortest round-trip form), so two
  identical runs give byte-identical files; missing values read ``nan``; ``locked`` is 0/1.
* ``summary.json`` on close: see :meth:`Recorder.summary`.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import itertools
import json
import logging
import math
import re
import sys
import typing
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Final

import numpy as np
import orjson
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import common
from common import native
from common.errors import TeleopError
from common.messages import MESSAGE_TYPES, Cmd, Feedback, Message, Scan, State, Vec2

log = logging.getLogger(__name__)

MCAP_NAME: Final = "run.mcap"
CSV_NAME: Final = "signals.csv"
_PLAIN: Final = re.compile(r"[^,\"\r\n]*")
"""A CSV cell the csv module writes as it is (no delimiter, quote or line break)."""
SUMMARY_NAME: Final = "summary.json"
EVENTS: Final = "/events"
TOPICS: Final[dict[str, type[Message]]] = {
    "/state": State,
    "/feedback": Feedback,
    "/cmd": Cmd,
    "/scan": Scan,
}
"""MCAP topic of each recorded wire message type."""
CSV_COLUMNS: Final = (
    "t", "x", "y", "phi", "v", "omega", "L", "ref_x", "ref_y", "target_x", "target_y",
    "fx", "fy", "fo_x", "fo_y", "fv_x", "fv_y", "f_dev_x", "f_dev_y",
    "clearance", "contacts", "mode", "locked",
)  # fmt: skip
"""Fixed columns of ``signals.csv``: s, m, rad, m/s, rad/s, m, N (world frame), m, count."""

_NAN = float("nan")
_EVENT_SCHEMA: Final = {
    "title": "Event",
    "description": "Something that happened during the run (start, contact, stop, ...).",
    "type": "object",
    "properties": {"kind": {"type": "string"}, "detail": {"type": "string"}},
    "required": ["kind", "detail"],
}


class RecordingError(TeleopError, ValueError):
    """A run recording cannot be written or read (says which file or value and why)."""


def _json_type(tp: Any) -> dict[str, Any]:
    scalars = {bool: "boolean", int: "integer", float: "number", str: "string"}
    if tp in scalars:
        return {"type": scalars[tp]}
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return {"type": "array", "items": _json_type(args[0])}
    if origin is tuple and len(set(args)) == 1:
        n = len(args)
        return {"type": "array", "items": _json_type(args[0]), "minItems": n, "maxItems": n}
    if origin is dict and args[0] is str:
        return {"type": "object", "additionalProperties": _json_type(args[1])}
    raise TypeError(f"no JSON schema for field type {tp!r}")


def _class_source(cls: type) -> ast.ClassDef:
    """:func:`common.native.class_source`, failing as a RecordingError."""
    try:
        return native.class_source(cls)
    except (OSError, SyntaxError, LookupError) as exc:
        raise RecordingError(f"cannot read the source of {cls.__name__}: {exc}") from exc


def _field_hints(cls: type) -> dict[str, Any]:
    """Field name → type of a dataclass, evaluated from its source annotations."""
    namespace = vars(sys.modules[cls.__module__])
    return {
        stmt.target.id: eval(ast.unparse(stmt.annotation), namespace)
        for stmt in _class_source(cls).body
        if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
    }


def _field_docs(cls: type) -> dict[str, str]:
    """The docstrings under the dataclass fields of ``cls`` (they carry the units)."""
    docs: dict[str, str] = {}
    for field, doc in itertools.pairwise(_class_source(cls).body):
        if (
            isinstance(field, ast.AnnAssign)
            and isinstance(field.target, ast.Name)
            and isinstance(doc, ast.Expr)
            and isinstance(doc.value, ast.Constant)
            and isinstance(doc.value.value, str)
        ):
            docs[field.target.id] = doc.value.value
    return docs


def message_schema(cls: type[Message]) -> dict[str, Any]:
    """JSON schema (draft 2020-12) of the JSON form of a wire message class.

    The State schema also declares the recorder's optional ``device_force`` and ``extra``.
    """
    hints = _field_hints(cls)
    docs = _field_docs(cls)
    props = {}
    for f in dataclasses.fields(cls):
        props[f.name] = _json_type(hints[f.name])
        if f.name in docs:
            props[f.name]["description"] = docs[f.name]
    required = list(props)
    if cls is State:
        props["device_force"] = {
            **_json_type(Vec2),
            "description": "Force rendered on the haptic device, world X/Y axes, N (recorder)",
        }
        props["extra"] = {
            "type": "object",
            "additionalProperties": {"type": ["number", "null"]},
            "description": "Further named signals, e.g. passivity energies in J (recorder)",
        }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": cls.__name__,
        "description": (ast.get_docstring(_class_source(cls), clean=False) or "").strip(),
        "type": "object",
        "properties": props,
        "required": required,
    }


_NAMES: Final = {cls: tuple(f.name for f in dataclasses.fields(cls)) for cls in MESSAGE_TYPES}


def to_json(msg: Message) -> dict[str, Any]:
    """The JSON form of a wire message: its fields by name (tuples become arrays)."""
    return {name: getattr(msg, name) for name in _NAMES[type(msg)]}


def _tuples(x: Any) -> Any:
    return tuple(_tuples(e) for e in x) if isinstance(x, list) else x


def from_json(cls: type[Message], payload: Mapping[str, Any]) -> Message:
    """The wire message ``cls`` of a recorded JSON form (recorder-only keys are dropped)."""
    names = _NAMES[cls]
    missing = [n for n in names if n not in payload]
    if missing:
        raise RecordingError(f"recorded {cls.__name__} lacks {', '.join(missing)}")
    return cls(**{n: _tuples(payload[n]) for n in names})


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, list | tuple):
        return [_finite(e) for e in x]
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    return x


def _dumps(payload: Mapping[str, Any]) -> bytes:
    """Compact JSON of one message. orjson writes NaN and ±inf as null (they are not JSON, and
    Foxglove would reject the message) and floats in their shortest round-trip form, as
    ``json`` does, at a fraction of its cost (``python -m bench.bench_recording``)."""
    return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)


def _ns(t: float) -> int:
    if not math.isfinite(t) or t < 0.0:
        raise RecordingError(f"run time t = {t!r} s must be finite and >= 0")
    return round(t * 1e9)


def _norm(f: Sequence[float]) -> float:
    return math.hypot(float(f[0]), float(f[1]))


class Recorder:
    """Record one run into ``out_dir`` (created); a context manager, closing writes the summary.

    ``meta`` (JSON-serialisable: scenario name, seed, world, ...) is stored in the MCAP and the
    summary, with ``software`` defaulting to ``common.__version__``. ``force_threshold`` [N]
    is the |F| above which :meth:`summary` counts time. Every method takes ``t``, the run
    clock in s (≥ 0).
    """

    def __init__(
        self, out_dir: str | Path, meta: Mapping[str, Any], *, force_threshold: float = 1.0
    ) -> None:
        if not force_threshold >= 0.0:
            raise RecordingError(f"force_threshold = {force_threshold!r} N must be >= 0")
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.meta: dict[str, Any] = {"software": common.__version__, **meta}
        self.force_threshold = force_threshold
        self._mcap = open(self.out_dir / MCAP_NAME, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(self._mcap, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"passive-teleop {common.__version__}")
        self._writer.add_metadata(
            "run", {k: v if isinstance(v, str) else json.dumps(v) for k, v in self.meta.items()}
        )
        self._channels: dict[str, int] = {}
        for topic, cls in TOPICS.items():
            self._channel(topic, cls.__name__, message_schema(cls))
        self._channel(EVENTS, "Event", _EVENT_SCHEMA)
        self._csv = open(self.out_dir / CSV_NAME, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._rows = csv.writer(self._csv, lineterminator="\n")
        self._extra_keys: tuple[str, ...] | None = None
        self._warned_keys: set[str] = set()
        self._feedback: Feedback | None = None
        self._rtt: list[float] = []
        self._closed = False
        self.status = "ok"
        self.counts: Counter[str] = Counter({topic: 0 for topic in self._channels})
        self.events: Counter[str] = Counter()
        # Running statistics (see summary()).
        self._t_first = self._t_last = self._state_t0 = _NAN
        self._prev: tuple[float, float, float, float] | None = None  # t, x, y, |F|
        self._path = self._above = self._max_force = 0.0
        self._max_device: float | None = None
        self._min_clearance: float | None = None
        self._contacts = 0

    def _channel(self, topic: str, name: str, schema: Mapping[str, Any]) -> None:
        data = json.dumps(schema, indent=1).encode()
        schema_id = self._writer.register_schema(f"passive_teleop.{name}", "jsonschema", data)
        self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)

    def _write(self, topic: str, t: float, payload: Mapping[str, Any], seq: int = 0) -> None:
        if self._closed:
            raise RecordingError(f"recorder of {self.out_dir} is closed; start a new one")
        ns = _ns(t)
        self._writer.add_message(self._channels[topic], ns, _dumps(payload), ns, seq % 2**32)
        self.counts[topic] += 1
        self._t_first = t if math.isnan(self._t_first) else min(self._t_first, t)
        self._t_last = t if math.isnan(self._t_last) else max(self._t_last, t)

    def state(
        self,
        t: float,
        msg: State,
        *,
        device_force: Vec2 | None = None,
        extra: Mapping[str, float] | None = None,
    ) -> None:
        """Record a State at run time ``t`` [s]: MCAP message, CSV row and statistics.

        ``device_force`` [N] is the force rendered on the haptic device (device frame axes
        mapped to world X/Y), ``extra`` further named signals (e.g. ``E_master`` [J]).
        """
        payload = to_json(msg)
        if device_force is not None:
            payload["device_force"] = [float(device_force[0]), float(device_force[1])]
        if extra:
            payload["extra"] = {str(k): float(v) for k, v in extra.items()}
        self._write("/state", t, payload, msg.seq)
        self._row(t, msg, device_force, extra or {})
        self._update(t, msg, device_force)

    def feedback(self, t: float, msg: Feedback) -> None:
        """Record a Feedback at ``t`` [s]; its F_o and F_v fill the next CSV rows."""
        self._write("/feedback", t, to_json(msg), msg.seq)
        self._feedback = msg
        self._max_force = max(self._max_force, _norm(msg.force))

    def cmd(self, t: float, msg: Cmd) -> None:
        """Record a Cmd at ``t`` [s]."""
        self._write("/cmd", t, to_json(msg), msg.seq)

    def scan(self, t: float, msg: Scan) -> None:
        """Record a Scan at ``t`` [s]."""
        self._write("/scan", t, to_json(msg), msg.seq)

    def event(self, t: float, kind: str, detail: str = "") -> None:
        """Record an event ``kind`` (e.g. ``"contact"``) with free text ``detail`` at ``t`` [s]."""
        self._write(EVENTS, t, {"kind": kind, "detail": detail})
        self.events[kind] += 1

    def set_rtt(self, samples_ms: Sequence[float]) -> None:
        """Round-trip times of the run [ms], summarised as p50/p99 in the summary."""
        self._rtt = [float(x) for x in samples_ms if math.isfinite(x)]

    def _row(self, t: float, msg: State, dev: Vec2 | None, extra: Mapping[str, float]) -> None:
        if self._extra_keys is None:
            clash = sorted(set(extra) & set(CSV_COLUMNS))
            if clash:
                raise RecordingError(f"extra signal name(s) {clash} clash with CSV columns")
            self._extra_keys = tuple(extra)
            self._rows.writerow((*CSV_COLUMNS, *self._extra_keys))
        for key in extra.keys() - set(self._extra_keys) - self._warned_keys:
            log.warning("extra signal %r first seen after the first state: not in the CSV", key)
            self._warned_keys.add(key)
        fb = self._feedback
        fo = fb.force_obstacles if fb else (_NAN, _NAN)
        fv = fb.force_virtual if fb else (_NAN, _NAN)
        dev = dev if dev is not None else (_NAN, _NAN)
        x, y, phi = msg.pose
        floats = (
            t, x, y, phi, *msg.speed, msg.L, *msg.ref_point, *msg.target, *msg.force, *fo, *fv,
            *dev, msg.min_clearance,
        )  # fmt: skip
        # The text the csv module would write, without its per-character scan of each field
        # (most of a row's cost): a float as repr (the shortest round-trip form), an int as
        # str; float() first also makes a numpy scalar, or an int where a float is meant, a
        # float (one text for one value, compiled or not). Only ``mode`` could need quoting;
        # a mode with a delimiter, quote or line break goes through the csv module.
        mode = str(msg.mode)
        cells = [
            *map(repr, map(float, floats)),
            str(int(msg.contacts)),
            mode,
            "1" if msg.locked else "0",
            *[repr(float(extra.get(k, _NAN))) for k in self._extra_keys],
        ]
        if _PLAIN.fullmatch(mode):
            self._csv.write(",".join(cells) + "\n")
        else:
            self._rows.writerow(cells)

    def _update(self, t: float, msg: State, dev: Vec2 | None) -> None:
        x, y = float(msg.pose[0]), float(msg.pose[1])
        force = _norm(msg.force)
        if self._prev is None:
            self._state_t0 = t
        else:
            t0, x0, y0, f0 = self._prev
            self._path += math.hypot(x - x0, y - y0)
            if f0 > self.force_threshold:
                self._above += t - t0
        self._prev = (t, x, y, force)
        self._max_force = max(self._max_force, force)
        if dev is not None:
            self._max_device = max(self._max_device or 0.0, _norm(dev))
        clearance = float(msg.min_clearance)
        if self._min_clearance is None or clearance < self._min_clearance:
            self._min_clearance = clearance
        self._contacts = msg.contacts

    def summary(self) -> dict[str, Any]:
        """Figures of the run so far (written to ``summary.json`` by :meth:`close`).

        ``duration_s`` spans every record; ``path_length_m`` sums the state-to-state distance
        of P0; ``mean_speed_mps`` is that over the time spanned by states; ``contacts`` is the
        last state's count; ``time_above_threshold_s`` counts state intervals that start with
        |F| > ``force_threshold_N``; ``max_force_N`` is the largest world |F| of states and
        feedback; ``max_device_force_N`` the largest rendered |f_dev| (None if never given);
        RTT percentiles are None without :meth:`set_rtt`.
        """
        span = self._prev[0] - self._state_t0 if self._prev else 0.0
        rtt = np.percentile(self._rtt, [50.0, 99.0]).tolist() if self._rtt else [None, None]
        return {
            "status": self.status,
            "duration_s": 0.0 if math.isnan(self._t_first) else self._t_last - self._t_first,
            "path_length_m": self._path,
            "mean_speed_mps": self._path / span if span > 0.0 else 0.0,
            "contacts": self._contacts,
            "min_clearance_m": self._min_clearance,
            "force_threshold_N": self.force_threshold,
            "time_above_threshold_s": self._above,
            "max_force_N": self._max_force,
            "max_device_force_N": self._max_device,
            "rtt_p50_ms": rtt[0],
            "rtt_p99_ms": rtt[1],
            "rtt_samples": len(self._rtt),
            "messages": dict(self.counts),
            "events": dict(sorted(self.events.items())),
            "meta": self.meta,
        }

    def close(self) -> None:
        """Finish the MCAP, flush the CSV and write ``summary.json`` (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._extra_keys is None:
            self._rows.writerow(CSV_COLUMNS)
        self._csv.close()
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._mcap.close()
        text = json.dumps(_finite(self.summary()), indent=2, allow_nan=False) + "\n"
        (self.out_dir / SUMMARY_NAME).write_text(text, encoding="utf-8")

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is not None:
            self.status = f"error: {exc_type.__name__}"
        self.close()


def iter_mcap(path: str | Path) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Every message of a recording as (topic, log_time [ns], decoded JSON), in time order."""
    try:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
                yield channel.topic, message.log_time, json.loads(message.data)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read recording: {exc.strerror}") from exc
    except (McapError, ValueError, EOFError) as exc:
        raise RecordingError(f"{path}: not a readable MCAP recording ({exc})") from exc


def read_mcap(path: str | Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """A recording by topic: ``{topic: [(log_time_ns, message_dict), ...]}`` in time order."""
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {t: [] for t in (*TOPICS, EVENTS)}
    for topic, ns, payload in iter_mcap(path):
        out.setdefault(topic, []).append((ns, payload))
    return out
