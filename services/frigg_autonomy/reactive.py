"""Frigg's reactive layer (thesis 5.3, paper section II) and control execution layer (thesis 5.1.3, 5.4).

Three behaviours share one contract (:class:`Behaviour`) and are coordinated by subsumption in a fixed
priority order, Cable Tension > Obstacle Avoidance > Drift of Position (thesis 5.3): every behaviour
updates every step, so breadcrumbs keep being recorded and drift keeps being measured, but only the
highest-priority active one speaks. The control execution layer then gives that reactive command
priority over the deliberative one (thesis 5.4). Every command carries ``layer="reactive"`` and the
behaviour's name, so the record shows who drove the vehicle and why.

Pure Python over plain data: no zenoh, no clock of its own (time comes in :class:`ReactiveInputs`).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

from common.mathutil import bearing, cross_track_distance, dist2, point_segment_distance3, wrap_angle
from common.messages import NavEstimate, ObstacleReport
from services.frigg_autonomy.commands import Command

Point = tuple[float, float, float]  # north, east, depth (m)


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
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"ReactiveParams.{name} must be a positive finite number, got {v!r}")
        if isinstance(self.breadcrumbs, bool) or not isinstance(self.breadcrumbs, int) or self.breadcrumbs < 1:
            raise ValueError(f"ReactiveParams.breadcrumbs must be an integer >= 1, got {self.breadcrumbs!r}")
        if isinstance(self.max_legs, bool) or not isinstance(self.max_legs, int) or self.max_legs < 1:
            raise ValueError(f"ReactiveParams.max_legs must be an integer >= 1, got {self.max_legs!r}")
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
    leg_start: Point | None  # where the current deliberative leg began (for drift, eqs. 5.4-5.6)
    uses_path_planning: bool  # the active action is Sampling/Charging: it replans its path instead


@dataclass(frozen=True)
class Reaction:
    """A behaviour's output: a setpoint overriding the deliberative one and/or a request to the supervision."""

    command: Command | None
    trigger: str | None  # "drift", "obstacle_on_path", "waypoint_in_obstacle", "manual_control"
    message: str = ""  # why, for the mission record
    waypoint: Point | None = None  # with "waypoint_in_obstacle": a safe replacement for the target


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


class Behaviour(Protocol):
    """One reactive behaviour. ``update`` runs every step; it returns None when the behaviour has nothing
    to do. ``suppressed`` tells it that a higher-priority behaviour overrode this step's reaction, so a
    one-shot request (a trigger) is not lost but offered again once it can win."""

    name: str
    priority: int  # higher wins

    def update(self, x: ReactiveInputs) -> Reaction | None: ...

    def active(self) -> bool: ...

    def suppressed(self, x: ReactiveInputs, by: str) -> None: ...


# ---------------------------------------------------------------- small helpers


def _position(nav: NavEstimate) -> Point:
    return (nav.north, nav.east, nav.depth)


def _target(cmd: Command) -> Point:
    return (cmd.north, cmd.east, cmd.depth)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _hold(action: str, behaviour: str, at: Point, heading: float) -> Command:
    """Station keeping: the point and heading held, no speed asked on any axis."""
    return Command(action, at[0], at[1], at[2], wrap_angle(heading), layer="reactive", behaviour=behaviour)


def _goto(action: str, behaviour: str, to: Point, heading: float, speed: float) -> Command:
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


def _heading_to(frm: Point, to: Point, current: float, freeze_m: float) -> float:
    """Bearing to the point, or the current heading when it is too close for its bearing to mean anything."""
    if dist2(frm[0], frm[1], to[0], to[1]) <= freeze_m:
        return current
    return bearing(frm[0], frm[1], to[0], to[1])


# ---------------------------------------------------------------- obstacle-avoidance geometry (eqs. 5.1-5.3)


def danger_radius(diameter: float, e: float) -> float:
    """Eq. 5.1: R = D/2 + e, the radius of the region the vehicle must stay out of."""
    if not _finite(diameter, e) or diameter < 0 or e < 0:
        raise ValueError(f"danger_radius: diameter and e must be finite and >= 0, got D={diameter!r}, e={e!r}")
    return diameter / 2.0 + e


@dataclass(frozen=True)
class AvoidancePlan:
    """The temporary waypoint of thesis fig. 5.6 and the quantities it came from (kept for the record)."""

    north: float
    east: float
    depth: float
    heading: float  # psi_new
    beta: float  # bearing vehicle -> obstacle
    alpha: float  # eq. 5.3
    side: int  # -1: psi_new = beta - alpha (pass with the obstacle to starboard), +1: beta + alpha
    radius: float  # R, eq. 5.1
    distance: float  # S, horizontal
    length: float  # L, vehicle -> waypoint

    @property
    def point(self) -> Point:
        return (self.north, self.east, self.depth)


