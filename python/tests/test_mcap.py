"""run.mcap read with the `mcap` package, as any other tool would read it: after
``fleet run paper-3 --out D`` the scene channel has one message per recorded tick, the true-pose
messages match trajectory.csv row for row, and every fault of the summary is an event on
``/events``. Foxglove's well-known schemas are protobuf; the few fields the test needs are read
with a small wire-format decoder below rather than a generated module."""

from __future__ import annotations

import json
import math
import re
import struct
from collections import defaultdict
from pathlib import Path
from typing import Dict, List, Tuple

from mcap.reader import make_reader

from conftest import run_fleet


# --- protobuf wire format: just enough for foxglove.PoseInFrame and foxglove.SceneUpdate ---

def _varint(b: bytes, i: int) -> Tuple[int, int]:
    shift = value = 0
    while True:
        c = b[i]
        i += 1
        value |= (c & 0x7F) << shift
        if c < 0x80:
            return value, i
        shift += 7


def _fields(b: bytes) -> Dict[int, list]:
    """field number → values (ints, doubles, or bytes of length-delimited fields)."""
    out: Dict[int, list] = defaultdict(list)
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _varint(b, i)
        elif wire == 1:
            (v,) = struct.unpack_from("<d", b, i)
            i += 8
        elif wire == 2:
            n, i = _varint(b, i)
            v = bytes(b[i : i + n])
            i += n
        elif wire == 5:
            (v,) = struct.unpack_from("<f", b, i)
            i += 4
        else:
            raise ValueError(f"wire type {wire}")
        out[num].append(v)
    return out


def _msg(b: bytes, num: int) -> Dict[int, list]:
    f = _fields(b)
    return _fields(f[num][0]) if num in f else defaultdict(list)


def _d(f: Dict[int, list], num: int) -> float:
    """A double field (proto3 leaves out zeros)."""
    return f[num][0] if num in f else 0.0


def _pose(pose: Dict[int, list]) -> Tuple[float, float, float]:
    """x, y and yaw of a foxglove.Pose (position 1, orientation 2)."""
    p = _fields(pose[1][0]) if 1 in pose else defaultdict(list)
    q = _fields(pose[2][0]) if 2 in pose else defaultdict(list)
    yaw = 2.0 * math.atan2(_d(q, 3), _d(q, 4))
    return _d(p, 1), _d(p, 2), yaw


def _same_angle(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, math.tau)) < 1e-9


# --- the record ---

