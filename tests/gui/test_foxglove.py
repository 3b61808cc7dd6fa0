"""The Foxglove export of a log written before the recorder carried the channels: the well-known schemas
and the right contents, read back."""

from __future__ import annotations

import itertools
import json
import math

import pytest
from mcap.reader import make_reader

from common.codec import encode
from common.messages import Event
from rov.foxglove import CHANNELS
from rov.gui.foxglove import export
from rov.recorder import Recorder
from tests.gui.conftest import write_truth_log

SCENARIO = {
    "name": "fx",
    "vehicle": {"start": {"north": 100.0, "east": 200.0, "depth": 0.0}},
    "mission": {"end": {"north": 130.0, "east": 200.0, "depth": 5.0}},
    "world": {
        "obstacles": [{"id": 7, "north": 110.0, "east": 203.0, "depth": 10.0, "diameter": 2.0}],
        "dock": {"north": 95.0, "east": 200.0, "depth": 20.0},
    },
}
PLAN = Event(source="frigg", kind="plan", t_s=1.0, message="(100.0,200.0) (105.0,201.0)", data={"layer": "path"})


def plan_at_step_10(rec: Recorder, k: int) -> None:
    if k == 10:
        rec.submit("rov/minerva/frigg/events", encode(PLAN))


def test_export_writes_foxglove_schemas_and_contents(tmp_path):
    write_truth_log(tmp_path / "mission.mcap", SCENARIO, 60, math.pi / 2, plan_at_step_10)  # an old log
    path, counts = export(tmp_path)
    assert path == tmp_path / "foxglove.mcap"
    assert counts["/tf"] == 60 and counts["/rov/path"] == 1
    assert counts["/scene"] == 2  # at the start, and again with the new path
    got: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            assert schema.name == CHANNELS[channel.topic] and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            got.setdefault(channel.topic, []).append(json.loads(message.data))
    tf = got["/tf"][-1]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "rov")
    assert tf["translation"] == pytest.approx({"x": 0.0, "y": 5.9, "z": -10.0})  # east, north, up
    assert tf["rotation"] == pytest.approx({"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0})  # heading east = yaw 0
    assert tf["timestamp"] == {"sec": 5, "nsec": 900000000}  # the exporter's time axis is sim time
    path_poses = got["/rov/path"][0]["poses"]
    assert [p["position"] for p in path_poses] == [{"x": 0.0, "y": 0.0, "z": -10.0}, {"x": 1.0, "y": 5.0, "z": -10.0}]
    first, last = ({e["id"]: e for e in s["entities"]} for s in (got["/scene"][0], got["/scene"][-1]))
    body, safety = first["obstacle-7"]["cylinders"]
    assert body["pose"]["position"] == {"x": 3.0, "y": 10.0, "z": -10.0} and body["size"]["x"] == 2.0
    assert safety["size"]["x"] == 2 * (1.0 + 2.0) and safety["color"]["a"] < 1  # R = d/2 + 2 m
    assert {"dock", "end", "vessel"} <= set(first) and "path" not in first
    assert set(last) == set(first) | {"path"}  # each update is the whole scene
    assert last["path"]["lines"][0]["points"] == [p["position"] for p in path_poses]
    track = got["/rov/track"][-1]["poses"]
    assert len(track) >= 2 and all(b["position"]["y"] > a["position"]["y"] for a, b in itertools.pairwise(track))
