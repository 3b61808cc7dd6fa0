"""The local-operation sub-planner and its actions: Mapping, Sampling, Charging (thesis 5.2.2).

Execution follows the thesis's algorithm 3 (hierarchical planning, DO over jobs) as a step-wise stack
machine, because acting happens one control step at a time: a STATE job (the requested operations done)
is planned by the STRIPS sub-planner into a SEQUENCE of SUBTASKs; a subtask whose fluent already holds is
skipped, otherwise it is refined into a PRIMITIVE action that needs only geometric planning (setpoints,
an A* path, a docking path) and is executed. A replan replaces the stack with the STATE job again.

- Mapping follows its fixed setpoints; an interrupted Mapping resumes at the setpoint it was heading for.
- Sampling descends to the centre's depth, follows an A* path to the region and holds there SAMPLE_HOLD_S.
- Charging homes along an A* path to an approach point DOCK_APPROACH_M behind the dock along its heading,
  goes to the point DOCK_ABOVE_M above the dock, descends onto it, holds until the battery reaches the
  scenario's charge level, and rises back above the dock.
Pure Python: no zenoh. The A* planner is injected (``path_planner``), by default pathplan.plan_path.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

from common.geometry import Obstacle, Vec2, Vec3
from common.mathutil import bearing, dist2
from common.scenario import Dock, MappingOperation, OperationSpec, SamplingOperation
from common.scenario import Obstacle as ScenarioObstacle
from services.frigg_autonomy.action import Action, ActionStatus, Inputs, nominal_timeout
from services.frigg_autonomy.commands import Command
from services.frigg_autonomy.mission import (
    ARRIVAL_TOLERANCE,
    DELIBERATIVE_SPEED,
    HEADING_FREEZE_M,
    PlanningFailed,
    solve,
)

DOCK_APPROACH_M = 5.0  # approach point: this far from the dock entrance, against the dock heading
DOCK_ABOVE_M = 2.0  # the point above the dock
DOCK_SPEED = 0.1  # m/s, the final descent onto the dock and the rise off it
DOCK_TOLERANCE_M = 0.3  # the docking path's points are reached this closely
SAMPLE_HOLD_S = 5.0  # the sample is taken while holding this long inside the region
VERTICAL_TOLERANCE_M = 0.3
CHARGE_TIMEOUT_S = 7200.0  # a dock that does not charge the battery in this long fails Charging
# A* first plans with every obstacle grown by this much (on top of its own margin), so a planned path keeps
# out of the reactive layer's danger region (e = 2 m beyond the surface) with some tracking slack: Sampling
# and Charging then avoid obstacles by replanning alone (thesis table 7.8), not by reactive escapes. When no
# such path exists (a goal near an obstacle), the plan falls back to the planner's own margin.
PATH_EXTRA_CLEARANCE_M = 1.5
DOCK_NAME = "dock1"


def inflated(obstacles: Sequence[Obstacle], extra_m: float) -> list[Obstacle]:
    """The obstacles with ``extra_m`` added to each radius (a wider berth for the path planner)."""
    if not math.isfinite(extra_m) or extra_m < 0:
        raise ValueError(f"inflated: extra_m must be finite and >= 0, got {extra_m!r}")
    return [o.grown(extra_m) for o in obstacles]


class PathResultLike(Protocol):
    ok: bool
    waypoints: Sequence[Vec2]
    reason: str
    expanded: int
    length_m: float


#: (start, goal, depth, obstacles) -> the path: pathplan.plan_path by default, injectable for tests.
PathPlanner = Callable[[Vec2, Vec2, float, list[Obstacle]], PathResultLike]


def default_path_planner(start: Vec2, goal: Vec2, depth: float, obstacles: list[Obstacle]) -> PathResultLike:
    from services.frigg_autonomy import pathplan

    return pathplan.plan_path(start, goal, depth, obstacles)  # type: ignore[return-value]


@dataclass
class LocalEvent:
    kind: str
    message: str = ""
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class OpRecord:
    """One requested operation: its PDDL name, kind, spec, and Mapping's progress."""

    index: int
    name: str
    kind: str
    spec: OperationSpec
    progress: int = 0