def avoidance_waypoint(
    vehicle: Point,
    obstacle: Point,
    diameter: float,
    course: float,
    e: float = 2.0,
    min_leg: float = 0.0,
    side: int | None = None,
    leg_factor: float = 1.0,
    aim_margin: float = 0.0,
) -> AvoidancePlan:
    """The temporary waypoint of thesis 5.3: R = D/2 + e (5.1), S the vehicle-obstacle distance (5.2),
    sin(alpha) = R/S (5.3), beta the bearing to the obstacle, psi the vehicle's course: psi < beta gives
    psi_new = beta - alpha, otherwise beta + alpha (angles compared after wrapping, so "smaller" means
    "the obstacle lies to starboard"). The thesis leaves L open; here L = leg_factor * sqrt(S^2 - R^2):
    the new heading is tangent to the danger circle, so the leg never enters it; with factor 1 the waypoint
    is the tangent point, with 2 (the reactive layer's default) its mirror image, as far from the obstacle as
    the vehicle was, so the leg passes the obstacle rather than ending on its edge. ``min_leg`` lengthens a
    leg that starts on the circle (L ~ 0) so successive legs walk round it. ``aim_margin`` aims the tangent at
    a circle that much wider than R (alpha = asin(min(1, (R + margin) / S))), room for the vehicle's
    tracking error on the leg; 0 is the thesis's construction. ``side`` forces the turn direction (kept
    across legs round one obstacle so they do not flip-flop).

    The construction is in the horizontal plane at the vehicle's depth (a heading change, thesis 5.3),
    so S is eq. 5.2 without the depth term; for an obstacle at the vehicle's depth, as in all the
    thesis's trials, they are the same."""
    if not _finite(*vehicle, *obstacle, course, min_leg):
        raise ValueError("avoidance_waypoint: vehicle, obstacle, course and min_leg must be finite")
    if not math.isfinite(aim_margin) or aim_margin < 0.0:
        raise ValueError(f"avoidance_waypoint: aim_margin must be finite and >= 0, got {aim_margin!r}")
    if not math.isfinite(leg_factor) or leg_factor < 1.0:
        raise ValueError(
            f"avoidance_waypoint: leg_factor must be >= 1 (the tangent point or beyond), got {leg_factor!r}"
        )
    if side not in (None, -1, 1):
        raise ValueError(f"avoidance_waypoint: side must be -1, +1 or None, got {side!r}")
    r = danger_radius(diameter, e)
    s = dist2(vehicle[0], vehicle[1], obstacle[0], obstacle[1])
    if s <= r:
        raise ValueError(f"avoidance_waypoint: the vehicle is inside the danger region (S={s:.3f} m <= R={r:.3f} m)")
    beta = bearing(vehicle[0], vehicle[1], obstacle[0], obstacle[1])
    aim = r + aim_margin
    alpha = math.asin(min(1.0, aim / s))
    if side is None:
        side = -1 if wrap_angle(course - beta) < 0.0 else 1
    psi_new = wrap_angle(beta + side * alpha)
    length = max(leg_factor * math.sqrt(max(0.0, s * s - aim * aim)), min_leg)
    return AvoidancePlan(
        north=vehicle[0] + length * math.cos(psi_new),
        east=vehicle[1] + length * math.sin(psi_new),
        depth=vehicle[2],
        heading=psi_new,
        beta=beta,
        alpha=alpha,
        side=side,
        radius=r,
        distance=s,
        length=length,
    )


def _away(centre: Point, frm: Point, fallback: float) -> float:
    """Horizontal direction from centre towards frm (fallback when they coincide horizontally)."""
    if dist2(centre[0], centre[1], frm[0], frm[1]) < 1e-6:
        return fallback
    return bearing(centre[0], centre[1], frm[0], frm[1])


def escape_point(vehicle: Point, obstacle: Point, radius: float, margin: float, fallback: float) -> Point:
    """Straight out of the danger region: radially away from the obstacle to ``radius + margin`` at the
    vehicle's depth (``fallback`` is the direction when the vehicle is right above or below it)."""
    d = _away(obstacle, vehicle, fallback)
    k = radius + margin
    return (obstacle[0] + k * math.cos(d), obstacle[1] + k * math.sin(d), vehicle[2])


def relocate_waypoint(target: Point, obstacle: Point, radius: float, margin: float, vehicle: Point) -> Point:
    """Thesis 9.2's open problem: a waypoint inside the danger region can never be reached. This is the
    nearest point outside it (``radius + margin`` from the obstacle, radially through the waypoint, at
    its depth), the supervision's alternative to skipping it."""
    d = _away(obstacle, target, bearing(obstacle[0], obstacle[1], vehicle[0], vehicle[1]))
    k = radius + margin
    return (obstacle[0] + k * math.cos(d), obstacle[1] + k * math.sin(d), target[2])


