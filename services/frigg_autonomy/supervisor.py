"""Frigg's supervision: runs the global plan, collects triggers, replans by the scenario's mode (thesis ch. 3).

Triggers: action failure / time-out, a new or moved target (fused detections), low battery (the local
sub-planner puts Charging first), a new obstacle on a planned path (the path planner replans), drift,
a waypoint inside an obstacle (moved or skipped), goal changes from scenario events or the operator
query, manual control. Every plan is reported as a ``plan`` event with its reason and statistics. No plan
or no path ends the mission ``failed`` while keeping station.

The supervision decides; its pieces live beside it: policy.py (the supervision modes, which triggers
replan, the concurrent planner), record.py (the mission record: plans, replans, events, the ending) and
goals.py (the operator's goal requests). Names other modules import from here are re-exported. Pure
Python: no zenoh.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from common.alarms import AlarmEdge, AlarmLatch, alarm_data
from common.events import is_due
from common.geometry import Obstacle, Vec3
from common.messages import EndState, MissionState, TargetDetection
from common.scenario import DeleteOperation, GoalChange, OperationSpec, Point, Scenario
from services.frigg_autonomy.action import Action, ActionStatus, Inputs
from services.frigg_autonomy.commands import Command
from services.frigg_autonomy.goals import GoalRequest, apply_goal_request, parse_goal_request
from services.frigg_autonomy.local_ops import LocalOps, PathPlanner
from services.frigg_autonomy.mission import (
    Descent,
    GlobalPlan,
    GlobalState,
    Launch,
    Operation,
    PlanningFailed,
    StationKeeping,
    Transit,
    goal_reached,
    initial_state,
    plan_global,
)
from services.frigg_autonomy.policy import (
    CONCURRENT_PERIOD_S,
    CONCURRENT_SWAP_STEPS,
    FAILURES,
    MAX_RETRIES,
    MODES,
    TRIGGER_HOLDOFF_S,
    PlanResult,
    Policy,
    Replanning,
    Trigger,
)
from services.frigg_autonomy.reactive import BEHAVIOURS, FEED_LOST_KEY, Reaction, ReactiveEvent, ReactiveInputs
from services.frigg_autonomy.record import FriggEvent, MissionRecord
from services.frigg_autonomy.tracking import TargetTracker, TrackingError

__all__ = [  # what the service and the tests import from here (the policy's and goals' names re-exported)
    "CONCURRENT_PERIOD_S",
    "CONCURRENT_SWAP_STEPS",
    "FAILURES",
    "MAX_RETRIES",
    "MODES",
    "TRIGGER_HOLDOFF_S",
    "Frigg",
    "FriggEvent",
    "GoalRequest",
    "Policy",
    "Supervisor",
    "apply_goal_request",
    "parse_goal_request",
    "reactive_action",
]


class Supervisor:
    """The deliberative layer's supervision of one mission: the mission's progress towards its goal (what
    the global planner needs), the local sub-planner under Operation, and the decisions of each step. The
    mode's bookkeeping is ``replanning`` (policy.py), what happened is ``record`` (record.py)."""

    def __init__(self, sc: Scenario, path_planner: PathPlanner | None = None, lockstep: bool = True) -> None:
        m = sc.mission
        self.sc, self.lockstep = sc, lockstep
        self.replanning = Replanning(m.supervision)
        self.policy: Policy = self.replanning.policy
        self.record = MissionRecord()
        s0 = initial_state(sc)
        # the mission's progress towards its goal
        self.end: Vec3 = s0.end
        self.goal_changes: list[dict[str, Any]] = []  # {t_s, source, end}: the journal keeps them
        self.tracker = TargetTracker(s0.target)
        self.tracking: str | None = None  # the sensor whose detection moved the target (names the Transit)
        self.started = False
        self.operation_started = False
        self.operation_done = False
        self.depth_cap: float | None = None
        self.battery_low = False
        self.local = LocalOps(
            m.operations,
            m.local_method,
            sc.world.dock,
            m.charge_until_soc,
            sc.world.known_obstacles,
            path_planner,
            replan_after_each=self.policy.name != "run_lazy_lookahead",
        )
        self.scenario_events = [e for e in sc.events if isinstance(e, GoalChange | DeleteOperation)]
        # the step
        self.k = 0
        self.t = 0.0
        self.hold: StationKeeping | None = None
        #: Sensors a global action stopped for (Njord dropped them): keep station until they are back.
        self.sensor_wait: frozenset[str] = frozenset()
        # a mission restored from the journal (journal.py): the first plan is a "resumed" one
        self.resume_pending = False
        self.resume_at_site = False  # the Operation was in force: plan from the site, as the killed Frigg did
        self.resumed_actions: set[str] = set()  # the actions in force then: their restart is marked resumed

    # -------------------------------------------------------------- what others read
    @property
    def state(self) -> MissionState:
        return self.record.state

    @property
    def end_state(self) -> EndState | None:
        return self.record.end_state

    @property
    def reason(self) -> str:
        return self.record.reason

    @property
    def replans(self) -> int:
        return self.record.replans

    @property
    def events(self) -> list[FriggEvent]:
        """The events of this step not yet taken (the record's)."""
        return self.record.events

    @events.setter
    def events(self, value: list[FriggEvent]) -> None:
        self.record.events = value

    @property
    def plan(self) -> list[Action]:
        return self.record.plan

    @property
    def action(self) -> Action | None:
        return self.record.action

    @property
    def action_name(self) -> str:
        rec = self.record
        if rec.ended or rec.action is None:
            return "StationKeeping"
        return self.active_action.name  # type: ignore[union-attr]

    @property
    def plan_names(self) -> list[str]:
        """The mission's action sequence: the actions done so far, then what the plan in force has left."""
        return self.record.plan_names

    @property
    def plan_index(self) -> int:
        return self.record.plan_index

    @property
    def active_action(self) -> Action | None:
        """The action driving now: the local one under Operation while there is one, else the global one."""
        a = self.record.action  # Supervisor.action, one property less (several times a step)
        if isinstance(a, Operation) and self.local.action is not None:
            return self.local.action
        return a

    @property
    def leg_start(self) -> Vec3 | None:
        a = self.active_action
        return a.leg_start if a is not None else None

    @property
    def uses_path_planning(self) -> bool:
        a = self.active_action
        return a is not None and a.uses_path_planning

    # -------------------------------------------------------------- inputs from outside
    def trigger(self, name: str, message: str = "", **data: Any) -> None:
        """Queue a trigger; it is handled at the start of the next step."""
        self.replanning.queue(Trigger(name, message, data))

    def goal_change(self, end: Point, source: str = "operator", t: float | None = None) -> str:
        """Move the mission's end; the ``goal_changed`` event tells the record which goal is in force."""
        self.end = (end.north, end.east, end.depth)
        self.goal_changes.append({"t_s": self.t if t is None else t, "source": source, "end": self.end})
        msg = f"end moved to ({end.north}, {end.east}, {end.depth})"
        self.trigger("goal_change", msg)
        data = {"source": source, "north": end.north, "east": end.east, "depth": end.depth}
        self.record.emit("goal_changed", self.t if t is None else t, msg, data)
        return "end position changed"

    def delete_operation(self, index: int) -> str:
        msg = self.local.delete(index)
        self.trigger("delete_operation", msg, index=index)
        return msg

    def change_operation(self, index: int, spec: OperationSpec) -> str:
        msg = self.local.change(index, spec)
        if self.operation_done:
            self.operation_done = False
        self.trigger("change_operation", msg, index=index)
        return msg

    def on_reaction(self, reaction: Reaction, x: Inputs) -> None:
        """A reactive-layer request (thesis 5.3): what the deliberative layer does about it."""
        name, msg = reaction.trigger, reaction.message
        if name == "manual_control":
            self._end("manual_control", msg or "handed over to manual control", x)
        elif name == "obstacle_on_path" and x.obstacle is not None and x.obstacle.detected:
            o = x.obstacle
            self.record.emit("trigger", x.t, msg, {"name": name})
            if not self.local.add_obstacle(Obstacle(o.north, o.east, o.depth, o.diameter), x):
                self._end("failed", self.local.failure or "no path around the new obstacle", x)
        elif name == "waypoint_in_obstacle":
            self.record.emit("trigger", x.t, msg, {"name": name})
            act, wp = self.active_action, reaction.waypoint
            if act is not None and (wp is None or not act.move_waypoint(wp[0], wp[1])):
                act.skip_waypoint()  # an action that cannot move its waypoint (Mapping) drops it
        elif name:
            self.trigger(name, msg)

    # -------------------------------------------------------------- the step
    def step(self, x: Inputs, detections: Sequence[TargetDetection] = ()) -> tuple[Command | None, list[FriggEvent]]:
        """One supervision step: the deliberative command in force (None until navigation exists: Njord
        then holds its own pose) and the events of this step."""
        self.k += 1
        self.t = x.t
        try:
            cmd = self._step(x, detections)
        except Exception as exc:  # a bug in one step must not kill the service: hold and fail safely
            self._end("failed", f"internal error: {type(exc).__name__}: {exc}", x)
            cmd = self.hold_command(x)
        for e in self.local.take_events():
            self.record.emit(e.kind, x.t, e.message, {"layer": "local", **e.data})
        events = self.record.take_events()
        if self.resumed_actions:
            for e in events:
                name = e.data.get("action")
                if e.kind == "action_started" and name in self.resumed_actions:
                    e.data["resumed"] = True  # the same action going on after a restart, not a new one
                    self.resumed_actions.discard(name)
        return cmd, events

    def _step(self, x: Inputs, detections: Sequence[TargetDetection]) -> Command | None:
        if self.record.ended:
            return self.hold_command(x)
        if x.nav is None:
            return None
        if self.record.state == "waiting":
            self.record.state = "running"
            if not self._replan("initial", x):
                return self.hold_command(x)
        elif self.resume_pending:
            self.resume_pending = False
            ok = self._replan("resumed", x)
            self.resume_at_site = False
            if not ok:
                return self.hold_command(x)
        self._scenario_events(x)
        if detections:  # most steps have none: _detections would do nothing
            self._detections(x, detections)
        if x.battery is not None and x.battery.low != self.battery_low:
            self.battery_low = x.battery.low
            if x.battery.low:
                msg = f"battery low ({x.battery.soc:.0%})"
                self.record.emit("trigger", x.t, msg, {"name": "low_battery"})
                self.local.set_battery(True)
        if self.sensor_wait and not self._sensors_back(x):
            return self.hold_command(x)
        if self.replanning.pending:  # none queued (most steps): nothing to record or replan on
            self._handle_triggers(x)
        if self.record.state != "running":
            return self.hold_command(x)
        self._concurrent(x)
        for _ in range(len(self.plan) + 4):
            act = self.action
            if act is None:
                if not self._plan_ended(x):
                    return self.hold_command(x)
                continue
            cmd, status = act.update(x)
            if status is ActionStatus.RUNNING:
                self.hold = None
                return cmd
            if not self._action_ended(act, status, x):
                return self.hold_command(x)
            if self.record.state != "running":
                return self.hold_command(x)
        return self.hold_command(x)

    # -------------------------------------------------------------- pieces of the step
    def _scenario_events(self, x: Inputs) -> None:
        """Apply the mission-layer scenario events due now: Verdandi's trigger rule (common.events), with
        the navigation estimate as the position (Frigg never sees the truth)."""
        if not self.scenario_events:  # all applied (or none): nothing due, every step of most missions
            return
        left = []
        pos = (x.nav.north, x.nav.east, x.nav.depth) if x.nav is not None else None
        for e in self.scenario_events:
            # a trigger-less scenario event (only a Scenario built in code: loading rejects it) never fires here
            if (e.at_s is None and e.when is None) or not is_due(e, x.t, pos):
                left.append(e)
                continue
            try:
                if isinstance(e, GoalChange):
                    msg = self.goal_change(e.end, "scenario", x.t)
                else:
                    msg = self.delete_operation(e.index)
                self.events.append(FriggEvent("event_applied", x.t, msg, {"event": e.event}))
            except ValueError as exc:
                self.events.append(FriggEvent("event_rejected", x.t, str(exc), {"event": e.event}))
        self.scenario_events = left

    def _detections(self, x: Inputs, detections: Sequence[TargetDetection]) -> None:
        if self.operation_started:
            return
        for d in detections:
            try:
                moved = self.tracker.update(d.sensor, d.north, d.east, d.depth, d.std_m)
            except TrackingError as exc:
                self.record.emit("input_rejected", x.t, str(exc))
                continue
            e = self.tracker.estimate
            data = {
                "source": e.source,
                "north": round(e.north, 3),
                "east": round(e.east, 3),
                "depth": round(e.depth, 3),
                "sigma": round(e.sigma, 4),
            }
            self.record.emit("target_update", x.t, self.tracker.note, data)
            if moved:
                self.tracking = e.source
                self.trigger("target_moved", f"target estimate from {e.source}", source=e.source)

    def _sensors_back(self, x: Inputs) -> bool:
        """Holding for dropped sensors: False while one is still dropped; once all are back, replan from
        here (True, unless no plan: the mission then ended)."""
        if self.sensor_wait & x.dropped:
            return False
        names = ", ".join(sorted(self.sensor_wait))
        self.sensor_wait = frozenset()
        self.record.emit("trigger", x.t, f"{names} back from Njord: replanning", {"name": "sensors_back"})
        return self._replan("sensors_back", x)

    def _handle_triggers(self, x: Inputs) -> None:
        todo, want = self.replanning.take(x.t)
        for tr in todo:
            self.record.emit("trigger", x.t, tr.message, {"name": tr.name, **tr.data})
        if want is not None:
            self._request_replan(want, x)

    def _action_ended(self, act: Action, status: ActionStatus, x: Inputs) -> bool:
        """Effects of a finished action, or the reaction to a failed one; False when nothing goes on this
        step (the mission ended, or it keeps station for dropped sensors)."""
        layer = "global"
        if status is ActionStatus.FAILED:
            why = act.failure or f"{act.name} failed"
            self.record.emit("action_failed", x.t, why, {"action": act.name, "layer": layer})
            if act.missing:  # not the action's fault and no retry would help: hold until the sensors are back
                self.sensor_wait = act.missing
                self.record.drop_rest()
                self.hold = None
                return False
            kind = "action_timeout" if "timed out" in why else "action_failed"
            give_up = self.replanning.failed(act.name)
            if isinstance(act, Operation) or give_up:
                self._end("failed", f"{act.name} failed: {why}", x)
                return False
            self.record.drop_rest()
            return self._replan(kind, x)
        self.record.emit("action_finished", x.t, "", {"action": act.name, "layer": layer})
        if isinstance(act, Launch):
            self.started = True
        elif isinstance(act, Operation):
            self.operation_done = True
        elif isinstance(act, Descent) and act.guarded_depth is not None:
            self.depth_cap = act.guarded_depth
        elif isinstance(act, Transit) and act.name.endswith("Tracking"):
            self.tracking = None
        if goal_reached(self._gstate(x)):
            self._end("completed", "all goals reached", x)
            return False
        self.record.advance(act)
        if self.policy.replan_after_action:
            if self.policy.concurrent:
                self._request_replan("action_finished", x)
            else:
                self.record.drop_rest()  # nothing in progress: the new plan starts fresh
                return self._replan("action_finished", x)
        if self.action is not None:
            self._start(x)
        return True

    def _plan_ended(self, x: Inputs) -> bool:
        if goal_reached(self._gstate(x)):
            self._end("completed", "all goals reached", x)
            return False
        if self.replanning.job is not None:
            return False  # keep station until the concurrent plan arrives
        return self._replan("plan_exhausted", x)

    # -------------------------------------------------------------- planning
    def _gstate(self, x: Inputs) -> GlobalState:
        assert x.nav is not None
        p = (x.nav.north, x.nav.east, x.nav.depth)
        at_site = isinstance(self.action, Operation) or self.resume_at_site
        if at_site and self.operation_started and not self.operation_done:
            p = self.tracker.estimate.position  # the sub-planner moves the vehicle: globally it is at the site
        return GlobalState(
            p, self.tracker.estimate.position, self.end, self.started, self.operation_done, self.depth_cap
        )

    def _operation(self) -> Action:
        return Operation(local=self.local if self.local.records else None)

    def _compute(self, s: GlobalState, tracking: str | None) -> GlobalPlan:
        return plan_global(s, self.sc.mission.global_method, self._operation, tracking)

    def _request_replan(self, reason: str, x: Inputs) -> None:
        if not self.policy.concurrent:
            self._replan(reason, x)
            return
        s, tracking = self._gstate(x), self.tracking  # a snapshot: acting goes on meanwhile
        self.replanning.start_job(reason, self.k, lambda: self._safe_compute(s, tracking))

    def _safe_compute(self, s: GlobalState, tracking: str | None) -> PlanResult:
        try:
            return self._compute(s, tracking)
        except PlanningFailed as exc:
            return exc

    def _concurrent(self, x: Inputs) -> None:
        if not self.policy.concurrent:
            return
        if self.replanning.periodic_due(x.t):
            self._request_replan("periodic", x)
        job = self.replanning.due_job(self.k, self.lockstep)
        if job is not None:
            self._install(job.outcome(), job.reason, x)

    def _replan(self, reason: str, x: Inputs) -> bool:
        return self._install(self._safe_compute(self._gstate(x), self.tracking), reason, x)

    def _install(self, r: PlanResult, reason: str, x: Inputs) -> bool:
        self.replanning.last_plan_t = x.t
        if isinstance(r, PlanningFailed):
            self.record.emit("plan_failed", x.t, str(r), {"reason": reason, "layer": "global"})
            self._end("failed", str(r), x)
            return False
        self.tracker.mark_planned()
        stats = {
            "method": r.method,
            "layer": "global",
            "expanded": r.expanded,
            "generated": r.generated,
            "length": len(r.steps),
        }
        self.record.planned(r.steps, reason, x.t, stats)
        cur, new = self.action, r.actions
        # Launch and Operation go on across a replan (a restart would repeat the self-check or the sub-plan).
        keep = cur is not None and bool(new) and new[0].name == cur.name and isinstance(cur, Launch | Operation)
        self.record.install(new, keep, reason, x.t)
        if not new:
            return self._plan_ended(x)
        if not keep:
            self._start(x)
        return True

    def _start(self, x: Inputs) -> None:
        act = self.plan[self.record.index]
        if isinstance(act, Operation):
            self.operation_started = True
        act.start(x)
        self.record.emit("action_started", x.t, "", {"action": act.name, "layer": "global"})

    # -------------------------------------------------------------- endings
    def _end(self, state: MissionState, reason: str, x: Inputs) -> None:
        self.record.end(state, reason, x.t)

    def hold_command(self, x: Inputs) -> Command | None:
        """Station keeping where the vehicle is (the pose captured the first time it is asked for)."""
        if self.hold is None:
            if x.nav is None:
                return None
            self.hold = StationKeeping()
            self.hold.start(x)
        return self.hold.update(x)[0]