def _cmd(name: str, n: float, e: float, d: float, psi: float, surge: float = 0.0, heave: float = 0.0) -> Command:
    return Command(name, n, e, d, psi, surge=surge, heave=heave)


@dataclass
class _Follow:
    """Waypoint following in 3-D: heading along the horizontal motion, each point within ``tol``."""

    points: list[Vec3]
    tol: float = ARRIVAL_TOLERANCE
    speed: float = DELIBERATIVE_SPEED
    heading: float = 0.0
    index: int = 0
    leg_start: Vec3 | None = None
    fixed_heading: float | None = None

    def begin(self, x: Inputs) -> None:
        assert x.nav is not None
        self.leg_start = (x.nav.north, x.nav.east, x.nav.depth)
        self.heading = x.nav.heading if self.fixed_heading is None else self.fixed_heading

    @property
    def target(self) -> Vec3:
        return self.points[min(self.index, len(self.points) - 1)]

    def step(self, name: str, x: Inputs) -> tuple[Command, bool]:
        """The command towards the current point; True once the last point is reached."""
        n, e, d = self.target
        if x.nav is not None:
            while math.dist((x.nav.north, x.nav.east, x.nav.depth), self.target) < self.tol:
                if self.index + 1 >= len(self.points):
                    return _cmd(name, n, e, d, self.heading, self.speed, self.speed), True
                self.leg_start = self.target
                self.index += 1
                n, e, d = self.target
            if self.fixed_heading is None and dist2(x.nav.north, x.nav.east, n, e) > HEADING_FREEZE_M:
                self.heading = bearing(x.nav.north, x.nav.east, n, e)
        return _cmd(name, n, e, d, self.heading, self.speed, self.speed), False


def _length(points: Sequence[Vec3]) -> float:
    return sum(math.dist(a, b) for a, b in itertools.pairwise(points))


class MappingRun(Action):
    """Mapping: the fixed setpoints in order, resuming at the record's progress."""

    needs: ClassVar[frozenset[str]] = frozenset({"altitude", "dvl"})  # the survey's height and track

    def __init__(self, rec: OpRecord) -> None:
        assert isinstance(rec.spec, MappingOperation)
        self.rec = rec
        self.name = "Mapping"
        self.follow = _Follow([tuple(p) for p in rec.spec.mapping.waypoints[rec.progress :]])  # type: ignore[misc]

    @property
    def leg_start(self) -> Vec3 | None:
        return self.follow.leg_start

    def on_start(self, x: Inputs) -> None:
        self.follow.begin(x)
        assert x.nav is not None
        here = (x.nav.north, x.nav.east, x.nav.depth)
        self.timeout_s = nominal_timeout(_length([here, *self.follow.points]), DELIBERATIVE_SPEED)

    def skip_waypoint(self) -> bool:
        """The setpoint lies in an obstacle's danger region: go on with the next (False if none is left)."""
        f = self.follow
        if f.index + 1 >= len(f.points):
            self.rec.progress = len(self.rec.spec.mapping.waypoints)  # type: ignore[union-attr]
            return False
        f.leg_start = f.target
        f.index += 1
        return True

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        base = len(self.rec.spec.mapping.waypoints) - len(self.follow.points)  # type: ignore[union-attr]
        cmd, done = self.follow.step(self.name, x)
        self.rec.progress = base + self.follow.index + (1 if done else 0)
        return cmd, ActionStatus.FINISHED if done else ActionStatus.RUNNING

    def timeout_failure(self, x: Inputs) -> str:
        return f"Mapping timed out at setpoint {self.rec.progress}"


