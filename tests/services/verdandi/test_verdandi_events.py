"""Every event Verdandi applies has an effect that shows; the scenario's events: list validates with
clear messages; run-time injections parse or are refused with a reason."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from common.scenario import Scenario, ScenarioError, parse_event, parse_scenario
from common.vehicle import load_vehicle
from services.verdandi_sim.__main__ import parse_injection
from services.verdandi_sim.sim import Simulator
from tests.conftest import TRANSIT_DEMO

V = load_vehicle("minerva")
BASE = yaml.safe_load(TRANSIT_DEMO.read_text())
START = BASE["vehicle"]["start"]
IDLE = (0.0,) * 5


def sim_with(events: list[dict], **top: object) -> Simulator:
    return Simulator(Scenario.model_validate({**BASE, "events": events, **top}), V)


def run(sim: Simulator, seconds: float, rpm: tuple[float, ...] = IDLE) -> list:
    """Step the simulator; return each step's outputs."""
    outs = []
    for _ in range(round(seconds / sim.dt)):
        outs.append(sim.outputs())
        sim.advance(rpm)
    return outs


def logged(sim: Simulator) -> list:
    return sim.take_log()


def test_cable_snag_raises_tension_over_the_alarm_for_its_duration():
    sim = sim_with([{"at_s": 2.0, "event": "cable_snag", "duration_s": 3.0}])
    outs = run(sim, 8.0)
    alarm = [o.tether.t_s for o in outs if o.tether.alarm]
    assert alarm[0] == pytest.approx(2.0) and alarm[-1] == pytest.approx(4.9) and len(alarm) == 30
    assert max(o.tether.tension_n for o in outs if o.tether.t_s < 2.0) < 800
    log = logged(sim)
    assert [(a.kind, a.t_s) for a in log] == [("event_applied", 2.0), ("event_ended", 5.0)]
    assert log[0].data["event"] == "cable_snag" and log[0].data["origin"] == "scenario"


def test_low_battery_drops_the_state_of_charge_below_the_threshold():
    sim = sim_with(
        [{"at_s": 1.0, "event": "low_battery"}], vehicle={**BASE["vehicle"], "battery": {"low_threshold": 0.3}}
    )
    outs = run(sim, 2.0)
    assert not outs[9].battery.low and outs[10].battery.low and outs[10].battery.soc < 0.3
    sim2 = sim_with([{"at_s": 0.0, "event": "low_battery", "soc": 0.05}])
    assert sim2.outputs().battery.soc == pytest.approx(0.05)


def test_sensor_dropout_stops_new_samples_then_they_resume():
    sim = sim_with([{"at_s": 3.0, "event": "sensor_dropout", "sensor": "usbl", "duration_s": 4.0}])
    outs = run(sim, 10.0)
    stamps = sorted({o.sensors.north.t_s for o in outs})
    assert stamps == [0.0, 1.0, 2.0, 7.0, 8.0, 9.0]  # 1 Hz, none while it was out
    assert {o.sensors.depth.t_s for o in outs} == {o.sensors.t_s for o in outs}  # depth unaffected


def test_sensor_nan_sends_nan_marked_valid():
    sim = sim_with([{"at_s": 1.0, "event": "sensor_nan", "sensor": "depth", "duration_s": 0.5}])
    outs = run(sim, 2.0)
    bad = [o.sensors.t_s for o in outs if math.isnan(o.sensors.depth.value)]
    assert bad == pytest.approx([1.0, 1.1, 1.2, 1.3, 1.4])
    assert all(o.sensors.depth.valid for o in outs)


def test_freeze_sensor_repeats_the_values_bit_for_bit_with_fresh_stamps():
    sim = sim_with([{"at_s": 2.0, "event": "freeze_sensor", "sensor": "dvl", "duration_s": 3.0}])
    outs = run(sim, 8.0, (0.0, 0.0, 0.0, 800.0, 800.0))  # accelerating: a live DVL would change every sample
    at = {round(o.sensors.t_s, 1): o.sensors for o in outs}
    held = (at[1.9].surge.value, at[1.9].sway.value)
    frozen = [o.sensors for o in outs if 2.0 <= o.sensors.t_s < 5.0 - 1e-9]
    assert len(frozen) == 30 and all((m.surge.value, m.sway.value) == held for m in frozen)
    stamps = sorted({m.surge.t_s for m in frozen})  # new samples at the DVL's 5 Hz, as a hung driver sends
    assert stamps == pytest.approx([2.0 + 0.2 * i for i in range(15)])
    assert all(m.surge.valid for m in frozen)
    plain = {round(o.sensors.t_s, 1): o.sensors for o in run(sim_with([]), 8.0, (0.0, 0.0, 0.0, 800.0, 800.0))}
    assert plain[1.9].surge.value == held[0] and all(plain[t].surge.value != held[0] for t in (2.0, 3.0, 4.8))
    assert all(at[t].surge == plain[t].surge for t in at if t >= 5.0)  # live again, its noise stream unshifted
    assert all(at[t].depth == plain[t].depth and at[t].north == plain[t].north for t in at)  # others untouched
    log = logged(sim)
    assert [(a.kind, a.t_s, a.data["event"], a.data["sensor"]) for a in log] == [
        ("event_applied", 2.0, "freeze_sensor", "dvl"),
        ("event_ended", 5.0, "freeze_sensor", "dvl"),
    ]
    assert log[0].data["duration_s"] == 3.0 and log[0].data["origin"] == "scenario"


