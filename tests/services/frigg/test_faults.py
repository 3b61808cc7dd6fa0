"""Frigg's reactions to faults (issue 13), pure: a silent obstacle feed makes the vehicle keep station with
one alarm (raised once, cleared once) and the mission goes on when it returns; an action that needs a
sensor Njord dropped stops, naming the sensor, and the mission goes on once it is back."""

from __future__ import annotations

import math

import pytest

from common.alarms import Fault
from common.messages import NavEstimate, NjordStatus
from common.scenario import SENSOR_NAMES, load_scenario
from services.frigg_autonomy.__main__ import dropped_sensors
from services.frigg_autonomy.action import Inputs
from services.frigg_autonomy.commands import Command
from services.frigg_autonomy.local_ops import ChargingRun, LocalOps, MappingRun, SamplingRun
from services.frigg_autonomy.mission import Descent, Launch, Transit
from services.frigg_autonomy.reactive import FEED_LOST_KEY, FeedLoss, ReactiveInputs, ReactiveLayer, ReactiveParams
from services.frigg_autonomy.reactive import control_execution as execute
from services.frigg_autonomy.supervisor import Frigg, Supervisor
from tests.conftest import ROOT, TRANSIT_DEMO

SC = load_scenario(TRANSIT_DEMO)
START = (SC.vehicle.start.north, SC.vehicle.start.east, SC.vehicle.start.depth)


def nav(p) -> NavEstimate:
    return NavEstimate(step=0, t_s=0, north=p[0], east=p[1], depth=p[2], heading=0, u=0, v=0, w=0, r=0, quality=1)


def ri(t: float, p, age: float, peer_lost: bool = False) -> ReactiveInputs:
    return ReactiveInputs(t, nav(p), None, False, Command("Transit", p[0] + 20, p[1], p[2], 0.0, surge=0.3), None,
                          False, feed_age_s=age, feed_peer_lost=peer_lost)  # fmt: skip


# ---------------------------------------------------------------- the feed lost


def test_feed_loss_keeps_station_past_the_timeout_and_lets_go_when_the_feed_returns():
    b = FeedLoss(ReactiveParams(feed_timeout_s=1.0))
    assert b.update(ri(0.0, (0, 0, 10), 0.0)) is None and b.update(ri(0.9, (0, 0, 10), 1.0)) is None  # at the limit
    r = b.update(ri(1.0, (0.3, 0, 10), 1.1))
    assert r is not None and r.trigger is None and b.alarm == (FEED_LOST_KEY, "obstacle feed silent for 1.1 s (> 1 s)")
    assert (r.command.north, r.command.east, r.command.depth) == (0.3, 0, 10)  # where it noticed
    assert r.command.surge == r.command.sway == r.command.heave == 0.0 and r.command.layer == "reactive"
    r2 = b.update(ri(5.0, (0.6, 0, 10), 5.1))  # the vehicle overshot: the hold point does not move with it
    assert (r2.command.north, r2.command.east) == (0.3, 0)
    assert b.update(ri(5.1, (0.4, 0, 10), 0.1)) is None and b.alarm is None
    assert b.note == "obstacle feed back after 4.1 s"
    lost = b.update(ri(6.0, (0, 0, 10), 0.0, peer_lost=True))  # the feed's process gone: at once
    assert lost is not None and b.alarm[1] == "obstacle feed lost (its process is gone)"


def test_feed_loss_speed_goes_on_slowly_instead():
    b = FeedLoss(ReactiveParams(feed_timeout_s=1.0, feed_loss_speed=0.1))
    r = b.update(ri(2.0, (0, 0, 10), 2.0))
    assert r.command.north == 20 and r.command.surge == 0.1 and r.command.behaviour == "feed_loss"
    assert b.alarm_action == "reduced_speed 0.1 m/s"
    with pytest.raises(ValueError, match="feed_loss_speed"):
        ReactiveParams(feed_loss_speed=-1.0)
    with pytest.raises(ValueError, match="feed_timeout_s"):
        ReactiveParams(feed_timeout_s=0.0)


