"""Scripted faults and the restart policy, pure (no zenoh, no processes): which process events of a scenario
are due at a sim time, how long `rov run` waits before the n-th restart of a crashed service, the fault
list built from the services' alarm edges, and the vehicle's excursion over a fault's window. The runner
(rov/supervisor.py) and the monitor (rov/monitor.py) do the side effects; this module only decides."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from common.alarms import AlarmEdge
from common.scenario import PROCESS_EVENTS, EventSpec

#: sim seconds after the first scripted fault over which its excursion is measured when its alarms never
#: all clear (or clear later than this)
EXCURSION_WINDOW_S = 30.0
#: the sim events (applied by Verdandi) that count as scripted faults for the excursion, besides the
#: process events; older fault events (thruster_failure, sensor_nan, ...) are part of missions, not of
#: fault-tolerance checks
SIM_FAULT_EVENTS = frozenset({"freeze_sensor", "sensor_jump"})
#: the runner's process-fault kinds that are scripted faults (the rest, exits and restarts, follow them)
APPLIED_KINDS = frozenset({"kill_service", "hang_service", "router_restart"})
#: an exit code that says "bad input": restarting with the same arguments cannot help
EXIT_BAD_INPUT = 2


@dataclass(frozen=True)
class RestartPolicy:
    """On-failure restarts with bounded retries and an exponential backoff (as docker's on-failure policy,
    but short: a vehicle without its controller cannot wait long)."""

    retries: int
    base_s: float = 0.25
    cap_s: float = 2.0

    def backoff_s(self, n: int) -> float:
        """The wait before the ``n``-th restart (1-based): base, 2 base, 4 base ... up to cap."""
        return min(self.cap_s, self.base_s * 2.0 ** max(0, n - 1))

    def allows(self, used: int) -> bool:
        """Whether one more restart is allowed after ``used`` restarts."""
        return used < self.retries


@dataclass(frozen=True)
class Scheduled:
    """One process event of the scenario: its index among the scenario's events and the event."""

    index: int
    spec: EventSpec

    @property
    def at_s(self) -> float:
        return float(self.spec.at_s or 0.0)


@dataclass
class FaultPlan:
    """The scenario's process events in ``at_s`` order; :meth:`due` hands each out once."""

    pending: list[Scheduled] = field(default_factory=list)

    @classmethod
    def from_events(cls, events: Sequence[EventSpec]) -> FaultPlan:
        chosen = [Scheduled(i, e) for i, e in enumerate(events) if e.event in PROCESS_EVENTS and e.at_s is not None]
        return cls(sorted(chosen, key=lambda s: (s.at_s, s.index)))

    def due(self, t_s: float, tolerance_s: float = 1e-9) -> list[Scheduled]:
        """The events whose ``at_s`` has been reached at sim time ``t_s`` (removed from the plan)."""
        out = [s for s in self.pending if s.at_s <= t_s + tolerance_s]
        self.pending = self.pending[len(out) :]
        return out


# ---------------------------------------------------------------- the fault list from alarm edges


@dataclass
class FaultLog:
    """Every alarm the services raised, each with its clearing time: ``alarm`` events open an entry, the
    matching ``alarm_cleared`` (same source, code and subject) closes the latest open one. A cleared event
    with no open entry (its raise was lost, or came from an instance that died) is counted, not invented."""

    entries: list[dict[str, Any]] = field(default_factory=list)
    orphan_clears: int = 0

    def add(
        self,
        kind: str,
        source: str,
        t_s: float,
        message: str,
        data: dict[str, Any],
        wall: float,
        raised_wall_unix: float | None = None,
    ) -> bool:
        """Fold one event; True if it was an alarm edge. ``wall``: when it arrived (monotonic);
        ``raised_wall_unix``: when the service raised it (Unix time), if it said."""
        if kind not in (AlarmEdge.RAISED.value, AlarmEdge.CLEARED.value):
            return False
        code = str(data.get("code") or "")
        subject = str(data.get("subject") or "")
        if kind == AlarmEdge.RAISED.value:
            if data.get("republished") and any(
                e["source"] == source and e["code"] == code and e["subject"] == subject and e["cleared_t_s"] is None
                for e in self.entries
            ):
                return True  # re-raised after a router outage (common.alarms.EventHold): already open here
            self.entries.append(
                {
                    "t_s": t_s,
                    "source": source,
                    "code": code,
                    "subject": subject,
                    "what": message,
                    "detected_after_s": data.get("detected_after_s"),
                    "action": data.get("action") or "",
                    "cleared_t_s": None,
                    "_wall": wall,
                    "_raised_wall_unix": raised_wall_unix,
                }
            )
            return True
        for e in reversed(self.entries):
            if e["source"] == source and e["code"] == code and e["subject"] == subject and e["cleared_t_s"] is None:
                e["cleared_t_s"] = t_s
                e["_cleared_wall"] = wall
                return True
        self.orphan_clears += 1
        return True

    def public(self) -> list[dict[str, Any]]:
        """The entries for summary.json: by time, without the receive wall times."""
        rows = [{k: v for k, v in e.items() if not k.startswith("_")} for e in self.entries]
        return sorted(rows, key=lambda e: (e["t_s"], e["source"], e["code"], e["subject"]))


