"""The reactive layer's contract: its parameters, what it sees (:class:`ReactiveInputs`), what a behaviour
answers (:class:`Reaction`), the record it makes (:class:`ReactiveEvent`), the :class:`Behaviour` base class
every behaviour derives from, and the commands behaviours issue (always ``layer="reactive"`` with the
behaviour's name, so the record shows who drove the vehicle and why). Pure Python: no zenoh."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

from common.geometry import Vec3
from common.mathutil import wrap_angle
from common.messages import NavEstimate, ObstacleReport
from services.frigg_autonomy.commands import Command


@dataclass(frozen=True)
class ReactiveParams:
    """Tuning of the reactive layer. Defaults are the thesis's numbers where it gives them (e, 0.1 m/s,
    5 s, 10 s x 10 breadcrumbs, 5 m feed range); the rest are this implementation's choices."""

    e_m: float = 2.0  # safety parameter e of eq. 5.1 (thesis 7.2.1)
    reactive_speed: float = 0.1  # m/s, every reactive move (thesis 8.4 / vehicle-parameters)
    tension_confirm_s: float = 5.0  # station keeping before believing the tension alarm
    breadcrumb_period_s: float = 10.0
    breadcrumbs: int = 10  # kept, newest first on backtrack: up to 100 s of track
    # Cross-track distance (eqs. 5.4-5.6) that counts as drift. 2 m = e: drifting off the planned line by
    # more than the obstacle safety margin can carry the vehicle into water the plan (A* with margins)
    # thought unsafe, and it is twice Transit's 1 m arrival tolerance, so navigation noise does not trip it.
    drift_threshold_m: float = 2.0
    drift_rearm_m: float = 1.0  # hysteresis: a new excursion only after coming back within this
    max_report_range_m: float = 6.0  # the feed's 5 m plus slack; farther reports are stale or bogus
    waypoint_tolerance_m: float = 0.5  # a reactive waypoint / breadcrumb counts as reached within this
    same_obstacle_m: float = 1.0  # reports this close (position and diameter) are the same obstacle
    min_leg_m: float = 1.0  # shortest avoidance leg L, so a vehicle on the danger circle still progresses
    # L of fig. 5.6 (left open by the thesis) as a multiple of the tangent length sqrt(S^2 - R^2): 2 ends the
    # leg past the obstacle, as far from it as the vehicle began, so one leg usually clears it and a nearer
    # obstacle behind it is approached and seen (the re-aims of thesis 7.2.1 and 7.4.1).
    leg_factor: float = 2.0
    # The leg is aimed tangent to R + this: the vehicle follows a leg only within a few decimetres (Njord's
    # reference model rounds the corner where the leg begins), and a leg aimed exactly at R is entered.
    aim_margin_m: float = 0.5
    escape_margin_m: float = 0.5  # an escape from inside the danger region ends this far outside it
    # Hysteresis of an avoidance (thesis 7.2.1: "the vehicle reaches eta_OA and ... moves towards eta_end").
    # Engaging tests the straight path against R; letting go needs more, or the vehicle, released right on the
    # danger circle, drifts back into it on the next step and the setpoint chatters between the layers.
    release_margin_m: float = 0.25  # at the temporary waypoint: the straight path must clear R by this much
    early_release_margin_m: float = 1.0  # before reaching it: only a path this clearly safe ends the leg early
    vertical_move_m: float = 1.0  # a deliberative move with less horizontal extent than this is vertical
    max_sweep_rad: float = 2.0 * math.pi  # circling an obstacle this far without clearing it: give up
    max_legs: int = 60  # avoidance legs in one episode before giving up (several obstacles in turn)
    heading_freeze_m: float = 2.0  # closer than this to a waypoint its bearing is noise: keep heading
    crumb_timeout_factor: float = 3.0  # a breadcrumb not reached in factor * distance / speed + slack
    crumb_timeout_slack_s: float = 30.0  # ... is skipped, so backtracking always ends in manual control
    # The obstacle feed's newest report older than this (vehicle time, scenario.faults.feed_timeout_s): the
    # water ahead is unseen, so the vehicle keeps station (or, with feed_loss_speed, goes on that slowly).
    feed_timeout_s: float = 1.0
    feed_loss_speed: float | None = None

    def __post_init__(self) -> None:
        for name in (
            "e_m",
            "reactive_speed",
            "tension_confirm_s",
            "breadcrumb_period_s",
            "drift_threshold_m",
            "drift_rearm_m",
            "max_report_range_m",
            "waypoint_tolerance_m",
            "same_obstacle_m",
            "min_leg_m",
            "escape_margin_m",
            "release_margin_m",
            "early_release_margin_m",
            "vertical_move_m",
            "max_sweep_rad",
            "heading_freeze_m",
            "crumb_timeout_factor",
            "crumb_timeout_slack_s",
            "feed_timeout_s",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"ReactiveParams.{name} must be a positive finite number, got {v!r}")
        if isinstance(self.breadcrumbs, bool) or not isinstance(self.breadcrumbs, int) or self.breadcrumbs < 1:
            raise ValueError(f"ReactiveParams.breadcrumbs must be an integer >= 1, got {self.breadcrumbs!r}")
        if isinstance(self.max_legs, bool) or not isinstance(self.max_legs, int) or self.max_legs < 1:
            raise ValueError(f"ReactiveParams.max_legs must be an integer >= 1, got {self.max_legs!r}")
        v = self.feed_loss_speed
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0):
            raise ValueError(f"ReactiveParams.feed_loss_speed must be None or a positive finite speed, got {v!r}")
        a = self.aim_margin_m
        if isinstance(a, bool) or not isinstance(a, int | float) or not math.isfinite(a) or a < 0:
            raise ValueError(f"ReactiveParams.aim_margin_m must be a finite number >= 0, got {a!r}")
        f = self.leg_factor
        if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f) or f < 1:
            raise ValueError(f"ReactiveParams.leg_factor must be a number >= 1, got {self.leg_factor!r}")
        if self.early_release_margin_m < self.release_margin_m:
            raise ValueError(
                f"ReactiveParams.early_release_margin_m ({self.early_release_margin_m}) must be at least "
                f"release_margin_m ({self.release_margin_m}): leaving a leg early needs the clearer path"
            )
        if self.drift_rearm_m >= self.drift_threshold_m:
            raise ValueError(
                f"ReactiveParams.drift_rearm_m ({self.drift_rearm_m}) must be below drift_threshold_m "
                f"({self.drift_threshold_m}) or the drift alarm has no hysteresis"
            )


