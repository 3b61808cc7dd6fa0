"""Scenario and run-time events: when each fires, and how it is described in the log. Which effect an
event has on the world is the simulator's business (sim.py); this module only schedules."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

from common.scenario import SIM_EVENTS, EventSpec

Scalar = float | int | str | bool | None


@dataclass
class Pending:
    spec: EventSpec
    source: str  # "scenario" or "runtime"
    index: int  # position in the scenario's events, or the runtime sequence number


def flatten(spec: EventSpec) -> dict[str, Scalar]:
    """The event's fields as flat scalars (nested mappings joined with '_'), for an Event's data."""
    out: dict[str, Scalar] = {}

    def walk(prefix: str, x: Any) -> None:
        if isinstance(x, dict):
            for k, v in x.items():
                walk(f"{prefix}_{k}" if prefix else k, v)
        elif isinstance(x, list | tuple):
            for i, v in enumerate(x):
                walk(f"{prefix}_{i}", v)
        elif x is not None:
            out[prefix] = x

    walk("", spec.model_dump(exclude={"at_s", "when"}))
    return out


@dataclass
class EventQueue:
    """Pending events in a deterministic order: scenario events in file order, then run-time ones in
    arrival order. Run-time events arrive on zenoh's threads, so ``inject`` only appends under a lock;
    ``due`` (the simulation thread) takes them in at step boundaries."""

    pending: list[Pending] = field(default_factory=list)
    _inbox: list[EventSpec] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _runtime: int = 0

    @classmethod
    def from_scenario(cls, events: list[EventSpec]) -> EventQueue:
        return cls(pending=[Pending(e, "scenario", i) for i, e in enumerate(events)])

    def inject(self, spec: EventSpec) -> None:
        with self._lock:
            self._inbox.append(spec)

    def due(self, t: float, pos: tuple[float, float, float]) -> list[Pending]:
        """Remove and return the events whose trigger holds at time ``t`` with the vehicle at ``pos``."""
        with self._lock:
            new, self._inbox = self._inbox, []
        for spec in new:
            self.pending.append(Pending(spec, "runtime", self._runtime))
            self._runtime += 1
        fire: list[Pending] = []
        keep: list[Pending] = []
        for ev in self.pending:
            s = ev.spec
            if s.at_s is not None:
                hit = t + 1e-9 >= s.at_s
            elif s.when is not None:
                hit = math.dist(pos, s.when.near) <= s.when.within_m
            else:  # run time, no trigger: now
                hit = True
            (fire if hit else keep).append(ev)
        self.pending = keep
        return fire


def is_sim_event(spec: EventSpec) -> bool:
    """True for the events Verdandi acts on; the others (goal_change, delete_operation) are passed on
    to the mission layer as they fire."""
    return spec.event in SIM_EVENTS