class _PathLeg:
    """Vertical move to ``depth``, then an A* path at that depth to ``goal``; replans when told about a new
    obstacle on the path. ``arrived`` ends it early (Sampling: inside the region)."""

    def __init__(
        self,
        goal: Vec2,
        depth: float,
        obstacles: list[Obstacle],
        planner: PathPlanner,
        events: list[LocalEvent],
        what: str,
    ) -> None:
        self.goal, self.depth, self.obstacles, self.planner = goal, depth, obstacles, planner
        self.events, self.what = events, what
        self.follow: _Follow | None = None
        self.hold: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.failure = ""

    def plan(self, n: float, e: float, reason: str) -> bool:
        r = self.planner((n, e), self.goal, self.depth, inflated(self.obstacles, PATH_EXTRA_CLEARANCE_M))
        clearance = "wide"
        if not r.ok:
            r, clearance = self.planner((n, e), self.goal, self.depth, list(self.obstacles)), "standard"
        pts = [(p[0], p[1]) for p in r.waypoints]
        while pts and dist2(n, e, *pts[0]) < ARRIVAL_TOLERANCE and len(pts) > 1:
            pts.pop(0)
        text = " ".join(f"({p[0]:.1f},{p[1]:.1f})" for p in pts)
        if not r.ok or not pts:
            self.failure = f"no A* path for {self.what} to ({self.goal[0]:.1f}, {self.goal[1]:.1f}): {r.reason}"
            self.events.append(LocalEvent("plan_failed", self.failure, {"layer": "path", "reason": reason}))
            return False
        self.events.append(
            LocalEvent(
                "plan",
                text,
                {
                    "layer": "path",
                    "reason": reason,
                    "method": "astar",
                    "expanded": r.expanded,
                    "length": len(pts),
                    "length_m": round(float(r.length_m), 3),
                    "action": self.what,
                    "clearance": clearance,
                },
            )
        )
        prev = self.follow
        self.follow = _Follow([(a, b, self.depth) for a, b in pts])
        self.follow.leg_start = (n, e, self.depth)
        if prev is not None:
            self.follow.heading = prev.heading
        return True

    def begin(self, x: Inputs) -> None:
        assert x.nav is not None
        self.hold = (x.nav.north, x.nav.east, x.nav.heading)

    @property
    def leg_start(self) -> Vec3 | None:
        return self.follow.leg_start if self.follow else None

    def step(self, name: str, x: Inputs) -> tuple[Command, ActionStatus]:
        """The command and whether the leg is running, finished or failed (no path)."""
        n0, e0, psi0 = self.hold
        if self.follow is None:
            if x.nav is not None and abs(x.nav.depth - self.depth) > VERTICAL_TOLERANCE_M:
                return _cmd(name, n0, e0, self.depth, psi0, heave=DELIBERATIVE_SPEED), ActionStatus.RUNNING
            if x.nav is None or not self.plan(x.nav.north, x.nav.east, "initial"):
                status = ActionStatus.FAILED if x.nav is not None else ActionStatus.RUNNING
                return _cmd(name, n0, e0, self.depth, psi0), status
            self.follow.heading = x.nav.heading  # type: ignore[union-attr]
        cmd, done = self.follow.step(name, x)  # type: ignore[union-attr]
        return cmd, ActionStatus.FINISHED if done else ActionStatus.RUNNING

    def add_obstacle(self, obs: Obstacle, x: Inputs) -> bool:
        """Replan from where the vehicle is, the new obstacle avoided with the known ones."""
        if self.follow is None or x.nav is None:
            return True  # the path is planned later, with the obstacle already known
        return self.plan(x.nav.north, x.nav.east, "obstacle_on_path")


