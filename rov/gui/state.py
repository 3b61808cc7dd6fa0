"""The operator station's pure core: what the page is shown and who may drive. No zenoh, no HTTP.

- :class:`StateBuilder` folds the latest sample of each topic (decoded to plain dicts) into the one JSON
  state a page gets about ten times a second, and keeps what must outlive a sample: the track (across mode
  switches), the obstacles the feed has detected, the event log (never dropped; each page reads it from
  its own cursor).
- :class:`RateLimiter` bounds how often something happens (the push to the pages).
- :class:`ManualControl` is the dead-man: one page at a time holds manual control; its command is only in
  force while it keeps sending keep-alives, and goes to zero the moment it stops.

Time is always passed in (``now``), so the tests drive these with a fake clock."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from common.alarms import RAISED_WALL

#: the keys a page's state is built from, as "service/topic" (the key after rov/<vehicle>/)
STATE_TOPICS = (
    "verdandi/clock",
    "verdandi/truth",
    "verdandi/battery",
    "verdandi/tether",
    "verdandi/detection",
    "njord/nav",
    "njord/status",
    "frigg/setpoint",
    "frigg/status",
    "vslam/obstacle",
    "vslam/pose",
)
#: no sample for this long (wall seconds) and the page warns that the link is stale
STALE_AFTER_S = 2.0
#: a new track point once the vehicle has moved this far (m) ...
TRACK_MIN_STEP_M = 0.2
#: ... and at most this many points are kept (then every other point of the older half is thinned out)
TRACK_MAX_POINTS = 20000
#: two detections closer than this (m) are the same obstacle
SAME_OBSTACLE_M = 1.0
#: events kept for pages that join late (a page that is connected reads every one from its cursor)
EVENTS_KEPT = 50000
#: the thesis's safety margin e: the safety circle is R = d/2 + e (thesis 7.2.1, as rov/plot.py draws it)
SAFETY_MARGIN_M = 2.0


def topic_of(key_expr: str) -> str:
    """'rov/minerva/njord/nav' -> 'njord/nav'."""
    return "/".join(key_expr.split("/")[-2:])


@dataclass
class EventLog:
    """Every event, in arrival order, with a global index so each page reads from its own cursor: a slow
    page never makes another miss one, and nothing is dropped while a page is connected."""

    items: list[dict[str, Any]] = field(default_factory=list)
    base: int = 0  # global index of items[0]
    limit: int = EVENTS_KEPT

    @property
    def end(self) -> int:
        return self.base + len(self.items)

    def append(self, ev: dict[str, Any]) -> None:
        self.items.append(ev)
        if len(self.items) > self.limit:  # only pages that joined very late lose the oldest
            cut = len(self.items) - self.limit
            del self.items[:cut]
            self.base += cut

    def since(self, cursor: int) -> tuple[list[dict[str, Any]], int]:
        """The events from ``cursor`` on and the new cursor."""
        start = max(cursor, self.base) - self.base
        return self.items[start:], self.end


@dataclass
class Track:
    """The vehicle's path in local metres, kept across mode switches; a point per ``TRACK_MIN_STEP_M``."""

    points: list[tuple[float, float, float]] = field(default_factory=list)  # t_s, north, east (local)
    base: int = 0  # points thinned away so far do not renumber what pages already have: a reset says so
    resets: int = 0

    def add(self, t_s: float, north: float, east: float) -> None:
        if self.points:
            _, n0, e0 = self.points[-1]
            if math.hypot(north - n0, east - e0) < TRACK_MIN_STEP_M:
                return
        self.points.append((round(t_s, 2), round(north, 2), round(east, 2)))
        if len(self.points) > TRACK_MAX_POINTS:
            half = len(self.points) // 2
            self.points = self.points[:half:2] + self.points[half:]
            self.resets += 1  # pages re-read the whole track

    def clear(self) -> None:
        self.points.clear()
        self.resets += 1


