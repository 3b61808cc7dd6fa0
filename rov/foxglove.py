"""The mission in Foxglove's well-known schemas, so Foxglove's 3D and plot panels show a run with no set-up.

:class:`FoxgloveConverter` is pure and incremental: it is fed the decoded samples of a run one at a time and
returns the foxglove messages they give. The recorder (rov/recorder.py) runs it live in its writer thread,
so ``mission.mcap`` carries these channels; the exporter (``python -m rov.gui.foxglove``) runs it over a log
written before that. No zenoh, no I/O.

Frames: ``world`` is local east/north/up in metres from the scenario's vessel (or the vehicle's start), the
3D panel's convention (x east, y north, z up, so z = -depth); ``rov`` is the vehicle (x forward; yaw only).
Channels (topic names start with ``/``, Foxglove's convention, which also keeps them apart from the
recorded ``rov/**`` keys):

- ``/tf`` ``foxglove.FrameTransform`` world -> rov, from the true pose, every GroundTruth step;
- ``/rov/pose`` ``foxglove.PoseInFrame`` the true pose, every step; ``/rov/estimate`` Njord's estimate,
  every :data:`ESTIMATE_EVERY_S` of sim time;
- ``/rov/track`` ``foxglove.PosesInFrame`` the track so far (every :data:`TRACK_EVERY_S` of sim time, a
  point per :data:`TRACK_STEP_M` and the vehicle's pose, at most :data:`TRACK_MAX_POSES`: then every other
  point is dropped and the step doubles, so a long run's track messages stay small);
- ``/rov/path`` ``foxglove.PosesInFrame`` each A* path Frigg planned (its ``plan`` events of layer path);
- ``/scene`` ``foxglove.SceneUpdate`` the whole scene, each time it changes: the scenario's obstacles
  (cylinders) with their safety circles (R = d/2 + 2 m, translucent), the dock, the end and operation site,
  the vessel, each obstacle the feed detected (orange) and the current path (a line). Whole, because after a
  seek Foxglove shows the last message of a topic: one that held only the change would hide the rest.

A message's ``timestamp`` is the log time it is written at, so the panels' transform lookups and the log's
time axis agree (the recorder's log time is the wall clock; the exporter's is sim time).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from typing import Any

from common.messages import SERVICES

SAFETY_MARGIN_M = 2.0
TRACK_EVERY_S = 5.0
TRACK_STEP_M = 0.5
TRACK_MAX_POSES = 400
#: the estimate's rate (sim time): the 3D panel's arrow needs no more, and every message costs the recorder
#: thread (the estimate's full rate is on njord/nav, for the plot panel)
ESTIMATE_EVERY_S = 0.5
#: two detections closer than this (m) are the same obstacle
SAME_OBSTACLE_M = 1.0
#: the attachment the runner stores the resolved scenario in (seed override applied), for `rov plot`, the
#: replay and the static scene here
SCENARIO_ATTACHMENT = "scenario.json"

#: (channel, schema name, log time ns, message)
Derived = tuple[str, str, int, dict[str, Any]]

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC, "orientation": _QUAT}}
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
                "cylinders": {"type": "array"}, "lines": {"type": "array"}, "texts": {"type": "array"}}}},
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
#: sim times are sums of float steps: 1.5000000000000002 s after 1 s is half a second
_EPS_S = 1e-6
_UNIT = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_POINT = re.compile(r"\((-?[\d.]+),\s*(-?[\d.]+)\)")


def stamp(ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def quat_yaw(heading: float) -> dict[str, float]:
    """A heading (rad from north towards east) as a rotation about world z (east/north/up): yaw = pi/2 - psi."""
    yaw = math.pi / 2 - heading
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def path_points(message: str) -> list[tuple[float, float]]:
    """The (north, east) waypoints of a Frigg ``plan`` event of layer path ("(n,e) (n,e) ...")."""
    return [(float(n), float(e)) for n, e in _POINT.findall(message)]


def _rgba(rgb: tuple[float, float, float], a: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a}


class FoxgloveConverter:
    """One run of one vehicle. :meth:`start` with the scenario (the static scene), then :meth:`feed` every
    decoded sample in arrival order; both return the foxglove messages to write. Topics it does not use
    cost one dict lookup (the recorder feeds it every sample of the run)."""

    #: channel metadata ``derived`` value, so readers of the log can tell these from recorded topics
    name = "foxglove"
    schemas = SCHEMAS

    def __init__(self, vehicle: str = "minerva") -> None:
        prefix = f"rov/{vehicle}/"
        self._handlers: dict[str, Callable[[int, dict[str, Any]], list[Derived]]] = {
            prefix + "verdandi/truth": self._truth,
            prefix + "njord/nav": self._nav,
            prefix + "vslam/obstacle": self._obstacle,
            **{f"{prefix}{s}/events": self._event for s in SERVICES},
        }
        self.origin = (0.0, 0.0)
        self._static: list[dict[str, Any]] = []
        self._detected: list[tuple[float, float, dict[str, Any]]] = []
        self._path: list[dict[str, Any]] = []
        self._depth = 0.0
        self._track: list[dict[str, Any]] = []
        self._track_step = TRACK_STEP_M
        self._last_track_t = -math.inf
        self._last_estimate_t = -math.inf

    # ------------------------------------------------------------------ input
    def attachment(self, name: str, data: bytes, log_time_ns: int) -> list[Derived]:
        """The recorder's attachments: the scenario's starts the scene, the others are ignored."""
        if name != SCENARIO_ATTACHMENT:
            return []
        sc = json.loads(data)
        return self.start(sc if isinstance(sc, dict) else None, log_time_ns)

    def start(self, scenario: dict[str, Any] | None, log_time_ns: int) -> list[Derived]:
        """The frame's origin and the static scene from the scenario (as its JSON, e.g. the attachment)."""
        sc = scenario or {}
        world, mission = sc.get("world") or {}, sc.get("mission") or {}
        start = (sc.get("vehicle") or {}).get("start") or {}
        v = world.get("vessel") or start or {}
        self.origin = (float(v.get("north", 0.0)), float(v.get("east", 0.0)))
        self._static = [
            self._entity(f"obstacle-{o.get('id', i)}", cylinders=self._obstacle_prims(o, (0.8, 0.25, 0.25)))
            for i, o in enumerate(world.get("obstacles") or [])
        ]
        origin = {"north": self.origin[0], "east": self.origin[1], "depth": 0.0}
        for name, p, rgb, kind in (
            ("dock", world.get("dock"), (0.2, 0.6, 0.9), "cubes"),
            ("end", mission.get("end"), (0.25, 0.75, 0.45), "spheres"),
            ("operation_site", mission.get("operation_site"), (0.5, 0.8, 1.0), "spheres"),
            ("vessel", world.get("vessel") or origin, (0.6, 0.6, 0.7), "cubes"),
        ):  # fmt: skip
            if p:
                at = self.enu(p)
                prim = {"pose": {"position": at, "orientation": _UNIT}, "size": {"x": 1.5, "y": 1.5, "z": 1.0},
                        "color": _rgba(rgb)}  # fmt: skip
                text = {"pose": {"position": {**at, "z": at["z"] + 1.5}, "orientation": _UNIT}, "billboard": True,
                        "font_size": 14.0, "scale_invariant": True, "color": _rgba((1.0, 1.0, 1.0)),
                        "text": name}  # fmt: skip
                self._static.append(self._entity(name, **{kind: [prim]}, texts=[text]))
        return [self._scene(log_time_ns)]

    def feed(self, topic: str, log_time_ns: int, obj: dict[str, Any]) -> list[Derived]:
        """The messages one decoded sample gives (mostly none)."""
        h = self._handlers.get(topic)
        return h(log_time_ns, obj) if h is not None else []

    # ------------------------------------------------------------------ conversions
    def enu(self, p: dict[str, Any]) -> dict[str, float]:
        return {"x": p["east"] - self.origin[1], "y": p["north"] - self.origin[0], "z": -float(p.get("depth", 0.0))}

    def pose(self, p: dict[str, Any]) -> dict[str, Any]:
        return {"position": self.enu(p), "orientation": quat_yaw(float(p.get("heading", 0.0)))}

    def _truth(self, ns: int, m: dict[str, Any]) -> list[Derived]:
        ts = stamp(ns)
        p = self.pose(m)
        self._depth = float(m["depth"])
        out: list[Derived] = [
            ("/tf", "foxglove.FrameTransform", ns, {"timestamp": ts, "parent_frame_id": "world",
                                                     "child_frame_id": "rov", "translation": p["position"],
                                                     "rotation": p["orientation"]}),
            ("/rov/pose", "foxglove.PoseInFrame", ns, {"timestamp": ts, "frame_id": "world", "pose": p}),
        ]  # fmt: skip
        if not self._track or math.dist(_xy(self._track[-1]), _xy(p)) >= self._track_step:
            self._track.append(p)
            if len(self._track) > TRACK_MAX_POSES:
                keep = self._track[::2]  # the start stays; so does the newest point
                if keep[-1] is not p:
                    keep.append(p)
                self._track, self._track_step = keep, self._track_step * 2
        t = float(m["t_s"])
        if t - self._last_track_t >= TRACK_EVERY_S - _EPS_S or t < self._last_track_t:  # a restarted Verdandi: anew
            self._last_track_t = t
            poses = [*self._track] if self._track[-1] is p else [*self._track, p]  # up to the vehicle
            out.append(("/rov/track", "foxglove.PosesInFrame", ns,
                        {"timestamp": ts, "frame_id": "world", "poses": poses}))  # fmt: skip
        return out

    def _nav(self, ns: int, m: dict[str, Any]) -> list[Derived]:
        t = float(m["t_s"])
        if t - self._last_estimate_t < ESTIMATE_EVERY_S - _EPS_S and t >= self._last_estimate_t:  # a restart goes back
            return []
        self._last_estimate_t = t
        return [("/rov/estimate", "foxglove.PoseInFrame", ns, {"timestamp": stamp(ns), "frame_id": "world",
                                                               "pose": self.pose(m)})]  # fmt: skip

    def _event(self, ns: int, ev: dict[str, Any]) -> list[Derived]:
        if ev.get("kind") != "plan" or (ev.get("data") or {}).get("layer") != "path":
            return []
        self._path = [self.pose({"north": n, "east": e, "depth": self._depth}) for n, e in path_points(ev["message"])]
        msg = {"timestamp": stamp(ns), "frame_id": "world", "poses": self._path}
        return [("/rov/path", "foxglove.PosesInFrame", ns, msg), self._scene(ns)]

    def _obstacle(self, ns: int, m: dict[str, Any]) -> list[Derived]:
        if not m.get("detected"):
            return []
        n, e = float(m["north"]), float(m["east"])
        if any(math.dist((dn, de), (n, e)) < SAME_OBSTACLE_M for dn, de, _ in self._detected):
            return []
        i = len(self._detected) + 1
        self._detected.append((n, e, self._entity(f"detected-{i}", cylinders=self._obstacle_prims(m, (1.0, 0.6, 0.1)))))
        return [self._scene(ns)]

    # ------------------------------------------------------------------ scene
    def _scene(self, ns: int) -> Derived:
        ts = stamp(ns)
        entities = [*self._static, *(d for _, _, d in self._detected)]
        if self._path:
            line = {"type": 0, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _UNIT},
                    "thickness": 0.3, "scale_invariant": False, "points": [p["position"] for p in self._path],
                    "color": _rgba((1.0, 0.85, 0.2)), "colors": [], "indices": []}  # fmt: skip
            entities.append(self._entity("path", lines=[line]))
        return ("/scene", "foxglove.SceneUpdate", ns,
                {"deletions": [], "entities": [{**e, "timestamp": ts} for e in entities]})  # fmt: skip

    @staticmethod
    def _entity(eid: str, **prims: list[dict[str, Any]]) -> dict[str, Any]:
        return {"timestamp": stamp(0), "frame_id": "world", "id": eid, "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False, "metadata": [], "arrows": [], "cubes": prims.get("cubes", []),
                "spheres": prims.get("spheres", []), "cylinders": prims.get("cylinders", []),
                "lines": prims.get("lines", []), "triangles": [], "texts": prims.get("texts", []),
                "models": []}  # fmt: skip

    def _obstacle_prims(self, o: dict[str, Any], rgb: tuple[float, float, float]) -> list[dict[str, Any]]:
        """The obstacle's body and, translucent and flat, its safety circle (R = d/2 + 2 m)."""
        d = float(o["diameter"])
        r = d / 2 + SAFETY_MARGIN_M
        at = {"position": self.enu(o), "orientation": _UNIT}
        return [
            {"pose": at, "size": {"x": d, "y": d, "z": 2.0}, "bottom_scale": 1.0, "top_scale": 1.0,
             "color": _rgba(rgb)},
            {"pose": at, "size": {"x": 2 * r, "y": 2 * r, "z": 0.1}, "bottom_scale": 1.0, "top_scale": 1.0,
             "color": _rgba(rgb, 0.25)},
        ]  # fmt: skip


def _xy(p: dict[str, Any]) -> tuple[float, float]:
    return p["position"]["x"], p["position"]["y"]
