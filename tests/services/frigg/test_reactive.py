"""Frigg's reactive layer (thesis 5.3) and control execution (5.4): geometry against hand-worked numbers,
each behaviour's sequence, subsumption, and the registry."""

from __future__ import annotations

import dataclasses
import math

import pytest

from common.geometry import Vec3
from common.mathutil import cross_track_distance, point_segment_distance3
from common.messages import NavEstimate, ObstacleReport
from services.frigg_autonomy.commands import Command
from services.frigg_autonomy.reactive import (
    BEHAVIOURS,
    Behaviour,
    CableTension,
    DriftOfPosition,
    ObstacleAvoidance,
    Reaction,
    ReactiveInputs,
    ReactiveLayer,
    ReactiveParams,
    avoidance_waypoint,
    build_behaviours,
    control_execution,
    danger_radius,
    escape_point,
    relocate_waypoint,
)

#: the thesis's bare construction (leg to the tangent point of R itself), for the hand-worked numbers
TANGENT = ReactiveParams(leg_factor=1.0, aim_margin_m=0.0)


def nav(p: Vec3, psi: float = 0.0, t: float = 0.0) -> NavEstimate:
    return NavEstimate(step=0, t_s=t, north=p[0], east=p[1], depth=p[2], heading=psi, u=0, v=0, w=0, r=0, quality=1.0)


def report(o: tuple[float, float, float, float] | None) -> ObstacleReport:
    if o is None:
        return ObstacleReport(step=0, t_s=0, detected=False)
    return ObstacleReport(step=0, t_s=0, detected=True, north=o[0], east=o[1], depth=o[2], diameter=o[3])


def transit(target: Vec3, heading: float = 0.0) -> Command:
    return Command("Transit", *target, heading, surge=0.3)


def inputs(
    t: float,
    p: Vec3 | None,
    *,
    obstacle: tuple[float, float, float, float] | None = None,
    alarm: bool = False,
    target: Vec3 | None = None,
    leg_start: Vec3 | None = None,
    path_planning: bool = False,
    psi: float = 0.0,
) -> ReactiveInputs:
    return ReactiveInputs(
        t=t,
        nav=nav(p, psi, t) if p is not None else None,
        obstacle=report(obstacle),
        tension_alarm=alarm,
        deliberative=transit(target) if target is not None else None,
        leg_start=leg_start,
        uses_path_planning=path_planning,
    )


def feed(p: Vec3, obstacles: list[tuple[float, float, float, float]], rng: float = 5.0):
    """The VSLAM feed's contract (paper eq. 4): the nearest obstacle within 5 m, else nothing."""
    near = [(math.dist(p, o[:3]), o) for o in obstacles if math.dist(p, o[:3]) <= rng]
    return min(near)[1] if near else None


def move(p: Vec3, cmd: Command | None, dt: float) -> Vec3:
    """Kinematic vehicle: straight at the commanded speed to the commanded point (a hold stays put)."""
    if cmd is None:
        return p
    speed, to = max(cmd.surge, cmd.heave), (cmd.north, cmd.east, cmd.depth)
    d = math.dist(p, to)
    if speed == 0.0 or d < 1e-12:
        return p
    k = min(1.0, speed * dt / d)
    return (p[0] + k * (to[0] - p[0]), p[1] + k * (to[1] - p[1]), p[2] + k * (to[2] - p[2]))


# ---------------------------------------------------------------- geometry, hand-worked


def test_danger_radius_is_eq_5_1():
    assert danger_radius(2.0, 2.0) == 3.0
    assert danger_radius(1.0, 2.0) == 2.5
    with pytest.raises(ValueError, match="diameter"):
        danger_radius(-1.0, 2.0)


def test_avoidance_waypoint_dead_ahead_3_4_5_triangle():
    # S = 5, R = 2/2 + 2 = 3: sin(alpha) = 0.6, alpha = 36.87 deg, L = 4. Obstacle dead ahead (psi = beta):
    # "otherwise" -> psi_new = beta + alpha, waypoint 4 * (cos, sin)(36.87 deg) = (3.2, 2.4).
    p = avoidance_waypoint((0.0, 0.0, 10.0), (5.0, 0.0, 10.0), 2.0, course=0.0, e=2.0)
    assert p.radius == 3.0 and p.distance == 5.0
    assert math.degrees(p.alpha) == pytest.approx(36.8699, abs=1e-4)
    assert p.side == 1 and p.length == pytest.approx(4.0)
    assert (p.north, p.east, p.depth) == pytest.approx((3.2, 2.4, 10.0))
    # the leg ends on the danger circle: tangent, never inside
    assert math.dist((p.north, p.east), (5.0, 0.0)) == pytest.approx(3.0)