@dataclass(frozen=True)
class ReactiveInputs:
    """What the reactive layer sees at one step (built by the supervision from the service's inputs)."""

    t: float  # sim time, s
    nav: NavEstimate | None
    obstacle: ObstacleReport | None
    tension_alarm: bool  # tether tension over the alarm threshold this step
    deliberative: Command | None  # what the deliberative layer wants now (its target waypoint)
    leg_start: Vec3 | None  # where the current deliberative leg began (for drift, eqs. 5.4-5.6)
    uses_path_planning: bool  # the active action is Sampling/Charging: it replans its path instead
    feed_age_s: float = 0.0  # vehicle seconds since the obstacle feed's newest report (0 in lockstep)
    feed_peer_lost: bool = False  # the feed's process is known lost (its liveliness token vanished)


@dataclass(frozen=True)
class Reaction:
    """A behaviour's output: a setpoint overriding the deliberative one and/or a request to the supervision."""

    command: Command | None
    trigger: str | None  # "drift", "obstacle_on_path", "waypoint_in_obstacle", "manual_control"
    message: str = ""  # why, for the mission record
    waypoint: Vec3 | None = None  # with "waypoint_in_obstacle": a safe replacement for the target


EventKind = Literal[
    "behaviour_started", "behaviour_finished", "phase_changed", "trigger", "suppressed", "input_rejected", "error"
]


@dataclass(frozen=True)
class ReactiveEvent:
    """One line of the mission record about the reactive layer."""

    kind: EventKind
    behaviour: str
    t: float
    message: str = ""


_UNSEEN = object()  # a phase not yet recorded