def move(p, cmd: Command | None, dt: float = 0.1):
    """Kinematic vehicle: straight at the commanded speed to the commanded point (a hold stays put)."""
    if cmd is None:
        return p
    speed, to = max(cmd.surge, cmd.heave), (cmd.north, cmd.east, cmd.depth)
    d = math.dist(p, to)
    if speed == 0.0 or d < 1e-12:
        return p
    k = min(1.0, speed * dt / d)
    return tuple(a + k * (b - a) for a, b in zip(p, to, strict=True))


def fly_frigg(fr: Frigg, ages, until_t: float = 400.0, pos=START):
    """A kinematic vehicle under Frigg, with the feed's age at each step given by ``ages(t)``."""
    t, out, events = 0.0, [], []
    while t < until_t:
        t = round(t + 0.1, 6)
        cmd, ev = fr.step(Inputs(t, nav(pos), None, True, True, feed_age_s=ages(t)))
        events += ev
        out.append((t, pos, cmd))
        pos = move(pos, cmd)
        if fr.sup.state != "running" and t > 1:
            break
    return out, events


def test_a_silent_feed_mid_transit_holds_with_one_alarm_then_the_mission_goes_on():
    """The feed goes silent from t = 40 s to t = 70 s (its last report at 40 s)."""
    fr = Frigg(Supervisor(SC), ReactiveLayer(params=ReactiveParams(feed_timeout_s=1.0)), execute)

    def age(t: float) -> float:
        return round(t - 40.0, 6) if 40.0 <= t < 70.0 else 0.0

    out, events = fly_frigg(fr, age)
    alarms = [(e.kind, e.data) for e in events if e.kind in ("alarm", "alarm_cleared")]
    assert alarms == [
        ("alarm", {"code": Fault.FEED_LOST.value, "subject": "vslam", "action": "station_keeping",
                   "detected_after_s": 1.1}),
        ("alarm_cleared", {"code": "feed_lost", "subject": "vslam", "action": "resumed"}),
    ]  # fmt: skip
    lost = [(t, p, c) for t, p, c in out if 41.1 <= t < 70.0]
    assert lost and all(c.behaviour == "feed_loss" and c.layer == "reactive" for _, _, c in lost)
    assert len({p for _, p, _ in lost[1:]}) == 1  # the perfect vehicle stays put
    assert fr.sup.state == "completed"  # and afterwards the mission went on to the end
    assert [e.kind for e in events].count("behaviour_started") >= 1


def test_the_deadline_of_the_action_in_force_pauses_while_the_feed_is_lost():
    fr = Frigg(Supervisor(SC), ReactiveLayer(params=ReactiveParams(feed_timeout_s=1.0)), execute)
    out, _ = fly_frigg(fr, lambda t: 0.0 if t < 12.0 else 50.0, until_t=600.0)  # lost for good, after Launch
    act = fr.sup.active_action
    assert act is not None and act.paused_s > 0.9 * (out[-1][0] - 13.0)
    assert act.deadline > out[-1][0] and fr.sup.state == "running"  # nothing timed out


def test_in_lockstep_the_feed_is_never_late():
    # the service passes age 0 in lockstep (the feed's ack is waited for); a healthy run never holds for it
    fr = Frigg(Supervisor(SC), ReactiveLayer(params=ReactiveParams(feed_timeout_s=1.0)), execute)
    out, events = fly_frigg(fr, lambda t: 0.0)
    assert fr.sup.state == "completed" and not [e for e in events if e.kind.startswith("alarm")]
    assert not [c for _, _, c in out if c is not None and c.behaviour == "feed_loss"]


# ---------------------------------------------------------------- sensors Njord dropped