@dataclass
class ClientCursor:
    """How far one page has read the track and the event log."""

    track: int = 0
    track_resets: int = -1
    events: int = 0
    epoch: int = 0


class StateBuilder:
    """Latest samples in, one page state out. ``origin`` (north, east) makes the map local: the scenario's
    vessel (or the vehicle's start), as Njord uses it."""

    def __init__(self, origin: tuple[float, float] = (0.0, 0.0)) -> None:
        self.origin = origin
        self.latest: dict[str, dict[str, Any]] = {}
        self.services: dict[str, bool] = {}
        self.track = Track()
        self.nav_track = Track()
        self.detected: list[dict[str, Any]] = []
        self.events = EventLog()
        self.scenario: dict[str, Any] | None = None
        self.last_sample_wall: float | None = None
        self._last_t: float | None = None
        self._manual: dict[str, Any] = {"holder": None}
        #: bumped by :meth:`reset` (a replay's seek): every page then reads track and events afresh
        self.epoch = 0

    def reset(self) -> None:
        """Forget everything that moves (the scenario and the services stay): a replay seeked."""
        self.latest.clear()
        self.track = Track(resets=self.track.resets + 1)
        self.nav_track = Track()
        self.detected.clear()
        self.events = EventLog()
        self._last_t = None
        self.epoch += 1

    # ------------------------------------------------------------------ input
    def set_scenario(self, scenario: Mapping[str, Any]) -> None:
        """The scenario (from Verdandi's queryable or a log's attachment): origin and the static map."""
        self.scenario = dict(scenario)
        vessel = (scenario.get("world") or {}).get("vessel")
        start = (scenario.get("vehicle") or {}).get("start") or {}
        if vessel:
            self.origin = (float(vessel["north"]), float(vessel["east"]))
        elif start:
            self.origin = (float(start.get("north", 0.0)), float(start.get("east", 0.0)))

    def set_service(self, service: str, alive: bool) -> None:
        self.services[service] = alive

    def add_event(self, ev: Mapping[str, Any]) -> None:
        e = dict(ev)
        data = e.get("data")
        if isinstance(data, Mapping) and RAISED_WALL in data:  # the monitor's detection clock, not news
            e["data"] = {k: v for k, v in data.items() if k != RAISED_WALL}
        self.events.append(e)

    def update(self, samples: Mapping[str, Mapping[str, Any]], wall: float | None = None) -> None:
        """Fold the newest sample per topic ("service/topic" -> dict) in: the track, detected obstacles."""
        if not samples:
            return
        if wall is not None:
            self.last_sample_wall = wall
        for topic, msg in samples.items():
            self.latest[topic] = dict(msg)
        t = _num(self.latest.get("verdandi/clock", {}).get("t_s"))
        if t is not None and self._last_t is not None and t + 1.0 < self._last_t:  # a new run: start over
            self.track.clear()
            self.nav_track.clear()
            self.detected.clear()
        self._last_t = t if t is not None else self._last_t
        truth = samples.get("verdandi/truth")
        if truth is not None:
            n, e = self.local(truth["north"], truth["east"])
            self.track.add(truth["t_s"], n, e)
        nav = samples.get("njord/nav")
        if nav is not None:
            n, e = self.local(nav["north"], nav["east"])
            self.nav_track.add(nav["t_s"], n, e)
        ob = samples.get("vslam/obstacle")
        if ob is not None and ob.get("detected"):
            self._note_detection(ob)

    def _note_detection(self, ob: Mapping[str, Any]) -> None:
        n, e = self.local(ob["north"], ob["east"])
        for d in self.detected:
            if math.hypot(d["north"] - n, d["east"] - e) < SAME_OBSTACLE_M:
                d.update(north=n, east=e, diameter=ob["diameter"], t_s=ob["t_s"])
                return
        self.detected.append(
            {
                "north": n,
                "east": e,
                "depth": ob["depth"],
                "diameter": ob["diameter"],
                "t_s": ob["t_s"],
                "spurious": bool(ob.get("spurious")),
                "radius": ob["diameter"] / 2 + SAFETY_MARGIN_M,
            }
        )

    def set_manual(self, info: Mapping[str, Any]) -> None:
        self._manual = dict(info)

    # ------------------------------------------------------------------ output
    def local(self, north: float, east: float) -> tuple[float, float]:
        return north - self.origin[0], east - self.origin[1]

    def static_map(self) -> dict[str, Any]:
        """What does not move: obstacles from the scenario with safety circles, dock, vessel, operation site,
        end, operations (local metres)."""
        sc = self.scenario or {}
        world, mission = sc.get("world") or {}, sc.get("mission") or {}

        def pt(p: Mapping[str, Any] | None) -> dict[str, float] | None:
            if not p:
                return None
            n, e = self.local(p["north"], p["east"])
            return {"north": n, "east": e, "depth": p.get("depth", 0.0)}

        obstacles = [
            {**pt(o), "id": o.get("id"), "diameter": o["diameter"], "radius": o["diameter"] / 2 + SAFETY_MARGIN_M}  # type: ignore[dict-item]
            for o in world.get("obstacles") or []
        ]
        ops: list[dict[str, Any]] = []
        for i, op in enumerate(mission.get("operations") or []):
            if "mapping" in op:
                wps = [self.local(w[0], w[1]) for w in op["mapping"].get("waypoints") or []]
                ops.append({"index": i, "kind": "mapping", "points": [[n, e] for n, e in wps]})
            elif "sampling" in op:
                c = op["sampling"]["center"]
                n, e = self.local(c[0], c[1])
                ops.append({"index": i, "kind": "sampling", "north": n, "east": e, "radius": op["sampling"]["radius"]})
        return {
            "origin": {"north": self.origin[0], "east": self.origin[1]},
            "name": sc.get("name", ""),
            "obstacles": obstacles,
            "dock": pt(world.get("dock")),
            "vessel": pt(world.get("vessel")) or {"north": 0.0, "east": 0.0, "depth": 0.0},
            "target": pt(world.get("target")),
            "operation_site": pt(mission.get("operation_site")),
            "end": pt(mission.get("end")),
            "operations": ops,
            "seabed_depth": world.get("seabed_depth"),
        }

    def _pose(self, topic: str) -> dict[str, Any] | None:
        m = self.latest.get(topic)
        if m is None:
            return None
        n, e = self.local(m["north"], m["east"])
        return {"north": round(n, 3), "east": round(e, 3), "depth": m["depth"], "heading": m["heading"]}

    def snapshot(self, now: float, cursor: ClientCursor) -> dict[str, Any]:
        """One page's state at wall time ``now``: the latest of everything plus what it has not read yet of
        the track and the event log (``cursor`` is advanced)."""
        L = self.latest
        clock, truth, nav = L.get("verdandi/clock"), L.get("verdandi/truth"), L.get("njord/nav")
        njord, mission, sp = L.get("njord/status"), L.get("frigg/status"), L.get("frigg/setpoint")
        battery, tether = L.get("verdandi/battery"), L.get("verdandi/tether")
        if cursor.epoch != self.epoch:
            cursor.epoch, cursor.events, cursor.track_resets = self.epoch, 0, -1
        full = cursor.track_resets != self.track.resets
        if full:
            cursor.track, cursor.track_resets = 0, self.track.resets
        track = self.track.points[cursor.track :]
        cursor.track = len(self.track.points)
        events, cursor.events = self.events.since(cursor.events)
        age = None if self.last_sample_wall is None else now - self.last_sample_wall
        setpoint = None
        if sp is not None:
            n, e = self.local(sp["north"], sp["east"])
            setpoint = {**sp, "north": round(n, 3), "east": round(e, 3)}
        speed = None
        if truth is not None:
            speed = truth.get("speed")
        elif nav is not None:
            speed = math.hypot(nav["u"], nav["v"])
        end_state = mission.get("end_state") if mission else None
        return {
            "type": "state",
            "wall": now,
            "sim": {
                "t_s": clock["t_s"] if clock else None,
                "step": clock["step"] if clock else None,
                "lockstep": clock.get("lockstep") if clock else None,
                "final": bool(clock and clock.get("final")),
                "reason": clock.get("reason", "") if clock else "",
            },
            "link": {"age_s": None if age is None else round(age, 2), "stale": age is None or age > STALE_AFTER_S},
            "services": dict(sorted(self.services.items())),
            "truth": self._pose("verdandi/truth"),
            "nav": self._pose("njord/nav"),
            "nav_quality": nav.get("quality") if nav else None,
            "setpoint": setpoint,
            "mission": None
            if mission is None
            else {
                "state": mission["state"],
                "action": mission["action"],
                "layer": mission["layer"],
                "behaviour": mission.get("behaviour", ""),
                "plan": mission["plan"],
                "plan_index": mission["plan_index"],
                "end_state": end_state,
                "reason": mission.get("reason", ""),
                "replans": mission.get("replans", 0),
            },
            "njord": None
            if njord is None
            else {
                "mode": njord["mode"],
                "alarm": njord.get("alarm", ""),
                "alarm_codes": njord.get("alarm_codes", []),
                "saturated": njord.get("saturated", False),
                "thruster_saturated": njord.get("thruster_saturated", []),
                "quality": njord.get("quality"),
                "pos_std_m": njord.get("pos_std_m"),
                "dropped_sensors": njord.get("dropped_sensors", []),
                "waypoint_index": njord.get("waypoint_index"),
            },
            "gauges": {
                "depth": (truth or nav or {}).get("depth"),
                "heading_deg": _deg((nav or truth or {}).get("heading")),
                "speed": speed,
                "altitude": (truth or {}).get("altitude", (nav or {}).get("altitude")),
                "battery_soc": battery.get("soc") if battery else None,
                "battery_low": battery.get("low") if battery else None,
                "charging": battery.get("charging") if battery else None,
                "tether_n": tether.get("tension_n") if tether else None,
                "tether_alarm": tether.get("alarm") if tether else None,
                "tether_threshold_n": tether.get("alarm_threshold_n") if tether else None,
                "in_contact": (truth or {}).get("in_contact"),
            },
            "obstacle": _obstacle(L.get("vslam/obstacle"), self),
            "detected": self.detected,
            "track": {"full": full, "points": track},
            "events": events,
            "epoch": self.epoch,
            "manual": self._manual,
        }


