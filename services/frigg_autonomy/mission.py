"""Frigg's deliberative execution of the global-navigation plan.

:func:`global_plan` builds the global-navigation problem from the scenario by the thesis's algorithms
5-8 (H1/H2/H3, V1/V2/V3 and the 1 m rule), plans it with the STRIPS planner and the scenario's method,
and turns each step into an action with its start / finish conditions from thesis section 5.2.1.
For transit_demo that is table 7.1's Launch - Descent - Transit - Operation - Transit - Descent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from common.mathutil import bearing, dist2, wrap_angle
from common.messages import EndState, Layer, MissionState, NavEstimate, ObstacleReport
from common.scenario import Scenario
from services.frigg_autonomy.commands import Command

DELIBERATIVE_SPEED = 0.3  # m/s, thesis 8.4
ARRIVAL_TOLERANCE = 1.0  # m, Transit (thesis 5.2.1)
DEPTH_TOLERANCE = 0.2  # m, Descent: vertical moves finish on the depth, not 1 m short of it
LAUNCH_CHECK_S = 10.0
HEADING_FREEZE_M = 2.0  # closer than this the bearing to the waypoint is noise: keep the heading


@dataclass(frozen=True)
class Inputs:
    """What an action sees at step k: Njord's estimate and the obstacle feed of step k-1."""

    t: float
    nav: NavEstimate | None
    obstacle: ObstacleReport | None
    nav_fresh: bool
    feed_fresh: bool


class Action(Protocol):
    name: str

    def start(self, x: Inputs) -> None: ...

    def update(self, x: Inputs) -> tuple[Command, str]:
        """The command for this step and the action's status: running, finished or failed."""
        ...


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
class Launch:
    """A 10 s self-check: navigation estimate and obstacle feed alive and healthy; any failure
    restarts the count (thesis 5.2.1)."""

    duration_s: float = LAUNCH_CHECK_S
    name: str = "Launch"
    hold: _Hold = field(default_factory=_Hold)
    since: float | None = None
    restarts: int = 0

    def start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.hold.capture(x.nav)
        self.since = x.t

    def update(self, x: Inputs) -> tuple[Command, str]:
        h = self.hold
        cmd = Command(self.name, h.north, h.east, h.depth, h.heading, behaviour="self_check")
        healthy = x.nav is not None and x.nav_fresh and x.nav.quality >= 0.999 and x.feed_fresh
        if not healthy:
            if self.since is not None:
                self.restarts += 1
            self.since = None
            return cmd, "running"
        if self.since is None:
            self.since = x.t
        return cmd, "finished" if x.t - self.since >= self.duration_s - 1e-9 else "running"


@dataclass
class Descent:
    """Vertical move to ``depth`` at constant heave speed, north/east and heading held. North/east are
    the plan's position for this move when it has one (so a Transit's 1 m arrival tolerance is not
    carried to the end of the mission), else where the vehicle is when the action starts."""

    depth: float
    at: tuple[float, float] | None = None
    name: str = "Descent"
    hold: _Hold = field(default_factory=_Hold)

    def start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.hold.capture(x.nav)
        if self.at is not None:
            self.hold.north, self.hold.east = self.at

    def update(self, x: Inputs) -> tuple[Command, str]:
        h = self.hold
        cmd = Command(self.name, h.north, h.east, self.depth, h.heading, heave=DELIBERATIVE_SPEED)
        done = x.nav is not None and abs(x.nav.depth - self.depth) < DEPTH_TOLERANCE
        return cmd, "finished" if done else "running"


@dataclass
class Transit:
    """Horizontal move at constant depth, heading along the motion, finished within 1 m."""

    north: float
    east: float
    depth: float
    name: str = "Transit"
    heading: float = 0.0

    def start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.heading = x.nav.heading
        if dist2(x.nav.north, x.nav.east, self.north, self.east) > HEADING_FREEZE_M:
            self.heading = bearing(x.nav.north, x.nav.east, self.north, self.east)

    def update(self, x: Inputs) -> tuple[Command, str]:
        d = math.inf
        if x.nav is not None:
            d = dist2(x.nav.north, x.nav.east, self.north, self.east)
            if d > HEADING_FREEZE_M:
                self.heading = bearing(x.nav.north, x.nav.east, self.north, self.east)
        cmd = Command(self.name, self.north, self.east, self.depth, self.heading, surge=DELIBERATIVE_SPEED)
        return cmd, "finished" if d < ARRIVAL_TOLERANCE else "running"


@dataclass
class Operation:
    """Local operation at the site. With no operations requested it finishes at once; the local
    sub-planner (Mapping, Sampling, Charging) belongs to a later issue."""

    name: str = "Operation"
    hold: _Hold = field(default_factory=_Hold)

    def start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.hold.capture(x.nav)

    def update(self, x: Inputs) -> tuple[Command, str]:
        h = self.hold
        return Command(self.name, h.north, h.east, h.depth, h.heading), "finished"


