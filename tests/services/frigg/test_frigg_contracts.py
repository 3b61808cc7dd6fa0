"""Frigg's contracts (issue 12): the action base class and its clock, the reactive behaviour base class, the
shared point and obstacle types, Command as the step-free part of Setpoint, and the supervisor's split."""

from __future__ import annotations

import dataclasses
import math

import pytest

from common.geometry import Obstacle
from common.messages import NavEstimate, Setpoint
from common.scenario import MappingOperation, SamplingOperation, load_scenario
from services.frigg_autonomy import goals, policy, record
from services.frigg_autonomy import supervisor as sv
from services.frigg_autonomy.action import Action, ActionStatus, Inputs, nominal_timeout
from services.frigg_autonomy.commands import STAMP_FIELDS, Command
from services.frigg_autonomy.local_ops import MappingRun, OpRecord, SamplingRun
from services.frigg_autonomy.mission import Descent, Launch, Operation, StationKeeping, Transit
from services.frigg_autonomy.reactive import (
    BEHAVIOURS,
    Behaviour,
    Reaction,
    ReactiveEvent,
    ReactiveInputs,
    ReactiveLayer,
    control_execution,
)
from services.frigg_autonomy.supervisor import Frigg, Supervisor
from tests.conftest import TRANSIT_DEMO

SC = load_scenario(TRANSIT_DEMO)
SITE = SC.mission.operation_site


def nav(n: float, e: float, d: float) -> NavEstimate:
    return NavEstimate(step=0, t_s=0, north=n, east=e, depth=d, heading=0, u=0, v=0, w=0, r=0, quality=1)


def x(t: float, p: tuple[float, float, float]) -> Inputs:
    return Inputs(t=t, nav=nav(*p), obstacle=None, nav_fresh=True, feed_fresh=True)


# ---------------------------------------------------------------- the action contract


class _Walk(Action):
    """A minimal action: runs until ``done_at``, with a 10 s time-out."""

    name = "Walk"

    def __init__(self, done_at: float) -> None:
        self.done_at = done_at

    def on_start(self, x: Inputs) -> None:
        self.timeout_s = 10.0

    def act(self, x: Inputs) -> tuple[Command, ActionStatus]:
        done = x.t >= self.done_at
        return Command(self.name, 0, 0, 0, 0), ActionStatus.FINISHED if done else ActionStatus.RUNNING


def test_action_status_is_a_string_enum():
    assert [s.value for s in ActionStatus] == ["running", "finished", "failed"]
    assert ActionStatus.FAILED == "failed" and f"{ActionStatus.RUNNING}" == "running"


def test_the_base_class_owns_the_time_out_and_its_pause():
    a = _Walk(done_at=math.inf)
    a.start(x(100.0, (0, 0, 0)))
    assert a.update(x(109.0, (0, 0, 0)))[1] is ActionStatus.RUNNING
    a.pause(5.0)  # the reactive layer drove for 5 s: the deadline moves by as much
    assert a.deadline == 115.0 and a.update(x(114.0, (0, 0, 0)))[1] is ActionStatus.RUNNING
    _, st = a.update(x(115.5, (0, 0, 0)))
    assert st is ActionStatus.FAILED and a.status is st and a.failure == "Walk timed out after 10 s"
    late = _Walk(done_at=50.0)  # finishing in the step it would time out in wins
    late.start(x(0.0, (0, 0, 0)))
    assert late.update(x(50.0, (0, 0, 0)))[1] is ActionStatus.FINISHED and late.failure == ""


def test_the_base_class_declares_what_the_supervision_reads():
    a = _Walk(done_at=0.0)
    assert a.leg_start is None and a.uses_path_planning is False and a.failure == "" and a.status is None
    assert a.skip_waypoint() is False and a.move_waypoint(1.0, 2.0) is False
    assert a.add_obstacle(Obstacle(0, 0, 0, 1), x(0, (0, 0, 0))) is True
    assert a.timeout_s == math.inf  # until started: never times out
    spec = SamplingOperation.model_validate({"sampling": {"center": [20, 0, 15], "radius": 2}})
    sampling = SamplingRun(OpRecord(0, "sample0", "sampling", spec), [], lambda *a: None, [])  # type: ignore[arg-type]
    for act in (Launch(), Descent(5.0), Transit(1, 2, 3), Operation(), StationKeeping(), sampling):
        assert isinstance(act, Action)
    assert sampling.uses_path_planning and not Transit(1, 2, 3).uses_path_planning


def test_every_action_times_out_from_its_nominal_duration():
    tr = Transit(30, 0, 5)
    tr.start(x(0, (0, 0, 5)))
    assert tr.timeout_s == nominal_timeout(30.0, 0.3) == 3.0 * 30.0 / 0.3 + 60.0
    spec = MappingOperation.model_validate({"mapping": {"waypoints": [[0, 0, 5], [30, 0, 5]]}})
    m = MappingRun(OpRecord(0, "map0", "mapping", spec))
    m.start(x(0, (0, 0, 5)))
    assert m.timeout_s == nominal_timeout(30.0, 0.3)
    la = Launch()
    la.start(x(0, (0, 0, 5)))
    assert la.timeout_s == 120.0  # the self-check's own limit: it has no distance to scale by


