"""The Foxglove export reads back with the well-known schemas and the right contents."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest
from mcap.reader import make_reader

from common.codec import encode
from common.messages import Event, GroundTruth
from rov.gui.foxglove import CHANNELS, export
from rov.recorder import Recorder

SCENARIO = {
    "name": "fx",
    "vehicle": {"start": {"north": 100.0, "east": 200.0, "depth": 0.0}},
    "mission": {"end": {"north": 130.0, "east": 200.0, "depth": 5.0}},
    "world": {
        "obstacles": [{"id": 7, "north": 110.0, "east": 203.0, "depth": 10.0, "diameter": 2.0}],
        "dock": {"north": 95.0, "east": 200.0, "depth": 20.0},
    },
}


def write_log(path: Path) -> None:
    rec = Recorder(path)
    rec.attach("scenario.json", "application/json", json.dumps(SCENARIO).encode())
    for k in range(60):
        rec.submit(
            "rov/minerva/verdandi/truth",
            encode(
                GroundTruth(
                    step=k,
                    t_s=k * 0.1,
                    north=100.0 + k * 0.1,
                    east=200.0,
                    depth=10.0,
                    heading=math.pi / 2,
                    u=1.0,
                    v=0.0,
                    w=0.0,
                    r=0.0,
                    speed=1.0,
                    altitude=20.0,
                    thrust=[0.0] * 5,
                )
            ),
        )
    rec.submit(
        "rov/minerva/frigg/events",
        encode(
            Event(source="frigg", kind="plan", t_s=1.0, message="(100.0,200.0) (105.0,201.0)", data={"layer": "path"})
        ),
    )
    rec.close()


def test_export_writes_foxglove_schemas_and_contents(tmp_path):
    write_log(tmp_path / "mission.mcap")
    path, counts = export(tmp_path)
    assert path == tmp_path / "foxglove.mcap"
    assert counts["/tf"] == 60 and counts["/rov/path"] == 1 and counts["/scene"] == 1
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
    assert tf["timestamp"] == {"sec": 5, "nsec": 900000000}
    assert [p["position"]["y"] for p in got["/rov/path"][0]["poses"]] == [0.0, 5.0]
    scene = {e["id"]: e for e in got["/scene"][0]["entities"]}
    body, safety = scene["obstacle-7"]["cylinders"]
    assert body["pose"]["position"] == {"x": 3.0, "y": 10.0, "z": -10.0} and body["size"]["x"] == 2.0
    assert safety["size"]["x"] == 2 * (1.0 + 2.0) and safety["color"]["a"] < 1  # R = d/2 + 2 m
    assert {"dock", "end", "vessel"} <= set(scene)
    track = got["/rov/track"][-1]["poses"]
    assert len(track) >= 2 and all(b["position"]["y"] > a["position"]["y"] for a, b in itertools.pairwise(track))
