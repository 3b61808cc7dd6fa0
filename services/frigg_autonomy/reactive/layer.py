"""The reactive layer (thesis 5.3, paper section II) and the control execution layer (thesis 5.1.3, 5.4):
the registry of behaviours, their coordination by subsumption, and the rule that a reactive command has
priority over the deliberative one. Pure Python over plain data: no zenoh, no clock of its own."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from services.frigg_autonomy.commands import Command
from services.frigg_autonomy.reactive.cable_tension import CableTension
from services.frigg_autonomy.reactive.contract import Behaviour, Reaction, ReactiveEvent, ReactiveInputs, ReactiveParams
from services.frigg_autonomy.reactive.drift import DriftOfPosition
from services.frigg_autonomy.reactive.feed_loss import FeedLoss
from services.frigg_autonomy.reactive.geometry import all_finite
from services.frigg_autonomy.reactive.obstacle_avoidance import ObstacleAvoidance

# ---------------------------------------------------------------- registry

#: Every behaviour by name, in no particular order (the layer orders them by priority).
BEHAVIOURS: dict[str, type[Behaviour]] = {
    CableTension.name: CableTension,
    FeedLoss.name: FeedLoss,
    ObstacleAvoidance.name: ObstacleAvoidance,
    DriftOfPosition.name: DriftOfPosition,
}


def build_behaviours(names: Sequence[str], params: ReactiveParams | None = None) -> list[Behaviour]:
    """Behaviours by registry name (a scenario or test can choose them); unknown names are an error."""
    unknown = [n for n in names if n not in BEHAVIOURS]
    if unknown:
        raise ValueError(f"unknown reactive behaviour(s) {unknown}; known: {sorted(BEHAVIOURS)}")
    p = params or ReactiveParams()
    return [BEHAVIOURS[n](p) for n in names]


# ---------------------------------------------------------------- subsumption


def _sanitise(x: ReactiveInputs, events: list[ReactiveEvent]) -> ReactiveInputs:
    """Non-finite inputs are dropped (and recorded) so one bad message cannot steer the vehicle."""
    if not math.isfinite(x.t):
        raise ValueError(f"ReactiveInputs.t must be a finite time in seconds, got {x.t!r}")
    changes: dict[str, object] = {}
    fin = math.isfinite  # all_finite's test, inlined: this runs every step
    n = x.nav
    if n is not None and not (fin(n.north) and fin(n.east) and fin(n.depth) and fin(n.heading)):
        changes["nav"] = None
    d = x.deliberative
    if d is not None and not (fin(d.north) and fin(d.east) and fin(d.depth) and fin(d.heading)):
        changes["deliberative"] = None
    if x.leg_start is not None and (len(x.leg_start) != 3 or not all_finite(*x.leg_start)):
        changes["leg_start"] = None
    for name in changes:
        events.append(ReactiveEvent("input_rejected", "reactive_layer", x.t, f"{name} is not finite: ignored"))
    if not changes:
        return x
    return dataclasses.replace(x, tension_alarm=bool(x.tension_alarm), **changes)  # type: ignore[arg-type]


class ReactiveLayer:
    """Subsumption (thesis 4.3, 5.3): the behaviours, in priority order, are data; all of them update
    every step, the first that reacts wins and the rest are suppressed (told so, and recorded)."""

    def __init__(self, behaviours: Sequence[Behaviour] | None = None, params: ReactiveParams | None = None) -> None:
        self.params = params or ReactiveParams()
        bs = list(behaviours) if behaviours is not None else build_behaviours(list(BEHAVIOURS), self.params)
        for attr, key in (("name", lambda b: b.name), ("priority", lambda b: b.priority)):
            seen: dict[object, str] = {}
            for b in bs:
                v = key(b)
                if v in seen:
                    raise ValueError(f"reactive behaviours {seen[v]!r} and {b.name!r} share {attr} {v!r}")
                seen[v] = b.name
        self.behaviours: list[Behaviour] = sorted(bs, key=lambda b: -b.priority)
        self._suppressed: set[str] = set()
        self.winner: str | None = None  # who spoke last step

    def alarms(self) -> dict[str, tuple[str, str]]:
        """The alarms the behaviours' states amount to now: latch key -> (message, what is done about it)."""
        out: dict[str, tuple[str, str]] = {}
        for b in self.behaviours:
            a = b.alarm
            if a is not None:
                out[a[0]] = (a[1], b.alarm_action)
        return out

    @property
    def manual_control(self) -> bool:
        """A behaviour has handed the vehicle over to manual control (the mission ends so)."""
        return any(b.handed_over for b in self.behaviours)

    def update(self, x: ReactiveInputs) -> tuple[Reaction | None, list[ReactiveEvent]]:
        events: list[ReactiveEvent] = []
        x = _sanitise(x, events)
        winner: tuple[Behaviour, Reaction] | None = None
        suppressed_now: set[str] = set()
        for b in self.behaviours:
            r, own = b.tick(x)  # every behaviour, every step: breadcrumbs and drift keep being measured
            events += own
            if r is None:
                continue
            if winner is None:
                winner = (b, r)
                if r.trigger:
                    events.append(ReactiveEvent("trigger", b.name, x.t, f"{r.trigger}: {r.message}"))
                continue
            suppressed_now.add(b.name)
            b.suppressed(x, winner[0].name)
            if b.name not in self._suppressed or r.trigger:
                what = f" (held back trigger {r.trigger})" if r.trigger else ""
                events.append(ReactiveEvent("suppressed", b.name, x.t, f"by {winner[0].name}{what}: {r.message}"))
        self._suppressed = suppressed_now
        self.winner = winner[0].name if winner else None
        return (winner[1] if winner else None), events


# ---------------------------------------------------------------- control execution


def control_execution(deliberative: Command | None, reaction: Reaction | None) -> Command | None:
    """Thesis 5.4: a reactive command, when present, has priority; else the deliberative one."""
    if reaction is not None and reaction.command is not None:
        return reaction.command
    return deliberative