class SamplingRun(Action):
    """Sampling: descend to the centre's depth, A* path into the region, hold SAMPLE_HOLD_S inside it.
    Once inside, the sample is being taken: the time-out no longer applies."""

    uses_path_planning: ClassVar[bool] = True
    needs: ClassVar[frozenset[str]] = frozenset({"altitude", "dvl"})  # holding still near the seabed

    def __init__(
        self, rec: OpRecord, obstacles: list[Obstacle], planner: PathPlanner, events: list[LocalEvent]
    ) -> None:
        assert isinstance(rec.spec, SamplingOperation)
        c = rec.spec.sampling.center
        self.rec, self.radius, self.center = rec, rec.spec.sampling.radius, c
        self.name = "Sampling"
        self.leg = _PathLeg((c[0], c[1]), c[2], obstacles, planner, events, "Sampling")
        self.inside_since: float | None = None
        self.hold: tuple[float, float, float, float] = (*c, 0.0)

    @property
    def leg_start(self) -> Vec3 | None:
        return self.leg.leg_start

    def on_start(self, x: Inputs) -> None:
        assert x.nav is not None
        self.leg.begin(x)
        d = math.dist((x.nav.north, x.nav.east, x.nav.depth), self.center)
        self.timeout_s = nominal_timeout(2.0 * d, DELIBERATIVE_SPEED)  # down, then across: at most twice d

    def add_obstacle(self, obs: Obstacle, x: Inputs) -> bool:
        ok = self.leg.add_obstacle(obs, x)
        if not ok:
            self.failure = self.leg.failure
        return ok

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        n, e, d = self.center
        if x.nav is not None and self.inside_since is None:
            inside = dist2(x.nav.north, x.nav.east, n, e) <= self.radius
            if inside and abs(x.nav.depth - d) < VERTICAL_TOLERANCE_M * 2:
                self.inside_since = x.t
                self.hold = (x.nav.north, x.nav.east, d, x.nav.heading)
        if self.inside_since is not None:
            hn, he, hd, hpsi = self.hold
            cmd = Command(self.name, hn, he, hd, hpsi, behaviour="sample")
            done = x.t - self.inside_since >= SAMPLE_HOLD_S - 1e-9
            return cmd, ActionStatus.FINISHED if done else ActionStatus.RUNNING
        cmd, status = self.leg.step(self.name, x)
        if status is ActionStatus.FAILED:
            self.failure = self.leg.failure
        elif status is ActionStatus.FINISHED:  # at the path's end but not inside the region (a moved centre): hold
            status = ActionStatus.RUNNING
        return cmd, status

    def timed_out(self, x: Inputs) -> bool:
        return self.inside_since is None and super().timed_out(x)

    def timeout_failure(self, x: Inputs) -> str:
        return "Sampling timed out before reaching the region"


def docking_path(dock: Dock) -> tuple[Vec3, Vec3, Vec3]:
    """(approach point, point above the dock, the dock): the approach point is DOCK_APPROACH_M from the
    dock entrance against the dock heading, both upper points DOCK_ABOVE_M above the dock."""
    psi = math.radians(dock.heading)
    up = max(0.0, dock.depth - DOCK_ABOVE_M)
    approach = (dock.north - DOCK_APPROACH_M * math.cos(psi), dock.east - DOCK_APPROACH_M * math.sin(psi), up)
    return approach, (dock.north, dock.east, up), (dock.north, dock.east, dock.depth)


