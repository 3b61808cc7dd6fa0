"""Frigg's deliberative actions and the global-navigation planning that orders them.

Each action is an :class:`~services.frigg_autonomy.action.Action` (the contract: explicit start, finish
and failure conditions, thesis 5.1.1, 5.2.1; the time-out and its pause are the base class's); here each
says what it commands and when it is done. :func:`plan_global` builds the global task by
algorithms 5-8 from the current state (so a replan starts where the vehicle is), plans it with the
scenario's method and maps every step to an action. Sonar and Camera Tracking are Transits towards the
target estimate, named after the sensor whose detection caused the replan (the thesis keeps them out
of the planner, 5.2.1). Pure Python: no zenoh.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import ClassVar, Protocol

from common.geometry import Vec2, Vec3
from common.mathutil import bearing, dist2
from common.messages import NavEstimate
from common.scenario import Scenario
from services.frigg_autonomy.action import Action, ActionStatus, Inputs, nominal_timeout
from services.frigg_autonomy.commands import Command

DELIBERATIVE_SPEED = 0.3  # m/s, thesis 8.4
ARRIVAL_TOLERANCE = 1.0  # m, Transit (thesis 5.2.1)
DEPTH_TOLERANCE = 0.2  # m, Descent: vertical moves finish on the depth, not 1 m short of it
LAUNCH_CHECK_S = 10.0
LAUNCH_TIMEOUT_S = 120.0  # a self-check that keeps failing this long fails Launch
HEADING_FREEZE_M = 2.0  # closer than this the bearing to the waypoint is noise: keep the heading
SLOWDOWN_M = 2.0  # Descent: heave speed falls off linearly over the last metres (thesis 5.2.1)
MIN_HEAVE = 0.05  # m/s, the slowest commanded heave near the target depth
SAFE_ALTITUDE_M = 2.0  # Descent's altitude guard: never closer to the seabed than this


@dataclass
class _Hold:
    """Pose captured when an action starts (what 'keep north/east/heading unchanged' refers to)."""

    north: float = 0.0
    east: float = 0.0
    depth: float = 0.0
    heading: float = 0.0

    def capture(self, nav: NavEstimate) -> None:
        self.north, self.east, self.depth, self.heading = nav.north, nav.east, nav.depth, nav.heading


@dataclass
class Launch(Action):
    """A 10 s self-check: navigation estimate and obstacle feed alive and healthy; any failure
    restarts the count (thesis 5.2.1). It has no distance to scale a time-out by: its time-out is
    LAUNCH_TIMEOUT_S of action time, and only a failing check ends it so."""

    duration_s: float = LAUNCH_CHECK_S
    timeout_s: float = LAUNCH_TIMEOUT_S
    name: str = "Launch"
    hold: _Hold = field(default_factory=_Hold)
    since: float | None = None
    restarts: int = 0
    healthy: bool = True

    def on_start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.hold.capture(x.nav)
        self.since = x.t

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        h = self.hold
        cmd = Command(self.name, h.north, h.east, h.depth, h.heading, behaviour="self_check")
        self.healthy = x.nav is not None and x.nav_fresh and x.nav.quality >= 0.999 and x.feed_fresh
        if not self.healthy:
            if self.since is not None:
                self.restarts += 1
            self.since = None
            return cmd, ActionStatus.RUNNING
        if self.since is None:
            self.since = x.t
        return cmd, ActionStatus.FINISHED if x.t - self.since >= self.duration_s - 1e-9 else ActionStatus.RUNNING

    def timed_out(self, x: Inputs) -> bool:
        return not self.healthy and self.elapsed(x) >= self.timeout_s

    def timeout_failure(self, x: Inputs) -> str:
        return f"self-check failing for {self.timeout_s:.0f} s ({self.restarts} restarts)"


@dataclass
class Descent(Action):
    """Vertical move to ``depth`` at constant heave speed, slowing over the last SLOWDOWN_M, north/east and
    heading held. North/east are the plan's position for this move when it has one, else where the
    vehicle is at the start. Altitude guard (thesis 5.2.1): when the seabed is closer than the planned
    depth allows, the vehicle holds SAFE_ALTITUDE_M above it and the action finishes there, recording the
    reachable depth in ``guarded_depth`` for the planner."""

    needs: ClassVar[frozenset[str]] = frozenset({"depth"})  # a vertical move steers on the depth sensor
    depth: float
    at: Vec2 | None = None
    name: str = "Descent"
    hold: _Hold = field(default_factory=_Hold)
    guarded_depth: float | None = None
    left: float = math.inf  # m from the depth in force, for the time-out message
    goal: float = 0.0  # the depth in force (the planned one, or the altitude guard's)

    def on_start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.hold.capture(x.nav)
        if self.at is not None:
            self.hold.north, self.hold.east = self.at
        self.timeout_s = nominal_timeout(abs(self.depth - x.nav.depth), DELIBERATIVE_SPEED)

    def target_depth(self, nav: NavEstimate) -> float:
        """The planned depth, or the deepest safe one when the altimeter shows the seabed too close."""
        if nav.altitude is not None and self.depth > nav.depth:
            limit = nav.depth + nav.altitude - SAFE_ALTITUDE_M
            if limit < self.depth:
                return max(nav.depth if self.guarded_depth is None else self.guarded_depth, limit)
        return self.depth

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        h = self.hold
        if x.nav is None:
            cmd = Command(self.name, h.north, h.east, h.depth, h.heading, heave=DELIBERATIVE_SPEED)
            return cmd, ActionStatus.RUNNING
        goal = self.goal = self.target_depth(x.nav)
        guarded = goal < self.depth - 1e-9
        if guarded:
            self.guarded_depth = goal
        left = self.left = abs(x.nav.depth - goal)
        heave = max(MIN_HEAVE, DELIBERATIVE_SPEED * min(1.0, left / SLOWDOWN_M))
        cmd = Command(
            self.name, h.north, h.east, goal, h.heading, heave=heave, behaviour="altitude_guard" if guarded else ""
        )
        return cmd, ActionStatus.FINISHED if left < DEPTH_TOLERANCE else ActionStatus.RUNNING

    def timed_out(self, x: Inputs) -> bool:
        return x.nav is not None and super().timed_out(x)  # without a depth there is nothing to time out on

    def timeout_failure(self, x: Inputs) -> str:
        return f"timed out after {self.timeout_s:.0f} s, {self.left:.1f} m from depth {self.goal:.1f}"


@dataclass
class Transit(Action):
    """Horizontal motion at constant depth, heading along the motion, waypoint by waypoint; each is reached
    within ARRIVAL_TOLERANCE. ``name`` is SonarTracking / CameraTracking when the waypoint is a target
    estimate from that sensor."""

    north: float
    east: float
    depth: float
    name: str = "Transit"
    heading: float = 0.0
    waypoints: list[Vec2] = field(default_factory=list)
    index: int = 0
    leg_start: Vec3 | None = None  # a field here (the base has a property): Transit keeps it up to date
    distance: float = math.inf  # m to the current waypoint, for the time-out message

    def __post_init__(self) -> None:
        if not self.waypoints:
            self.waypoints = [(self.north, self.east)]

    @property
    def waypoint(self) -> Vec2:
        return self.waypoints[min(self.index, len(self.waypoints) - 1)]

    def on_start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.heading = x.nav.heading
        self.leg_start = (x.nav.north, x.nav.east, self.depth)
        n, e = self.waypoint
        if dist2(x.nav.north, x.nav.east, n, e) > HEADING_FREEZE_M:
            self.heading = bearing(x.nav.north, x.nav.east, n, e)
        pts = [(x.nav.north, x.nav.east), *self.waypoints]
        length = sum(dist2(*a, *b) for a, b in itertools.pairwise(pts))
        self.timeout_s = nominal_timeout(length, DELIBERATIVE_SPEED)

    def skip_waypoint(self) -> bool:
        """Drop the current waypoint (it lies in an obstacle's danger region); False if it was the last."""
        if self.index + 1 >= len(self.waypoints):
            return False
        self.leg_start = (*self.waypoint, self.depth)
        self.index += 1
        return True

    def move_waypoint(self, north: float, east: float) -> bool:
        self.waypoints[self.index] = (north, east)
        if self.index == len(self.waypoints) - 1:
            self.north, self.east = north, east
        return True

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        n, e = self.waypoint
        d = math.inf
        if x.nav is not None:
            d = dist2(x.nav.north, x.nav.east, n, e)
            while d < ARRIVAL_TOLERANCE and self.index + 1 < len(self.waypoints):
                self.leg_start = (n, e, self.depth)
                self.index += 1
                n, e = self.waypoint
                d = dist2(x.nav.north, x.nav.east, n, e)
            if d > HEADING_FREEZE_M:
                self.heading = bearing(x.nav.north, x.nav.east, n, e)
        self.distance = d
        cmd = Command(self.name, n, e, self.depth, self.heading, surge=DELIBERATIVE_SPEED)
        return cmd, ActionStatus.FINISHED if d < ARRIVAL_TOLERANCE else ActionStatus.RUNNING

    def timeout_failure(self, x: Inputs) -> str:
        return f"timed out after {self.timeout_s:.0f} s, {self.distance:.1f} m from the waypoint"


class LocalOperation(Protocol):
    """What Operation hands over to: the local-operation sub-planner (local_ops.LocalOps). Its own actions
    keep their own time-outs; None as a command: nothing to command this step (Operation holds)."""

    failure: str

    def start(self, x: Inputs) -> None: ...

    def update(self, x: Inputs) -> tuple[Command | None, ActionStatus]: ...


@dataclass
class Operation(Action):
    """Local operation at the site: hands over to the sub-planner and waits for its goals (thesis 5.2.2).
    Without a sub-planner (no operations requested) it finishes at once."""

    local: LocalOperation | None = None
    name: str = "Operation"
    hold: _Hold = field(default_factory=_Hold)

    def on_start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.hold.capture(x.nav)
        if self.local is not None:
            self.local.start(x)

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        h = self.hold
        hold = Command(self.name, h.north, h.east, h.depth, h.heading)
        if self.local is None:
            return hold, ActionStatus.FINISHED
        cmd, status = self.local.update(x)
        if status is ActionStatus.FAILED:
            self.failure = self.local.failure
        return cmd or hold, status


@dataclass
class StationKeeping(Action):
    """Hold a pose: before a plan exists, on errors, and when nothing else applies (thesis 5.2.1). Never
    finishes by itself, never times out."""

    pose: tuple[float, float, float, float] | None = None
    name: str = "StationKeeping"

    def on_start(self, x: Inputs) -> None:
        if self.pose is None and x.nav is not None:
            self.pose = (x.nav.north, x.nav.east, x.nav.depth, x.nav.heading)

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        if self.pose is None:
            self.on_start(x)
        n, e, d, psi = self.pose or (0.0, 0.0, 0.0, 0.0)
        return Command(self.name, n, e, d, psi), ActionStatus.RUNNING


# ------------------------------------------------------------------ planning


class PlanningFailed(Exception):
    """No plan: the message says why."""


@dataclass(frozen=True)
class PlanOutcome:
    """A plan from the STRIPS planner with its statistics (what every plan event records)."""

    steps: list[str]
    method: str
    expanded: int
    generated: int


@lru_cache(maxsize=4)
def _domain(path: str) -> object:
    from planner.pddl_io import parse_domain

    return parse_domain(path)


def warm_up() -> None:
    """Import the planner, build its parsers and parse the ROV domains at start-up: the first plan of a
    process otherwise spends 0.5-3 s there, which in a real-time run is a first step that long (peers
    then rightly report Frigg silent and the ESCs trip)."""
    from planner import api  # noqa: F401 - imported for its side effect: the planner's modules loaded
    from planner.pddl_io import warm_parsers
    from services.frigg_autonomy.planning import rov_tasks as rt

    warm_parsers()
    for d in (rt.GLOBAL_DOMAIN, rt.LOCAL_DOMAIN, rt.DEVICE_DOMAIN):
        _domain(str(d))


def solve(domain_path: Path, problem_text: str, method: str, what: str) -> PlanOutcome:
    """Ground and plan one problem with a named method; PlanningFailed says why there is no plan."""
    from planner.api import METHODS, plan_task
    from planner.grounding import Unreachable, ground
    from planner.pddl_io import parse_problem_text

    if method not in METHODS:
        raise PlanningFailed(f"unknown planning method {method!r}; choose from {', '.join(METHODS)}")
    domain = _domain(str(domain_path))
    problem = parse_problem_text(problem_text, domain, f"<{what}>")  # type: ignore[arg-type]
    try:
        task = ground(domain, problem)  # type: ignore[arg-type]
    except Unreachable as exc:
        raise PlanningFailed(f"{what} is unsolvable: {exc}") from None
    m = METHODS[method]
    r = plan_task(task, m.search, m.heuristic, m.helpful, m.weight, time_limit_s=10.0)
    if not r.solved:
        raise PlanningFailed(f"no plan for {what} ({method}): {r.reason}")
    return PlanOutcome(list(r.plan), method, r.expanded, r.generated)


@dataclass(frozen=True)
class GlobalState:
    """What the global planner needs: where the vehicle is, the target estimate, the end, and progress."""

    position: Vec3
    target: Vec3
    end: Vec3
    started: bool = False
    operation_done: bool = False
    depth_cap: float | None = None  # the deepest depth the altitude guard allowed, if it acted


@dataclass(frozen=True)
class GlobalPlan:
    actions: list[Action]
    steps: list[str]  # the planner's plan, IPC format
    method: str
    expanded: int
    generated: int


def goal_reached(s: GlobalState) -> bool:
    """The global goal holds under the 1 m rule: launched, operation done, at the end in both planes."""
    from services.frigg_autonomy.planning.rov_tasks import SAME_PLACE_M

    p, e = s.position, _capped(s.end, s.depth_cap)
    return (
        s.started
        and s.operation_done
        and dist2(p[0], p[1], e[0], e[1]) < SAME_PLACE_M
        and abs(p[2] - e[2]) < SAME_PLACE_M
    )


def _capped(p: Vec3, cap: float | None) -> Vec3:
    return p if cap is None or p[2] <= cap else (p[0], p[1], cap)


def plan_global(
    s: GlobalState,
    method: str,
    operation: Callable[[], Action] | None = None,
    tracking: str | None = None,
    name: str = "global-navigation",
) -> GlobalPlan:
    """Plan global navigation from ``s`` and map each step to an action. ``operation`` makes the
    Operation action (with its sub-planner); ``tracking`` (sonar / camera) names the Transit towards the
    target estimate after a detection."""
    from services.frigg_autonomy.planning import rov_tasks as rt

    target, end = _capped(s.target, s.depth_cap), _capped(s.end, s.depth_cap)
    symbols = rt.global_symbols(s.position, target, end)
    text = rt.global_navigation_problem(s.position, target, end, s.started, s.operation_done, name)
    out = solve(rt.GLOBAL_DOMAIN, text, method, "global navigation")
    actions: list[Action] = []
    for step in rt.plan_waypoints(out.steps, symbols):
        n, e, d = step.waypoint
        if step.action == "launch":
            actions.append(Launch())
        elif step.action == "descent":
            # The 1 m rule merged the vehicle's position with a goal's: hold the goal's north/east, not where
            # the vehicle happened to be when it arrived (within the arrival tolerance).
            for p in (end, target) if s.operation_done else (target, end):
                if dist2(n, e, p[0], p[1]) < rt.SAME_PLACE_M:
                    n, e = p[0], p[1]
                    break
            actions.append(Descent(d, (n, e)))
        elif step.action == "transit":
            to_target = not s.operation_done and (n, e) == symbols.horizontal[symbols.target_h]
            label = f"{tracking.capitalize()}Tracking" if tracking and to_target else "Transit"
            actions.append(Transit(n, e, d, name=label))
        else:
            actions.append(operation() if operation is not None else Operation())
    return GlobalPlan(actions, out.steps, method, out.expanded, out.generated)


def initial_state(sc: Scenario) -> GlobalState:
    """The global state at the start: the target estimate is mission.target, else the operation site."""
    st, end = sc.vehicle.start, sc.mission.end
    tg = sc.mission.target or sc.mission.operation_site
    return GlobalState((st.north, st.east, st.depth), (tg.north, tg.east, tg.depth), (end.north, end.east, end.depth))


def global_plan(sc: Scenario) -> GlobalPlan:
    """The initial global plan of a scenario with its global method."""
    return plan_global(initial_state(sc), sc.mission.global_method, name="global-navigation")
