"""Feed Loss: the vehicle does not move into water it cannot see (issue 13, "the obstacle feed dies").

Obstacle Avoidance is only as good as the obstacle feed: with its reports stale, an obstacle ahead goes
unnoticed (before this behaviour existed, a killed feed let Frigg drive into obstacle 1 and stay pinned
against it for 28 s). So when the feed's newest report is older than ``feed_timeout_s`` of vehicle time, or
the feed's process is known lost, this behaviour keeps station where the vehicle was when it noticed, until
reports come again; the deliberative action in force then goes on (its deadline paused meanwhile: a
reactive command stops an action's clock). With ``feed_loss_speed`` set (a scenario option) it lets the
deliberative command go on at that reduced speed instead.

Its priority is below Cable Tension (a backtrack follows breadcrumbs through water already crossed) and
above Obstacle Avoidance (which cannot see either). The state is an alarm (Fault.FEED_LOST, subject the
feed's service): Frigg publishes its edges only, raised once and cleared once."""

from __future__ import annotations

import dataclasses

from common.alarms import Fault, alarm_key
from common.geometry import Vec3
from common.messages import VSLAM
from services.frigg_autonomy.commands import Command
from services.frigg_autonomy.reactive.contract import Behaviour, Reaction, ReactiveInputs, ReactiveParams, hold_command
from services.frigg_autonomy.reactive.geometry import nav_position

#: The latch key of the feed-lost alarm (its subject: the feed's service).
FEED_LOST_KEY = alarm_key(Fault.FEED_LOST, VSLAM)


class FeedLoss(Behaviour):
    """Station keeping (or the reduced speed) while the obstacle feed is silent; see the module."""

    name = "feed_loss"
    priority = 3

    def __init__(self, params: ReactiveParams | None = None) -> None:
        super().__init__(params)
        self.lost = False
        self.since: float | None = None  # sim time the loss was noticed
        self.detected_after_s = 0.0  # the report's age when the loss was noticed
        self.why = ""
        self._hold_at: Vec3 | None = None
        self._hold_heading = 0.0

    @property
    def phase(self) -> str:
        return "lost" if self.lost else "seeing"

    @property
    def alarm(self) -> tuple[str, str] | None:
        return (FEED_LOST_KEY, self.why) if self.lost else None

    @property
    def alarm_action(self) -> str:
        return "station_keeping" if self.p.feed_loss_speed is None else f"reduced_speed {self.p.feed_loss_speed:g} m/s"

    def is_lost(self, x: ReactiveInputs) -> bool:
        """The loss condition: the newest report too old, or the feed's process gone."""
        return x.feed_peer_lost or x.feed_age_s > self.p.feed_timeout_s + 1e-9

    def react(self, x: ReactiveInputs) -> Reaction | None:
        if not self.is_lost(x):
            if self.lost:
                self.note = f"obstacle feed back after {x.t - (self.since or x.t):.1f} s"
            self.lost, self.since, self._hold_at = False, None, None
            return None
        if not self.lost:
            self.lost, self.since, self.detected_after_s = True, x.t, x.feed_age_s
            self.why = (
                "obstacle feed lost (its process is gone)"
                if x.feed_peer_lost and x.feed_age_s <= self.p.feed_timeout_s
                else f"obstacle feed silent for {x.feed_age_s:.1f} s (> {self.p.feed_timeout_s:g} s)"
            )
        if x.nav is not None and self._hold_at is None:
            self._hold_at, self._hold_heading = nav_position(x.nav), x.nav.heading
        v = self.p.feed_loss_speed
        if v is not None and x.deliberative is not None:
            return Reaction(_slowed(x.deliberative, v, self.name), None, f"{self.why}: going on at {v:g} m/s")
        if self._hold_at is None:
            return Reaction(None, None, f"{self.why} (no navigation yet: nothing to hold)")
        cmd = hold_command("StationKeeping", self.name, self._hold_at, self._hold_heading)
        return Reaction(cmd, None, f"{self.why}: keeping station until it returns")


def _slowed(cmd: Command, speed: float, behaviour: str) -> Command:
    """The deliberative command with every speed capped at ``speed``, issued by this behaviour."""
    return dataclasses.replace(
        cmd,
        surge=min(cmd.surge, speed),
        sway=min(cmd.sway, speed),
        heave=min(cmd.heave, speed),
        layer="reactive",
        behaviour=behaviour,
    )