class ChargingRun(Action):
    """Charging: homing (A*) to the approach point, the docking path, charge, rise off the dock. No overall
    time-out (homing and docking take what the path takes); the charge itself fails after CHARGE_TIMEOUT_S
    of action time at the dock."""

    uses_path_planning: ClassVar[bool] = True
    needs: ClassVar[frozenset[str]] = frozenset({"depth"})  # the descent onto the dock

    def __init__(
        self,
        dock: Dock | None,
        charge_until: float,
        obstacles: list[Obstacle],
        planner: PathPlanner,
        events: list[LocalEvent],
    ) -> None:
        self.name = "Charging"
        self.dock, self.charge_until = dock, charge_until
        self.phase = "homing"
        self.events = events
        self.leg: _PathLeg | None = None
        self.follow: _Follow | None = None
        self.charge_started = 0.0
        self.psi = 0.0
        if dock is not None:
            self.approach, self.above, self.on = docking_path(dock)
            self.psi = math.radians(dock.heading)
            self.leg = _PathLeg(self.approach[:2], self.approach[2], obstacles, planner, events, "Charging")

    @property
    def leg_start(self) -> Vec3 | None:
        if self.phase == "homing" and self.leg is not None:
            return self.leg.leg_start
        return self.follow.leg_start if self.follow else None

    def on_start(self, x: Inputs) -> None:
        if self.leg is not None:
            self.leg.begin(x)

    def add_obstacle(self, obs: Obstacle, x: Inputs) -> bool:
        if self.phase != "homing" or self.leg is None:
            return True
        ok = self.leg.add_obstacle(obs, x)
        if not ok:
            self.failure = self.leg.failure
        return ok

    def _phase(self, phase: str, points: list[Vec3], x: Inputs, speed: float) -> None:
        self.phase = phase
        self.follow = _Follow(points, tol=DOCK_TOLERANCE_M, speed=speed, fixed_heading=self.psi)
        self.follow.begin(x)
        self.events.append(LocalEvent("behaviour_started", phase, {"behaviour": phase, "action": self.name}))

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        if self.dock is None or self.leg is None:
            self.failure = "Charging needs world.dock"
            return Command(self.name, 0.0, 0.0, 0.0, 0.0), ActionStatus.FAILED
        if self.phase == "homing":
            cmd, status = self.leg.step(self.name, x)
            if status is ActionStatus.FAILED:
                self.failure = self.leg.failure
                return cmd, status
            if status is ActionStatus.RUNNING:
                return cmd, status
            self._phase("docking", [self.above, self.on], x, DELIBERATIVE_SPEED)
        assert self.follow is not None
        if self.phase == "docking":
            if self.follow.index >= 1:  # above the dock: descend slowly
                self.follow.speed = DOCK_SPEED
            cmd, done = self.follow.step(self.name, x)
            if not done:
                return cmd, ActionStatus.RUNNING
            self.phase, self.charge_started = "charging", self.elapsed(x)
            self.events.append(LocalEvent("behaviour_started", "charging", {"behaviour": "charging"}))
        if self.phase == "charging":
            n, e, d = self.on
            cmd = Command(self.name, n, e, d, self.psi, behaviour="charging")
            soc = x.battery.soc if x.battery is not None else None
            if soc is not None and soc >= self.charge_until - 1e-9:
                self.events.append(LocalEvent("behaviour_finished", f"charged to {soc:.0%}", {"behaviour": "charging"}))
                self._phase("undocking", [self.above], x, DOCK_SPEED)
            elif self.elapsed(x) - self.charge_started > CHARGE_TIMEOUT_S:
                self.failure = f"the battery did not reach {self.charge_until:.0%} at the dock"
                return cmd, ActionStatus.FAILED
            else:
                return cmd, ActionStatus.RUNNING
        cmd, done = self.follow.step(self.name, x)
        return cmd, ActionStatus.FINISHED if done else ActionStatus.RUNNING


# ------------------------------------------------------------------ algorithm 3: jobs and DO


@dataclass
class Primitive:
    """A refined subtask: the action to execute, what its end does, and the operation it serves (if any)."""

    action: Action
    on_finish: Callable[[], None] | None = None
    started: bool = False
    rec: OpRecord | None = None


@dataclass
class Subtask:
    name: str
    fluent: Callable[[], bool]
    refine: Callable[[], Primitive]


@dataclass
class JobSequence:
    tasks: list[Any]


@dataclass
class StateJob:
    """The desired state: every requested operation done."""

    reason: str


def _kind(spec: OperationSpec) -> str:
    return "mapping" if isinstance(spec, MappingOperation) else "sampling"