def test_avoidance_waypoint_turns_away_from_an_obstacle_to_starboard():
    # Obstacle at (3, 4): beta = 53.13 deg, S = 5; course 45 deg < beta -> psi_new = beta - alpha = 16.26 deg.
    # cos/sin(16.26 deg) = 0.96/0.28 -> waypoint (3.84, 1.12).
    p = avoidance_waypoint((0.0, 0.0, 5.0), (3.0, 4.0, 5.0), 2.0, course=math.radians(45.0))
    assert p.side == -1
    assert math.degrees(p.heading) == pytest.approx(16.2602, abs=1e-4)
    assert (p.north, p.east) == pytest.approx((3.84, 1.12))
    assert math.dist((p.north, p.east), (3.0, 4.0)) == pytest.approx(3.0)


def test_avoidance_waypoint_compares_angles_across_plus_minus_pi():
    # Obstacle due south (beta = -pi after wrapping), course 174 deg: the obstacle is 6 deg to starboard, so
    # psi_new = 180 - 36.87 = 143.13 deg and the waypoint is (-3.2, +2.4). A raw "psi < beta" (3.04 < -3.14)
    # would turn the wrong way, to (-3.2, -2.4).
    p = avoidance_waypoint((0.0, 0.0, 0.0), (-5.0, 0.0, 0.0), 2.0, course=math.radians(174.0))
    assert p.side == -1
    assert (p.north, p.east) == pytest.approx((-3.2, 2.4))


def test_avoidance_waypoint_minimum_leg_and_inside_region():
    p = avoidance_waypoint((0.0, 0.0, 0.0), (3.001, 0.0, 0.0), 2.0, course=0.0, min_leg=1.0)
    assert p.length == 1.0  # tangent length ~0.08 m: lengthened so the next leg makes progress
    with pytest.raises(ValueError, match="inside the danger region"):
        avoidance_waypoint((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), 2.0, course=0.0)


def test_cross_track_distance_is_eqs_5_4_to_5_6():
    # ab = 10, as = 5, bs = sqrt(45): cos A = (100 + 25 - 45) / (2 * 5 * 10) = 0.8, d = 5 * 0.6 = 3
    assert cross_track_distance((0, 0, 0), (10, 0, 0), (4, 3, 0)) == pytest.approx(3.0)
    # behind the leg start: cos A = (100 + 25 - 205) / 100 = -0.8, still d = 3 (distance to the line)
    assert cross_track_distance((0, 0, 0), (10, 0, 0), (-4, 3, 0)) == pytest.approx(3.0)
    assert cross_track_distance((1, 1, 1), (1, 1, 1), (1, 4, 5)) == pytest.approx(5.0)  # zero-length leg
    assert point_segment_distance3((5, 1, 0), (0, 0, 0), (10, 0, 0)) == pytest.approx(1.0)


def test_relocated_and_escape_points_sit_just_outside_the_danger_region():
    assert relocate_waypoint((6.0, 1.0, 10.0), (5.0, 0.0, 10.0), 3.0, 0.5, (0.0, 0.0, 10.0)) == pytest.approx(
        (5.0 + 3.5 / math.sqrt(2), 3.5 / math.sqrt(2), 10.0)
    )
    assert escape_point((4.0, 0.0, 7.0), (5.0, 0.0, 10.0), 3.0, 0.5, 0.0) == pytest.approx((1.5, 0.0, 7.0))


# ---------------------------------------------------------------- obstacle avoidance


def test_obstacle_avoidance_steers_round_and_the_deliberative_action_resumes():
    layer = ReactiveLayer(build_behaviours(["obstacle_avoidance"]))
    obstacles = [(7.0, 0.5, 10.0, 2.0)]
    start, target = (0.0, 0.0, 10.0), (20.0, 0.0, 10.0)
    p, drivers, kinds, worst = start, [], [], math.inf
    for k in range(400):
        x = inputs(float(k), p, obstacle=feed(p, obstacles), target=target, leg_start=start)
        reaction, events = layer.update(x)
        cmd = control_execution(x.deliberative, reaction)
        assert cmd is not None
        drivers.append(cmd.behaviour or cmd.layer)
        kinds += [e.kind for e in events]
        if cmd.layer == "reactive":
            assert (cmd.behaviour, cmd.surge, cmd.heave) == ("obstacle_avoidance", 0.1, 0.1)
        p = move(p, cmd, 1.0)
        worst = min(worst, math.dist(p, obstacles[0][:3]))
        if math.dist(p, target) < 0.5:
            break
    assert math.dist(p, target) < 0.5  # the mission's waypoint was reached
    assert worst >= 3.0 - 1e-3  # never inside R = D/2 + e
    # deliberative, then reactive, then deliberative again: one avoidance episode, released when clear
    runs = [d for i, d in enumerate(drivers) if i == 0 or d != drivers[i - 1]]
    assert runs == ["deliberative", "obstacle_avoidance", "deliberative"]
    assert kinds.count("behaviour_started") == 1 and kinds.count("behaviour_finished") == 1


