"""A run's log in Foxglove's well-known schemas, so Foxglove Studio's 3D and plot panels show a mission with
no set-up: ``python -m rov.gui.foxglove DIR`` reads ``DIR/mission.mcap`` and writes ``DIR/foxglove.mcap``.

Frames: ``world`` is local east/north/up in metres from the scenario's vessel (or the vehicle's start), the
3D panel's convention (x east, y north, z up, so z = -depth); ``rov`` is the vehicle (x forward). Channels:

- ``/tf`` ``foxglove.FrameTransform`` world -> rov, from the true pose, every step;
- ``/rov/pose`` ``foxglove.PoseInFrame`` the true pose, ``/rov/estimate`` Njord's estimate;
- ``/rov/track`` ``foxglove.PosesInFrame`` the track so far (every 5 s of sim time, a point per 0.5 m);
- ``/rov/path`` ``foxglove.PosesInFrame`` each A* path Frigg planned (its ``plan`` events of layer path);
- ``/scene`` ``foxglove.SceneUpdate`` the scenario's obstacles (cylinders) with their safety circles
  (R = d/2 + 2 m, translucent), the dock (cube), the end and operation site (spheres), the vessel, and each
  obstacle the feed detected (orange).

The recorder (rov/recorder.py) could write these channels live into mission.mcap itself; this exporter
keeps the recorder as it is. Pure Python: no zenoh."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.writer import Writer

from rov.gui.replay import ReplayError, ReplaySource

SAFETY_MARGIN_M = 2.0
TRACK_EVERY_S = 5.0
TRACK_STEP_M = 0.5

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
#: the JSON schemas of the foxglove.* messages used (the fields we fill; Foxglove matches on the name)
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransform": {
        "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                       "translation": _VEC, "rotation": _QUAT},
    },
    "foxglove.PoseInFrame": {
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    },
    "foxglove.PosesInFrame": {
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": _POSE}},
    },
    "foxglove.SceneUpdate": {
        "type": "object",
        "properties": {
            "deletions": {"type": "array"},
            "entities": {"type": "array", "items": {"type": "object", "properties": {
                "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "frame_locked": {"type": "boolean"}, "cubes": {"type": "array"}, "spheres": {"type": "array"},
                "cylinders": {"type": "array"}, "texts": {"type": "array"}}}},
        },
    },
}  # fmt: skip
CHANNELS = {
    "/tf": "foxglove.FrameTransform",
    "/rov/pose": "foxglove.PoseInFrame",
    "/rov/estimate": "foxglove.PoseInFrame",
    "/rov/track": "foxglove.PosesInFrame",
    "/rov/path": "foxglove.PosesInFrame",
    "/scene": "foxglove.SceneUpdate",
}


def stamp(t_s: float) -> dict[str, int]:
    sec = math.floor(t_s)
    return {"sec": int(sec), "nsec": round((t_s - sec) * 1e9) % 1_000_000_000}


def quat_yaw(heading: float) -> dict[str, float]:
    """A heading (rad from north towards east) as a rotation about world z (east/north/up): yaw = pi/2 - psi."""
    yaw = math.pi / 2 - heading
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


class Exporter:
    """Turns the replay source's series (already on the sim-time axis) into foxglove messages."""

    def __init__(self, src: ReplaySource) -> None:
        self.src = src
        sc = src.scenario or {}
        world = sc.get("world") or {}
        start = (sc.get("vehicle") or {}).get("start") or {}
        v = world.get("vessel") or start or {"north": 0.0, "east": 0.0}
        self.origin = (float(v.get("north", 0.0)), float(v.get("east", 0.0)))

    def enu(self, p: dict[str, Any]) -> dict[str, float]:
        return {"x": p["east"] - self.origin[1], "y": p["north"] - self.origin[0], "z": -float(p.get("depth", 0.0))}

    def pose(self, p: dict[str, Any]) -> dict[str, Any]:
        return {"position": self.enu(p), "orientation": quat_yaw(float(p.get("heading", 0.0)))}

    def messages(self) -> Iterator[tuple[str, float, dict[str, Any]]]:
        """(channel, sim time, message) in time order per channel."""
        sc = self.src.scenario or {}
        yield "/scene", self.src.t0, self.scene(sc, self.src.t0)
        track: list[dict[str, Any]] = []
        last_track_t = -math.inf
        truth = self.src.series["verdandi/truth"]
        for t, raw in zip(truth.t, truth.raw, strict=True):
            m = json.loads(raw)
            yield "/tf", t, {"timestamp": stamp(t), "parent_frame_id": "world", "child_frame_id": "rov",
                             "translation": self.enu(m), "rotation": quat_yaw(m["heading"])}  # fmt: skip
            yield "/rov/pose", t, {"timestamp": stamp(t), "frame_id": "world", "pose": self.pose(m)}
            p = self.pose(m)
            if not track or math.dist(_xy(track[-1]), _xy(p)) >= TRACK_STEP_M:
                track.append(p)
            if t - last_track_t >= TRACK_EVERY_S:
                last_track_t = t
                yield "/rov/track", t, {"timestamp": stamp(t), "frame_id": "world", "poses": list(track)}
        nav = self.src.series["njord/nav"]
        for t, raw in zip(nav.t, nav.raw, strict=True):
            yield "/rov/estimate", t, {"timestamp": stamp(t), "frame_id": "world", "pose": self.pose(json.loads(raw))}
        for t, raw in zip(self.src.events.t, self.src.events.raw, strict=True):
            ev = json.loads(raw)
            if ev.get("kind") == "plan" and (ev.get("data") or {}).get("layer") == "path":
                pts = re.findall(r"\((-?[\d.]+),\s*(-?[\d.]+)\)", ev.get("message", ""))
                depth = _depth_at(self.src, t)
                poses = [self.pose({"north": float(n), "east": float(e), "depth": depth}) for n, e in pts]
                yield "/rov/path", t, {"timestamp": stamp(t), "frame_id": "world", "poses": poses}
        detected: list[dict[str, Any]] = []
        ob = self.src.series["vslam/obstacle"]
        for t, raw in zip(ob.t, ob.raw, strict=True):
            m = json.loads(raw)
            if not m.get("detected"):
                continue
            if any(math.dist((d["north"], d["east"]), (m["north"], m["east"])) < 1.0 for d in detected):
                continue
            detected.append(m)
            i = len(detected)
            yield "/scene", t, {"deletions": [], "entities": [
                self.entity(t, f"detected-{i}", cylinders=self.obstacle(m, (1.0, 0.6, 0.1)))]}  # fmt: skip

    def entity(self, t: float, eid: str, **prims: list[dict[str, Any]]) -> dict[str, Any]:
        return {"timestamp": stamp(t), "frame_id": "world", "id": eid, "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False, "metadata": [], "arrows": [], "cubes": prims.get("cubes", []),
                "spheres": prims.get("spheres", []), "cylinders": prims.get("cylinders", []), "lines": [],
                "triangles": [], "texts": prims.get("texts", []), "models": []}  # fmt: skip

    def obstacle(self, o: dict[str, Any], rgb: tuple[float, float, float]) -> list[dict[str, Any]]:
        d = float(o["diameter"])
        r = d / 2 + SAFETY_MARGIN_M
        ident = {"position": self.enu(o), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
        color = {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": 1.0}
        return [
            {"pose": ident, "size": {"x": d, "y": d, "z": 2.0}, "bottom_scale": 1.0, "top_scale": 1.0, "color": color},
            {"pose": ident, "size": {"x": 2 * r, "y": 2 * r, "z": 0.1}, "bottom_scale": 1.0, "top_scale": 1.0,
             "color": {**color, "a": 0.25}},
        ]  # fmt: skip

    def scene(self, sc: dict[str, Any], t: float) -> dict[str, Any]:
        world, mission = sc.get("world") or {}, sc.get("mission") or {}
        entities = [
            self.entity(t, f"obstacle-{o.get('id')}", cylinders=self.obstacle(o, (0.8, 0.25, 0.25)))
            for o in world.get("obstacles") or []
        ]
        unit = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        origin = {"north": self.origin[0], "east": self.origin[1], "depth": 0.0}
        for name, p, rgb, kind in (
            ("dock", world.get("dock"), (0.2, 0.6, 0.9), "cubes"),
            ("end", mission.get("end"), (0.25, 0.75, 0.45), "spheres"),
            ("operation_site", mission.get("operation_site"), (0.5, 0.8, 1.0), "spheres"),
            ("vessel", world.get("vessel") or origin, (0.6, 0.6, 0.7), "cubes"),
        ):  # fmt: skip
            if p:
                prim = {"pose": {"position": self.enu(p), "orientation": unit}, "size": {"x": 1.5, "y": 1.5, "z": 1.0},
                        "color": {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": 1.0}}  # fmt: skip
                text = {"pose": {"position": {**self.enu(p), "z": self.enu(p)["z"] + 1.5}, "orientation": unit},
                        "billboard": True, "font_size": 14.0, "scale_invariant": True,
                        "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": name}  # fmt: skip
                entities.append(self.entity(t, name, **{kind: [prim]}, texts=[text]))
        return {"deletions": [], "entities": entities}


def _xy(p: dict[str, Any]) -> tuple[float, float]:
    return p["position"]["x"], p["position"]["y"]


def _depth_at(src: ReplaySource, t: float) -> float:
    s = src.series["verdandi/truth"]
    i = s.index_at(t)
    return float(json.loads(s.raw[i])["depth"]) if i >= 0 else 0.0


def export(run: str | Path, out: str | Path | None = None) -> tuple[Path, dict[str, int]]:
    """Write the foxglove MCAP of a run (its directory or mission.mcap); its path and messages per channel."""
    src = ReplaySource(run)
    path = Path(out) if out is not None else src.path.with_name("foxglove.mcap")
    ex = Exporter(src)
    counts = dict.fromkeys(CHANNELS, 0)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="rov-autonomy foxglove export")
        sids = {n: w.register_schema(n, "jsonschema", json.dumps(s).encode()) for n, s in SCHEMAS.items()}
        chans = {c: w.register_channel(c, "json", sids[s]) for c, s in CHANNELS.items()}
        # in log-time order across channels (serialised first: the track messages are the big ones)
        rows = sorted(((t, channel, json.dumps(msg).encode()) for channel, t, msg in ex.messages()),
                      key=lambda r: r[0])  # fmt: skip
        for t, channel, data in rows:
            ns = round(t * 1e9)
            w.add_message(chans[channel], ns, data, ns, counts[channel])
            counts[channel] += 1
        w.finish()
    return path, counts


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rov.gui.foxglove", description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run's directory or its mission.mcap")
    p.add_argument("--out", help="output file (default foxglove.mcap beside the log)")
    a = p.parse_args(argv)
    try:
        path, counts = export(a.run, a.out)
    except ReplayError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{path}: " + ", ".join(f"{c} {n}" for c, n in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
