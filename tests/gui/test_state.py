"""The operator station's pure core: page state, the event log's cursors, the track, the rate limiter and
the dead-man of manual control, all on a fake clock."""

from __future__ import annotations

import itertools
import math

import pytest

from rov.gui.state import (
    DEADMAN_S,
    STALE_AFTER_S,
    ClientCursor,
    EventLog,
    ManualControl,
    RateLimiter,
    StateBuilder,
    Track,
    clamp_command,
    services_from_tokens,
    topic_of,
)

SCENARIO = {
    "name": "t",
    "vehicle": {"start": {"north": 1000.0, "east": 2000.0, "depth": 10.0}},
    "mission": {
        "end": {"north": 1030.0, "east": 1990.0, "depth": 0.0},
        "operation_site": {"north": 1010.0, "east": 2000.0, "depth": 15.0},
        "operations": [
            {"mapping": {"waypoints": [[1010.0, 2000.0, 15.0], [1020.0, 2000.0, 15.0]]}},
            {"sampling": {"center": [1015.0, 2005.0, 15.0], "radius": 5.0}},
        ],
    },
    "world": {
        "obstacles": [{"id": 1, "north": 1005.0, "east": 2001.0, "depth": 15.0, "diameter": 2.0}],
        "dock": {"north": 995.0, "east": 2002.0, "depth": 27.0},
        "vessel": None,
    },
}


def pose(t: float, n: float, e: float, **kw: object) -> dict[str, object]:
    return {
        "step": int(t * 10),
        "t_s": t,
        "north": n,
        "east": e,
        "depth": 10.0,
        "heading": 0.5,
        "u": 0.1,
        "v": 0.0,
        "w": 0.0,
        "r": 0.0,
        **kw,
    }


def test_topic_of():
    assert topic_of("rov/minerva/njord/nav") == "njord/nav"


def test_static_map_is_local_to_the_start_when_there_is_no_vessel():
    sb = StateBuilder()
    sb.set_scenario(SCENARIO)
    m = sb.static_map()
    assert m["origin"] == {"north": 1000.0, "east": 2000.0}
    assert m["obstacles"][0]["north"] == 5.0 and m["obstacles"][0]["east"] == 1.0
    assert m["obstacles"][0]["radius"] == 1.0 + 2.0  # R = d/2 + e, e = 2 m
    assert m["end"] == {"north": 30.0, "east": -10.0, "depth": 0.0}
    assert m["dock"]["north"] == -5.0
    assert m["operations"][0]["points"] == [[10.0, 0.0], [20.0, 0.0]]
    assert m["operations"][1] == {"index": 1, "kind": "sampling", "north": 15.0, "east": 5.0, "radius": 5.0}


def test_snapshot_carries_the_latest_of_everything_in_local_metres():
    sb = StateBuilder()
    sb.set_scenario(SCENARIO)
    sb.set_service("njord", True)
    sb.update(
        {
            "verdandi/clock": {"step": 12, "t_s": 1.2, "dt_s": 0.1, "lockstep": False},
            "verdandi/truth": pose(1.2, 1001.0, 2002.0, speed=0.2, altitude=20.0, in_contact=False),
            "njord/nav": pose(1.2, 1001.1, 2002.1, quality=1.0),
            "frigg/status": {
                "step": 12,
                "t_s": 1.2,
                "state": "running",
                "action": "Transit",
                "layer": "deliberative",
                "plan": ["Launch", "Transit"],
                "plan_index": 1,
                "behaviour": "",
                "replans": 2,
            },
            "frigg/setpoint": {
                "step": 12,
                "t_s": 1.2,
                "action": "Transit",
                "north": 1010.0,
                "east": 2000.0,
                "depth": 15.0,
                "heading": 0.0,
                "surge": 0.3,
            },
            "verdandi/battery": {"soc": 0.5, "low": False, "charging": False},
            "verdandi/tether": {"tension_n": 120.0, "alarm": False, "alarm_threshold_n": 800.0},
        },
        wall=100.0,
    )
    st = sb.snapshot(100.5, ClientCursor())
    assert st["sim"]["t_s"] == 1.2 and st["sim"]["step"] == 12
    assert st["truth"]["north"] == pytest.approx(1.0) and st["truth"]["east"] == pytest.approx(2.0)
    assert st["nav"]["north"] == pytest.approx(1.1)
    assert st["setpoint"]["north"] == pytest.approx(10.0) and st["setpoint"]["east"] == pytest.approx(0.0)
    assert st["mission"]["action"] == "Transit" and st["mission"]["plan_index"] == 1
    assert st["gauges"]["speed"] == 0.2 and st["gauges"]["battery_soc"] == 0.5 and st["gauges"]["tether_n"] == 120.0
    assert st["gauges"]["heading_deg"] == pytest.approx(math.degrees(0.5))
    assert st["services"] == {"njord": True}
    assert st["link"] == {"age_s": 0.5, "stale": False}
    assert sb.snapshot(100.0 + STALE_AFTER_S + 0.1, ClientCursor())["link"]["stale"]