# ---------------------------------------------------------------- behaviours


class CableTension:
    """Thesis 5.3 / 7.2.2: on the tension alarm, keep station for 5 s to confirm; an alarm that clears
    meanwhile was a false one and control goes back. One that persists starts a backtrack through the
    breadcrumbs (recorded every 10 s, the last 10, newest first: back to where the vehicle was up to
    100 s earlier); then hold there and hand over to manual control, for good."""

    name = "cable_tension"
    priority = 3
    action = "CableTension"

    def __init__(self, params: ReactiveParams | None = None) -> None:
        self.p = params or ReactiveParams()
        self.state: Literal["idle", "confirming", "backtracking", "holding"] = "idle"
        self.crumbs: deque[Point] = deque(maxlen=self.p.breadcrumbs)
        self._last_crumb_t: float | None = None
        self._last_nav: NavEstimate | None = None
        self._since = 0.0
        self._hold_at: Point | None = None
        self._hold_heading = 0.0
        self._route: list[Point] = []
        self._crumb_deadline: float | None = None
        self._last_cmd: Command | None = None
        self._heading = 0.0
        self._announce = False
        self._announced = False
        self._active = False
        self.note = ""

    @property
    def phase(self) -> str:
        return self.state

    @property
    def handed_over(self) -> bool:
        """The vehicle is holding for manual control (terminal)."""
        return self.state == "holding"

    def active(self) -> bool:
        return self._active

    def suppressed(self, x: ReactiveInputs, by: str) -> None:
        if self._announced and self.state == "holding":
            self._announce = True  # offer the hand-over again

    def update(self, x: ReactiveInputs) -> Reaction | None:
        r = self._update(x)
        self._active = r is not None
        if r is not None and r.command is not None:
            self._last_cmd = r.command
        return r

    def _update(self, x: ReactiveInputs) -> Reaction | None:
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
            self.crumbs.append(_position(nav))
            self._last_crumb_t = t

    def _capture_hold(self, nav: NavEstimate | None) -> None:
        if nav is not None:
            self._hold_at, self._hold_heading = _position(nav), nav.heading
            self._heading = nav.heading

    def _holding_reaction(self, message: str) -> Reaction:
        trigger = None
        if self.state == "holding" and (self._announce or not self._announced):
            trigger, self._announce, self._announced = "manual_control", False, True
        if self._hold_at is None:
            return Reaction(None, trigger, message + " (no navigation yet: nothing to hold)")
        return Reaction(_hold(self.action, self.name, self._hold_at, self._hold_heading), trigger, message)

    def _start_crumb(self, pos: Point, t: float) -> None:
        if self._route:
            d = math.dist(pos, self._route[0])
            self._crumb_deadline = t + self.p.crumb_timeout_factor * d / self.p.reactive_speed
            self._crumb_deadline += self.p.crumb_timeout_slack_s

    def _backtrack(self, x: ReactiveInputs, nav: NavEstimate | None, message: str) -> Reaction:
        if nav is None:  # keep the last reactive setpoint: never hand the vehicle back mid-backtrack
            return Reaction(self._last_cmd, None, "backtracking: no navigation yet")
        pos = _position(nav)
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
        self._heading = _heading_to(pos, crumb, self._heading, self.p.heading_freeze_m)
        notes.append(f"backtracking to breadcrumb ({len(self._route)} left)")
        return Reaction(
            _goto(self.action, self.name, crumb, self._heading, self.p.reactive_speed), None, "; ".join(notes)
        )


@dataclass
class _Obstacle:
    north: float
    east: float
    depth: float
    diameter: float

    @property
    def point(self) -> Point:
        return (self.north, self.east, self.depth)

    def same_as(self, other: _Obstacle, tol: float) -> bool:
        """The feed reports the nearest obstacle every step: the same one again must not restart anything."""
        return math.dist(self.point, other.point) <= tol and abs(self.diameter - other.diameter) <= tol


