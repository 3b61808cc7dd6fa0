"""Cable Tension, the reactive layer's highest-priority behaviour (thesis 5.3, 7.2.2)."""

from __future__ import annotations

import math
from collections import deque
from typing import Literal

from common.geometry import Vec3
from common.messages import NavEstimate
from services.frigg_autonomy.reactive.contract import (
    Behaviour,
    Reaction,
    ReactiveInputs,
    ReactiveParams,
    goto_command,
    hold_command,
)
from services.frigg_autonomy.reactive.geometry import heading_to, nav_position


class CableTension(Behaviour):
    """Thesis 5.3 / 7.2.2: on the tension alarm, keep station for 5 s to confirm; an alarm that clears
    meanwhile was a false one and control goes back. One that persists starts a backtrack through the
    breadcrumbs (recorded every 10 s, the last 10, newest first: back to where the vehicle was up to
    100 s earlier); then hold there and hand over to manual control, for good."""

    name = "cable_tension"
    priority = 4
    action = "CableTension"

    def __init__(self, params: ReactiveParams | None = None) -> None:
        super().__init__(params)
        self.state: Literal["idle", "confirming", "backtracking", "holding"] = "idle"
        self.crumbs: deque[Vec3] = deque(maxlen=self.p.breadcrumbs)
        self._last_crumb_t: float | None = None
        self._last_nav: NavEstimate | None = None
        self._since = 0.0
        self._hold_at: Vec3 | None = None
        self._hold_heading = 0.0
        self._route: list[Vec3] = []
        self._crumb_deadline: float | None = None
        self._heading = 0.0
        self._announce = False
        self._announced = False

    @property
    def phase(self) -> str:
        return self.state

    @property
    def handed_over(self) -> bool:
        """The vehicle is holding for manual control (terminal)."""
        return self.state == "holding"

    def suppressed(self, x: ReactiveInputs, by: str) -> None:
        if self._announced and self.state == "holding":
            self._announce = True  # offer the hand-over again

    def react(self, x: ReactiveInputs) -> Reaction | None:
        if x.nav is not None:
            self._last_nav = x.nav
        nav = self._last_nav
        if self.state == "idle":
            if not x.tension_alarm:
                self._record(x.t, x.nav)
                return None
            self.state, self._since = "confirming", x.t
            self._capture_hold(nav)
            self.note = ""
            return self._holding_reaction(f"tension alarm: station keeping {self.p.tension_confirm_s:g} s to confirm")
        if self.state == "confirming":
            if not x.tension_alarm:
                self.state, self.note = "idle", f"tension alarm cleared after {x.t - self._since:.1f} s: false alarm"
                return None
            if x.t - self._since < self.p.tension_confirm_s:
                return self._holding_reaction("confirming tension alarm")
            self._route = list(reversed(self.crumbs))  # newest first
            self.state, self._crumb_deadline = "backtracking", None
            msg = f"tension alarm confirmed: backtracking over {len(self._route)} breadcrumbs"
            return self._backtrack(x, nav, msg)
        if self.state == "backtracking":
            return self._backtrack(x, nav, "")
        return self._holding_reaction("holding for manual control")

    def _record(self, t: float, nav: NavEstimate | None) -> None:
        if nav is None:
            return
        if self._last_crumb_t is None or t - self._last_crumb_t >= self.p.breadcrumb_period_s - 1e-9:
            self.crumbs.append(nav_position(nav))
            self._last_crumb_t = t

    def _capture_hold(self, nav: NavEstimate | None) -> None:
        if nav is not None:
            self._hold_at, self._hold_heading = nav_position(nav), nav.heading
            self._heading = nav.heading

    def _holding_reaction(self, message: str) -> Reaction:
        trigger = None
        if self.state == "holding" and (self._announce or not self._announced):
            trigger, self._announce, self._announced = "manual_control", False, True
        if self._hold_at is None:
            return Reaction(None, trigger, message + " (no navigation yet: nothing to hold)")
        return Reaction(hold_command(self.action, self.name, self._hold_at, self._hold_heading), trigger, message)

    def _start_crumb(self, pos: Vec3, t: float) -> None:
        if self._route:
            d = math.dist(pos, self._route[0])
            self._crumb_deadline = t + self.p.crumb_timeout_factor * d / self.p.reactive_speed
            self._crumb_deadline += self.p.crumb_timeout_slack_s

    def _backtrack(self, x: ReactiveInputs, nav: NavEstimate | None, message: str) -> Reaction:
        if nav is None:  # keep the last reactive setpoint: never hand the vehicle back mid-backtrack
            return Reaction(self._last_cmd, None, "backtracking: no navigation yet")
        pos = nav_position(nav)
        if self._crumb_deadline is None:
            self._start_crumb(pos, x.t)
        notes = [message] if message else []
        while self._route and (
            math.dist(pos, self._route[0]) <= self.p.waypoint_tolerance_m or x.t >= (self._crumb_deadline or 0.0)
        ):
            if math.dist(pos, self._route[0]) > self.p.waypoint_tolerance_m:
                notes.append(f"breadcrumb {self._route[0]} not reached in time: skipped")
            self._route.pop(0)
            self._start_crumb(pos, x.t)
        if not self._route:
            self.state = "holding"
            self._hold_at, self._hold_heading = pos, self._heading
            notes.append("backtrack finished: holding, hand over to manual control")
            return self._holding_reaction("; ".join(notes))
        crumb = self._route[0]
        self._heading = heading_to(pos, crumb, self._heading, self.p.heading_freeze_m)
        notes.append(f"backtracking to breadcrumb ({len(self._route)} left)")
        return Reaction(
            goto_command(self.action, self.name, crumb, self._heading, self.p.reactive_speed), None, "; ".join(notes)
        )