def test_mapping_and_sampling_clocks_pause_like_the_global_actions():
    """Issue 12's latent bug: only Launch, Descent and Transit used to pause; Mapping and Sampling timed out
    while the reactive layer drove."""
    spec = MappingOperation.model_validate({"mapping": {"waypoints": [[0, 0, 5], [30, 0, 5]]}})
    m = MappingRun(OpRecord(0, "map0", "mapping", spec))
    m.start(x(0, (0, 0, 5)))
    m.pause(10_000)
    assert m.update(x(10_000, (0, 0, 5)))[1] is ActionStatus.RUNNING
    assert m.update(x(10_000 + m.timeout_s + 1, (0, 0, 5)))[1] is ActionStatus.FAILED
    assert "timed out" in m.failure
    sspec = SamplingOperation.model_validate({"sampling": {"center": [20, 0, 5], "radius": 2}})
    s = SamplingRun(OpRecord(1, "sample1", "sampling", sspec), [], lambda *a: None, [])  # type: ignore[arg-type]
    s.start(x(0, (20, 10, 5)))
    s.pause(10_000)
    s.leg.follow = None
    s.leg.plan = lambda *a: False  # type: ignore[method-assign]  # no path yet: it keeps trying
    assert s.timed_out(x(10_000, (20, 10, 5))) is False and s.timed_out(x(10_000 + s.timeout_s + 1, (0, 0, 5)))


def _mission_with_mapping() -> Supervisor:
    wps = [[SITE.north, SITE.east + 5, SITE.depth], [SITE.north + 5, SITE.east + 5, SITE.depth]]
    spec = MappingOperation.model_validate({"mapping": {"waypoints": wps}})
    return Supervisor(SC.model_copy(update={"mission": SC.mission.model_copy(update={"operations": [spec]})}))


class _TakeOverDuring:
    """A reactive layer that holds the vehicle for good once the supervisor runs ``action``."""

    def __init__(self, sup: Supervisor, action: str) -> None:
        self.sup, self.action, self.since = sup, action, None

    def update(self, ri: ReactiveInputs) -> tuple[Reaction | None, list[ReactiveEvent]]:
        if self.since is None and self.sup.action_name != self.action:
            return None, []
        if self.since is None:
            self.since = ri.t
        assert ri.nav is not None
        p = ri.nav
        cmd = Command("CableTension", p.north, p.east, p.depth, 0.0, layer="reactive", behaviour="cable_tension")
        return Reaction(cmd, None, "holding"), []


def test_a_reactive_takeover_during_mapping_no_longer_times_mapping_out():
    sup = _mission_with_mapping()
    frigg = Frigg(sup, _TakeOverDuring(sup, "Mapping"), control_execution)
    pos, t, failed = (SC.vehicle.start.north, SC.vehicle.start.east, SC.vehicle.start.depth), 0.0, []
    for _ in range(6000):
        t += 0.1 if frigg.reactive.since is None else 1.0  # type: ignore[union-attr]
        cmd, ev = frigg.step(x(t, pos))
        failed += [e for e in ev if e.kind == "action_failed"]
        if cmd is not None:
            pos = (cmd.north, cmd.east, cmd.depth)
        if frigg.reactive.since is not None and t - frigg.reactive.since > 2000:  # type: ignore[union-attr]
            break
    mapping = sup.active_action
    assert isinstance(mapping, MappingRun) and mapping.timeout_s < 300  # it would have timed out 10x over
    assert mapping.paused_s > 1900 and mapping.status is ActionStatus.RUNNING
    assert failed == [] and sup.state == "running"


# ---------------------------------------------------------------- the behaviour contract


class _Blink(Behaviour):
    """Reacts while ``on``; its phase follows it."""

    name, priority, action = "blink", 7, "Blink"

    def __init__(self) -> None:
        super().__init__()
        self.on, self.boom = False, False

    @property
    def phase(self) -> str | None:
        return "on" if self.on else "off"

    def react(self, x: ReactiveInputs) -> Reaction | None:
        if self.boom:
            raise RuntimeError("sensor went away")
        if not self.on:
            self.note = "switched off"
            return None
        return Reaction(None, None, "blinking")


def _ri(t: float) -> ReactiveInputs:
    return ReactiveInputs(t, nav(0, 0, 0), None, False, None, None, False)