class ObstacleAvoidance:
    """Thesis 5.3 / 7.2.1 / table 7.8, with thesis 9.2's open problem solved.

    - Actions without path planning: when the straight path to the deliberative target passes through
      the nearest obstacle's danger region (R = D/2 + e), steer to the temporary waypoint of eqs. 5.1-5.3;
      when it is reached and the path is still blocked, take the next leg round the same side; release
      as soon as the path to the target is clear, so the deliberative action resumes. A different, nearer
      obstacle that blocks the way while avoiding re-aims. The same obstacle reported again changes nothing.
    - A deliberative target inside the danger region cannot be reached: hold, and ask the supervision
      (trigger ``waypoint_in_obstacle``, with a relocated waypoint) to move or skip it. Circling one
      obstacle a full turn without clearing it is handled the same way. Nothing is chased forever.
    - Sampling / Charging (``uses_path_planning``): each newly seen obstacle is reported once with trigger
      ``obstacle_on_path`` so the path planner adds it to its map and replans; no reactive command
      unless the vehicle is inside the danger region, when it escapes straight out (safety first).
    """

    name = "obstacle_avoidance"
    priority = 2
    action = "ObstacleAvoidance"

    def __init__(self, params: ReactiveParams | None = None) -> None:
        self.p = params or ReactiveParams()
        self.mode: Literal["idle", "avoiding", "escaping", "holding"] = "idle"
        self.obstacle: _Obstacle | None = None
        self.plan: AvoidancePlan | None = None
        self.legs = 0
        self._escape: Point | None = None
        self._detour: list[Point] = []  # the legs left of a detour round a vertical move
        self._detour_heading = 0.0
        self._hold_at: Point | None = None
        self._hold_heading = 0.0
        self._sweep = 0.0
        self._last_angle = 0.0
        self._seen: list[_Obstacle] = []  # obstacles of the current episode
        self._known: deque[_Obstacle] = deque(maxlen=256)  # reported to the path planner
        self._flagged: list[Point] = []  # targets already reported as inside an obstacle
        self._last_cmd: Command | None = None
        self._fired: tuple[str, object] | None = None
        self._active = False
        self.note = ""

    @property
    def phase(self) -> str:
        """The mode and the obstacle it is about, so a re-aim at another obstacle is in the record."""
        o = self.obstacle
        if self.mode == "idle" or o is None:
            return self.mode
        return f"{self.mode} ({o.north:.1f}, {o.east:.1f}, {o.depth:.1f})"

    def active(self) -> bool:
        return self._active

    def suppressed(self, x: ReactiveInputs, by: str) -> None:
        """Undo this step's one-shot report so it is made again when it can reach the supervision."""
        if self._fired is None:
            return
        kind, what = self._fired
        if kind == "obstacle_on_path" and isinstance(what, _Obstacle) and what in self._known:
            self._known.remove(what)
        elif kind == "waypoint_in_obstacle" and what in self._flagged:
            self._flagged.remove(what)  # type: ignore[arg-type]
        self._fired = None

    def update(self, x: ReactiveInputs) -> Reaction | None:
        self._fired = None
        r = self._update(x)
        self._active = r is not None
        if r is not None and r.command is not None:
            self._last_cmd = r.command
        return r

    # -------------------------------------------------------------- inputs

    def _report(self, x: ReactiveInputs) -> _Obstacle | None:
        o = x.obstacle
        if o is None or not o.detected or not _finite(o.north, o.east, o.depth, o.diameter):
            return None
        obs = _Obstacle(o.north, o.east, o.depth, o.diameter)
        if x.nav is not None and math.dist(_position(x.nav), obs.point) > self.p.max_report_range_m:
            return None
        return obs

    def _radius(self, obs: _Obstacle) -> float:
        return danger_radius(obs.diameter, self.p.e_m)

    # -------------------------------------------------------------- the behaviour

    def _update(self, x: ReactiveInputs) -> Reaction | None:
        obs = self._report(x)
        if x.nav is None:
            if self.mode != "idle" and self._last_cmd is not None:
                return Reaction(self._last_cmd, None, "no navigation: keeping the last avoidance setpoint")
            return None
        nav = x.nav
        pos = _position(nav)
        if x.uses_path_planning:
            return self._path_planning(x, pos, nav, obs)
        target = _target(x.deliberative) if x.deliberative is not None else None

        # The obstacles of this episode: the feed names only the nearest each step, so remember the others
        # seen since the episode began (once each: the same obstacle seen again is not a new one).
        if self.mode == "idle":
            self._seen = [obs] if obs is not None else []
        elif obs is not None and not any(obs.same_as(o, self.p.same_obstacle_m) for o in self._seen):
            self._seen.append(obs)
        if not self._seen:
            return None

        def near(os: list[_Obstacle]) -> _Obstacle:
            return min(os, key=lambda o: math.dist(pos, o.point))

        # A target inside a danger region can never be reached (thesis 9.2): hold and ask for a new one.
        if target is not None:
            swallowing = [o for o in self._seen if math.dist(target, o.point) < self._radius(o)]
            if swallowing:
                return self._hold_for_supervision(pos, nav, near(swallowing), target, "the target waypoint is inside")
        if self.mode == "holding":
            if target is not None and target in self._flagged and self.obstacle is not None:
                return self._hold_for_supervision(pos, nav, self.obstacle, target, "could not get round")
            self._release("the supervision changed the target waypoint")

        # Inside a danger region: get out first.
        inside = [o for o in self._seen if math.dist(pos, o.point) < self._radius(o)]
        if inside:
            self.obstacle = near(inside)
            return self._escape_reaction(pos, nav, self.obstacle, self._radius(self.obstacle))
        if self.mode == "escaping":
            if self._escape is not None and not self._reached(pos, self._escape):
                return Reaction(self._last_cmd, None, "escaping the danger region")
            self._release("out of the danger region")

        if target is None:
            if self.mode == "avoiding" and self.plan is not None and not self._reached(pos, self.plan.point):
                return Reaction(self._last_cmd, None, "no deliberative target: finishing the avoidance leg")
            if self.mode == "avoiding":
                self._release("avoidance leg done (no deliberative target)")
            return None

        blocking = self._blocking(pos, target, 0.0)
        if self.mode != "avoiding":
            if not blocking:
                return None
            self.obstacle = near(blocking)
            if self._vertical(pos, target):
                return self._start_detour(pos, nav, self.obstacle, target, "obstacle beside the vertical move")
            course = _heading_to(pos, target, nav.heading, 0.0)
            return self._start(pos, nav, self.obstacle, course, "obstacle on the path")
        if self._detour:
            return self._follow_detour(pos, nav, target, near)

        # Avoiding (hysteresis): the leg is flown to its temporary waypoint; only a straight path that clears
        # every danger region by a clear margin ends it early.
        assert self.plan is not None and self.obstacle is not None
        if not self._blocking(pos, target, self.p.early_release_margin_m):
            self._release(f"straight path clearly safe after {self.legs} leg(s): deliberative action resumes")
            return None
        # A different, nearer obstacle in the way (of the target or of this leg) re-aims.
        cur, leg_end = self.obstacle, self.plan.point
        in_the_way = [
            o
            for o in self._seen
            if o is not cur
            and math.dist(pos, o.point) < math.dist(pos, cur.point)
            and (o in blocking or point_segment_distance3(o.point, pos, leg_end) < self._radius(o))
        ]
        if in_the_way:
            self.obstacle = near(in_the_way)
            return self._start(pos, nav, self.obstacle, self.plan.heading, "re-aimed at a nearer obstacle")
        angle = _away(cur.point, pos, 0.0)
        self._sweep += wrap_angle(angle - self._last_angle)
        self._last_angle = angle
        if abs(self._sweep) > self.p.max_sweep_rad or self.legs >= self.p.max_legs:
            return self._hold_for_supervision(pos, nav, cur, target, "could not get round")
        if not self._reached(pos, leg_end):
            return Reaction(self._last_cmd, None, "avoiding: flying the leg to its temporary waypoint")
        still = self._blocking(pos, target, self.p.release_margin_m, receding_ok=True)
        if not still:
            self._release(
                f"temporary waypoint reached after {self.legs} leg(s), path clear: deliberative action resumes"
            )
            return None
        nxt = cur if cur in still else near(still)
        if nxt is not cur:
            self.obstacle = nxt
            return self._start(pos, nav, nxt, self.plan.heading, "next obstacle in the way")
        return self._leg(pos, nav, cur, self.plan.heading, self.plan.side, "next leg round the obstacle")

    def _blocking(self, pos: Point, target: Point, margin: float, receding_ok: bool = False) -> list[_Obstacle]:
        """The episode's obstacles whose danger region, grown by ``margin``, the straight path pos -> target cuts.
        With ``receding_ok`` a path that only moves away from an obstacle (its nearest point is the vehicle's
        own position) does not count: a vehicle that has walked round the danger circle is released there."""
        out = []
        for o in self._seen:
            d = point_segment_distance3(o.point, pos, target)
            if d < self._radius(o) + margin and not (receding_ok and d >= math.dist(pos, o.point) - 1e-9):
                out.append(o)
        return out

    def _vertical(self, pos: Point, target: Point) -> bool:
        """A Launch / Descent-like move: the heading-change construction of eqs. 5.1-5.3 has no course to change."""
        horizontal = dist2(pos[0], pos[1], target[0], target[1])
        return horizontal < self.p.vertical_move_m and abs(target[2] - pos[2]) > horizontal

    # -------------------------------------------------------------- vertical moves (thesis 5.3's open case)

    def _start_detour(self, pos: Point, nav: NavEstimate, obs: _Obstacle, target: Point, why: str) -> Reaction:
        """An obstacle beside (above, below) a vertical move: step sideways, horizontally straight away from it,
        to a column R + escape margin from its centre, and make the vertical move there. The sideways step only
        increases the distance to the obstacle and the column clears its danger region, so neither leg can hit
        it; the deliberative action brings the vehicle back over its point once past."""
        if self.mode != "avoiding":
            self.legs = 0
        self.mode, self.plan, self.note = "avoiding", None, ""
        r = self._radius(obs)
        d = _away(obs.point, pos, wrap_angle(nav.heading + math.pi))
        k = max(r + self.p.escape_margin_m, dist2(pos[0], pos[1], obs.north, obs.east))  # never back towards it
        side = (obs.north + k * math.cos(d), obs.east + k * math.sin(d), pos[2])
        self._detour = [side, (side[0], side[1], target[2])]
        self._detour_heading = nav.heading
        self.legs += 1
        msg = (
            f"{why}: obstacle at ({obs.north:.2f}, {obs.east:.2f}, {obs.depth:.2f}) D={obs.diameter:.2f} m, "
            f"R={r:.2f} m: sideways to ({side[0]:.2f}, {side[1]:.2f}), then to depth {target[2]:.2f} m there"
        )
        return Reaction(self._detour_cmd(), None, msg)

    def _detour_cmd(self) -> Command:
        return _goto(self.action, self.name, self._detour[0], self._detour_heading, self.p.reactive_speed)

    def _follow_detour(
        self, pos: Point, nav: NavEstimate, target: Point, near: Callable[[list[_Obstacle]], _Obstacle]
    ) -> Reaction | None:
        while self._detour and math.dist(pos, self._detour[0]) <= self.p.waypoint_tolerance_m:
            self._detour.pop(0)
        if not self._detour:
            self._release(f"vertical move made beside the obstacle after {self.legs} detour(s)")
            return None
        # The rest of the detour must stay clear of every obstacle seen meanwhile; if not, detour round that one.
        legs = [pos, *self._detour]
        for a, b in itertools.pairwise(legs):
            hit = [o for o in self._seen if point_segment_distance3(o.point, a, b) < self._radius(o)]
            if hit:
                if self.legs >= self.p.max_legs:
                    return self._hold_for_supervision(pos, nav, near(hit), target, "could not get past")
                self.obstacle = near(hit)
                return self._start_detour(pos, nav, self.obstacle, target, "another obstacle beside the detour")
        return Reaction(self._detour_cmd(), None, "detour round the vertical move")

    def _reached(self, pos: Point, wp: Point) -> bool:
        return dist2(pos[0], pos[1], wp[0], wp[1]) <= self.p.waypoint_tolerance_m

    def _start(self, pos: Point, nav: NavEstimate, obs: _Obstacle, course: float, why: str) -> Reaction:
        """A fresh side for a new obstacle (the thesis's rule); legs count over the whole episode."""
        if self.mode != "avoiding":
            self.legs = 0
        self.mode, self._sweep = "avoiding", 0.0
        self._last_angle = _away(obs.point, pos, 0.0)
        self.note = ""
        return self._leg(pos, nav, obs, course, None, why)

    def _leg(self, pos: Point, nav: NavEstimate, obs: _Obstacle, course: float, side: int | None, why: str) -> Reaction:
        r = self._radius(obs)
        if dist2(pos[0], pos[1], obs.north, obs.east) <= r:  # inside the footprint, above or below it
            return self._escape_reaction(pos, nav, obs, r)
        self.plan = avoidance_waypoint(
            pos,
            obs.point,
            obs.diameter,
            course,
            self.p.e_m,
            self.p.min_leg_m,
            side,
            self.p.leg_factor,
            self.p.aim_margin_m,
        )
        self.legs += 1
        p = self.plan
        cmd = _goto(self.action, self.name, p.point, p.heading, self.p.reactive_speed)
        msg = (
            f"{why}: obstacle at ({obs.north:.2f}, {obs.east:.2f}, {obs.depth:.2f}) D={obs.diameter:.2f} m, "
            f"R={p.radius:.2f} S={p.distance:.2f} alpha={math.degrees(p.alpha):.1f} deg "
            f"psi_new={math.degrees(p.heading):.1f} deg L={p.length:.2f} m, leg {self.legs}"
        )
        return Reaction(cmd, None, msg)

    def _escape_reaction(self, pos: Point, nav: NavEstimate, obs: _Obstacle, r: float) -> Reaction:
        self.mode = "escaping"
        self._escape = escape_point(pos, obs.point, r, self.p.escape_margin_m, wrap_angle(nav.heading + math.pi))
        heading = nav.heading
        cmd = _goto(self.action, self.name, self._escape, heading, self.p.reactive_speed)
        return Reaction(cmd, None, f"inside the danger region of the obstacle (R={r:.2f} m): moving straight out")

    def _hold_for_supervision(self, pos: Point, nav: NavEstimate, obs: _Obstacle, target: Point, why: str) -> Reaction:
        r = self._radius(obs)
        if math.dist(pos, obs.point) < r:
            return self._escape_reaction(pos, nav, obs, r)
        if self.mode != "holding":
            self.mode, self._hold_at, self._hold_heading = "holding", pos, nav.heading
        self.obstacle = obs
        trigger = None
        if target not in self._flagged:  # once per target: the same unreachable waypoint is reported once
            self._flagged.append(target)
            self._fired = ("waypoint_in_obstacle", target)
            trigger = "waypoint_in_obstacle"
        suggestion = relocate_waypoint(target, obs.point, r, self.p.escape_margin_m, pos)
        cmd = _hold(self.action, self.name, self._hold_at or pos, self._hold_heading)
        msg = f"{why} the danger region of the obstacle (R={r:.2f} m): holding; move or skip the waypoint"
        return Reaction(cmd, trigger, msg, waypoint=suggestion)

    def _release(self, why: str) -> None:
        self.mode, self.plan, self._escape, self.obstacle, self.note = "idle", None, None, None, why
        self._detour = []

    def _path_planning(self, x: ReactiveInputs, pos: Point, nav: NavEstimate, obs: _Obstacle | None) -> Reaction | None:
        if self.mode in ("avoiding", "holding"):
            self._release("a path-planning action took over: it replans round the obstacle")
        conc = obs if obs is not None else (self.obstacle if self.mode == "escaping" else None)
        cmd: Command | None = None
        msg = ""
        if conc is not None:
            r = self._radius(conc)
            if math.dist(pos, conc.point) < r:
                self.obstacle = conc
                esc = self._escape_reaction(pos, nav, conc, r)
                cmd, msg = esc.command, esc.message
        if cmd is None and self.mode == "escaping":
            if self._escape is not None and not self._reached(pos, self._escape):
                cmd, msg = self._last_cmd, "escaping the danger region"
            else:
                self._release("out of the danger region")
        trigger = None
        if obs is not None and not any(obs.same_as(k, self.p.same_obstacle_m) for k in self._known):
            self._known.append(obs)
            self._fired = ("obstacle_on_path", obs)
            trigger = "obstacle_on_path"
            msg = (msg + "; " if msg else "") + (
                f"new obstacle at ({obs.north:.2f}, {obs.east:.2f}, {obs.depth:.2f}) D={obs.diameter:.2f} m: "
                "replan the path"
            )
        if cmd is None and trigger is None:
            return None
        return Reaction(cmd, trigger, msg)