# ------------------------------------------------------------------ the whole of Frigg's decision


class Frigg:
    """Deliberative supervision, then the reactive layer, then the control execution layer (thesis 5.1):
    the reactive command has priority, and its triggers go back to the supervision."""

    def __init__(
        self,
        sup: Supervisor,
        reactive: ReactiveLayerLike | None = None,
        execute: Callable[[Command | None, Reaction | None], Command | None] | None = None,
    ) -> None:
        self.sup, self.reactive, self.execute = sup, reactive, execute
        self.last_t: float | None = None
        #: The reactive layer's alarms (the feed lost): only their edges become events.
        self.alarms = AlarmLatch()

    def step(
        self, x: Inputs, detections: Sequence[TargetDetection] = (), tension_alarm: bool = False
    ) -> tuple[Command | None, list[FriggEvent]]:
        cmd, events = self.sup.step(x, detections)
        if self.reactive is None:
            return cmd, events
        a = self.sup.active_action  # once for both (Supervisor.leg_start, .uses_path_planning)
        ri = ReactiveInputs(
            x.t,
            x.nav,
            x.obstacle,
            tension_alarm,
            cmd,
            a.leg_start if a is not None else None,
            a is not None and a.uses_path_planning,
            feed_age_s=x.feed_age_s,
            feed_peer_lost=x.feed_peer_lost,
        )
        reaction, revents = self.reactive.update(ri)
        events += self._alarm_edges(x)
        for e in revents:
            events.append(FriggEvent(e.kind, e.t, e.message, {"behaviour": e.behaviour, "layer": "reactive"}))
            action = reactive_action(e.behaviour)
            if action and e.kind in ("behaviour_started", "behaviour_finished"):
                # The thesis counts reactive behaviours among the executed actions (figs 7.3, 7.5): record them so.
                kind = "action_started" if e.kind == "behaviour_started" else "action_finished"
                events.append(FriggEvent(kind, e.t, e.message, {"action": action, "layer": "reactive"}))
        if reaction is not None and reaction.trigger:
            self.sup.on_reaction(reaction, x)
            events += self.sup.record.take_events()
        out = self.execute(cmd, reaction) if self.execute is not None else cmd
        if self.sup.state in ("completed", "failed") and out is not None and out.layer == "deliberative":
            out = self.sup.hold_command(x)
        if out is not None and out.layer == "reactive" and self.last_t is not None:
            act = self.sup.active_action  # looked up only when a reactive command overrides it
            if act is not None:
                act.pause(x.t - self.last_t)  # the overridden action is not acting: its clock stops, whatever it is
        self.last_t = x.t
        return out, events

    def _alarm_edges(self, x: Inputs) -> list[FriggEvent]:
        """The reactive layer's alarms that were raised or cleared this step, as alarm events."""
        alarms: Callable[[], dict[str, tuple[str, str]]] | None = getattr(self.reactive, "alarms", None)
        now = alarms() if alarms is not None else {}
        if not now and not self.alarms.active:  # none raised, none to clear: most steps
            return []
        out = []
        for ch in self.alarms.update({k: m for k, (m, _) in now.items()}):
            raised = ch.edge is AlarmEdge.RAISED
            action = now[ch.code][1] if raised else "resumed"
            after = x.feed_age_s if raised and ch.code == FEED_LOST_KEY else None
            text = ch.message if raised else f"cleared: {ch.message}"
            out.append(FriggEvent(ch.edge.value, x.t, text, alarm_data(ch, action=action, detected_after_s=after)))
        return out


class ReactiveLayerLike(Protocol):
    """What Frigg needs of the reactive layer (reactive.ReactiveLayer; a test may stand in for it)."""

    def update(self, x: ReactiveInputs) -> tuple[Reaction | None, list[ReactiveEvent]]: ...


def reactive_action(behaviour: str) -> str:
    """The action name a reactive behaviour executes under (CableTension, ObstacleAvoidance), '' if none."""
    cls = BEHAVIOURS.get(behaviour)
    return cls.action if cls is not None else ""
