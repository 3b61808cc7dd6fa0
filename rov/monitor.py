"""The mission monitor: folds every message of a run into the summary. Pure: feed it (key, message)
pairs; the runner does the zenoh side."""

from __future__ import annotations

import math
import re
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from common.alarms import RAISED_WALL
from common.events import ObstacleAnnouncement
from common.geometry import track_clearance
from common.messages import (
    PUBLISHED_EVENT,
    Ack,
    BatteryState,
    Clock,
    Event,
    GroundTruth,
    Message,
    MissionStatus,
    ObstacleReport,
    TargetDetection,
    TetherTension,
)
from common.scenario import Obstacle, Scenario
from common.session import COSTS_EVENT
from rov.faults import EXCURSION_WINDOW_S, SIM_FAULT_EVENTS, FaultLog, alarms_clear_at, excursion, first_fault

#: Verdandi's event kinds that go into the summary's ``sim_events``.
SIM_EVENT_KINDS = ("event_applied", "event_ended", "event_triggered", "event_rejected", "battery_empty")


def plan_steps(text: str) -> list[str]:
    """A plan event's message as its steps: "(launch rov) (descent rov v1 v2)" -> two steps."""
    steps = re.findall(r"\([^()]*\)", text)
    return steps or text.split()


@dataclass
class MissionMonitor:
    scenario: Scenario
    messages: Counter[str] = field(default_factory=Counter)
    decode_errors: dict[str, int] = field(default_factory=dict)
    plan: list[str] | None = None
    plans: list[dict[str, Any]] = field(default_factory=list)
    published: dict[str, dict[str, int]] = field(default_factory=dict)
    #: each service's step-cost account (common.session.StepCosts), per step, from its last words
    step_costs: dict[str, dict[str, float]] = field(default_factory=dict)
    new_obstacles: dict[int, tuple[Obstacle, float]] = field(default_factory=dict)
    track: list[tuple[float, float, float, float]] = field(default_factory=list)
    false_detections: int = 0
    actions: list[dict[str, Any]] = field(default_factory=list)
    replans: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    obstacles_detected: set[int] = field(default_factory=set)
    collisions: list[dict[str, Any]] = field(default_factory=list)
    #: Frigg's ``goal_changed`` events in arrival order: the end in force moves with each one
    goal_changes: list[dict[str, Any]] = field(default_factory=list)
    sim_events: list[dict[str, Any]] = field(default_factory=list)
    max_tension: float | None = None
    battery: BatteryState | None = None
    detections: Counter[str] = field(default_factory=Counter)
    max_speed: float = 0.0
    last_truth: GroundTruth | None = None
    last_status: MissionStatus | None = None
    end_status: MissionStatus | None = None
    first_clock_wall: float | None = None
    final_clock: Clock | None = None
    final_clock_wall: float | None = None
    sim_time: float = 0.0
    #: every alarm edge of every service (summary ``faults``)
    fault_log: FaultLog = field(default_factory=FaultLog)
    #: what `rov run` did to the processes: kills, hangs, router restarts, exits, restarts
    process_faults: list[dict[str, Any]] = field(default_factory=list)
    #: Verdandi's fault events (freeze_sensor, sensor_jump) as applied, with their receive wall time
    sim_faults: list[dict[str, Any]] = field(default_factory=list)
    #: the run's start on the monotonic clock (set by the runner), for wall times relative to it
    wall0: float | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    finished: threading.Event = field(default_factory=threading.Event)

    def count(self, key_expr: str) -> None:
        with self.lock:
            self.messages[key_expr] += 1

    def bad_payload(self, source: str) -> None:
        with self.lock:
            self.decode_errors[source] = self.decode_errors.get(source, 0) + 1

    def feed(self, msg: Message, wall: float) -> None:
        with self.lock:
            if isinstance(msg, GroundTruth):
                self._truth(msg)
            elif isinstance(msg, Clock):
                self.sim_time = max(self.sim_time, msg.t_s) if not msg.final else self.sim_time
                self.decode_errors["verdandi"] = msg.decode_errors
                if self.first_clock_wall is None:
                    self.first_clock_wall = wall
                if msg.final:
                    self.final_clock, self.final_clock_wall = msg, wall
                    self.finished.set()
            elif isinstance(msg, MissionStatus):
                self.last_status = msg
                if self.plan is None and msg.plan:
                    self.plan = list(msg.plan)
                if msg.end_state is not None and self.end_status is None:
                    self.end_status = msg
            elif isinstance(msg, ObstacleReport):
                if msg.detected and msg.obstacle_id is not None:
                    self.obstacles_detected.add(msg.obstacle_id)
                elif msg.detected and msg.spurious:
                    self.false_detections += 1
            elif isinstance(msg, Ack):
                self.decode_errors[msg.service] = msg.decode_errors
            elif isinstance(msg, Event):
                self._event(msg, wall)
            elif isinstance(msg, TetherTension):
                self.max_tension = max(self.max_tension or 0.0, msg.tension_n)
            elif isinstance(msg, BatteryState):
                if self.battery is None or msg.step >= self.battery.step:
                    self.battery = msg
            elif isinstance(msg, TargetDetection):
                self.detections[msg.sensor] += 1

    def _truth(self, m: GroundTruth) -> None:
        self.last_truth = m
        self.max_speed = max(self.max_speed, m.speed)
        self.track.append((m.t_s, m.north, m.east, m.depth))

    def min_clearance(self) -> float | None:
        """Closest approach of the true centre to any obstacle's surface, each obstacle counted from when
        it exists (new_obstacle events); computed at the end, so arrival order does not matter."""
        if not self.track:
            return None
        obstacles = [(o, 0.0) for o in self.scenario.world.obstacles] + list(self.new_obstacles.values())
        spheres = [(o.north, o.east, o.depth, o.diameter / 2.0, since) for o, since in obstacles]
        best = track_clearance(sorted(self.track), spheres)
        return best if math.isfinite(best) else None

    def note_process_fault(self, entry: dict[str, Any]) -> None:
        """The runner's record of one thing it did to a process (keys starting with _ stay private)."""
        with self.lock:
            self.process_faults.append(dict(entry))

    def _event(self, e: Event, wall: float = 0.0) -> None:
        raised_wall = e.data.pop(RAISED_WALL, None)
        raised_wall = raised_wall if isinstance(raised_wall, int | float) else None
        if self.fault_log.add(e.kind, e.source, e.t_s, e.message, e.data, wall, raised_wall):
            self.events.append({"t_s": e.t_s, "source": e.source, "kind": e.kind, "message": e.message, **e.data})
            return
        if e.kind == PUBLISHED_EVENT:  # a service's final publish counts, for the recording check
            self.published[e.source] = {k: int(v) for k, v in e.data.items() if isinstance(v, int)}
            return
        if e.kind == COSTS_EVENT:  # wall-clock figures: kept out of the events (the summary stays repeatable)
            self.step_costs[e.source] = {k: v for k, v in e.data.items() if isinstance(v, int | float)}
            return
        self.events.append({"t_s": e.t_s, "source": e.source, "kind": e.kind, "message": e.message, **e.data})
        if e.kind == "plan":
            entry = {"t_s": e.t_s, "steps": plan_steps(e.message), **e.data}
            self.plans.append(entry)
            if e.data.get("reason", "initial") != "initial":
                self.replans.append({"t_s": e.t_s, **e.data, "steps": entry["steps"]})
        elif e.kind == "resumed" and e.source == "frigg":
            self._close_reactive_actions(e.t_s)
        elif e.kind == "action_started":
            name = e.data.get("action")
            if e.data.get("resumed"):  # a restarted Frigg carries on the action its journal had in force
                open_one = next((a for a in reversed(self.actions) if a["name"] == name and a["end_s"] is None), None)
                if open_one is not None:
                    open_one["resumed_s"] = [*open_one.get("resumed_s", []), e.t_s]
                    return
            self.actions.append({"name": name, "layer": e.data.get("layer"), "start_s": e.t_s, "end_s": None})
        elif e.kind in ("action_finished", "action_failed"):
            for a in reversed(self.actions):
                if a["name"] == e.data.get("action") and a["end_s"] is None:
                    a["end_s"] = e.t_s
                    if e.kind == "action_failed":
                        a["failed"] = True
                    break
        elif e.kind == "goal_changed" and e.source == "frigg":
            end = {k: e.data.get(k) for k in ("north", "east", "depth")}
            if all(isinstance(v, int | float) and math.isfinite(v) for v in end.values()):
                self.goal_changes.append({"t_s": e.t_s, "source": e.data.get("source", "operator"), "end": end})
        elif e.kind == "replan":
            self.replans.append({"t_s": e.t_s, "reason": e.message})
        elif e.source == "verdandi" and e.kind in SIM_EVENT_KINDS:
            self.sim_events.append({"t_s": e.t_s, "kind": e.kind, "message": e.message, **e.data})
            if e.data.get("event") in SIM_FAULT_EVENTS:
                self.sim_faults.append({"t_s": e.t_s, "kind": e.kind, **e.data, "_wall": wall})
            a = ObstacleAnnouncement.from_event(e)
            if a is not None:
                self.new_obstacles[a.obstacle.id] = (a.obstacle, e.t_s)
        elif e.kind == "collision":
            self.collisions.append(
                {
                    "t_s": e.t_s,
                    "what": e.data.get("what"),
                    "obstacle_id": e.data.get("obstacle_id"),
                    "north": e.data.get("north"),
                    "east": e.data.get("east"),
                    "depth": e.data.get("depth"),
                }
            )

    def _close_reactive_actions(self, t_resumed: float) -> None:
        """A restarted Frigg resumes its deliberative action from the journal, but its reactive layer starts
        afresh (it re-triggers from what it sees): a reactive action open at the crash ended with the process
        that ran it, at the last status it published (or at the restart, if none came)."""
        last = self.last_status.t_s if self.last_status is not None else t_resumed
        for a in self.actions:
            if a["end_s"] is None and a.get("layer") == "reactive":
                a["end_s"] = max(a["start_s"], min(last, t_resumed))
                a["interrupted"] = "frigg restarted"

    def fault_excursion(self) -> dict[str, Any] | None:
        """The first scripted fault, how soon an alarm followed and how far the vehicle went (rov.faults.
        excursion): from where it was when the fault was applied, until the alarms raised after it have all
        cleared, or EXCURSION_WINDOW_S sim seconds if they have not by then. Caller holds the lock."""
        first = first_fault(self.process_faults, self.sim_faults)
        if first is None:
            return None
        t0 = first["t_s"]
        faults = self.fault_log.entries
        ex = excursion(self.track, t0, alarms_clear_at(faults, t0, EXCURSION_WINDOW_S))
        if ex is None:
            return None
        after = sorted((f for f in faults if f["t_s"] >= t0 - 1e-9), key=lambda f: (f["t_s"], f["_wall"]))
        alarm = after[0] if after else None
        return {
            "fault": first["what"],
            **ex,
            "first_alarm": (
                {k: alarm[k] for k in ("t_s", "source", "code", "subject", "detected_after_s")} if alarm else None
            ),
            "detected_after_s": round(alarm["t_s"] - t0, 6) if alarm else None,
            "detected_after_wall_s": _detected_wall(alarm, first),
        }

    def final_goal(self) -> dict[str, float]:
        """The end in force at the end of the run: the scenario's, or the last goal change's."""
        if self.goal_changes:
            last = max(self.goal_changes, key=lambda g: g["t_s"])  # events can arrive out of order
            return dict(last["end"])
        end = self.scenario.mission.end
        return {"north": end.north, "east": end.east, "depth": end.depth}

    def end_state(self) -> tuple[str, str]:
        if self.end_status is not None:
            return str(self.end_status.end_state), self.end_status.reason
        reason = self.final_clock.reason if self.final_clock else "the simulation did not finish"
        if reason.startswith("time limit"):
            return "timed_out", reason
        return "failed", reason

    def summary(
        self, wall_time_s: float, startup_s: float, extra_errors: dict[str, int] | None = None
    ) -> dict[str, Any]:
        with self.lock:
            end_state, reason = self.end_state()
            goal = self.final_goal()
            tr = self.last_truth
            final_err = math.dist((tr.north, tr.east, tr.depth), tuple(goal.values())) if tr else None
            stepping = (
                self.final_clock_wall - self.first_clock_wall
                if self.final_clock_wall is not None and self.first_clock_wall is not None
                else None
            )
            errors = dict(sorted({**self.decode_errors, **(extra_errors or {})}.items()))
            clearance = self.min_clearance()
            fx = self.fault_excursion()
            wall0 = self.wall0 if self.wall0 is not None else 0.0
            process = sorted(
                (
                    {k: v for k, v in p.items() if not k.startswith("_")}
                    | ({"wall_s": round(p["_wall"] - wall0, 3)} if "_wall" in p else {})
                    for p in self.process_faults
                ),
                key=lambda p: p.get("wall_s", 0.0),
            )
            return {
                "scenario": self.scenario.name,
                "seed": self.scenario.seed,
                "completed": end_state == "completed",
                "end_state": end_state,
                "end_reason": reason,
                "sim_time_s": round(self.sim_time, 6),
                "wall_time_s": round(wall_time_s, 3),
                "startup_s": round(startup_s, 3),
                "real_time_factor": round(self.sim_time / stepping, 2) if stepping else None,
                "step_costs": dict(sorted(self.step_costs.items())),
                "plan": self.plan or [],
                "plans": self.plans,
                "actions": self.actions,
                "replans": self.replans,
                "obstacles_detected": sorted(self.obstacles_detected),
                "false_detections": self.false_detections,
                "min_clearance_m": round(clearance, 4) if clearance is not None else None,
                "sim_events": sorted(self.sim_events, key=lambda x: (x["t_s"], str(x.get("event")), x["kind"])),
                "max_tether_tension_n": round(self.max_tension, 1) if self.max_tension is not None else None,
                "final_battery_soc": round(self.battery.soc, 4) if self.battery else None,
                "detections": dict(sorted(self.detections.items())),
                "collisions": len(self.collisions),
                "collision_events": self.collisions,
                "final_position": (
                    {"north": round(tr.north, 4), "east": round(tr.east, 4), "depth": round(tr.depth, 4)}
                    if tr
                    else None
                ),
                "final_goal": goal,
                "goal_changes": sorted(self.goal_changes, key=lambda g: g["t_s"]),
                "final_position_error_m": round(final_err, 4) if final_err is not None else None,
                "max_speed_mps": round(self.max_speed, 4),
                "event_counts": dict(sorted(Counter(f"{e['source']}/{e['kind']}" for e in self.events).items())),
                "faults": self.fault_log.public(),
                "process_faults": process,
                "fault_excursion_m": fx["excursion_m"] if fx else None,
                "fault_excursion": fx,
                "messages": dict(sorted(self.messages.items())),
                "decode_errors": errors,
            }

    def published_counts(self) -> dict[str, int]:
        """Samples per key from the services' final ``published`` reports (Node.report_published)."""
        with self.lock:
            out: dict[str, int] = {}
            for counts in self.published.values():
                out.update(counts)
            return out

    def progress(self) -> str:
        with self.lock:
            st, tr = self.last_status, self.last_truth
            t = tr.t_s if tr else 0.0
            act = st.action if st else "-"
            pos = f"N {tr.north:.1f} E {tr.east:.1f} D {tr.depth:.1f}" if tr else ""
            return f"t={t:7.1f} s  {act:<15} {pos}"


#: Summary fields that depend on the wall clock; everything else is deterministic for a fixed seed.
WALL_CLOCK_FIELDS = ("wall_time_s", "startup_s", "real_time_factor", "step_costs")


def _detected_wall(alarm: dict[str, Any] | None, fault: dict[str, Any]) -> float | None:
    """Wall seconds from a fault to its first alarm: from the service's own raise stamp when both sides
    have one (an alarm held over a router outage arrives late, but was raised in time), else from when the
    monitor saw each."""
    if alarm is None:
        return None
    raised, applied = alarm.get("_raised_wall_unix"), fault.get("wall_unix")
    if isinstance(raised, int | float) and isinstance(applied, int | float):
        return round(raised - applied, 3)
    arrived, seen = alarm.get("_wall"), fault.get("wall")
    return round(arrived - seen, 3) if isinstance(arrived, float) and isinstance(seen, float) and arrived else None