def test_each_page_reads_every_event_once_from_its_own_cursor():
    sb = StateBuilder()
    a, b = ClientCursor(), ClientCursor()
    for i in range(3):
        sb.add_event({"kind": f"e{i}"})
    assert [e["kind"] for e in sb.snapshot(0, a)["events"]] == ["e0", "e1", "e2"]
    sb.add_event({"kind": "e3"})
    assert [e["kind"] for e in sb.snapshot(0, a)["events"]] == ["e3"]
    assert [e["kind"] for e in sb.snapshot(0, b)["events"]] == ["e0", "e1", "e2", "e3"]  # a slow page misses none
    assert sb.snapshot(0, a)["events"] == []


def test_an_alarms_raise_stamp_is_not_shown():
    from common.alarms import RAISED_WALL

    sb = StateBuilder()
    sb.add_event({"kind": "alarm", "data": {"code": "esc_watchdog", RAISED_WALL: 1797438437.02}})
    (e,) = sb.snapshot(0, ClientCursor())["events"]
    assert e["data"] == {"code": "esc_watchdog"}


def test_event_log_keeps_the_newest_when_over_its_limit():
    log = EventLog(limit=3)
    for i in range(5):
        log.append({"i": i})
    got, end = log.since(0)
    assert [e["i"] for e in got] == [2, 3, 4] and end == 5
    assert log.since(4)[0] == [{"i": 4}]


def test_track_is_incremental_survives_mode_switches_and_thins_when_long():
    sb = StateBuilder()
    c = ClientCursor()
    sb.update({"verdandi/truth": pose(0.0, 0.0, 0.0)})
    sb.update({"verdandi/truth": pose(0.1, 0.05, 0.0)})  # under TRACK_MIN_STEP_M: not a new point
    sb.update({"njord/status": {"mode": "manual"}})
    sb.update({"verdandi/truth": pose(0.2, 1.0, 0.0)})
    st = sb.snapshot(0, c)
    assert st["track"]["full"] and [p[1] for p in st["track"]["points"]] == [0.0, 1.0]
    sb.update({"verdandi/truth": pose(0.3, 2.0, 0.0)})
    st = sb.snapshot(0, c)
    assert not st["track"]["full"] and [p[1] for p in st["track"]["points"]] == [2.0]
    t = Track()
    for i in range(25000):
        t.add(i, i * 1.0, 0.0)
    assert len(t.points) <= 20001 and t.points[-1][1] == 24999.0 and t.resets >= 1


def test_a_new_run_clears_the_track():
    sb = StateBuilder()
    sb.update({"verdandi/clock": {"t_s": 50.0, "step": 500}, "verdandi/truth": pose(50, 5.0, 5.0)})
    sb.update({"verdandi/clock": {"t_s": 0.0, "step": 0}, "verdandi/truth": pose(0, 0.0, 0.0)})
    assert [p[1] for p in sb.track.points] == [0.0]