def _num(x: Any) -> float | None:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else None


def _deg(rad: float | None) -> float | None:
    return None if rad is None else math.degrees(rad) % 360.0


def _obstacle(ob: Mapping[str, Any] | None, sb: StateBuilder) -> dict[str, Any] | None:
    if not ob or not ob.get("detected"):
        return None
    n, e = sb.local(ob["north"], ob["east"])
    return {
        "north": n,
        "east": e,
        "diameter": ob["diameter"],
        "distance_m": ob.get("distance_m"),
        "radius": ob["diameter"] / 2 + SAFETY_MARGIN_M,
        "spurious": ob.get("spurious", False),
    }


class RateLimiter:
    """At most one ``ready(now)`` True per ``period_s``: the page push runs at a bounded rate however fast
    samples arrive (a lockstep run makes thousands a second)."""

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate must be > 0 Hz, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self._next: float | None = None

    def ready(self, now: float) -> bool:
        if self._next is None or now >= self._next - 1e-9:  # the tolerance: float sums of the period
            # keep the cadence; if we fell behind by more than a period, restart it from now
            self._next = (
                now + self.period_s
                if self._next is None or now - self._next > self.period_s
                else (self._next + self.period_s)
            )
            return True
        return False

    def wait_s(self, now: float) -> float:
        """How long until the next ``ready``."""
        return 0.0 if self._next is None else max(0.0, self._next - now)