class DriftOfPosition:
    """Thesis 5.3: under lazy supervision the plan is not refreshed every step, so a vehicle pushed off
    its leg (current, waves, saturated thrusters) must be noticed. The cross-track distance d of
    eqs. 5.4-5.6 from the line leg start -> deliberative target is compared with a threshold; crossing
    it asks the supervision for a replan (trigger ``drift``) once per excursion. No command: the new
    plan is the remedy.

    While a higher-priority behaviour overrides it, the deviation is that behaviour's doing, not drift,
    and its own remedy (an avoidance leg, a replan, manual control) supersedes a drift replan: the
    excursion is dropped and the line is re-based at the vehicle, so after an obstacle avoidance drift
    is measured on the straight way from where the deliberative action resumed."""

    name = "drift_of_position"
    priority = 1

    def __init__(self, params: ReactiveParams | None = None) -> None:
        self.p = params or ReactiveParams()
        self.distance: float | None = None  # last cross-track distance, m (for the record)
        self.excursion = False
        self._leg: tuple[Point, Point] | None = None  # as given by the supervision
        self._line_start: Point | None = None  # the leg start, or where an override left the vehicle
        self._rebase = False
        self._active = False
        self.note = ""

    def active(self) -> bool:
        return self._active

    def suppressed(self, x: ReactiveInputs, by: str) -> None:
        self.excursion, self._rebase = False, True
        self.note = f"overridden by {by}: drift measured afresh from where it lets go"

    def update(self, x: ReactiveInputs) -> Reaction | None:
        r = self._update(x)
        self._active = r is not None
        return r

    def _update(self, x: ReactiveInputs) -> Reaction | None:
        if x.nav is None or x.deliberative is None or x.leg_start is None:
            self.distance = None
            return None
        pos = _position(x.nav)
        leg = (x.leg_start, _target(x.deliberative))
        if leg != self._leg:  # a new leg (typically after a replan): a new excursion may be reported
            self._leg, self._line_start, self.excursion, self._rebase = leg, leg[0], False, False
        if self._rebase:
            self._line_start, self._rebase = pos, False
        assert self._line_start is not None
        d = cross_track_distance(self._line_start, leg[1], pos)
        self.distance = d
        if self.excursion and d < self.p.drift_rearm_m:
            self.excursion = False
            self.note = f"back on the leg (cross-track {d:.2f} m)"
        if self.excursion or d <= self.p.drift_threshold_m:
            return None
        self.excursion = True
        return Reaction(None, "drift", f"cross-track distance {d:.2f} m > {self.p.drift_threshold_m:g} m: replan")