def test_the_same_obstacle_seen_again_does_not_move_the_waypoint():
    oa = ObstacleAvoidance(TANGENT)
    first = oa.update(inputs(0, (0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10)))
    assert first is not None and first.command is not None
    assert (first.command.north, first.command.east) == pytest.approx((3.2, 2.4))
    # the feed keeps reporting it, with VSLAM jitter, while the vehicle moves along the leg
    for k, (p, o) in enumerate([((0.4, 0.3, 10), (5.2, 0.1, 10, 2.1)), ((0.8, 0.6, 10), (4.8, -0.2, 10, 1.9))]):
        r = oa.update(inputs(k + 1, p, obstacle=o, target=(20, 0, 10)))
        assert r is not None and r.command == first.command
    assert oa.legs == 1


def test_a_new_nearer_obstacle_while_avoiding_re_aims():
    oa = ObstacleAvoidance(TANGENT)
    oa.update(inputs(0, (0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10)))  # waypoint (3.2, 2.4)
    # Half-way along the leg, at (1.6, 1.2) heading 36.87 deg, obstacle B at (4.4, 3.3), D = 0.2: R = 2.1,
    # S = 3.5 (A is 3.61 away), so sin(alpha) = 0.6, psi_new = 2 * 36.87 = 73.74 deg (cos 0.28, sin 0.96),
    # L = sqrt(3.5^2 - 2.1^2) = 2.8 -> waypoint (1.6 + 0.784, 1.2 + 2.688).
    r = oa.update(inputs(1, (1.6, 1.2, 10), obstacle=(4.4, 3.3, 10, 0.2), target=(20, 0, 10)))
    assert r is not None and r.command is not None and "re-aimed" in r.message
    assert (r.command.north, r.command.east) == pytest.approx((2.384, 3.888))
    assert math.degrees(r.command.heading) == pytest.approx(73.7398, abs=1e-3)
    # A reported again: farther than B now, so it does not take over
    again = oa.update(inputs(2, (1.6, 1.2, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10)))
    assert again is not None and again.command == r.command


def test_no_avoidance_for_an_obstacle_off_the_path():
    oa = ObstacleAvoidance(ReactiveParams())
    # 4 m to the side of a northward leg: the path passes 4 m > R = 3 from it
    assert oa.update(inputs(0, (0, 0, 10), obstacle=(3, 4, 10, 2), target=(20, 0, 10))) is None
    assert not oa.active()


def test_a_waypoint_inside_the_danger_region_is_reported_and_never_chased():
    layer = ReactiveLayer(build_behaviours(["obstacle_avoidance"]))
    obstacles = [(9.0, 0.0, 10.0, 2.0)]
    p, target = (0.0, 0.0, 10.0), (10.0, 0.0, 10.0)  # 1 m from the obstacle's centre, R = 3
    triggers: list[Reaction] = []
    for k in range(60):
        reaction, _ = layer.update(inputs(float(k), p, obstacle=feed(p, obstacles), target=target))
        if reaction is not None and reaction.trigger:
            triggers.append(reaction)
        p = move(p, control_execution(transit(target), reaction), 1.0)
    assert [r.trigger for r in triggers] == ["waypoint_in_obstacle"]  # once, not every step
    assert triggers[0].waypoint == pytest.approx((12.5, 0.0, 10.0))  # moved out to R + 0.5 through it
    assert p[0] == pytest.approx(4.2)  # held where the obstacle was first seen (4.8 m away), not circling
    # the supervision takes the suggested waypoint: the obstacle is then avoided and the waypoint reached
    target = triggers[0].waypoint
    for k in range(60, 600):
        reaction, _ = layer.update(inputs(float(k), p, obstacle=feed(p, obstacles), target=target))
        assert reaction is None or reaction.trigger is None
        p = move(p, control_execution(transit(target), reaction), 1.0)
        assert math.dist(p, obstacles[0][:3]) >= 3.0 - 1e-3
        if math.dist(p, target) < 0.5:
            break
    assert math.dist(p, target) < 0.5


def test_circling_without_clearing_gives_up_instead_of_looping():
    oa = ObstacleAvoidance(ReactiveParams(max_sweep_rad=0.3))
    o, target = (5.0, 0.0, 10.0, 2.0), (20.0, 0.0, 10.0)
    p: Vec3 = (0.0, 0.0, 10.0)
    seen: list[str | None] = []
    for k in range(200):
        r = oa.update(inputs(float(k), p, obstacle=o, target=target))
        seen.append(r.trigger if r else None)
        p = move(p, r.command if r else transit(target), 1.0)
    assert seen.count("waypoint_in_obstacle") == 1
    assert oa.mode == "holding"


