"""Run recordings: MCAP channels/schemas/payloads, CSV determinism, summary figures."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from common import __version__
from common.messages import Cmd, Feedback, State, examples
from lab.recording import (
    CSV_COLUMNS,
    CSV_NAME,
    EVENTS,
    MCAP_NAME,
    SUMMARY_NAME,
    TOPICS,
    Recorder,
    RecordingError,
    from_json,
    message_schema,
    read_mcap,
)

CMD, FEEDBACK, STATE, SCAN, *_ = examples()
EXTRA_KEYS = ("E_master", "E_slave")

Record = tuple[float, str, Any, dict[str, Any]]
"""(run time [s], topic, message or (kind, detail), keyword arguments of the state call)."""


def synthetic_run(duration: float = 4.0) -> list[Record]:
    """A 4-s drive in the triangle world: cmd/feedback at 100 Hz, state 50 Hz, scan 10 Hz."""
    out: list[Record] = [(0.0, EVENTS, ("start", "synthetic"), {})]
    contacts = 0
    for i in range(round(duration / 0.01)):
        t = i * 0.01
        a = 0.4 * t
        x, y, phi = 3.0 + 1.5 * math.sin(a), 3.0 - 1.5 * math.cos(a), a
        locked = 1.5 <= t < 2.5
        fo = (0.8 * math.sin(3.0 * t), 1.5 * math.cos(2.0 * t))
        fv = (-0.9 * math.cos(phi), -0.9 * math.sin(phi)) if locked else (0.0, 0.0)
        force = (fo[0] + fv[0], fo[1] + fv[1])
        vel = (0.2 * math.cos(a), 0.2 * math.sin(a))
        cmd = Cmd(
            seq=i, stamp=t, session="s1", enable=True, L=0.3, vel=vel, acc=(0.0, 0.0),
            energy_in=0.1 * t,
        )  # fmt: skip
        fb = Feedback(
            seq=i, stamp=t, cmd_seq=i - 1, cmd_stamp=max(t - 0.01, 0.0),
            force=force, force_obstacles=fo, force_virtual=fv,
            energy_in=0.05 * t, energy_observed=0.02 * t - 0.01, damping=0.0, dissipated=0.0,
        )  # fmt: skip
        out += [(t, "/cmd", cmd, {}), (t, "/feedback", fb, {})]
        if i == 250:
            contacts += 1
            out.append((t, EVENTS, ("contact", "front bumper"), {}))
        if i % 2 == 0:
            state = dataclasses.replace(
                STATE, seq=i // 2, stamp=t, pose=(x, y, phi), speed=(0.6, 0.4),
                ref_point=(x + 0.3 * math.cos(phi), y + 0.3 * math.sin(phi)), target=(x, y),
                L=0.3 + 0.05 * math.sin(t), mode="driving" if t < 3.5 else "stopped",
                contacts=contacts, min_clearance=1.0 - 0.2 * t, locked=locked, force=force,
            )  # fmt: skip
            kwargs = {
                "device_force": (0.5 * force[0], 0.5 * force[1]),
                "extra": {"E_master": 0.01 * t, "E_slave": 0.02 * t - 0.01},
            }
            out.append((t, "/state", state, kwargs))
        if i % 10 == 0:
            scan = dataclasses.replace(SCAN, seq=i // 10, stamp=t, pose=(x, y, phi))
            out.append((t, "/scan", scan, {}))
    out.append((duration, EVENTS, ("stop", "end of run"), {}))
    return out


def record(out_dir: Path, records: list[Record], meta: dict[str, Any] | None = None) -> Path:
    """Write ``records`` with a Recorder into ``out_dir``; returns ``out_dir``."""
    meta = {"scenario": "synthetic", "seed": 7, "world": "triangle"} if meta is None else meta
    with Recorder(out_dir, meta) as rec:
        for t, topic, msg, kwargs in records:
            if topic == EVENTS:
                rec.event(t, *msg)
            else:
                getattr(rec, topic.lstrip("/"))(t, msg, **kwargs)
    return out_dir


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Record]]:
    records = synthetic_run()
    return record(tmp_path_factory.mktemp("run"), records), records


def _matches(value: Any, schema: dict[str, Any]) -> bool:
    """Minimal JSON-schema check (the subset message_schema emits)."""
    kind = schema["type"]
    kinds = kind if isinstance(kind, list) else [kind]
    py: dict[str, type | tuple[type, ...]] = {
        "number": (int, float), "integer": int, "boolean": bool, "string": str,
        "array": list, "object": dict, "null": type(None),
    }  # fmt: skip
    if not any(isinstance(value, py[k]) for k in kinds):
        return False
    if isinstance(value, bool) and "boolean" not in kinds:
        return False
    if isinstance(value, list):
        n_ok = schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value))
        return n_ok and all(_matches(e, schema["items"]) for e in value)
    if isinstance(value, dict) and "properties" in schema:
        if not set(schema["required"]) <= value.keys() <= schema["properties"].keys():
            return False
        return all(_matches(v, schema["properties"][k]) for k, v in value.items())
    if isinstance(value, dict):
        return all(_matches(v, schema["additionalProperties"]) for v in value.values())
    return True


def test_mcap_channels_and_schemas_are_json(run: tuple[Path, list[Record]]) -> None:
    path = run[0] / MCAP_NAME
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {*TOPICS, EVENTS}
    for topic, channel in channels.items():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        body = json.loads(schema.data)
        if topic in TOPICS:
            cls = TOPICS[topic]
            assert body == message_schema(cls)
            assert body["required"] == [f.name for f in dataclasses.fields(cls)]
    assert "m, m, rad" in json.loads(summary.schemas[channels["/state"].schema_id].data)[
        "properties"]["pose"]["description"]  # fmt: skip
    assert meta["run"]["scenario"] == "synthetic" and meta["run"]["seed"] == "7"
    assert meta["run"]["software"] == __version__


def test_message_counts_match_what_was_published(run: tuple[Path, list[Record]]) -> None:
    out, records = run
    expected = {topic: sum(r[1] == topic for r in records) for topic in (*TOPICS, EVENTS)}
    assert expected == {"/state": 200, "/feedback": 400, "/cmd": 400, "/scan": 40, "/events": 3}
    recorded = read_mcap(out / MCAP_NAME)
    assert {topic: len(msgs) for topic, msgs in recorded.items()} == expected
    assert json.loads((out / SUMMARY_NAME).read_text())["messages"] == expected
    with open(out / MCAP_NAME, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    by_id = {c.id: c.topic for c in summary.channels.values()}
    counts = summary.statistics.channel_message_counts
    assert {by_id[i]: n for i, n in counts.items()} == expected


def test_payloads_round_trip_and_match_their_schema(run: tuple[Path, list[Record]]) -> None:
    out, records = run
    recorded = read_mcap(out / MCAP_NAME)
    for topic in (*TOPICS, EVENTS):
        sent = [r for r in records if r[1] == topic]
        schema = message_schema(TOPICS[topic]) if topic in TOPICS else None
        for (t, _, msg, kwargs), (ns, payload) in zip(sent, recorded[topic], strict=True):
            assert ns == round(t * 1e9)
            if topic == EVENTS:
                assert payload == {"kind": msg[0], "detail": msg[1]}
                continue
            assert schema is not None and _matches(payload, schema), payload
            assert from_json(TOPICS[topic], payload) == msg
            if topic == "/state":
                assert payload["device_force"] == list(kwargs["device_force"])
                assert payload["extra"] == kwargs["extra"]


def test_csv_has_one_row_per_state_with_exact_values(run: tuple[Path, list[Record]]) -> None:
    out, records = run
    with open(out / CSV_NAME, newline="") as f:
        rows = list(csv.DictReader(f))
    states = [r for r in records if r[1] == "/state"]
    assert list(rows[0]) == [*CSV_COLUMNS, *EXTRA_KEYS]
    assert len(rows) == len(states)
    for row, (t, _, msg, kwargs) in zip(rows, states, strict=True):
        assert float(row["t"]) == t and float(row["phi"]) == msg.pose[2]
        assert (float(row["fx"]), float(row["fy"])) == msg.force
        assert float(row["f_dev_x"]) == kwargs["device_force"][0]
        assert float(row["E_slave"]) == kwargs["extra"]["E_slave"]
        assert row["mode"] == msg.mode and row["locked"] == ("1" if msg.locked else "0")
    # fo/fv come from the feedback recorded just before each state (same t here).
    feedback = {r[0]: r[2] for r in records if r[1] == "/feedback"}
    assert float(rows[80]["fv_x"]) == feedback[float(rows[80]["t"])].force_virtual[0] != 0.0


def test_identical_runs_give_identical_bytes(tmp_path: Path) -> None:
    records = synthetic_run(1.0)
    a, b = record(tmp_path / "a", records), record(tmp_path / "b", records)
    for name in (CSV_NAME, SUMMARY_NAME, MCAP_NAME):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def _square_state(i: int, t: float, x: float, y: float, force: float) -> State:
    return dataclasses.replace(
        STATE, seq=i, stamp=t, pose=(x, y, 0.0), force=(0.0, force),
        min_clearance=0.3 + abs(t - 6.0) / 10.0, contacts=i // 400,
    )  # fmt: skip


def test_summary_of_a_known_square(tmp_path: Path) -> None:
    # 2 m square at 0.5 m/s sampled at 50 Hz: 16 s, 8 m; |F| = 3 N for t in [2, 5).
    with Recorder(tmp_path, {"scenario": "square"}, force_threshold=1.0) as rec:
        for i in range(801):
            t = i / 50.0
            s = (0.5 * t) % 8.0 if i < 800 else 0.0
            side, u = divmod(s, 2.0)
            x, y = [(u, 0.0), (2.0, u), (2.0 - u, 2.0), (0.0, 2.0 - u)][int(side)]
            rec.state(t, _square_state(i, t, x, y, 3.0 if 2.0 <= t < 5.0 else 0.5),
                      device_force=(0.0, -2.5 if t == 3.0 else 0.1))  # fmt: skip
        rec.feedback(16.0, dataclasses.replace(FEEDBACK, force=(4.0, 3.0)))
        rec.set_rtt([float(k) for k in range(1, 101)])
    summary = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert summary["status"] == "ok"
    assert summary["duration_s"] == 16.0
    assert summary["path_length_m"] == pytest.approx(8.0, abs=1e-9)
    assert summary["mean_speed_mps"] == pytest.approx(0.5, abs=1e-9)
    assert summary["time_above_threshold_s"] == pytest.approx(3.0, abs=1e-9)
    assert summary["max_force_N"] == 5.0  # the feedback's (4, 3)
    assert summary["max_device_force_N"] == 2.5
    assert summary["min_clearance_m"] == pytest.approx(0.3)  # at t = 6 s
    assert summary["contacts"] == 2
    assert summary["rtt_p50_ms"] == pytest.approx(50.5)
    assert summary["rtt_p99_ms"] == pytest.approx(99.01)
    assert summary["rtt_samples"] == 100
    assert summary["meta"] == {"software": __version__, "scenario": "square"}


def test_summary_without_rtt_or_device_force_has_nulls(tmp_path: Path) -> None:
    with Recorder(tmp_path, {}) as rec:
        rec.state(0.0, STATE)
    summary = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert summary["rtt_p50_ms"] is None and summary["max_device_force_N"] is None
    assert summary["path_length_m"] == 0.0 and summary["mean_speed_mps"] == 0.0


def test_an_exception_in_the_run_still_writes_everything(tmp_path: Path) -> None:
    with pytest.raises(KeyError), Recorder(tmp_path, {}) as rec:
        rec.state(0.5, STATE)
        raise KeyError("boom")
    summary = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert summary["status"] == "error: KeyError"
    assert len(read_mcap(tmp_path / MCAP_NAME)["/state"]) == 1
    with pytest.raises(RecordingError, match="closed"):
        rec.state(1.0, STATE)


def test_empty_run_writes_a_header_only_csv(tmp_path: Path) -> None:
    Recorder(tmp_path, {}).close()
    assert (tmp_path / CSV_NAME).read_text() == ",".join(CSV_COLUMNS) + "\n"
    assert read_mcap(tmp_path / MCAP_NAME) == {t: [] for t in (*TOPICS, EVENTS)}


@pytest.mark.parametrize("t", [-0.001, math.nan, math.inf])
def test_bad_run_time_is_refused(tmp_path: Path, t: float) -> None:
    with Recorder(tmp_path, {}) as rec, pytest.raises(RecordingError, match="run time"):
        rec.cmd(t, CMD)


def test_extra_names_must_not_shadow_columns(tmp_path: Path) -> None:
    with Recorder(tmp_path, {}) as rec, pytest.raises(RecordingError, match="clash"):
        rec.state(0.0, STATE, extra={"x": 1.0})


def test_late_extra_keys_and_missing_ones(tmp_path: Path) -> None:
    with Recorder(tmp_path, {}) as rec:
        rec.state(0.0, STATE, extra={"E_master": 1.0})
        rec.state(0.02, STATE, extra={"E_slave": 2.0})
    with open(tmp_path / CSV_NAME, newline="") as f:
        rows = list(csv.DictReader(f))
    assert "E_slave" not in rows[0] and rows[1]["E_master"] == "nan"


def test_csv_rows_are_the_csv_modules_text_also_for_a_mode_that_needs_quoting(
    tmp_path: Path,
) -> None:
    """The recorder writes rows without the csv module where nothing needs quoting: the text
    must be what the module writes, and a mode that does need it must still be quoted."""
    states = [
        dataclasses.replace(STATE, stamp=0.5, pose=(0.1, -2.937, 1e-17), contacts=3),
        dataclasses.replace(STATE, mode='odd, "quoted"\nmode', locked=True),
    ]
    with Recorder(tmp_path, {}) as rec:
        for k, st in enumerate(states):
            rec.state(0.02 * k, st, device_force=(math.nan, 2.5), extra={"E_slave": 1 / 3})
    text = (tmp_path / CSV_NAME).read_text()
    with open(tmp_path / CSV_NAME, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[2][CSV_COLUMNS.index("mode")] == 'odd, "quoted"\nmode'
    # the csv module's text of the same typed values: floats (repr), two ints, the mode
    expected = io.StringIO()
    writer = csv.writer(expected, lineterminator="\n")
    writer.writerow(rows[0])
    for row in rows[1:]:
        writer.writerow(
            [c if name == "mode" else int(c) if name in ("contacts", "locked") else float(c)
             for name, c in zip(rows[0], row, strict=True)]
        )  # fmt: skip
    assert text == expected.getvalue()


def test_non_finite_values_are_recorded_as_null(tmp_path: Path) -> None:
    with Recorder(tmp_path, {}) as rec:
        rec.feedback(0.0, dataclasses.replace(FEEDBACK, force=(math.nan, 1.0)))
    (_, payload), = read_mcap(tmp_path / MCAP_NAME)["/feedback"]  # fmt: skip
    assert payload["force"] == [None, 1.0]


def test_unreadable_recording_is_a_recording_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not a readable MCAP"):
        read_mcap(bad)
    with pytest.raises(RecordingError, match="cannot read"):
        read_mcap(tmp_path / "missing.mcap")


def test_from_json_names_missing_fields() -> None:
    payload = json.loads(json.dumps(dataclasses.asdict(CMD)))
    del payload["L"]
    with pytest.raises(RecordingError, match="Cmd lacks L"):
        from_json(Cmd, payload)
