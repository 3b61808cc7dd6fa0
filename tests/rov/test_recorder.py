"""The MCAP mission log: JSON channels with JSON schemas (what Foxglove reads), undecodable samples kept
raw and counted, nothing lost, a consumer fed from the writer thread; the Foxglove channels derived live,
apart from the samples and the recording check."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader

from common.codec import encode
from common.messages import Clock, Event, GroundTruth, Measurement, NavEstimate, ObstacleReport, Sensors
from common.scenario import load_scenario
from rov.foxglove import CHANNELS, FoxgloveConverter, path_points
from rov.monitor import MissionMonitor
from rov.recorder import Recorder, compare_counts, inline_refs, read_attachment, read_log
from rov.runner import recording_summary
from tests.conftest import TRANSIT_DEMO

CLOCK = "rov/minerva/verdandi/clock"
SENSORS = "rov/minerva/verdandi/sensors"


def m(v: float) -> Measurement:
    return Measurement(value=v, t_s=0.0)


def sensors(k: int, depth: float = 10.0) -> Sensors:
    vals = {n: m(1.0) for n in ("altitude", "heading", "yaw_rate", "north", "east", "surge", "sway")}
    return Sensors(step=k, t_s=k * 0.1, depth=m(depth), **vals)


def test_records_json_with_schemas_and_keeps_bad_samples(tmp_path):
    got: list[tuple[str, object]] = []
    rec = Recorder(tmp_path / "log.mcap", lambda k, msg, _w: got.append((k, msg)))
    rec.attach("scenario.json", "application/json", b'{"name": "x"}')
    for k in range(50):
        rec.submit(CLOCK, encode(Clock(step=k, t_s=k * 0.1, dt_s=0.1, lockstep=True)))
    rec.submit(SENSORS, encode(sensors(0, depth=float("nan"))))
    rec.submit(CLOCK, b"\x00\xffnot msgpack")
    rec.submit("rov/minerva/nobody/knows", b"\x01")
    stats = rec.close()
    assert stats["recorded"] == {CLOCK: 51, SENSORS: 1, "rov/minerva/nobody/knows": 1}
    assert stats["undecodable"] == {CLOCK: 1, "rov/minerva/nobody/knows": 1}
    assert len(got) == 53 and sum(msg is None for _, msg in got) == 2

    with open(tmp_path / "log.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 53
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas["Clock"].encoding == "jsonschema"
        clock_schema = json.loads(schemas["Clock"].data)
        assert clock_schema["properties"]["step"]["type"] == "integer"
        assert "$ref" not in schemas["Sensors"].data.decode()  # inlined for viewers
        encodings = sorted((c.topic, c.message_encoding) for c in summary.channels.values())
        assert encodings == [
            ("rov/minerva/nobody/knows", "msgpack"),
            (CLOCK, "json"),
            (CLOCK, "msgpack"),
            (SENSORS, "json"),
        ]
    msgs = list(read_log(tmp_path / "log.mcap"))
    clocks = [x for t, _, x in msgs if t == CLOCK]
    assert [c["step"] for c in clocks] == list(range(50))
    (sens,) = [x for t, _, x in msgs if t == SENSORS]
    assert sens["depth"]["value"] is None and sens["heading"]["value"] == 1.0  # NaN has no JSON form
    assert [t for t, _, _ in read_log(tmp_path / "log.mcap", {"verdandi/sensors"})] == [SENSORS]
    assert read_attachment(tmp_path / "log.mcap", "scenario.json") == b'{"name": "x"}'


def test_many_threads_nothing_lost_and_wait_for(tmp_path):
    rec = Recorder(tmp_path / "log.mcap")
    payload = encode(Clock(step=1, t_s=0.1, dt_s=0.1, lockstep=True))

    def burst(i: int) -> None:
        for _ in range(2000):
            rec.submit(f"rov/minerva/verdandi/clock{i}", payload)

    threads = [threading.Thread(target=burst, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert rec.wait_for({f"rov/minerva/verdandi/clock{i}": 2000 for i in range(4)}, 30.0)
    assert not rec.wait_for({"rov/minerva/verdandi/clock0": 2001}, 0.2)
    stats = rec.close()
    assert sum(stats["recorded"].values()) == 8000


def test_compare_counts():
    ok = compare_counts({"a": 3, "b": 1}, {"a": 3, "b": 1})
    assert ok["all_match"] and ok["topics"]["a"] == {"published": 3, "recorded": 3, "match": True}
    bad = compare_counts({"a": 3}, {"a": 2, "c": 1})
    assert not bad["all_match"]
    assert bad["topics"]["c"] == {"published": None, "recorded": 1, "match": False}
    assert not compare_counts({}, {})["all_match"]


def test_inline_refs():
    schema = {"$defs": {"M": {"type": "object"}}, "properties": {"x": {"$ref": "#/$defs/M"}}}
    assert inline_refs(schema) == {"properties": {"x": {"type": "object"}}}


# ---------------------------------------------------------------- the Foxglove channels, written live
TRUTH = "rov/minerva/verdandi/truth"
SCENARIO = {
    "name": "fx",
    "vehicle": {"start": {"north": 100.0, "east": 200.0}},
    "mission": {},
    "world": {
        "vessel": {"north": 90.0, "east": 195.0},
        "obstacles": [
            {"id": 3, "north": 120.0, "east": 205.0, "depth": 10.0, "diameter": 4.0},
            {"id": 4, "north": 130.0, "east": 190.0, "depth": 10.0, "diameter": 1.0},
        ],
    },
}
PLAN = Event(
    source="frigg", kind="plan", t_s=2.0, message="(102.0,200.0) (110.0,204.5) (125.0,204.5)", data={"layer": "path"}
)


def truth(k: int) -> GroundTruth:
    return GroundTruth(
        step=k, t_s=k * 0.1, north=100.0 + 0.1 * k, east=200.0 - 0.05 * k, depth=5.0 + 0.01 * k, heading=0.3,
        u=1.0, v=0.0, w=0.0, r=0.0, speed=1.0, altitude=20.0, thrust=[0.0] * 5,
    )  # fmt: skip


def record_stream(path: Path, derive: FoxgloveConverter | None, consumer=None) -> dict:
    """A small mission's stream: truth, clock and nav each step, an obstacle report each step (one
    detection), a plan event at step 20; the scenario attached first, as the runner does."""
    rec = Recorder(path, consumer, derive=derive)
    rec.attach("scenario.json", "application/json", json.dumps(SCENARIO).encode())
    for k in range(120):
        rec.submit(TRUTH, encode(truth(k)))
        rec.submit(CLOCK, encode(Clock(step=k, t_s=k * 0.1, dt_s=0.1, lockstep=True)))
        rec.submit("rov/minerva/njord/nav", encode(NavEstimate(**truth(k).model_dump(include=NAV_FIELDS), quality=1.0)))
        seen = 60 <= k < 70
        ob = ObstacleReport(step=k, t_s=k * 0.1, detected=seen, north=120.2, east=205.0, depth=10.0, diameter=4.0)
        rec.submit("rov/minerva/vslam/obstacle", encode(ob))
        if k == 20:
            rec.submit("rov/minerva/frigg/events", encode(PLAN))
    return rec.close()


NAV_FIELDS = set(NavEstimate.model_fields) & set(GroundTruth.model_fields)


def test_the_log_carries_the_foxglove_channels_written_live(tmp_path):
    path = tmp_path / "mission.mcap"
    stats = record_stream(path, FoxgloveConverter())
    assert stats["derive_errors"] == 0
    assert stats["derived"] == {"/rov/estimate": 24, "/rov/path": 1, "/rov/pose": 120, "/rov/track": 3,
                                "/scene": 3, "/tf": 120}  # fmt: skip
    assert not any(k.startswith("/") for k in stats["recorded"])  # not samples

    by_topic: dict[str, list[tuple[int, dict]]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic.startswith("/"):
                assert schema.name == CHANNELS[channel.topic] and schema.encoding == "jsonschema"
                assert json.loads(schema.data)["type"] == "object"
                assert channel.message_encoding == "json" and channel.metadata == {"derived": "foxglove"}
            else:
                assert "derived" not in channel.metadata
            by_topic.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    assert set(CHANNELS) <= set(by_topic)

    # the pose of step 37, in world (east/north/up from the vessel), at the truth sample's own log time
    t37, gt = by_topic[TRUTH][37]
    assert gt["step"] == 37
    ns, pose = by_topic["/rov/pose"][37]
    assert ns == t37 and pose["timestamp"] == {"sec": t37 // 10**9, "nsec": t37 % 10**9}
    assert pose["frame_id"] == "world"
    assert pose["pose"]["position"] == pytest.approx(
        {"x": gt["east"] - 195.0, "y": gt["north"] - 90.0, "z": -gt["depth"]}
    )
    yaw = math.pi / 2 - gt["heading"]
    assert pose["pose"]["orientation"] == pytest.approx(
        {"x": 0, "y": 0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}
    )
    assert by_topic["/tf"][37][1]["translation"] == pose["pose"]["position"]

    # the scene: at start, at the plan, at the detection; each holds every obstacle with its safety circle
    scenes = [{e["id"]: e for e in m["entities"]} for _, m in by_topic["/scene"]]
    for o in SCENARIO["world"]["obstacles"]:
        for scene in scenes:
            body, circle = scene[f"obstacle-{o['id']}"]["cylinders"]
            assert body["pose"]["position"] == {"x": o["east"] - 195.0, "y": o["north"] - 90.0, "z": -10.0}
            assert circle["size"]["x"] == 2 * (o["diameter"] / 2 + 2.0)
    assert "detected-1" in scenes[-1] and "path" in scenes[-1] and "detected-1" not in scenes[1]

    # the path: the plan event's waypoints, at the vehicle's depth then
    ((_, path_msg),) = by_topic["/rov/path"]
    depth = truth(20).depth
    want = [x for n, e in path_points(PLAN.message) for x in (e - 195.0, n - 90.0, -depth)]
    assert [p["position"][a] for p in path_msg["poses"] for a in "xyz"] == pytest.approx(want)

    # the readers of the log still see the recorded samples only
    assert {t for t, _, _ in read_log(path)} == set(stats["recorded"])


def test_the_recording_check_is_unchanged_by_the_derived_channels(tmp_path):
    without = record_stream(tmp_path / "a.mcap", None)
    with_ = record_stream(tmp_path / "b.mcap", FoxgloveConverter())
    assert with_["recorded"] == without["recorded"] and with_["undecodable"] == without["undecodable"] == {}
    published = dict(without["recorded"])  # what the services would report, exactly
    monitor = MissionMonitor(load_scenario(str(TRANSIT_DEMO)))
    monitor.published = {"verdandi": published}
    summaries = [recording_summary(monitor, s) for s in (without, with_)]
    assert summaries[0] == summaries[1] and summaries[1]["all_match"]
    assert not any(k.startswith("/") for k in summaries[1]["topics"])
    assert compare_counts(published, with_["recorded"]) == compare_counts(published, without["recorded"])
    with open(tmp_path / "b.mcap", "rb") as f:  # the file's own statistics do hold the derived messages
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == sum(with_["recorded"].values()) + sum(with_["derived"].values())


class Flaky(FoxgloveConverter):
    """Raises on one truth sample, returns what JSON cannot hold for another."""

    def feed(self, topic, log_time_ns, obj):
        if topic == TRUTH and obj["step"] == 10:
            raise RuntimeError("a converter bug")
        if topic == TRUTH and obj["step"] == 11:
            return [("/tf", "foxglove.FrameTransform", log_time_ns, {"x": object()})]
        return super().feed(topic, log_time_ns, obj)


def test_a_converter_failure_costs_its_own_output_only(tmp_path, caplog):
    caplog.set_level("WARNING", logger="rov.recorder")
    got: list[str] = []
    rec = Recorder(tmp_path / "log.mcap", lambda k, _m, _w: got.append(k), derive=Flaky())
    rec.attach("scenario.json", "application/json", b"{not json")  # bad input: no scene, origin (0, 0)
    for k in range(30):
        rec.submit(TRUTH, encode(truth(k)))
    stats = rec.close()
    assert stats["error"] is None and stats["recorded"] == {TRUTH: 30} and len(got) == 30
    assert stats["derive_errors"] == 3 and stats["derived"]["/tf"] == 28
    assert "/scene" not in stats["derived"]
    assert len([r for r in caplog.records if "foxglove" in r.getMessage()]) == 1  # said once
    steps = [m["step"] for _, _, m in read_log(tmp_path / "log.mcap")]
    assert steps == list(range(30))
    with open(tmp_path / "log.mcap", "rb") as f:
        tfs = [json.loads(m.data) for _s, c, m in make_reader(f).iter_messages(topics=["/tf"])]
    assert tfs[12]["translation"]["y"] == pytest.approx(truth(14).north)  # no origin from the scenario


def test_the_writer_runs_below_the_process_and_records_all_the_same(tmp_path: Path) -> None:
    """Issue 17: the writer thread yields the cores to the services (it is queued and catches up); zenoh's
    threads, which only queue, keep the process's priority."""
    import os
    import time

    from rov.recorder import WRITER_NICE

    base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    for nice, want in ((WRITER_NICE, min(base + WRITER_NICE, 19)), (0, base)):
        rec = Recorder(tmp_path / f"n{nice}.mcap", nice=nice)
        for k in range(50):
            rec.submit("rov/minerva/verdandi/clock", encode(Clock(step=k, t_s=k * 0.1, dt_s=0.1, lockstep=True)))
        deadline = time.monotonic() + 5.0
        while rec.total() < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert os.getpriority(os.PRIO_PROCESS, rec._thread.native_id) == want
        assert rec.close()["recorded"] == {"rov/minerva/verdandi/clock": 50}
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == base  # the caller's thread is untouched