def test_freeze_holds_a_slow_sensor_at_its_last_sample():
    sim = sim_with([{"at_s": 2.5, "event": "freeze_sensor", "sensor": "usbl", "duration_s": 3.0}])
    outs = run(sim, 8.0, (0.0, 0.0, 0.0, 800.0, 800.0))
    by_stamp = {o.sensors.north.t_s: (o.sensors.north.value, o.sensors.east.value) for o in outs}
    assert sorted(by_stamp) == [float(t) for t in range(8)]  # still 1 Hz, newly stamped
    assert by_stamp[3.0] == by_stamp[4.0] == by_stamp[5.0] == by_stamp[2.0]  # the sample it had at 2.5 s
    assert by_stamp[6.0] != by_stamp[2.0]


def test_sensor_jump_offsets_the_readings_for_its_duration():
    events = [{"at_s": 2.0, "event": "sensor_jump", "sensor": s, "offset": off, "duration_s": 2.0}
              for s, off in (("usbl", 5.0), ("depth", -1.5), ("compass", 0.5), ("dvl", 0.2), ("gyro", 0.1),
                             ("altitude", 3.0))]  # fmt: skip
    plain, jumped = sim_with([]), sim_with(events)
    a, b = run(plain, 6.0), run(jumped, 6.0)  # same seed, same noise: the difference is the offset alone
    for x, y in zip(a, b, strict=True):
        d = {f: getattr(y.sensors, f).value - getattr(x.sensors, f).value
             for f in ("north", "east", "depth", "heading", "surge", "sway", "yaw_rate", "altitude")}  # fmt: skip
        if 2.0 <= x.sensors.north.t_s < 4.0 - 1e-9:  # usbl samples (1 Hz) taken during the jump
            assert d["north"] == pytest.approx(5.0) and d["east"] == pytest.approx(5.0)
        else:
            assert d["north"] == d["east"] == 0.0
        if 2.0 <= x.sensors.t_s < 4.0 - 1e-9:
            assert d["depth"] == pytest.approx(-1.5) and d["altitude"] == pytest.approx(3.0)
            assert d["heading"] == pytest.approx(0.5) and d["yaw_rate"] == pytest.approx(0.1)
            assert d["surge"] == pytest.approx(0.2) and d["sway"] == pytest.approx(0.2)
        elif x.sensors.t_s >= 4.0:
            assert d["depth"] == d["heading"] == d["surge"] == d["yaw_rate"] == d["altitude"] == 0.0
    assert b[-1].truth == a[-1].truth  # the vehicle itself never moved differently
    log = logged(jumped)
    assert [(a.kind, a.t_s) for a in log] == [("event_applied", 2.0)] * 6 + [("event_ended", 4.0)] * 6
    assert {a.data["sensor"] for a in log if a.kind == "event_ended"} == {e["sensor"] for e in events}
    assert log[0].data["offset"] == 5.0 and log[0].message == "usbl offset by +5 for 2 s"


def test_compass_jump_wraps_the_heading():
    start = {**START, "heading": 170.0}
    sim = sim_with([{"at_s": 0.0, "event": "sensor_jump", "sensor": "compass", "offset": math.radians(20.0),
                     "duration_s": 1.0}], vehicle={**BASE["vehicle"], "start": start})  # fmt: skip
    h = sim.outputs().sensors.heading.value
    assert -math.pi <= h < -math.radians(160.0)  # 190 degrees, wrapped


def test_thruster_failure_kills_that_thrust_only():
    fwd = (0.0, 0.0, 0.0, 800.0, 800.0)
    sim = sim_with([{"at_s": 2.0, "event": "thruster_failure", "thruster": 4, "duration_s": 2.0}])
    outs = run(sim, 6.0, fwd)
    at = {round(o.truth.t_s, 1): o.truth.thrust for o in outs}
    assert at[1.9][3] > 10 and at[3.0][3] == 0.0 and at[3.0][4] > 10  # thruster 4 is forward_starboard
    assert at[5.9][3] > 10  # back after its duration
    assert outs[35].truth.r < 0  # the port thruster alone turns it to port
    kinds = [(a.kind, a.data.get("thruster")) for a in logged(sim)]
    assert kinds == [("event_applied", 4), ("event_ended", 4)]


def test_current_change_carries_the_vehicle():
    sim = sim_with([{"at_s": 1.0, "event": "current_change", "current": {"north": 0.0, "east": 0.3}}])
    run(sim, 120.0)
    assert sim.state.east - START["east"] > 0.3 * 119 - 15  # mostly carried after the added-mass transient
    assert abs(sim.state.north - START["north"]) < 1.0