def test_path_planning_actions_replan_instead_of_steering():
    oa = ObstacleAvoidance(ReactiveParams())
    r = oa.update(inputs(0, (0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10), path_planning=True))
    assert r is not None and r.trigger == "obstacle_on_path" and r.command is None
    # the same obstacle again (jitter included): nothing new to tell the planner
    assert (
        oa.update(inputs(1, (0.1, 0, 10), obstacle=(5.3, 0.1, 10, 2), target=(20, 0, 10), path_planning=True)) is None
    )
    r2 = oa.update(inputs(2, (0.2, 0, 10), obstacle=(3, -4, 10, 1), target=(20, 0, 10), path_planning=True))
    assert r2 is not None and r2.trigger == "obstacle_on_path"
    # inside the danger region: immediate danger, escape straight out even under path planning
    r3 = oa.update(inputs(3, (3.0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10), path_planning=True))
    assert r3 is not None and r3.command is not None and r3.trigger is None
    assert (r3.command.north, r3.command.east, r3.command.surge) == pytest.approx((1.5, 0.0, 0.1))


# ---------------------------------------------------------------- cable tension


def run_tension(alarm_from: float, alarm_until: float = math.inf, until: float = 900.0):
    """Transit north at 0.3 m/s; the alarm is on in [alarm_from, alarm_until)."""
    layer = ReactiveLayer()
    start, target = (0.0, 0.0, 10.0), (500.0, 0.0, 10.0)
    p, rows = start, []
    for k in range(int(until)):
        t = float(k)
        x = inputs(t, p, alarm=alarm_from <= t < alarm_until, target=target, leg_start=start)
        reaction, events = layer.update(x)
        cmd = control_execution(x.deliberative, reaction)
        rows.append((t, p, cmd, reaction, events))
        p = move(p, cmd, 1.0)
    return layer, rows


def test_cable_tension_confirms_backtracks_100_s_then_hands_over():
    layer, rows = run_tension(160.0)
    ct = layer.behaviours[0]
    assert isinstance(ct, CableTension)
    # breadcrumbs every 10 s, the last 10: t = 60 ... 150 s, i.e. north 18 ... 45 m
    assert [c[0] for c in ct.crumbs] == pytest.approx([0.3 * t for t in range(60, 160, 10)])
    by_t = {r[0]: r for r in rows}
    for t in range(160, 165):  # 5 s of station keeping where the alarm came (north 48 m)
        cmd = by_t[t][2]
        assert (cmd.layer, cmd.behaviour, cmd.surge) == ("reactive", "cable_tension", 0.0)
        assert cmd.north == pytest.approx(48.0)
    assert by_t[165][2].north == pytest.approx(45.0) and by_t[165][2].surge == 0.1  # newest breadcrumb first
    targets = []
    for _, _, cmd, _, _ in rows[165:]:
        if cmd.surge > 0 and (not targets or targets[-1] != cmd.north):
            targets.append(cmd.north)
    assert targets == pytest.approx([0.3 * t for t in range(150, 50, -10)])  # newest first, back 100 s
    triggers = [(r[0], r[3].trigger) for r in rows if r[3] is not None and r[3].trigger]
    assert [tr for _, tr in triggers] == ["manual_control"]
    assert layer.manual_control
    final = rows[-1][2]
    assert final.behaviour == "cable_tension" and final.surge == 0.0 and final.north == pytest.approx(18.0, abs=0.5)
    phases = [e.message for r in rows for e in r[4] if e.kind == "phase_changed"]
    assert phases == ["idle -> confirming", "confirming -> backtracking", "backtracking -> holding"]


def test_a_tension_alarm_that_clears_within_5_s_is_a_false_alarm():
    layer, rows = run_tension(50.0, 53.0, until=80.0)
    drivers = [r[2].layer for r in rows]
    assert drivers[50:53] == ["reactive"] * 3 and drivers[53] == "deliberative"
    events = [e for r in rows for e in r[4]]
    assert any(e.kind == "behaviour_finished" and "false alarm" in e.message for e in events)
    assert not layer.manual_control and not any("backtracking" in e.message for e in events)
    assert rows[-1][1][0] > rows[53][1][0]  # the transit carried on


# ---------------------------------------------------------------- drift of position


def test_drift_triggers_a_replan_once_per_excursion():
    d = DriftOfPosition(ReactiveParams(drift_threshold_m=2.0, drift_rearm_m=1.0))
    a, b = (0.0, 0.0, 10.0), (20.0, 0.0, 10.0)

    def at(t: float, p: Vec3, leg_start: Vec3 = a) -> str | None:
        r = d.update(inputs(t, p, target=b, leg_start=leg_start))
        assert r is None or r.command is None  # drift never steers
        return r.trigger if r else None

    assert at(0, (5, 1.9, 10)) is None
    assert at(1, (5, 2.5, 10)) == "drift" and d.distance == pytest.approx(2.5)
    assert at(2, (6, 2.6, 10)) is None  # same excursion
    assert at(3, (7, 1.5, 10)) is None  # between re-arm and threshold: still the same excursion
    assert at(4, (7, 0.5, 10)) is None  # back within 1 m: re-armed
    assert at(5, (8, -2.2, 10)) == "drift"
    assert at(6, (8, -2.2, 10), leg_start=(8, -2.2, 10)) is None  # replanned: a new leg from here