def test_the_behaviour_base_class_owns_the_started_finished_and_phase_events():
    b = _Blink()
    assert b.tick(_ri(0.0)) == (None, [])
    b.on = True
    r, ev = b.tick(_ri(1.0))
    assert r is not None and b.active()
    assert [(e.kind, e.message) for e in ev] == [("behaviour_started", "blinking"), ("phase_changed", "off -> on")]
    assert b.tick(_ri(2.0))[1] == []
    b.on = False
    _, ev = b.tick(_ri(3.0))
    assert [(e.kind, e.message) for e in ev] == [("behaviour_finished", "switched off"), ("phase_changed", "on -> off")]
    b.boom = True
    r, ev = b.tick(_ri(4.0))
    assert r is None and [(e.kind, e.message) for e in ev] == [("error", "RuntimeError: sensor went away")]


def test_the_behaviour_base_class_declares_what_the_layer_and_supervision_read():
    class Quiet(Behaviour):
        name, priority = "quiet", 1

        def react(self, x: ReactiveInputs) -> Reaction | None:
            return None

    q = Quiet()
    assert q.phase is None and q.handed_over is False and q.note == "" and q.action == "" and not q.active()
    q.suppressed(_ri(0.0), "someone")  # a no-op by default
    assert not ReactiveLayer([q]).manual_control
    assert {n: c.action for n, c in BEHAVIOURS.items()} == {
        "cable_tension": "CableTension",
        "feed_loss": "",  # station keeping, not one of the thesis's executed actions
        "obstacle_avoidance": "ObstacleAvoidance",
        "drift_of_position": "",
    }
    assert all(issubclass(c, Behaviour) for c in BEHAVIOURS.values())
    assert sv.reactive_action("obstacle_avoidance") == "ObstacleAvoidance" and sv.reactive_action("nope") == ""


# ---------------------------------------------------------------- the shared types


def test_one_obstacle_type_with_radius_and_clearance():
    o = Obstacle(10.0, 0.0, 5.0, 2.0, id=3)
    assert o.radius == 1.0 and o.point == (10.0, 0.0, 5.0)
    assert o.clearance((13.0, 0.0, 5.0)) == 2.0 and o.clearance((10.0, 0.0, 5.0)) == -1.0
    assert o.horizontal_clearance(10.0, 4.0) == 3.0
    assert o.grown(0.5) == Obstacle(10.0, 0.0, 5.0, 3.0) and o.grown(0.5).id == 3
    assert o == Obstacle(10.0, 0.0, 5.0, 2.0)  # the id is for the record, not the geometry
    assert len({o, Obstacle(10.0, 0.0, 5.0, 2.0)}) == 1
    assert o.same_as(Obstacle(10.5, 0.0, 5.0, 2.4), 1.0) and not o.same_as(Obstacle(12.0, 0.0, 5.0, 2.0), 1.0)


def test_command_is_the_step_free_part_of_setpoint():
    cmd = Command("Transit", 1.0, 2.0, 3.0, 0.5, surge=0.3, layer="reactive", behaviour="x")
    sp = cmd.to_setpoint(7, 0.7)
    assert sp == Setpoint(step=7, t_s=0.7, **cmd.__dict__)  # the call the service has always made
    assert [f.name for f in dataclasses.fields(Command)] == [n for n in Setpoint.model_fields if n not in STAMP_FIELDS]


# ---------------------------------------------------------------- the supervisor's split


def test_the_supervisor_re_exports_its_parts_and_keeps_what_the_service_reads():
    assert sv.GoalRequest is goals.GoalRequest and sv.parse_goal_request is goals.parse_goal_request
    assert sv.apply_goal_request is goals.apply_goal_request and sv.FriggEvent is record.FriggEvent
    assert sv.MODES is policy.MODES and sv.CONCURRENT_SWAP_STEPS == policy.CONCURRENT_SWAP_STEPS
    sup = Supervisor(SC)
    assert (sup.state, sup.end_state, sup.reason, sup.replans) == ("waiting", None, "", 0)
    assert (sup.action_name, sup.plan_names, sup.plan_index) == ("StationKeeping", [], 0)
    _, ev = sup.step(x(0.1, (SC.vehicle.start.north, SC.vehicle.start.east, SC.vehicle.start.depth)))
    assert sup.state == "running" and sup.action_name == "Launch" and sup.plan_names[0] == "Launch"
    assert {"kind", "t", "message", "data"} <= {f.name for f in dataclasses.fields(ev[0])}
    with pytest.raises(ValueError, match="unknown supervision mode"):
        Supervisor(SC.model_copy(update={"mission": SC.mission.model_copy(update={"supervision": "run_fast"})}))


def test_the_replanning_policy_holds_off_advisory_triggers_only():
    r = policy.Replanning("run_lookahead")
    r.queue(policy.Trigger("drift", "3 m"))
    r.queue(policy.Trigger("goal_change"))
    todo, want = r.take(10.0)
    assert [t.name for t in todo] == ["drift", "goal_change"] and want == "drift"
    r.queue(policy.Trigger("drift"))
    r.queue(policy.Trigger("goal_change"))
    assert r.take(12.0)[1] == "goal_change"  # drift again within the hold-off: only the failure counts
    assert [r.failed("Transit") for _ in range(3)] == [False, False, True]