# ---------------------------------------------------------------- registry, subsumption, control execution

BEHAVIOURS: dict[str, Callable[[ReactiveParams], Behaviour]] = {
    CableTension.name: CableTension,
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


def _sanitise(x: ReactiveInputs, events: list[ReactiveEvent]) -> ReactiveInputs:
    """Non-finite inputs are dropped (and recorded) so one bad message cannot steer the vehicle."""
    if not math.isfinite(x.t):
        raise ValueError(f"ReactiveInputs.t must be a finite time in seconds, got {x.t!r}")
    changes: dict[str, object] = {}
    n = x.nav
    if n is not None and not _finite(n.north, n.east, n.depth, n.heading):
        changes["nav"] = None
    d = x.deliberative
    if d is not None and not _finite(d.north, d.east, d.depth, d.heading):
        changes["deliberative"] = None
    if x.leg_start is not None and (len(x.leg_start) != 3 or not _finite(*x.leg_start)):
        changes["leg_start"] = None
    for name in changes:
        events.append(ReactiveEvent("input_rejected", "reactive_layer", x.t, f"{name} is not finite: ignored"))
    if not changes:
        return x
    return ReactiveInputs(
        t=x.t,
        nav=changes.get("nav", x.nav),  # type: ignore[arg-type]
        obstacle=x.obstacle,
        tension_alarm=bool(x.tension_alarm),
        deliberative=changes.get("deliberative", x.deliberative),  # type: ignore[arg-type]
        leg_start=changes.get("leg_start", x.leg_start),  # type: ignore[arg-type]
        uses_path_planning=x.uses_path_planning,
    )


class ReactiveLayer:
    """Subsumption (thesis 4.3, 5.3): the behaviours, in priority order, are data; all of them update
    every step, the first that reacts wins and the rest are suppressed (told so, and recorded)."""

    def __init__(self, behaviours: Sequence[Behaviour] | None = None, params: ReactiveParams | None = None) -> None:
        self.params = params or ReactiveParams()
        bs = list(behaviours) if behaviours is not None else build_behaviours(list(BEHAVIOURS), self.params)
        for attr in ("name", "priority"):
            seen: dict[object, str] = {}
            for b in bs:
                v = getattr(b, attr)
                if v in seen:
                    raise ValueError(f"reactive behaviours {seen[v]!r} and {b.name!r} share {attr} {v!r}")
                seen[v] = b.name
        self.behaviours: list[Behaviour] = sorted(bs, key=lambda b: -b.priority)
        self._was_active: dict[str, bool] = {b.name: False for b in self.behaviours}
        self._phase: dict[str, object] = {b.name: getattr(b, "phase", None) for b in self.behaviours}
        self._suppressed: set[str] = set()
        self.winner: str | None = None  # who spoke last step

    @property
    def manual_control(self) -> bool:
        """A behaviour has handed the vehicle over to manual control (the mission ends so)."""
        return any(getattr(b, "handed_over", False) for b in self.behaviours)

    def update(self, x: ReactiveInputs) -> tuple[Reaction | None, list[ReactiveEvent]]:
        events: list[ReactiveEvent] = []
        x = _sanitise(x, events)
        winner: tuple[Behaviour, Reaction] | None = None
        suppressed_now: set[str] = set()
        for b in self.behaviours:
            try:
                r = b.update(x)
                active = b.active()
            except Exception as exc:  # one faulty behaviour must not stop the others
                events.append(ReactiveEvent("error", b.name, x.t, f"{type(exc).__name__}: {exc}"))
                r, active = None, False
            if active and not self._was_active[b.name]:
                events.append(ReactiveEvent("behaviour_started", b.name, x.t, r.message if r else ""))
            elif not active and self._was_active[b.name]:
                events.append(ReactiveEvent("behaviour_finished", b.name, x.t, getattr(b, "note", "")))
            self._was_active[b.name] = active
            phase = getattr(b, "phase", None)  # optional: a behaviour's internal stage, for the record
            if phase != self._phase[b.name]:
                events.append(ReactiveEvent("phase_changed", b.name, x.t, f"{self._phase[b.name]} -> {phase}"))
                self._phase[b.name] = phase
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


def control_execution(deliberative: Command | None, reaction: Reaction | None) -> Command | None:
    """Thesis 5.4: a reactive command, when present, has priority; else the deliberative one."""
    if reaction is not None and reaction.command is not None:
        return reaction.command
    return deliberative