def test_drift_is_measured_in_3d_against_the_leg():
    d = DriftOfPosition(ReactiveParams())
    r = d.update(inputs(0, (5, 0, 12.5), target=(20, 0, 10), leg_start=(0, 0, 10)))
    assert r is not None and r.trigger == "drift"


# ---------------------------------------------------------------- subsumption and control execution


def test_cable_tension_beats_an_obstacle_arriving_at_the_same_time():
    layer = ReactiveLayer(params=TANGENT)
    x = inputs(0, (0, 0, 10), obstacle=(5, 0, 10, 2), alarm=True, target=(20, 0, 10), leg_start=(0, 0, 10))
    reaction, events = layer.update(x)
    assert reaction is not None and reaction.command is not None
    assert reaction.command.behaviour == "cable_tension" and reaction.command.surge == 0.0
    assert layer.winner == "cable_tension"
    assert any(e.kind == "suppressed" and e.behaviour == "obstacle_avoidance" for e in events)
    # the avoidance kept its plan while suppressed: when the alarm clears it steers at once
    reaction, _ = layer.update(inputs(1, (0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10)))
    assert reaction is not None and reaction.command is not None
    assert reaction.command.behaviour == "obstacle_avoidance"
    assert (reaction.command.north, reaction.command.east) == pytest.approx((3.2, 2.4))


def test_drift_is_suppressed_while_an_avoidance_steers_and_not_reported_after():
    layer = ReactiveLayer()
    p, start, target = (0.0, 0.0, 10.0), (0.0, 0.0, 10.0), (20.0, 0.0, 10.0)
    triggers = []
    for k in range(300):
        x = inputs(float(k), p, obstacle=feed(p, [(7.0, 0.5, 10.0, 2.0)]), target=target, leg_start=start)
        reaction, _ = layer.update(x)
        if reaction is not None and reaction.trigger:
            triggers.append(reaction.trigger)
        p = move(p, control_execution(x.deliberative, reaction), 1.0)
    assert triggers == []  # the avoidance's deviation (up to ~3 m off the leg) is not drift
    assert math.dist(p, target) < 0.5


def test_the_priority_order_is_data_and_checked():
    layer = ReactiveLayer(build_behaviours(["drift_of_position", "cable_tension", "obstacle_avoidance"]))
    assert [b.name for b in layer.behaviours] == ["cable_tension", "obstacle_avoidance", "drift_of_position"]
    with pytest.raises(ValueError, match="share priority"):
        ReactiveLayer([DriftOfPosition(), _Stub("other", 1)])
    with pytest.raises(ValueError, match="unknown reactive behaviour"):
        build_behaviours(["wall_following"])


class _Stub(Behaviour):
    """A behaviour that always reacts (or raises), for the layer's own tests."""

    def __init__(self, name: str, priority: int, trigger: str | None = None, boom: bool = False) -> None:
        super().__init__()
        self.name, self.priority, self.trigger, self.boom = name, priority, trigger, boom
        self.suppressed_by: list[str] = []

    def react(self, x: ReactiveInputs) -> Reaction | None:
        if self.boom:
            raise RuntimeError("sensor went away")
        return Reaction(Command("Stub", 0, 0, 0, 0, layer="reactive", behaviour=self.name), self.trigger, self.name)

    def suppressed(self, x: ReactiveInputs, by: str) -> None:
        self.suppressed_by.append(by)


def test_the_highest_active_behaviour_wins_and_a_failing_one_is_recorded_not_fatal():
    low, high, broken = _Stub("low", 1, trigger="x"), _Stub("high", 5), _Stub("broken", 9, boom=True)
    layer = ReactiveLayer([low, broken, high])
    reaction, events = layer.update(inputs(0, (0, 0, 0)))
    assert reaction is not None and reaction.message == "high"
    assert low.suppressed_by == ["high"]
    kinds = {(e.kind, e.behaviour) for e in events}
    assert ("error", "broken") in kinds and ("suppressed", "low") in kinds
    _, events = layer.update(inputs(1, (0, 0, 0)))
    # suppression is recorded when it starts, or when it holds back a trigger (low always carries one)
    assert [e.kind for e in events if e.behaviour == "low"] == ["suppressed"]


def test_control_execution_gives_the_reactive_command_priority():
    d = transit((1, 2, 3))
    r = Command("CableTension", 0, 0, 0, 0, layer="reactive", behaviour="cable_tension")
    assert control_execution(d, Reaction(r, None)) is r
    assert control_execution(d, Reaction(None, "drift")) is d  # a request alone does not steer
    assert control_execution(d, None) is d
    assert control_execution(None, None) is None


# ---------------------------------------------------------------- registry and inputs