class Behaviour(ABC):
    """One reactive behaviour (thesis 5.3). As in py_trees' ``Behaviour.tick()``, the base class owns the
    bookkeeping every behaviour shares, so none can get it wrong: :meth:`update` keeps whether it is active
    and its last command, :meth:`tick` turns that into the record (``behaviour_started`` /
    ``behaviour_finished`` / ``phase_changed``, and ``error`` for a behaviour that raised: one faulty
    behaviour must not stop the others). A subclass implements :meth:`react`, which returns None when it
    has nothing to do, and may override the members the layer and the supervision read (declared here with
    their defaults): ``phase``, ``handed_over``, ``note``, ``action``, :meth:`suppressed`."""

    name: str  # the registry name, also in every command it issues
    priority: int  # higher wins
    #: The action the thesis counts the behaviour as (figs 7.3, 7.5: CableTension, ObstacleAvoidance); '' none.
    action: str = ""

    def __init__(self, params: ReactiveParams | None = None) -> None:
        self.p = params or ReactiveParams()
        #: Why the behaviour last let go (the message of its behaviour_finished event).
        self.note = ""
        self._active = False
        self._last_cmd: Command | None = None  # the last command it issued (kept while navigation is missing)
        self._was_active = False
        self._recorded_phase: object = _UNSEEN

    # -------------------------------------------------------------- what the layer and the supervision read
    @property
    def phase(self) -> str | None:
        """The behaviour's internal stage, for the record (None: it has none)."""
        return None

    @property
    def handed_over(self) -> bool:
        """The behaviour has handed the vehicle over to manual control (terminal)."""
        return False

    @property
    def alarm(self) -> tuple[str, str] | None:
        """The alarm the behaviour's state amounts to now, as (latch key, message); None: none. The layer
        collects them and Frigg publishes only the edges (common.alarms.AlarmLatch)."""
        return None

    @property
    def alarm_action(self) -> str:
        """What the behaviour does about its alarm, for the alarm's record."""
        return ""

    def active(self) -> bool:
        """It reacted this step (its reaction may still have been suppressed)."""
        return self._active

    def suppressed(self, x: ReactiveInputs, by: str) -> None:  # noqa: B027 - optional: most have nothing to undo
        """A higher-priority behaviour overrode this step's reaction: a one-shot request (a trigger) must not
        be lost but offered again once it can win."""

    # -------------------------------------------------------------- the bookkeeping
    def update(self, x: ReactiveInputs) -> Reaction | None:
        """:meth:`react`, remembering whether the behaviour is active and the command it issued."""
        r = self.react(x)
        self._active = r is not None
        if r is not None and r.command is not None:
            self._last_cmd = r.command
        return r

    def tick(self, x: ReactiveInputs) -> tuple[Reaction | None, list[ReactiveEvent]]:
        """One step as the layer runs it: :meth:`update` and the events it makes for the record."""
        if self._recorded_phase is _UNSEEN:
            self._recorded_phase = self.phase
        events: list[ReactiveEvent] = []
        try:
            r = self.update(x)
            active = self.active()
        except Exception as exc:  # one faulty behaviour must not stop the others
            events.append(ReactiveEvent("error", self.name, x.t, f"{type(exc).__name__}: {exc}"))
            r, active = None, False
        if active and not self._was_active:
            events.append(ReactiveEvent("behaviour_started", self.name, x.t, r.message if r else ""))
        elif not active and self._was_active:
            events.append(ReactiveEvent("behaviour_finished", self.name, x.t, self.note))
        self._was_active = active
        phase = self.phase
        if phase != self._recorded_phase:
            events.append(ReactiveEvent("phase_changed", self.name, x.t, f"{self._recorded_phase} -> {phase}"))
            self._recorded_phase = phase
        return r, events

    # -------------------------------------------------------------- the hook
    @abstractmethod
    def react(self, x: ReactiveInputs) -> Reaction | None:
        """This step's reaction, None when the behaviour has nothing to do."""


# ---------------------------------------------------------------- the commands behaviours issue


def hold_command(action: str, behaviour: str, at: Vec3, heading: float) -> Command:
    """Station keeping: the point and heading held, no speed asked on any axis."""
    return Command(action, at[0], at[1], at[2], wrap_angle(heading), layer="reactive", behaviour=behaviour)


def goto_command(action: str, behaviour: str, to: Vec3, heading: float, speed: float) -> Command:
    """A straight move at the reactive speed (horizontal and vertical)."""
    return Command(
        action,
        to[0],
        to[1],
        to[2],
        wrap_angle(heading),
        surge=speed,
        heave=speed,
        layer="reactive",
        behaviour=behaviour,
    )