def test_new_obstacle_is_solid():
    ahead = {"id": 9, "north": START["north"] + 3.0, "east": START["east"], "depth": START["depth"], "diameter": 1.0}
    sim = sim_with([{"at_s": 0.5, "event": "new_obstacle", "obstacle": ahead}])
    contacts = []
    for _ in range(400):
        sim.outputs()
        contacts += sim.advance((0.0, 0.0, 0.0, 800.0, 800.0))
    assert [c.obstacle_id for c in contacts] == [9]
    assert sim.state.north < ahead["north"] - 0.5  # stopped on its surface, not through it
    assert logged(sim)[0].data["obstacle_id"] == 9


def test_when_trigger_fires_once_near_the_point():
    near = [START["north"] + 5.0, START["east"], START["depth"]]
    sim = sim_with([{"when": {"near": near, "within_m": 1.0}, "event": "low_battery"}])
    outs = run(sim, 120.0, (0.0, 0.0, 0.0, 400.0, 400.0))
    log = logged(sim)
    assert len(log) == 1 and log[0].kind == "event_applied"
    fired = next(o for o in outs if o.battery.low)
    assert math.dist((fired.truth.north, fired.truth.east, fired.truth.depth), near) <= 1.05


def test_mission_layer_events_are_passed_on_not_applied():
    end = {"north": 1.0, "east": 2.0, "depth": 3.0}
    sim = sim_with(
        [{"at_s": 0.0, "event": "goal_change", "end": end}, {"at_s": 0.0, "event": "delete_operation", "index": 0}]
    )
    sim.outputs()
    log = logged(sim)
    assert [a.kind for a in log] == ["event_triggered", "event_triggered"]
    assert log[0].data["end_north"] == 1.0 and log[1].data["index"] == 0


def test_runtime_injection_applies_at_the_next_step():
    sim = sim_with([])
    run(sim, 1.0)
    sim.inject(parse_event({"event": "cable_snag", "duration_s": 1.0}))
    out = sim.outputs()
    assert out.tether.alarm and out.tether.t_s == pytest.approx(1.0)
    assert logged(sim)[0].data["origin"] == "runtime"


def test_injection_payloads():
    spec, reply = parse_injection(json.dumps({"event": "thruster_failure", "thruster": 2}).encode())
    assert reply.accepted and spec.thruster == 2
    for payload, why in [
        (b"", "empty query"),
        (b"{not json", "not JSON"),
        (b'{"event": "meteor"}', "does not match any of the expected tags"),
        (b'{"event": "sensor_dropout", "sensor": "gps", "duration_s": 1}', "sensor_dropout.sensor"),
        (
            b'{"event": "cable_snag", "duration_s": 1, "at_s": 1, "when": {"near": [0, 0, 0], "within_m": 1}}',
            "not both",
        ),
    ]:
        spec, reply = parse_injection(payload)
        assert spec is None and not reply.accepted and why in reply.error, reply.error


def test_injected_thruster_that_does_not_exist_is_refused_in_the_log():
    sim = sim_with([])
    sim.inject(parse_event({"event": "thruster_failure", "thruster": 9}))
    sim.outputs()
    assert [a.kind for a in logged(sim)] == ["event_rejected"] and not sim.failed


GOOD = TRANSIT_DEMO.read_text()


def with_events(text: str) -> str:
    return GOOD.replace("events: []", f"events: {text}")


def test_scenario_events_validate_and_errors_name_the_event():
    sc = parse_scenario(
        with_events(
            "[{at_s: 160, event: cable_snag, duration_s: 30}, {at_s: 60, event: sensor_dropout, sensor: usbl,"
            " duration_s: 60}, {when: {near: [7036902, 570125, 15], within_m: 3}, event: low_battery}]"
        ),
        "x",
    )
    assert [e.event for e in sc.events] == ["cable_snag", "sensor_dropout", "low_battery"]
    bad = [
        ("[{at_s: 1, event: meteor}]", "events.0: Input tag 'meteor' found using 'event' does not match"),
        ("[{event: low_battery}]", "events.0: give at_s (seconds) or when"),
        ("[{at_s: 1, event: thruster_failure, thruster: 6}]", "events.0.thruster: thruster 6 does not exist"),
        ("[{at_s: 1, event: cable_snag}]", "events.0.cable_snag.duration_s: Field required"),
        (
            "[{at_s: 1, event: new_obstacle, obstacle: {id: 1, north: 0, east: 0, depth: 5, diameter: 1}},"
            " {at_s: 2, event: new_obstacle, obstacle: {id: 1, north: 0, east: 0, depth: 6, diameter: 1}}]",
            "events.1.obstacle.id: obstacle id 1 is already used at events.0.obstacle",
        ),
    ]
    for text, msg in bad:
        with pytest.raises(ScenarioError) as e:
            parse_scenario(with_events(text), "x.yaml")
        assert msg in str(e.value), str(e.value)
        assert "x.yaml:" in str(e.value)


def test_a_process_fault_cannot_be_injected_into_verdandi():
    spec, reply = parse_injection(json.dumps({"event": "kill_service", "service": "njord", "at_s": 1}).encode())
    assert spec is None and not reply.accepted and "rov run" in reply.error