STIMULI = {
    # name -> inputs that make that behaviour react on its own
    "cable_tension": inputs(0, (0, 0, 10), alarm=True),
    "obstacle_avoidance": inputs(0, (0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10)),
    "drift_of_position": inputs(0, (5, 3, 10), target=(20, 0, 10), leg_start=(0, 0, 10)),
    "feed_loss": dataclasses.replace(inputs(0, (0, 0, 10), target=(20, 0, 10)), feed_age_s=1.5),
}


def test_every_registered_behaviour_is_built_by_name_and_reacts():
    assert set(STIMULI) == set(BEHAVIOURS)  # a new behaviour needs a stimulus here
    for name, make in BEHAVIOURS.items():
        b = make(ReactiveParams())
        assert b.name == name
        quiet = inputs(0, (0, 0, 10), target=(20, 0, 10), leg_start=(0, 0, 10))
        assert b.update(quiet) is None and not b.active()
        r = ReactiveLayer([make(ReactiveParams())]).update(STIMULI[name])[0]
        assert r is not None and (r.command is None or r.command.behaviour == name)
        assert r.command is not None or r.trigger is not None
    prio = sorted(BEHAVIOURS, key=lambda n: -BEHAVIOURS[n](ReactiveParams()).priority)
    # thesis 5.3, with feed loss (issue 13) under the backtrack and over the avoidance that cannot see
    assert prio == ["cable_tension", "feed_loss", "obstacle_avoidance", "drift_of_position"]


def test_bad_parameters_and_inputs_are_named():
    with pytest.raises(ValueError, match="e_m"):
        ReactiveParams(e_m=-1.0)
    with pytest.raises(ValueError, match="breadcrumbs"):
        ReactiveParams(breadcrumbs=0)
    with pytest.raises(ValueError, match="drift_rearm_m"):
        ReactiveParams(drift_threshold_m=1.0, drift_rearm_m=1.5)
    layer = ReactiveLayer()
    bad = nav((0, 0, 10)).model_copy(update={"north": float("nan")})  # an adapter that skipped validation
    x = ReactiveInputs(0.0, bad, None, True, transit((20, 0, 10)), None, False)
    reaction, events = layer.update(x)
    assert [(e.kind, e.message) for e in events if e.kind == "input_rejected"] == [
        ("input_rejected", "nav is not finite: ignored")
    ]
    assert reaction is not None and reaction.command is None  # nothing to hold on to yet, but no crash
    with pytest.raises(ValueError, match=r"ReactiveInputs\.t must be a finite time"):
        layer.update(ReactiveInputs(float("inf"), None, None, False, None, None, False))


def test_an_unreachable_breadcrumb_is_skipped_so_the_hand_over_still_comes():
    ct = CableTension(ReactiveParams(crumb_timeout_factor=1.0, crumb_timeout_slack_s=5.0))
    for t in range(0, 30):  # crumbs at north 0, 10, 20 (t = 0, 10, 20)
        ct.update(inputs(float(t), (float(t), 0.0, 10.0)))
    reactions = [ct.update(inputs(float(t), (30.0, 0.0, 10.0), alarm=True)) for t in range(30, 700)]
    # the vehicle is stuck at north 30 (tether caught): each breadcrumb times out after distance / 0.1 m/s + 5 s,
    # 10, 20 and 30 m away: 105 + 205 + 305 s after the 5 s confirmation
    triggers = [(30 + i, r.trigger) for i, r in enumerate(reactions) if r is not None and r.trigger]
    assert triggers == [(35 + 105 + 205 + 305, "manual_control")]
    assert ct.handed_over and reactions[-1] is not None and reactions[-1].command is not None
    assert (reactions[-1].command.north, reactions[-1].command.surge) == (30.0, 0.0)


# ---------------------------------------------------------------- hysteresis, the thesis's stories, vertical moves


def surface_feed(p: Vec3, obstacles: list[tuple[float, float, float, float]], rng: float = 5.0):
    """The VSLAM feed as the service implements it: the obstacle whose surface is nearest, within 5 m."""
    near = [(math.dist(p, o[:3]) - o[3] / 2, o) for o in obstacles if math.dist(p, o[:3]) - o[3] / 2 <= rng]
    return min(near)[1] if near else None


