"""The converter behind the log's Foxglove channels, on synthetic samples: frames, throttling, the scene."""

from __future__ import annotations

import itertools
import math

import pytest

from rov.foxglove import CHANNELS, SAFETY_MARGIN_M, TRACK_MAX_POSES, FoxgloveConverter, path_points

TRUTH = "rov/minerva/verdandi/truth"
SCENARIO = {
    "vehicle": {"start": {"north": 0.0, "east": 0.0}},
    "mission": {"end": {"north": 60.0, "east": 30.0, "depth": 5.0}},
    "world": {
        "vessel": {"north": 10.0, "east": 20.0},
        "dock": {"north": 12.0, "east": 20.0, "depth": 30.0},
        "obstacles": [
            {"id": 1, "north": 40.0, "east": 25.0, "depth": 10.0, "diameter": 2.0},
            {"id": 2, "north": 50.0, "east": 15.0, "depth": 10.0, "diameter": 5.0},
        ],
    },
}


def truth(t: float, north: float, east: float = 20.0, heading: float = 0.0) -> dict:
    return {"step": round(t * 10), "t_s": t, "north": north, "east": east, "depth": 7.5, "heading": heading}


def started() -> FoxgloveConverter:
    c = FoxgloveConverter()
    c.start(SCENARIO, 0)
    return c


def test_the_scene_at_start_holds_the_scenario_with_safety_circles():
    c = FoxgloveConverter()
    ((channel, schema, ns, scene),) = c.start(SCENARIO, 123)
    assert (channel, schema, ns) == ("/scene", "foxglove.SceneUpdate", 123) == (channel, CHANNELS[channel], ns)
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {"obstacle-1", "obstacle-2", "dock", "end", "vessel"}
    for o in SCENARIO["world"]["obstacles"]:
        body, circle = ents[f"obstacle-{o['id']}"]["cylinders"]
        # world is east/north/up from the vessel
        assert body["pose"]["position"] == {"x": o["east"] - 20.0, "y": o["north"] - 10.0, "z": -10.0}
        assert body["size"]["x"] == o["diameter"]
        assert circle["size"]["x"] == pytest.approx(2 * (o["diameter"] / 2 + SAFETY_MARGIN_M))
        assert circle["pose"] == body["pose"] and circle["color"]["a"] < body["color"]["a"]
    assert ents["vessel"]["cubes"][0]["pose"]["position"] == {"x": 0.0, "y": 0.0, "z": -0.0}
    assert ents["dock"]["cubes"][0]["pose"]["position"] == {"x": 0.0, "y": 2.0, "z": -30.0}
    assert all(e["timestamp"] == {"sec": 0, "nsec": 123} for e in scene["entities"])


def test_truth_gives_tf_and_pose_in_world_every_step_and_the_track_every_5_s():
    c = started()
    out = c.feed(TRUTH, 2_500_000_000, truth(0.0, 13.0, 24.0, heading=0.0))  # heading north
    by = {ch: m for ch, _s, _ns, m in out}
    assert set(by) == {"/tf", "/rov/pose", "/rov/track"}
    tf = by["/tf"]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "rov")
    assert tf["translation"] == {"x": 4.0, "y": 3.0, "z": -7.5}
    assert tf["rotation"] == pytest.approx({"x": 0, "y": 0, "z": math.sin(math.pi / 4), "w": math.cos(math.pi / 4)})
    assert tf["timestamp"] == {"sec": 2, "nsec": 500_000_000}
    assert by["/rov/pose"]["pose"] == {"position": tf["translation"], "orientation": tf["rotation"]}
    tracks = []
    for k in range(1, 121):  # 12 s more, northwards at 1 m/s
        out = c.feed(TRUTH, k, truth(k * 0.1, 13.0 + k * 0.1, 24.0))
        assert [ch for ch, *_ in out][:2] == ["/tf", "/rov/pose"]
        tracks += [m for ch, _s, _ns, m in out if ch == "/rov/track"]
    assert len(tracks) == 2  # at 5 s and 10 s
    ys = [p["position"]["y"] for p in tracks[-1]["poses"]]
    assert (
        ys[0] == 3.0 and ys[-1] == pytest.approx(13.0) and all(b - a >= 0.5 - 1e-9 for a, b in itertools.pairwise(ys))
    )


def test_a_long_track_is_thinned_keeping_its_start_and_ending_at_the_vehicle():
    c = started()
    last: list = []
    for k in range(5000):
        out = c.feed(TRUTH, k, truth(k * 1.0, 10.0 + k))  # 1 m per step, a track message each 5 steps
        last = [m for ch, _s, _ns, m in out if ch == "/rov/track"] or last
    poses = last[0]["poses"]
    assert len(poses) <= TRACK_MAX_POSES + 1  # and the vehicle's pose
    assert poses[0]["position"]["y"] == 0.0 and poses[-1]["position"]["y"] == pytest.approx(4995.0)


def test_detections_and_plans_update_the_whole_scene_once_each():
    c = started()
    c.feed(TRUTH, 1, truth(0.1, 20.0))  # the path takes the vehicle's depth
    ob = {"step": 1, "t_s": 0.1, "detected": True, "north": 40.2, "east": 25.1, "depth": 10.0, "diameter": 2.0}
    assert c.feed("rov/minerva/vslam/obstacle", 2, {**ob, "detected": False}) == []
    ((ch, _s, _ns, scene),) = c.feed("rov/minerva/vslam/obstacle", 3, ob)
    assert ch == "/scene" and {e["id"] for e in scene["entities"]} >= {"obstacle-1", "obstacle-2", "detected-1"}
    assert c.feed("rov/minerva/vslam/obstacle", 4, {**ob, "north": 40.5}) == []  # the same obstacle again
    plan = {
        "source": "frigg",
        "kind": "plan",
        "t_s": 0.2,
        "message": "(20.0,20.0) (30.5,-4.0)",
        "data": {"layer": "path"},
    }
    assert c.feed("rov/minerva/frigg/events", 5, {**plan, "data": {"layer": "deliberative"}}) == []
    out = c.feed("rov/minerva/frigg/events", 6, plan)
    assert [ch for ch, *_ in out] == ["/rov/path", "/scene"]
    poses = out[0][3]["poses"]
    assert [p["position"] for p in poses] == [{"x": 0.0, "y": 10.0, "z": -7.5}, {"x": -24.0, "y": 20.5, "z": -7.5}]
    ents = {e["id"]: e for e in out[1][3]["entities"]}
    assert {"obstacle-1", "obstacle-2", "detected-1", "dock", "path"} <= set(ents)  # the whole scene, again
    assert ents["path"]["lines"][0]["points"] == [p["position"] for p in poses]


def test_other_topics_and_vehicles_give_nothing():
    c = started()
    assert c.feed("rov/minerva/verdandi/clock", 1, {"step": 1, "t_s": 0.1}) == []
    assert c.feed("rov/other/verdandi/truth", 1, truth(0.1, 1.0)) == []
    assert c.attachment("notes.txt", b"not json", 1) == []
    assert path_points("(1.5,-2.0) (3,4)") == [(1.5, -2.0), (3.0, 4.0)]


def test_the_estimate_comes_every_half_second_of_sim_time():
    c = started()
    got = []
    for k in range(21):  # 2 s at 0.1 s
        got += [(ns, m) for ch, _s, ns, m in c.feed("rov/minerva/njord/nav", k, truth(k * 0.1, 10.0 + k)) if ch]
    assert [ns for ns, _ in got] == [0, 5, 10, 15, 20]
    assert got[1][1]["pose"]["position"] == {"x": 0.0, "y": 5.0, "z": -7.5}