# ---------------------------------------------------------------- the excursion over a fault's window


def first_fault(
    process_faults: Iterable[dict[str, Any]], sim_events: Iterable[dict[str, Any]]
) -> dict[str, Any] | None:
    """The first scripted fault: a process fault the runner applied (kill, hang, router restart) or a sim
    fault Verdandi applied (freeze_sensor, sensor_jump), as {t_s, what, wall}; None without any."""
    cands = [
        {
            "t_s": float(p["t_s"]),
            "what": f"{p['kind']} {p.get('service') or ''}".strip(),
            "wall": p.get("_wall"),
            "wall_unix": p.get("_wall_unix"),
        }
        for p in process_faults
        if p.get("kind") in APPLIED_KINDS and isinstance(p.get("t_s"), int | float)
    ]
    cands += [
        {"t_s": float(e["t_s"]), "what": f"{e.get('event')} {e.get('sensor') or ''}".strip(), "wall": e.get("_wall")}
        for e in sim_events
        if e.get("kind") == "event_applied" and e.get("event") in SIM_FAULT_EVENTS
    ]
    return min(cands, key=lambda c: c["t_s"]) if cands else None


def alarms_clear_at(faults: Sequence[dict[str, Any]], t0: float, window_s: float) -> float | None:
    """When the alarms of a fault applied at ``t0`` have all cleared: the alarms raised in [t0, t0 +
    window_s] as intervals [raised, cleared]; starting with the first of them, the end of the run of
    overlapping intervals. None if no alarm was raised in the window or one of that run never cleared."""
    spans = sorted(
        (float(f["t_s"]), math.inf if f.get("cleared_t_s") is None else float(f["cleared_t_s"]))
        for f in faults
        if t0 - 1e-9 <= float(f["t_s"]) <= t0 + window_s
    )
    if not spans:
        return None
    end = spans[0][1]
    for start, stop in spans[1:]:
        if start > end:
            break
        end = max(end, stop)
    return end if math.isfinite(end) else None


def excursion(
    track: Sequence[tuple[float, float, float, float]],
    t0: float,
    cleared: float | None,
    window_s: float = EXCURSION_WINDOW_S,
) -> dict[str, Any] | None:
    """The largest 3-D distance of the true position from where the vehicle was at ``t0`` (the last truth
    sample at or before it, else the first after), over the truth samples with t0 <= t <= t1, where t1 is
    ``cleared`` (the fault's alarms all cleared) if that comes within ``window_s``, else t0 + window_s.
    ``track`` holds (t, north, east, depth) rows, any order. None without truth samples."""
    if not track:
        return None
    rows = sorted(track)
    before = [r for r in rows if r[0] <= t0 + 1e-9]
    start = before[-1] if before else rows[0]
    t1, ended_by = t0 + window_s, "window"
    if cleared is not None and cleared <= t1:
        t1, ended_by = cleared, "alarms cleared"
    inside = [r for r in rows if t0 - 1e-9 <= r[0] <= t1 + 1e-9]
    best = max((math.dist(r[1:], start[1:]) for r in inside), default=0.0)
    return {
        "t0_s": round(t0, 6),
        "t1_s": round(t1, 6),
        "ended_by": ended_by,
        "from": {"north": round(start[1], 4), "east": round(start[2], 4), "depth": round(start[3], 4)},
        "excursion_m": round(best, 4),
    }