def laggy_run(start: Vec3, end: Vec3, obstacles, *, tau: float = 4.0, dt: float = 0.5, until: float = 900.0):
    """A vehicle that does not turn on the spot: its velocity follows the commanded one with time constant tau,
    so it overshoots a corner the way Njord's reference model does. Returns (drivers per step, episode log,
    closest centre distance minus R per obstacle, final position)."""
    layer = ReactiveLayer()
    oa = next(b for b in layer.behaviours if isinstance(b, ObstacleAvoidance))
    p, v = start, (0.0, 0.0, 0.0)
    drivers: list[str] = []
    log: list[tuple[str, tuple[float, float] | None]] = []
    worst = [math.inf] * len(obstacles)
    for k in range(int(until / dt)):
        x = inputs(k * dt, p, obstacle=surface_feed(p, obstacles), target=end, leg_start=start)
        reaction, events = layer.update(x)
        for e in events:
            if e.behaviour == "obstacle_avoidance" and e.kind == "phase_changed":
                o = oa.obstacle
                log.append((oa.mode, (o.north, o.east) if o else None))
        cmd = control_execution(transit(end), reaction)
        assert cmd is not None
        drivers.append(cmd.behaviour or cmd.layer)
        speed = max(cmd.surge, cmd.heave)
        to = (cmd.north, cmd.east, cmd.depth)
        d = math.dist(p, to)
        want = tuple(speed * (b - a) / d if d > 0.05 else 0.0 for a, b in zip(p, to, strict=True))
        v = tuple(vi + (wi - vi) * dt / tau for vi, wi in zip(v, want, strict=True))
        p = tuple(pi + vi * dt for pi, vi in zip(p, v, strict=True))  # type: ignore[assignment]
        for i, o in enumerate(obstacles):
            worst[i] = min(worst[i], math.dist(p, o[:3]) - danger_radius(o[3], 2.0))
        if math.dist(p, end) < 0.3:
            break
    return drivers, log, worst, p


TABLE_7_5 = [(14.0, 20.0, 15.0, 2.0), (12.0, 14.0, 15.0, 1.0), (22.0, 12.0, 15.0, 1.0), (26.0, 25.0, 15.0, 2.0)]
"""Thesis table 7.5 relative to (7036900, 570100): obstacles 1-4."""


def test_thesis_7_2_1_story_with_a_vehicle_that_overshoots_corners():
    # The scenario's return Transit: from the chosen operation site (7036898, 570124) to the thesis's end
    # (7036932, 570112), at 15 m. Obstacle 1 is avoided, 2 is met while still avoiding 1 (re-aim), the
    # temporary waypoint is reached and the Transit resumes, then 3 is met and avoided; 4 is never seen.
    drivers, log, worst, p = laggy_run((-2.0, 24.0, 15.0), (32.0, 12.0, 15.0), TABLE_7_5)
    assert math.dist(p, (32.0, 12.0, 15.0)) < 0.3
    o1, o2, o3 = (14.0, 20.0), (12.0, 14.0), (22.0, 12.0)
    assert log == [("avoiding", o1), ("avoiding", o2), ("idle", None), ("avoiding", o3), ("idle", None)]
    # no chatter: two avoidance episodes, each one uninterrupted stretch of reactive control
    runs = [d for i, d in enumerate(drivers) if i == 0 or d != drivers[i - 1]]
    assert runs == ["deliberative", "obstacle_avoidance", "deliberative", "obstacle_avoidance", "deliberative"]
    assert min(worst[:3]) > 0.0  # never inside a danger region R = D/2 + e, despite the overshoot
    assert worst[3] > 5.0 + 1.0 - 3.0  # obstacle 4's surface stays more than 5 m away (R = 3 = D/2 + 2)


def test_a_leg_is_flown_to_its_waypoint_unless_the_path_is_clearly_safe():
    oa = ObstacleAvoidance(ReactiveParams())
    first = oa.update(inputs(0, (0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10)))
    assert first is not None and first.command is not None
    # Defaults: aimed tangent to R + 0.5 = 3.5 (sin alpha = 0.7), L = 2 * sqrt(25 - 12.25) = 7.141 m:
    # waypoint (7.141 cos 44.43 deg, 7.141 * 0.7) = (5.100, 4.999), as far from the obstacle as the vehicle was.
    leg = 2.0 * math.sqrt(12.75)
    assert (first.command.north, first.command.east) == pytest.approx((leg * math.sqrt(0.51), leg * 0.7))
    assert math.dist((first.command.north, first.command.east), (5.0, 0.0)) == pytest.approx(5.0, abs=2e-3)
    # The target moves so that the straight path clears R = 3 (by 0.3 m) but not R + 1: keep flying the leg.
    r = oa.update(inputs(1, (0.5, 0.5, 10), target=(10, 4.27, 10)))
    assert r is not None and r.command == first.command and oa.mode == "avoiding"
    # A target whose path clears the danger region by more than 1 m ends the leg at once.
    assert oa.update(inputs(2, (0.5, 0.5, 10), target=(0.5, 20, 10))) is None and oa.mode == "idle"


def test_at_the_waypoint_a_path_that_only_grazes_the_region_takes_another_leg():
    oa = ObstacleAvoidance(TANGENT)
    oa.update(inputs(0, (0, 0, 10), obstacle=(5, 0, 10, 2), target=(20, 0, 10)))  # waypoint (3.2, 2.4)
    # At the waypoint (on the circle R = 3) the path to (20, 0) still cuts the region: the next leg, same side.
    r = oa.update(inputs(1, (3.2, 2.41, 10), target=(20, 0, 10)))
    assert r is not None and r.command is not None and "next leg" in r.message and oa.plan is not None
    assert oa.plan.side == 1 and oa.legs == 2
    # Past the obstacle, the path to the target only moves away from it: released at the waypoint.
    leg_end = oa.plan.point
    oa.plan = dataclasses.replace(oa.plan, north=7.0, east=3.0)  # (7, 3): 3 m beside the obstacle
    assert oa.update(inputs(2, (7.0, 3.0, 10), target=(20, 0, 10))) is None and oa.mode == "idle"
    assert leg_end != (7.0, 3.0, 10)