class PlanningFailed(Exception):
    """No global plan: the mission cannot start; the message says why."""


@dataclass(frozen=True)
class GlobalPlan:
    actions: list[Action]
    steps: list[str]  # the planner's plan, IPC format
    method: str
    expanded: int
    generated: int


def global_plan(sc: Scenario) -> GlobalPlan:
    """Plan global navigation for ``sc`` and map each step to an executable action."""
    from services.frigg_autonomy.planner import rov_tasks as rt
    from services.frigg_autonomy.planner.api import METHODS, plan_task
    from services.frigg_autonomy.planner.grounding import Unreachable, ground
    from services.frigg_autonomy.planner.pddl_io import parse_domain, parse_problem_text

    st, site, end = sc.vehicle.start, sc.mission.operation_site, sc.mission.end
    pts = ((st.north, st.east, st.depth), (site.north, site.east, site.depth), (end.north, end.east, end.depth))
    symbols = rt.global_symbols(*pts)
    domain = parse_domain(rt.GLOBAL_DOMAIN)
    problem = parse_problem_text(rt.global_problem_from_scenario(sc), domain, f"<global problem of {sc.name}>")
    try:
        task = ground(domain, problem)
    except Unreachable as exc:
        raise PlanningFailed(f"global navigation is unsolvable: {exc}") from None
    m = METHODS[sc.mission.global_method]
    r = plan_task(task, m.search, m.heuristic, m.helpful, m.weight, time_limit_s=10.0)
    if not r.solved:
        raise PlanningFailed(f"no global plan ({sc.mission.global_method}): {r.reason}")
    actions: list[Action] = []
    for step in rt.plan_waypoints(r.plan, symbols):
        n, e, d = step.waypoint
        if step.action == "launch":
            actions.append(Launch())
        elif step.action == "descent":
            actions.append(Descent(d, (n, e)))
        elif step.action == "transit":
            actions.append(Transit(n, e, d))
        else:
            actions.append(Operation())
    return GlobalPlan(actions, r.plan, sc.mission.global_method, r.expanded, r.generated)


@dataclass(frozen=True)
class MissionEvent:
    kind: str
    t: float
    action: str
    layer: Layer
    message: str = ""


@dataclass
class Mission:
    """Runs a plan action by action; before navigation exists and after the end it keeps station."""

    plan: list[Action]
    index: int = -1
    state: MissionState = "waiting"
    end_state: EndState | None = None
    reason: str = ""
    last: Command | None = None

    @property
    def plan_names(self) -> list[str]:
        return [a.name for a in self.plan]

    @property
    def action(self) -> str:
        if 0 <= self.index < len(self.plan):
            return self.plan[self.index].name
        return "StationKeeping"

    def step(self, x: Inputs) -> tuple[Command | None, list[MissionEvent]]:
        """One supervision step. Returns the command in force (None until a navigation estimate
        exists: Njord then holds its own pose) and the events of this step."""
        events: list[MissionEvent] = []
        if self.state in ("completed", "failed", "manual_control"):
            return self._keep_station(x), events
        if x.nav is None:
            return None, events
        if self.index < 0:
            self.state = "running"
            self._start(0, x, events)
        while True:
            act = self.plan[self.index]
            cmd, status = act.update(x)
            if status == "running":
                self.last = cmd
                return cmd, events
            events.append(
                MissionEvent(
                    "action_finished" if status == "finished" else "action_failed", x.t, act.name, "deliberative"
                )
            )
            if status == "failed":
                self.state, self.end_state, self.reason = "failed", "failed", f"{act.name} failed"
                return self._keep_station(x), events
            if self.index + 1 >= len(self.plan):
                self.state, self.end_state, self.reason = "completed", "completed", "all actions finished"
                self.index = len(self.plan)
                events.append(MissionEvent("mission_completed", x.t, "StationKeeping", "deliberative"))
                return self._keep_station(x), events
            self._start(self.index + 1, x, events)

    def _start(self, i: int, x: Inputs, events: list[MissionEvent]) -> None:
        self.index = i
        self.plan[i].start(x)
        events.append(MissionEvent("action_started", x.t, self.plan[i].name, "deliberative"))

    def _keep_station(self, x: Inputs) -> Command | None:
        if self.last is None or self.last.action != "StationKeeping":
            src = self.last or (
                Command("StationKeeping", x.nav.north, x.nav.east, x.nav.depth, x.nav.heading) if x.nav else None
            )
            if src is None:
                return None
            self.last = Command("StationKeeping", src.north, src.east, src.depth, wrap_angle(src.heading))
        return self.last
