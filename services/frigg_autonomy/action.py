"""The contract of every Frigg deliberative action, global (mission.py) and local (local_ops.py).

Each action has explicit start, finish and failure conditions (thesis 5.1.1, 5.2.1): it is started once, then
updated every step and answers with the command for the step and its :class:`ActionStatus`. As in py_trees'
``Behaviour.tick()``, the base class's :meth:`Action.update` does the bookkeeping every action shares, so no
action can forget it: the time-out, the pause while the reactive layer drives the vehicle, and the status;
a subclass only says what it commands and whether it is done (:meth:`Action.act`). An action also declares
the sensors it cannot do without (``needs``): when Njord drops one of them (a frozen or jumping sensor,
issue 13) the base class stops the action with a failure naming the sensor. Pure Python: no zenoh.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

from common.geometry import Obstacle, Vec3
from common.messages import BatteryState, NavEstimate, ObstacleReport
from services.frigg_autonomy.commands import Command

TIMEOUT_FACTOR = 3.0  # a move times out after this many times its nominal duration ...
TIMEOUT_MARGIN_S = 60.0  # ... plus this


class ActionStatus(StrEnum):
    """What an action answers each step (a StrEnum: it is recorded and compared as the plain string)."""

    RUNNING = "running"
    FINISHED = "finished"
    FAILED = "failed"


def nominal_timeout(distance_m: float, speed: float) -> float:
    """The time-out of a move of ``distance_m`` at ``speed``: TIMEOUT_FACTOR x nominal + TIMEOUT_MARGIN_S."""
    return TIMEOUT_FACTOR * distance_m / speed + TIMEOUT_MARGIN_S


@dataclass(frozen=True)
class Inputs:
    """What an action sees at step k: Njord's estimate, the obstacle feed and the battery of step k-1;
    the sensors Njord has dropped (NjordStatus of step k-1); how old the feed's newest report is (vehicle
    seconds; 0 in lockstep, where the feed cannot be late) and whether the feed's process is known lost."""

    t: float
    nav: NavEstimate | None
    obstacle: ObstacleReport | None
    nav_fresh: bool
    feed_fresh: bool
    battery: BatteryState | None = None
    dropped: frozenset[str] = field(default_factory=frozenset)
    feed_age_s: float = 0.0
    feed_peer_lost: bool = False


def sensor_failure(action: str, missing: frozenset[str]) -> str:
    """The failure of an action stopped because Njord dropped sensors it needs (names them)."""
    names = ", ".join(sorted(missing))
    return f"{action} stopped: Njord dropped the {names} sensor{'s' if len(missing) > 1 else ''} it needs"


class Action(ABC):
    """A deliberative action. Subclasses implement :meth:`act` (and :meth:`on_start` to capture what they
    hold); the supervision only calls :meth:`start`, :meth:`update` and :meth:`pause` and reads the members
    declared here, so every action answers them (the defaults say "not applicable").

    The clock: :meth:`elapsed` is the action's own time, sim time since the start minus the time it was
    paused (the reactive layer drove: a backtrack at 0.1 m/s, an obstacle avoidance). The action is not
    acting then and must not time out for it. ``timeout_s`` is set by :meth:`on_start` (inf: never)."""

    name: str = "Action"
    #: The action plans its own path round obstacles (Sampling, Charging): the reactive layer reports new
    #: obstacles to it instead of steering round them.
    uses_path_planning: ClassVar[bool] = False
    #: The sensors (common.scenario.SENSOR_NAMES) the action cannot do without: when Njord drops one, the
    #: action fails (``missing`` says which) and the supervision keeps station until it is back.
    needs: ClassVar[frozenset[str]] = frozenset()
    # The bookkeeping below lives in class-level defaults, so dataclass subclasses need not declare it.
    #: Why the action failed ('' while it has not).
    failure: str = ""
    #: The last status answered (None before the first update).
    status: ActionStatus | None = None
    started_at: float = 0.0
    #: Allowed action time from the start (excluding pauses) before the action fails as timed out.
    timeout_s: float = math.inf
    #: Sim time the reactive layer drove the vehicle since the start.
    paused_s: float = 0.0
    #: The needed sensors Njord had dropped when the action stopped for them (empty: it did not).
    missing: frozenset[str] = frozenset()

    # -------------------------------------------------------------- what the supervision reads
    @property
    def leg_start(self) -> Vec3 | None:
        """Where the current straight leg began (the reactive layer measures drift from it); None: no leg."""
        return None

    @property
    def deadline(self) -> float:
        """The sim time at which the action times out, given the pauses so far."""
        return self.started_at + self.paused_s + self.timeout_s

    def skip_waypoint(self) -> bool:
        """Drop the current waypoint (it lies in an obstacle's danger region); False when there is none to
        drop."""
        return False

    def move_waypoint(self, north: float, east: float) -> bool:
        """Replace the current waypoint by a safe one; False when this action cannot (skip it instead)."""
        return False

    def add_obstacle(self, obs: Obstacle, x: Inputs) -> bool:
        """A new obstacle on the way: a path-planning action replans round it; False when no path is left."""
        return True

    # -------------------------------------------------------------- the bookkeeping
    def start(self, x: Inputs) -> None:
        """Start the clock, then the action's own start (:meth:`on_start`)."""
        self.started_at, self.paused_s, self.status = x.t, 0.0, ActionStatus.RUNNING
        self.missing = frozenset()
        self.on_start(x)

    def update(self, x: Inputs) -> tuple[Command, ActionStatus]:
        """The command for this step and the status: :meth:`act`'s; failed when a needed sensor is dropped
        (checked first: acting on a frozen or jumping sensor is what must not happen) or when a running
        action has timed out (:meth:`timed_out`; finishing in the same step wins)."""
        missing = self.needs & x.dropped
        if missing:
            self.missing = frozenset(missing)
            self.failure = sensor_failure(self.name, self.missing)
            cmd, _ = self.act(x)
            self.status = ActionStatus.FAILED
            return cmd, ActionStatus.FAILED
        cmd, status = self.act(x)
        if status is ActionStatus.RUNNING and self.timed_out(x):
            self.failure, status = self.timeout_failure(x), ActionStatus.FAILED
        self.status = status
        return cmd, status

    def pause(self, dt: float) -> None:
        """The reactive layer drove the vehicle for ``dt`` s: stop the action's clock for that long."""
        if dt > 0.0:
            self.paused_s += dt

    def elapsed(self, x: Inputs) -> float:
        """The action's own time at ``x``: since the start, pauses excluded."""
        return x.t - self.started_at - self.paused_s

    def timed_out(self, x: Inputs) -> bool:
        """The time-out condition, checked after :meth:`act` answered running."""
        return self.elapsed(x) > self.timeout_s

    def timeout_failure(self, x: Inputs) -> str:
        """The failure message of a time-out; saying "timed out" makes the supervision record the replan as
        ``action_timeout`` rather than ``action_failed`` (Launch's failing self-check is the latter)."""
        return f"{self.name} timed out after {self.timeout_s:.0f} s"

    # -------------------------------------------------------------- the hooks
    def on_start(self, x: Inputs) -> None:  # noqa: B027 - an optional hook: most actions capture a pose here
        """Capture what the action holds or follows and set ``timeout_s``."""

    @abstractmethod
    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        """The command for this step and whether the action is running, finished or failed (with
        ``failure`` set) by its own conditions; the time-out is the base class's."""