#: the dead-man's time: a holder that sends nothing for this long (wall seconds) loses manual control
DEADMAN_S = 0.5
#: manual speeds are clamped to these (m/s, rad/s); Njord clamps again to its own limits
MAX_MANUAL = {"surge": 0.5, "sway": 0.5, "heave": 0.3, "yaw_rate": 0.3}
ZERO = {"surge": 0.0, "sway": 0.0, "heave": 0.0, "yaw_rate": 0.0}


@dataclass
class ManualControl:
    """Who drives by hand, and the command in force. One holder at a time (a page's client id); the command
    stays in force only while the holder's keep-alives keep coming: ``tick(now)`` returns the command to
    publish, zero once the holder has been silent for ``deadman_s`` (and then releases it)."""

    deadman_s: float = DEADMAN_S
    holder: str | None = None
    command: dict[str, float] = field(default_factory=lambda: dict(ZERO))
    last_seen: float = 0.0
    #: why control was last lost ("released", "dead-man: ...", "disconnected"), for the page
    last_release: str = ""
    #: bumped at every change of holder, so a page can tell a state older than its own take from a loss
    version: int = 0

    def take(self, client: str, now: float) -> tuple[bool, str]:
        """Ask for manual control; refused while another page holds it (and is alive)."""
        if self.holder is not None and self.holder != client and now - self.last_seen <= self.deadman_s:
            return False, "another operator station page holds manual control"
        self.holder, self.last_seen, self.command = client, now, dict(ZERO)
        self.version += 1
        return True, "manual control taken"

    def release(self, client: str, why: str = "released") -> bool:
        if self.holder != client:
            return False
        self.holder, self.command, self.last_release = None, dict(ZERO), why
        self.version += 1
        return True

    def keepalive(self, client: str, now: float, cmd: Mapping[str, Any] | None = None) -> bool:
        """The holder is alive (and, with ``cmd``, wants this command); False from anyone else."""
        if self.holder != client:
            return False
        self.last_seen = now
        if cmd is not None:
            self.command = clamp_command(cmd)
        return True

    def tick(self, now: float) -> tuple[dict[str, float] | None, str | None]:
        """(command to publish now or None when nobody drives, a release reason when the dead-man fired)."""
        if self.holder is None:
            return None, None
        if now - self.last_seen > self.deadman_s:
            who = self.holder
            self.release(who, f"dead-man: no keep-alive for {now - self.last_seen:.2f} s")
            return dict(ZERO), self.last_release
        return dict(self.command), None

    def info(self) -> dict[str, Any]:
        return {
            "holder": self.holder,
            "command": self.command,
            "last_release": self.last_release,
            "version": self.version,
        }


def clamp_command(cmd: Mapping[str, Any]) -> dict[str, float]:
    """A manual command from a page: known axes only, finite numbers, clamped to :data:`MAX_MANUAL`."""
    out = dict(ZERO)
    for axis, lim in MAX_MANUAL.items():
        v = cmd.get(axis, 0.0)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{axis}: must be a finite number, got {v!r}")
        out[axis] = max(-lim, min(lim, float(v)))
    unknown = set(cmd) - set(MAX_MANUAL)
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown axis (expected {', '.join(MAX_MANUAL)})")
    return out


def services_from_tokens(keys: Iterable[tuple[str, bool]]) -> dict[str, bool]:
    """Liveliness edges ("rov/<v>/<service>/alive", alive) -> service -> alive (the last edge wins)."""
    out: dict[str, bool] = {}
    for k, alive in keys:
        parts = k.split("/")
        if len(parts) == 4 and parts[3] == "alive":
            out[parts[2]] = alive
    return out