class LocalOps:
    """The sub-planner and executor under Operation. ``replan_after_each`` is Run-Lookahead's rule
    (replan after every local action); Charging's end always replans (thesis 5.2.2)."""

    def __init__(
        self,
        operations: Sequence[OperationSpec],
        method: str = "ffs",
        dock: Dock | None = None,
        charge_until: float = 0.9,
        known_obstacles: Sequence[Obstacle | ScenarioObstacle] = (),
        path_planner: PathPlanner | None = None,
        replan_after_each: bool = True,
    ) -> None:
        self.records: list[OpRecord] = [
            OpRecord(i, f"{'map' if _kind(op) == 'mapping' else 'sample'}{i}", _kind(op), op)
            for i, op in enumerate(operations)
        ]
        self.deleted: set[int] = set()
        self.done: set[str] = set()
        self.method, self.dock, self.charge_until = method, dock, charge_until
        self.obstacles = [Obstacle(o.north, o.east, o.depth, o.diameter, o.id) for o in known_obstacles]
        self.planner = path_planner or default_path_planner
        self.replan_after_each = replan_after_each
        self.stack: list[Any] = []
        self.events: list[LocalEvent] = []
        self.battery_low = False
        self.failure = ""
        self.current: Primitive | None = None
        self.plans = 0
        self.last_outcome: Any = None
        #: Sensors an action stopped for (Njord dropped them): hold until they are all back, then replan.
        self.waiting: frozenset[str] = frozenset()
        self._sensor_hold: Command | None = None

    # -------------------------------------------------------------- queries for the supervision
    @property
    def action(self) -> Action | None:
        return self.current.action if self.current is not None else None

    @property
    def pending(self) -> list[OpRecord]:
        return [r for r in self.records if r.index not in self.deleted and r.name not in self.done]

    def take_events(self) -> list[LocalEvent]:
        if not self.events:  # most steps
            return []
        ev = list(self.events)
        self.events.clear()  # in place: the actions hold this list
        return ev

    # -------------------------------------------------------------- planning (the STATE job)
    def plan_steps(self) -> list[str]:
        """The sub-planner's plan for what is left, given the battery; PlanningFailed if none."""
        from services.frigg_autonomy.planning import rov_tasks as rt

        pend = [r for r in self.records if r.index not in self.deleted]
        if not [r for r in pend if r.name not in self.done]:
            return []
        text = rt.local_operation_problem(
            [(r.kind, r.name) for r in pend],  # type: ignore[misc]
            battery_low=self.battery_low,
            done=[r.name for r in pend if r.name in self.done],
            dock=DOCK_NAME,
        )
        out = solve(rt.LOCAL_DOMAIN, text, self.method, "local operation")
        self.last_outcome = out
        return out.steps

    def _refine_plan(self, reason: str) -> JobSequence | None:
        try:
            steps = self.plan_steps()
        except PlanningFailed as exc:
            self.failure = str(exc)
            self.events.append(LocalEvent("plan_failed", str(exc), {"layer": "local", "reason": reason}))
            return None
        self.plans += 1
        out = self.last_outcome
        self.events.append(
            LocalEvent(
                "plan",
                " ".join(steps),
                {
                    "layer": "local",
                    "reason": reason,
                    "method": self.method,
                    "expanded": out.expanded if steps and out else 0,
                    "generated": out.generated if steps and out else 0,
                    "length": len(steps),
                },
            )
        )
        by_name = {r.name: r for r in self.records}
        tasks: list[Any] = []
        for s in steps:
            parts = s.strip("()").split()
            if parts[0] == "charging":
                tasks.append(Subtask("Charging", lambda: not self.battery_low, self._charging))
            else:
                rec = by_name[parts[2]]
                tasks.append(Subtask(rec.name, lambda r=rec: r.name in self.done, lambda r=rec: self._operation(r)))
        return JobSequence(tasks)

    def _charging(self) -> Primitive:
        act = ChargingRun(self.dock, self.charge_until, self.obstacles, self.planner, self.events)
        return Primitive(act, on_finish=lambda: self.request_replan("charged"))

    def _operation(self, rec: OpRecord) -> Primitive:
        if rec.kind == "mapping":
            act: Action = MappingRun(rec)
        else:
            act = SamplingRun(rec, self.obstacles, self.planner, self.events)

        def finish() -> None:
            self.done.add(rec.name)
            if self.replan_after_each:
                self.request_replan("action_finished")

        return Primitive(act, on_finish=finish, rec=rec)

    def request_replan(self, reason: str) -> None:
        """Throw away the rest of the local plan and plan again from the current state at the next step;
        a running primitive is abandoned (Mapping keeps its progress)."""
        if self.current is not None:
            self.events.append(
                LocalEvent("action_finished", f"interrupted: {reason}", {"action": self.current.action.name})
            )
        self.current = None
        self.stack = [StateJob(reason)]

    # -------------------------------------------------------------- operator and world changes
    def delete(self, index: int) -> str:
        if not 0 <= index < len(self.records):
            raise ValueError(f"operation {index} does not exist (there are {len(self.records)})")
        rec = self.records[index]
        if index in self.deleted:
            return f"operation {index} was already deleted"
        self.deleted.add(index)
        running = self.current is not None and self.current.rec is rec
        if running or self.stack:
            self.request_replan("delete_operation")
        return f"operation {index} ({rec.kind}) deleted" + (" while running" if running else "")

    def change(self, index: int, spec: OperationSpec) -> str:
        if not 0 <= index < len(self.records) or index in self.deleted:
            raise ValueError(f"operation {index} does not exist or was deleted")
        rec = self.records[index]
        if _kind(spec) != rec.kind:
            raise ValueError(f"operation {index} is {rec.kind}; give a {rec.kind} spec or delete it")
        rec.spec, rec.progress = spec, 0
        self.done.discard(rec.name)
        if self.stack or self.current is not None:
            self.request_replan("change_operation")
        return f"operation {index} ({rec.kind}) changed"

    def set_battery(self, low: bool) -> bool:
        """The power system's state; True when it turned low (the sub-planner replans with Charging)."""
        turned_low = low and not self.battery_low
        self.battery_low = low
        if turned_low and (self.stack or self.current is not None) and not isinstance(self.action, ChargingRun):
            self.request_replan("low_battery")
        return turned_low

    def add_obstacle(self, obs: Obstacle, x: Inputs) -> bool:
        """A new obstacle on a planned path: remember it; a path-planning action replans around it.
        False when no path is left (the action then fails)."""
        if all(math.dist(o.point, obs.point) > 0.5 for o in self.obstacles):
            self.obstacles.append(obs)
        act = self.action
        return act is None or act.add_obstacle(obs, x)  # only path-planning actions do anything with it

    # -------------------------------------------------------------- algorithm 3, one step at a time
    def start(self, x: Inputs) -> None:
        if x.battery is not None:
            self.battery_low = x.battery.low
        self.stack = [StateJob("initial")]
        self.current = None

    def _await_sensors(self, act: Action, x: Inputs) -> None:
        """``act`` stopped because Njord dropped sensors it needs: keep station where the vehicle is and
        plan again (from what is left: Mapping keeps its progress) once they are all back."""
        self.waiting = act.missing
        self.current = None
        self.stack = [StateJob("sensors_back")]
        n = x.nav
        self._sensor_hold = Command("StationKeeping", n.north, n.east, n.depth, n.heading) if n is not None else None

    def update(self, x: Inputs) -> tuple[Command | None, ActionStatus]:
        if x.battery is not None:
            self.set_battery(x.battery.low)
        if self.waiting:
            if self.waiting & x.dropped:
                return self._sensor_hold, ActionStatus.RUNNING
            names = ", ".join(sorted(self.waiting))
            self.events.append(LocalEvent("trigger", f"{names} back from Njord: replanning", {"name": "sensors_back"}))
            self.waiting, self._sensor_hold = frozenset(), None
        for _ in range(1000):  # bounded: each pass pops or refines a job
            if not self.stack:
                return None, ActionStatus.FINISHED
            job = self.stack[-1]
            if isinstance(job, StateJob):
                seq = self._refine_plan(job.reason)
                if seq is None:
                    return None, ActionStatus.FAILED
                self.stack[-1:] = list(reversed(seq.tasks))
            elif isinstance(job, JobSequence):
                self.stack[-1:] = list(reversed(job.tasks))
            elif isinstance(job, Subtask):
                if job.fluent():
                    self.stack.pop()
                else:
                    self.stack[-1] = job.refine()
            else:
                assert isinstance(job, Primitive)
                act = job.action
                if not job.started:
                    job.started = True
                    self.current = job
                    act.start(x)
                    self.events.append(LocalEvent("action_started", "", {"action": act.name}))
                cmd, status = act.update(x)
                if status is ActionStatus.RUNNING:
                    return cmd, status
                self.current = None
                if status is ActionStatus.FAILED:
                    why = act.failure or f"{act.name} failed"
                    self.events.append(LocalEvent("action_failed", why, {"action": act.name}))
                    if act.missing:  # not the operation's fault: wait for the sensors, then go on
                        self._await_sensors(act, x)
                        return self._sensor_hold, ActionStatus.RUNNING
                    self.failure = why
                    return cmd, status
                self.events.append(LocalEvent("action_finished", "", {"action": act.name}))
                self.stack.pop()
                if job.on_finish is not None:
                    job.on_finish()
        self.failure = "the local plan did not settle (internal error)"
        return None, ActionStatus.FAILED