@pytest.mark.parametrize(
    "obstacle",
    [(0.5, 2.0, 12.0, 2.0), (0.0, 0.0, 12.0, 2.0), (-1.5, 0.5, 18.0, 1.0)],
    ids=["beside", "right-below", "near-the-bottom"],
)
def test_a_vertical_move_next_to_an_obstacle_steps_aside_and_cannot_hit_it(obstacle):
    # A Descent from 5 m to 20 m at (0, 0): the vertical line passes within R of the obstacle (or through it).
    layer = ReactiveLayer(build_behaviours(["obstacle_avoidance"]))
    p: Vec3 = (0.0, 0.0, 5.0)
    target = (0.0, 0.0, 20.0)
    r_danger = danger_radius(obstacle[3], 2.0)
    closest, drivers = math.inf, []
    for k in range(2000):
        x = inputs(float(k), p, obstacle=surface_feed(p, [obstacle]), target=target)
        reaction, _ = layer.update(x)
        cmd = control_execution(Command("Descent", *target, 0.0, heave=0.3), reaction)
        assert cmd is not None
        drivers.append(cmd.behaviour or cmd.layer)
        assert reaction is None or reaction.trigger is None  # nothing to ask the supervision for
        p = move(p, cmd, 0.5)
        closest = min(closest, math.dist(p, obstacle[:3]))
        if math.dist(p, target) < 0.1:
            break
    assert math.dist(p, target) < 0.1  # the Descent still gets where it was going
    assert closest >= r_danger - 1e-6  # never inside the danger region on the way
    assert "obstacle_avoidance" in drivers  # a straight descent would have passed within R


def test_table_7_9_obstacle_4_met_while_avoiding_obstacle_3_re_aims_at_it():
    # Thesis 7.4.1, the return Transit: obstacles 3 (7036900, 570114, D 1) and 4 (7036893, 570105, D 2) of
    # table 7.9, relative to (7036900, 570100); the vehicle comes from the sampling region (7036920, 570112)
    # side towards an end south-west of obstacle 4, (7036884, 570100).
    o3, o4 = (0.0, 14.0, 15.0, 1.0), (-7.0, 5.0, 15.0, 2.0)
    end = (-16.0, 0.0, 15.0)
    oa = ObstacleAvoidance(ReactiveParams())
    start: Vec3 = (5.3, 15.1, 15.0)  # obstacle 3 just reported (surface 4.9 m away), in the way of the end
    r = oa.update(inputs(0, start, obstacle=surface_feed(start, [o3, o4]), target=end))
    assert r is not None and r.command is not None and oa.obstacle is not None and oa.obstacle.east == 14.0
    wp3 = (r.command.north, r.command.east, r.command.depth)
    assert point_segment_distance3(o3[:3], start, wp3) >= 2.5 + 0.5 - 1e-6  # the leg clears R + aim margin
    # Before that waypoint is reached the vehicle is pushed towards obstacle 4 (its surface now nearer than 3's)
    # and 4 lies across the way to the end: the same episode re-aims at 4 instead of finishing the leg for 3.
    at: Vec3 = (-3.0, 9.0, 15.0)
    assert math.dist(at, o4[:3]) - 1.0 < math.dist(at, o3[:3]) - 0.5 and math.dist(at, wp3) > 1.0
    r = oa.update(inputs(1, at, obstacle=surface_feed(at, [o3, o4]), target=end))
    assert r is not None and r.command is not None and "re-aimed" in r.message
    assert oa.obstacle is not None and (oa.obstacle.north, oa.obstacle.east) == (-7.0, 5.0)
    assert oa.mode == "avoiding" and oa.legs == 2
    # the new leg starts the turn on the side away from obstacle 4 and stays clear of both danger regions
    wp4 = (r.command.north, r.command.east, r.command.depth)
    assert point_segment_distance3(o4[:3], at, wp4) >= 3.0 + 0.5 - 1e-6
    assert point_segment_distance3(o3[:3], at, wp4) >= 2.5
    # and from there the vehicle gets to the end without entering either region
    p, worst = at, math.inf
    for k in range(2, 3000):
        reaction = oa.update(inputs(float(k), p, obstacle=surface_feed(p, [o3, o4]), target=end))
        p = move(p, control_execution(transit(end), reaction), 0.5)
        worst = min(worst, math.dist(p, o3[:3]) - 2.5, math.dist(p, o4[:3]) - 3.0)
        if math.dist(p, end) < 0.3:
            break
    assert math.dist(p, end) < 0.3 and worst > -1e-6