def _read(path: Path):
    """(summary, {topic: [(log_time, schema name, data)]}) of a run.mcap closed properly."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "run.mcap was closed"
        by_topic: Dict[str, List[Tuple[int, str, bytes]]] = defaultdict(list)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic[channel.topic].append((message.log_time, schema.name, message.data))
    return summary, by_topic


def _csv_rows(out: Path) -> List[List[str]]:
    return [l.split(",") for l in (out / "trajectory.csv").read_text().splitlines()[1:]]


def _csv_line(v: dict) -> str:
    """A /robot/<i>/state message as the trajectory.csv row it stands for (shortest
    round-trip floats, as both the CSV and JSON write them)."""
    keys = ["t", "robot", "x", "y", "theta", "v", "omega", "light"]
    return ",".join(repr(float(v[k])) if k != "robot" else str(v[k]) for k in keys) + (
        ",1" if v["alive"] else ",0"
    )


def _norm(row: List[str]) -> str:
    """A CSV row with its floats as Python writes them (1.0 for 1, and so on)."""
    return ",".join(c if i in (1, 8) else repr(float(c)) for i, c in enumerate(row))


def test_run_mcap_of_paper_3_opens_with_the_mcap_package(fleet_bin, run_id, out_dir):
    r = run_fleet(fleet_bin, ["paper-3", "--out", str(out_dir), "--run-id", run_id, "-q",
                              "--no-plots"])
    assert r.returncode == 0, r.stderr
    summary, msgs = _read(out_dir / "run.mcap")
    rows = _csv_rows(out_dir)
    n = 3
    ticks = sorted({float(row[0]) for row in rows})
    assert len(rows) == n * len(ticks)
    assert len(ticks) == 3001, "30 s at 10 ms, record_every = 1, and the final state"

    # The channels and their schemas: Foxglove's well-known ones where they fit, else JSON
    # with a JSON schema.
    schemas = {
        c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                  c.message_encoding)
        for c in summary.channels.values()
    }
    assert schemas["/scene"] == ("foxglove.SceneUpdate", "protobuf", "protobuf")
    for i in range(n):
        assert schemas[f"/robot/{i}/pose"] == ("foxglove.PoseInFrame", "protobuf", "protobuf")
        for kind in ("state", "beacon", "cmd", "sense"):
            name, enc, msg_enc = schemas[f"/robot/{i}/{kind}"]
            assert (enc, msg_enc) == ("jsonschema", "json") and name.startswith("fleet."), kind
    for topic in ("/world/truth", "/world/links", "/events"):
        assert schemas[topic][1:] == ("jsonschema", "json"), topic
    for s in summary.schemas.values():
        if s.encoding == "jsonschema":
            assert json.loads(s.data)["type"] == "object", s.name

    # One scene per recorded tick, logged at its sim time (lockstep: tick × dt since the epoch).
    scenes = sorted(msgs["/scene"])
    assert len(scenes) == len(ticks)
    assert [t for t, _, _ in scenes] == [round(t * 1e9) for t in ticks]

    # Every scene is the whole scene: the source, the obstacles, every robot as an oriented
    # shape (body, heading arrow at its true heading, safety disc of radius
    # safety_distance_m / 2) and its estimate, at the positions of the CSV.
    scenario = (out_dir / "scenario.toml").read_text()
    safety = float(re.search(r"^safety_distance_m = (.+)$", scenario, re.M).group(1))
    obstacles = scenario.count("[[obstacles]]")
    by_t = defaultdict(dict)
    for row in rows:
        by_t[float(row[0])][int(row[1])] = row
    for (time_ns, _, data), t in zip(scenes[:: 100] + scenes[-1:], ticks[:: 100] + ticks[-1:]):
        entities = {}
        for e in _fields(data)[2]:
            f = _fields(e)
            entities[f[3][0].decode()] = f
        expected = {"source", *(f"obstacle/{k}" for k in range(obstacles)),
                    *(f"robot/{i}" for i in range(n)), *(f"estimate/{i}" for i in range(n))}
        assert set(entities) == expected, sorted(entities)
        for i in range(n):
            e = entities[f"robot/{i}"]
            assert e[2][0] == b"world"
            row = by_t[t][i]
            body, disc = (_fields(c) for c in e[10][:2])
            x, y, _ = _pose(_fields(body[1][0]))
            assert (x, y) == (float(row[2]), float(row[3])), (t, i)
            assert _d(_fields(disc[2][0]), 1) == safety, "the safety disc's diameter"
            ax, ay, heading = _pose(_fields(_fields(e[7][0])[1][0]))
            assert (ax, ay) == (x, y) and _same_angle(heading, float(row[4])), (t, i)

    # The true poses: /robot/<i>/pose (foxglove.PoseInFrame) and /robot/<i>/state (the CSV row
    # with more) match trajectory.csv row for row.
    for i in range(n):
        csv_i = [row for row in rows if int(row[1]) == i]
        poses = sorted(msgs[f"/robot/{i}/pose"])
        assert len(poses) == len(csv_i), i
        for (time_ns, _, data), row in zip(poses, csv_i):
            m = _fields(data)
            assert m[2][0] == b"world"
            ts = _fields(m[1][0])
            assert ts.get(1, [0])[0] * 10**9 + ts.get(2, [0])[0] == time_ns
            assert time_ns == round(float(row[0]) * 1e9)
            x, y, yaw = _pose(_fields(m[3][0]))
            assert (x, y) == (float(row[2]), float(row[3])), row
            assert _same_angle(yaw, float(row[4])), row
        states = [json.loads(d) for _, _, d in sorted(msgs[f"/robot/{i}/state"])]
        assert [_csv_line(v) for v in states] == [_norm(row) for row in csv_i], i


def test_every_fault_of_the_summary_is_an_event_in_run_mcap(fleet_bin, run_id, out_dir):
    r = run_fleet(
        fleet_bin,
        ["paper-3", "--duration", "4", "--kill", "1@1.0", "--pause", "2@1.5:0.5",
         "--set", "supervisor.restart=on-failure", "--set", "supervisor.restart_delay_s=1.0",
         "--out", str(out_dir), "--run-id", run_id, "-q", "--no-plots"],
    )
    assert r.returncode == 0, r.stderr
    _, msgs = _read(out_dir / "run.mcap")
    events = [json.loads(d) for _, _, d in sorted(msgs["/events"], key=lambda m: m[0])]
    lines = [json.loads(l) for l in (out_dir / "events.jsonl").read_text().splitlines()]
    key = lambda e: json.dumps(e, sort_keys=True)  # noqa: E731
    assert sorted(map(key, events)) == sorted(map(key, lines)), "/events is events.jsonl"

    faults = json.loads((out_dir / "summary.json").read_text())["faults"]
    assert [(f["kind"], f["robot"]) for f in faults] == [("kill", 1), ("pause", 2)]

    def event(kind, robot, t, fault=None):
        found = [e for e in events if e["event"] == kind and e["robot"] == robot
                 and math.isclose(e["t"], t) and (fault is None or e["fault"] == fault)]
        assert found, f"no {kind} event of robot {robot} at {t} s in run.mcap: {events}"

    for k, f in enumerate(faults):
        # The fault itself, and what followed from it: detection, restart, resumption.
        event(f["kind"], f["robot"], f["at_s"], fault=k)
        if f["kind"] == "kill":
            event("dead", f["robot"], f["detected_at_s"])
        if f["restarted_at_s"] is not None:
            event("restarted", f["robot"], f["restarted_at_s"])
        if f["resumed_at_s"] is not None:
            event("continued", f["robot"], f["resumed_at_s"])
    # Log times are sim time: each event at its tick.
    for t_ns, _, d in msgs["/events"]:
        assert t_ns == round(json.loads(d)["t"] * 1e9)


def test_the_foxglove_layout_shows_channels_and_fields_the_record_has(fleet_bin, run_id, out_dir):
    """docs/foxglove-layout.json: the scene, distance to source and speeds of paper-7's robots,
    and the events, each a channel of run.mcap and each plotted field in its JSON schema."""
    layout = json.loads((Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json")
                        .read_text())
    r = run_fleet(fleet_bin, ["paper-7", "--duration", "1", "--out", str(out_dir),
                              "--run-id", run_id, "-q", "--no-plots"])
    assert r.returncode == 0, r.stderr
    summary, _ = _read(out_dir / "run.mcap")
    channels = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    panels = layout["configById"]
    scene = next(p for k, p in panels.items() if k.startswith("3D!"))
    assert scene["topics"]["/scene"]["visible"] is True
    plotted = {}
    for k, p in panels.items():
        if k.startswith("Plot!"):
            for path in p["paths"]:
                topic, field = path["value"].split(".", 1)
                plotted.setdefault(field, set()).add(topic)
        if k.startswith("RawMessages!"):
            assert p["topicPath"] in channels, p["topicPath"]
    assert plotted.keys() == {"distance_m", "v"}
    for field, topics in plotted.items():
        assert topics == {f"/robot/{i}/state" for i in range(7)}, field
        for topic in topics:
            props = json.loads(channels[topic].data)["properties"]
            assert field in props, (topic, field)