def test_detected_obstacles_are_merged_by_position():
    sb = StateBuilder()
    ob = {"step": 1, "t_s": 0.1, "detected": True, "north": 3.0, "east": 4.0, "depth": 15.0, "diameter": 2.0}
    sb.update({"vslam/obstacle": ob})
    sb.update({"vslam/obstacle": {**ob, "north": 3.3}})
    sb.update({"vslam/obstacle": {**ob, "north": 10.0}})
    sb.update({"vslam/obstacle": {**ob, "detected": False}})
    st = sb.snapshot(0, ClientCursor())
    assert len(st["detected"]) == 2 and st["detected"][0]["radius"] == 3.0
    assert st["obstacle"] is None


def test_reset_starts_every_page_afresh():
    sb = StateBuilder()
    c = ClientCursor()
    sb.add_event({"kind": "a"})
    sb.update({"verdandi/truth": pose(0, 0.0, 0.0)})
    sb.snapshot(0, c)
    sb.reset()
    sb.add_event({"kind": "b"})
    st = sb.snapshot(0, c)
    assert [e["kind"] for e in st["events"]] == ["b"] and st["track"]["full"] and st["truth"] is None


def test_rate_limiter_bounds_the_rate():
    rl = RateLimiter(10.0)
    fired = [t / 1000 for t in range(0, 2000, 5) if rl.ready(t / 1000)]
    assert len(fired) == 20  # 2 s at 10 Hz
    assert all(b - a >= 0.099 for a, b in itertools.pairwise(fired))
    assert rl.wait_s(fired[-1]) == pytest.approx(0.1)
    with pytest.raises(ValueError):
        RateLimiter(0)


def test_rate_limiter_restarts_the_cadence_after_a_stall():
    rl = RateLimiter(10.0)
    assert rl.ready(0.0)
    assert rl.ready(5.0)  # a stall: one at once, then the cadence from there, not a burst of 50
    assert not rl.ready(5.05)
    assert rl.ready(5.1)


def test_manual_control_one_holder_at_a_time():
    mc = ManualControl()
    assert mc.take("a", 0.0) == (True, "manual control taken")
    ok, why = mc.take("b", 0.1)
    assert not ok and "another" in why
    assert not mc.keepalive("b", 0.1, {"surge": 0.3})
    assert mc.tick(0.2) == ({"surge": 0.0, "sway": 0.0, "heave": 0.0, "yaw_rate": 0.0}, None)
    assert mc.release("a") and mc.holder is None
    assert mc.take("b", 0.3)[0]


def test_dead_man_zeroes_the_command_and_releases_when_keep_alives_stop():
    mc = ManualControl()
    mc.take("a", 0.0)
    mc.keepalive("a", 0.1, {"surge": 0.3, "yaw_rate": 0.1})
    cmd, why = mc.tick(0.1 + DEADMAN_S)  # exactly at the limit: still in force
    assert cmd == {"surge": 0.3, "sway": 0.0, "heave": 0.0, "yaw_rate": 0.1} and why is None
    cmd, why = mc.tick(0.1 + DEADMAN_S + 0.01)
    assert cmd == {"surge": 0.0, "sway": 0.0, "heave": 0.0, "yaw_rate": 0.0}
    assert why is not None and why.startswith("dead-man") and mc.holder is None
    assert mc.tick(2.0) == (None, None)  # nobody drives: nothing is published
    assert mc.take("b", 2.0)[0]  # a silent holder does not keep others out


def test_a_silent_holder_does_not_block_another_page():
    mc = ManualControl()
    mc.take("a", 0.0)
    assert mc.take("b", DEADMAN_S + 0.1)[0] and mc.holder == "b"


def test_manual_commands_are_clamped_and_checked():
    assert clamp_command({"surge": 5.0, "yaw_rate": -5.0}) == {
        "surge": 0.5,
        "sway": 0.0,
        "heave": 0.0,
        "yaw_rate": -0.3,
    }
    for bad in ({"surge": float("nan")}, {"surge": "fast"}, {"surge": True}, {"roll": 1.0}):
        with pytest.raises(ValueError):
            clamp_command(bad)


def test_services_from_tokens_last_edge_wins():
    edges = [
        ("rov/minerva/njord/alive", True),
        ("rov/minerva/frigg/alive", True),
        ("rov/minerva/njord/alive", False),
        ("rov/minerva/frigg/@zid/x", True),
    ]
    assert services_from_tokens(edges) == {"njord": False, "frigg": True}