def test_actions_declare_the_sensors_they_need():
    assert MappingRun.needs == SamplingRun.needs == frozenset({"altitude", "dvl"})
    assert Descent.needs == ChargingRun.needs == frozenset({"depth"})
    assert Transit.needs == Launch.needs == frozenset()
    for cls in (MappingRun, SamplingRun, ChargingRun, Descent, Transit, Launch):
        assert cls.needs <= set(SENSOR_NAMES), cls  # Njord's (and the scenario's) sensor names
    status = NjordStatus(step=0, t_s=0, mode="autonomy", quality=1.0)
    assert dropped_sensors(status) == frozenset() and dropped_sensors(None) == frozenset()
    assert dropped_sensors(status.model_copy(update={"dropped_sensors": ["dvl", "depth"]})) == {"dvl", "depth"}
    # the alarm alone does not drop a sensor: the status's list is the state
    assert dropped_sensors(status.model_copy(update={"alarm_code": "sensor_frozen/depth"})) == frozenset()


def x(t, p, dropped=()):
    return Inputs(t, nav(p), None, True, True, dropped=frozenset(dropped))


def test_a_dropped_sensor_stops_mapping_which_resumes_at_its_setpoint_once_it_is_back():
    smoke = load_scenario(ROOT / "scenarios" / "_frigg_smoke.yaml")
    ops = LocalOps(smoke.mission.operations[:1])
    wps = [tuple(w) for w in smoke.mission.operations[0].mapping.waypoints]
    pos, t = wps[0], 0.0
    ops.start(x(t, pos))
    for _ in range(2):  # at setpoint 0: on to 1; at 1: on to 2
        t += 1.0
        cmd, status = ops.update(x(t, pos))
        pos = (cmd.north, cmd.east, cmd.depth)
    ops.take_events()
    assert ops.records[0].progress == 2 and pos == wps[2]
    mid = tuple((a + b) / 2 for a, b in zip(wps[1], wps[2], strict=True))
    cmd, status = ops.update(x(t + 1, mid, {"dvl"}))
    ev = ops.take_events()
    assert status == "running" and [(e.kind, e.message) for e in ev] == [
        ("action_failed", "Mapping stopped: Njord dropped the dvl sensor it needs")
    ]
    assert (cmd.north, cmd.east, cmd.depth) == mid and cmd.action == "StationKeeping"  # station where it is
    for k in range(20):  # the sensor stays dropped: holding, nothing new
        cmd, status = ops.update(x(t + 2 + k, mid, {"dvl", "usbl"}))
        assert status == "running" and (cmd.north, cmd.east) == mid[:2]
    assert ops.take_events() == []
    cmd, status = ops.update(x(t + 30, mid, {"usbl"}))  # dvl back (usbl is not Mapping's business)
    kinds = [(e.kind, e.data.get("action", e.data.get("name"))) for e in ops.take_events()]
    assert kinds[0] == ("trigger", "sensors_back") and ("action_started", "Mapping") in kinds
    assert (cmd.north, cmd.east, cmd.depth) == wps[2] and ops.failure == ""


def test_a_dropped_depth_sensor_stops_the_descent_without_failing_the_mission():
    sup = Supervisor(SC)
    pos, t = START, 0.0
    while sup.action is None or sup.action.name != "Descent":  # launch: a perfect vehicle holds
        t = round(t + 0.1, 6)
        cmd, _ = sup.step(x(t, pos))
    cmd, ev = sup.step(x(t + 0.1, pos, {"depth"}))
    failed = [e for e in ev if e.kind == "action_failed"]
    assert [e.message for e in failed] == ["Descent stopped: Njord dropped the depth sensor it needs"]
    assert sup.state == "running" and cmd.action == "StationKeeping" and (cmd.north, cmd.east, cmd.depth) == pos
    for k in range(100):
        cmd, ev = sup.step(x(t + 0.2 + k * 0.1, pos, {"depth"}))
        assert cmd.action == "StationKeeping" and not [e for e in ev if e.kind in ("action_failed", "plan")]
    cmd, ev = sup.step(x(t + 20.0, pos))
    plans = [e.data["reason"] for e in ev if e.kind == "plan"]
    assert plans == ["sensors_back"] and cmd.action == "Descent" and sup.replanning.failures == {}
