"""Fault bookkeeping (issue 13), without zenoh: the restart policy, the schedule of scripted process events,
the fault list built from alarm edges, the excursion over a fault's window, the monitor's summary fields,
the new expectations and the recording check of restarted services."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from common.alarms import AlarmChange, AlarmEdge, alarm_data
from common.expect import Expectations, evaluate
from common.messages import Event, GroundTruth
from common.scenario import ScenarioError, load_scenario, parse_event
from rov.faults import (
    EXCURSION_WINDOW_S,
    FaultLog,
    FaultPlan,
    RestartPolicy,
    alarms_clear_at,
    excursion,
    first_fault,
)
from rov.monitor import MissionMonitor
from rov.recorder import compare_counts
from rov.report import fault_timeline
from tests.conftest import TRANSIT_DEMO

# ---------------------------------------------------------------- restart policy and schedule


def test_restart_backoff_doubles_up_to_its_cap_and_retries_are_bounded():
    p = RestartPolicy(3, base_s=0.25, cap_s=1.0)
    assert [p.backoff_s(n) for n in (1, 2, 3, 4, 5)] == [0.25, 0.5, 1.0, 1.0, 1.0]
    assert [p.allows(used) for used in range(5)] == [True, True, True, False, False]
    assert not RestartPolicy(0).allows(0)


def test_fault_plan_hands_out_process_events_once_in_time_order():
    events = [
        parse_event({"at_s": 30, "event": "router_restart", "down_s": 1}),
        parse_event({"at_s": 5, "event": "cable_snag", "duration_s": 2}),  # a sim event: not the runner's
        parse_event({"at_s": 10, "event": "kill_service", "service": "njord", "restart_after_s": 1}),
        parse_event({"at_s": 10, "event": "hang_service", "service": "frigg", "duration_s": 2}),
    ]
    plan = FaultPlan.from_events(events)
    assert plan.due(9.9) == []
    due = plan.due(10.0)
    assert [(d.index, d.spec.event) for d in due] == [(2, "kill_service"), (3, "hang_service")]
    assert plan.due(20.0) == []
    assert [d.index for d in plan.due(1e6)] == [0]
    assert plan.due(1e6) == []


def test_a_scenario_with_a_process_event_without_at_s_is_refused_at_load(tmp_path):
    """`rov run` sees only the sim time: the scenario itself refuses a process event without at_s."""
    import yaml

    data = yaml.safe_load(Path(TRANSIT_DEMO).read_text())
    data["events"] = [{"event": "kill_service", "service": "njord"}]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=r"events\.0.*kill_service needs at_s"):
        load_scenario(str(bad))


# ---------------------------------------------------------------- the fault list


def _alarm(edge: AlarmEdge, key: str, t: float, source: str = "njord", **kw: object) -> Event:
    data = alarm_data(AlarmChange(edge, key, "m"), **kw)  # type: ignore[arg-type]
    return Event(source=source, kind=edge.value, t_s=t, message=f"{key} {edge.value}", data=data)  # type: ignore[arg-type]


def test_fault_log_pairs_each_clear_with_its_own_raise():
    log = FaultLog()
    for e, wall in [
        (_alarm(AlarmEdge.RAISED, "peer_lost/frigg", 10.0, action="station_keeping", detected_after_s=0.4), 1.0),
        (_alarm(AlarmEdge.RAISED, "peer_lost/vslam", 11.0), 2.0),
        (_alarm(AlarmEdge.RAISED, "peer_lost/frigg", 11.5, source="vslam"), 2.5),  # another source: its own
        (_alarm(AlarmEdge.CLEARED, "peer_lost/frigg", 12.0), 3.0),
        (_alarm(AlarmEdge.CLEARED, "sensor_frozen/depth", 13.0), 4.0),  # no raise on record: counted only
    ]:
        assert log.add(e.kind, e.source, e.t_s, e.message, e.data, wall)
    assert not log.add("mode", "njord", 1.0, "", {}, 0.0)
    rows = log.public()
    assert [(r["source"], r["code"], r["subject"], r["cleared_t_s"]) for r in rows] == [
        ("njord", "peer_lost", "frigg", 12.0),
        ("njord", "peer_lost", "vslam", None),
        ("vslam", "peer_lost", "frigg", None),
    ]
    assert rows[0]["action"] == "station_keeping" and rows[0]["detected_after_s"] == 0.4
    assert rows[0]["what"] == "peer_lost/frigg alarm" and "_wall" not in rows[0]
    assert log.orphan_clears == 1


def test_alarms_clear_when_the_overlapping_run_of_alarms_after_the_fault_has_ended():
    f = [
        {"t_s": 5.0, "cleared_t_s": 6.0},  # before the fault: not its alarm
        {"t_s": 10.2, "cleared_t_s": 11.0},
        {"t_s": 10.8, "cleared_t_s": 12.5},  # overlaps the first: the fault is over at 12.5
        {"t_s": 20.0, "cleared_t_s": None},  # later and separate: not part of it
    ]
    assert alarms_clear_at(f, 10.0, EXCURSION_WINDOW_S) == 12.5
    assert alarms_clear_at([{"t_s": 10.5, "cleared_t_s": None}], 10.0, 30.0) is None
    assert alarms_clear_at([{"t_s": 50.0, "cleared_t_s": 51.0}], 10.0, 30.0) is None  # outside the window


def test_excursion_is_the_largest_distance_from_the_position_at_the_fault_inside_the_window():
    # moving north 0.3 m/s from t = 0; the fault at t = 10.05 (between samples), cleared at 12
    track = [(t / 10, 0.03 * t, 0.0, 5.0) for t in range(0, 300)]
    ex = excursion(track, 10.05, 12.0)
    assert ex is not None and ex["ended_by"] == "alarms cleared" and ex["t1_s"] == 12.0
    assert ex["from"] == {"north": 3.0, "east": 0.0, "depth": 5.0}  # the sample at t = 10.0, before the fault
    assert ex["excursion_m"] == pytest.approx(0.6, abs=1e-6)  # 0.3 m/s from t = 10 to t = 12
    never = excursion(track, 10.0, None, window_s=5.0)
    assert never is not None and never["ended_by"] == "window" and never["excursion_m"] == pytest.approx(1.5)
    late = excursion(track, 10.0, 100.0, window_s=5.0)  # cleared after the window: the window ends it
    assert late is not None and late["t1_s"] == 15.0
    assert excursion([], 1.0, None) is None


def test_first_fault_is_the_earliest_runner_or_simulator_fault():
    process = [
        {"kind": "exit", "t_s": 1.0, "service": "njord"},  # a crash, not a scripted fault
        {"kind": "kill_service", "t_s": 30.0, "service": "njord", "_wall": 5.0},
    ]
    sim = [
        {"kind": "event_applied", "event": "cable_snag", "t_s": 2.0},
        {"kind": "event_applied", "event": "freeze_sensor", "sensor": "depth", "t_s": 20.0, "_wall": 4.0},
    ]
    assert first_fault(process, sim) == {"t_s": 20.0, "what": "freeze_sensor depth", "wall": 4.0}
    assert first_fault(process, [])["what"] == "kill_service njord"  # type: ignore[index]
    assert first_fault([], []) is None


# ---------------------------------------------------------------- the monitor's summary


def _truth(t: float, n: float, e: float, d: float) -> GroundTruth:
    return GroundTruth(
        step=round(t * 10), t_s=t, north=n, east=e, depth=d, heading=0, u=0, v=0, w=0, r=0, speed=0,
        altitude=5, thrust=[0.0] * 6,
    )  # fmt: skip


def test_monitor_lists_faults_process_faults_and_the_excursion():
    m = MissionMonitor(load_scenario(TRANSIT_DEMO))
    m.wall0 = 100.0
    for k in range(0, 200):  # 0.2 m/s north until 10 s, then drifting 0.05 m/s
        t = k / 10
        m.feed(_truth(t, 0.2 * min(t, 10.0) + 0.05 * max(0.0, t - 10.0), 0.0, 5.0), 100.0 + t)
    m.note_process_fault({"kind": "kill_service", "service": "njord", "t_s": 10.0, "message": "killed", "_wall": 110.0})
    m.note_process_fault({"kind": "restart", "service": "njord", "t_s": 11.0, "message": "again", "_wall": 111.0})
    m.feed(_alarm(AlarmEdge.RAISED, "esc_watchdog", 10.5, source="verdandi", detected_after_s=0.5), 110.3)
    m.feed(_alarm(AlarmEdge.RAISED, "peer_lost/njord", 10.1, source="frigg", action="none"), 110.2)
    m.feed(_alarm(AlarmEdge.CLEARED, "peer_lost/njord", 13.0, source="frigg"), 113.0)
    m.feed(_alarm(AlarmEdge.CLEARED, "esc_watchdog", 14.0, source="verdandi"), 114.0)
    s = m.summary(20.0, 1.0)
    assert [(f["source"], f["code"], f["subject"], f["cleared_t_s"]) for f in s["faults"]] == [
        ("frigg", "peer_lost", "njord", 13.0),
        ("verdandi", "esc_watchdog", "", 14.0),
    ]
    assert [(p["kind"], p["wall_s"]) for p in s["process_faults"]] == [("kill_service", 10.0), ("restart", 11.0)]
    assert all("_wall" not in p for p in s["process_faults"])
    fx = s["fault_excursion"]
    assert fx["fault"] == "kill_service njord" and fx["t1_s"] == 14.0 and fx["ended_by"] == "alarms cleared"
    assert s["fault_excursion_m"] == pytest.approx(0.2, abs=1e-3)  # 4 s at 0.05 m/s
    assert fx["first_alarm"]["code"] == "peer_lost" and fx["detected_after_s"] == pytest.approx(0.1)
    assert fx["detected_after_wall_s"] == pytest.approx(0.2)
    assert s["event_counts"] == {"frigg/alarm": 1, "frigg/alarm_cleared": 1, "verdandi/alarm": 1,
                                 "verdandi/alarm_cleared": 1}  # fmt: skip
    rows = fault_timeline(s)
    assert [r["by"] for r in rows] == ["rov run", "frigg", "verdandi", "rov run"]


def test_detection_counts_from_the_services_raise_stamp_not_from_a_late_arrival():
    """A router restart: the alarms are raised at once but held until the router is back (common.alarms.
    EventHold), so they arrive seconds later. Detection is from the raise stamp; the stamp stays out of
    the summary (it differs run to run)."""
    from common.alarms import RAISED_WALL

    m = MissionMonitor(load_scenario(TRANSIT_DEMO))
    for k in range(0, 200):
        m.feed(_truth(k / 10, 0.0, 0.0, 5.0), 100.0 + k / 10)
    m.note_process_fault({"kind": "router_restart", "service": None, "t_s": 10.0, "message": "router down",
                          "_wall": 110.0, "_wall_unix": 1_000_010.0})  # fmt: skip
    alarm = _alarm(AlarmEdge.RAISED, "peer_lost/verdandi", 10.0, source="njord")
    alarm.data[RAISED_WALL] = 1_000_010.4  # as Node.event stamps it
    m.feed(alarm, 112.5)
    fx = m.summary(20.0, 1.0)["fault_excursion"]
    assert fx["detected_after_wall_s"] == pytest.approx(0.4)  # not 2.5 s: when it arrived
    assert all(RAISED_WALL not in e for e in m.events) and RAISED_WALL not in json.dumps(m.summary(20.0, 1.0))


def test_a_run_without_faults_has_empty_fault_fields():
    m = MissionMonitor(load_scenario(TRANSIT_DEMO))
    m.feed(_truth(1.0, 0.0, 0.0, 5.0), 0.0)
    s = m.summary(1.0, 0.1)
    assert s["faults"] == [] and s["process_faults"] == []
    assert s["fault_excursion_m"] is None and s["fault_excursion"] is None


# ---------------------------------------------------------------- expectations


def _results(expect: dict, summary: dict) -> dict[str, tuple[object, bool]]:
    return {r["name"]: (r["actual"], r["passed"]) for r in evaluate(Expectations(**expect), summary)}


FAULTY = {
    "faults": [
        {"code": "peer_lost", "subject": "njord", "t_s": 1.0},
        {"code": "esc_watchdog", "subject": "", "t_s": 1.5},
    ],
    "fault_excursion_m": 0.42,
    "event_counts": {"frigg/resumed": 1, "verdandi/alarm": 1},
    "actions": [
        {"name": "Mapping", "end_s": None},  # interrupted by a kill: not finished
        {"name": "Mapping", "end_s": 30.0},
        {"name": "Transit", "end_s": 40.0, "failed": True},
    ],
}


def test_faults_detected_needs_every_code_and_accepts_code_and_subject():
    r = _results({"faults_detected": ["peer_lost", "esc_watchdog/"]}, FAULTY)
    assert r["faults_detected"] == (["esc_watchdog", "peer_lost"], True)
    assert _results({"faults_detected": ["peer_lost/njord"]}, FAULTY)["faults_detected"][1]
    assert not _results({"faults_detected": ["peer_lost/frigg"]}, FAULTY)["faults_detected"][1]
    assert not _results({"faults_detected": ["sensor_frozen"]}, FAULTY)["faults_detected"][1]
    assert not _results({"faults_detected": ["peer_lost"]}, {})["faults_detected"][1]


def test_max_position_excursion_compares_the_summary_figure_and_fails_without_a_fault():
    assert _results({"max_position_excursion_m": {"le": 1.0}}, FAULTY)["max_position_excursion_m"] == (0.42, True)
    assert not _results({"max_position_excursion_m": {"le": 0.4}}, FAULTY)["max_position_excursion_m"][1]
    assert _results({"max_position_excursion_m": {"le": 1.0}}, {"fault_excursion_m": None}) == {
        "max_position_excursion_m": (None, False)
    }


def test_no_faults_counts_the_alarms():
    assert _results({"no_faults": True}, {"faults": []})["no_faults"] == (0, True)
    assert _results({"no_faults": True}, FAULTY)["no_faults"] == (2, False)
    assert _results({"no_faults": False}, FAULTY)["no_faults"] == (2, True)


def test_events_include_and_actions_finished():
    assert _results({"events_include": ["frigg/resumed", "alarm"]}, FAULTY)["events_include"][1]
    assert not _results({"events_include": ["njord/resumed"]}, FAULTY)["events_include"][1]
    r = _results({"actions_finished": {"Mapping": 1, "Transit": 0}}, FAULTY)
    assert r["actions_finished"] == ({"Mapping": 1, "Transit": 0}, True)
    assert not _results({"actions_finished": {"Mapping": 2}}, FAULTY)["actions_finished"][1]


def test_the_new_expectations_load_from_a_scenario(tmp_path):
    text = TRANSIT_DEMO.read_text() + (
        "  faults_detected: [peer_lost/njord]\n  max_position_excursion_m: {le: 1.0}\n  no_faults: false\n"
        "  events_include: [frigg/resumed]\n  actions_finished: {Launch: 1}\n"
    )
    p = tmp_path / "x.yaml"
    p.write_text(text)
    exp = load_scenario(p).expect
    assert exp is not None and exp.faults_detected == ["peer_lost/njord"] and exp.no_faults is False
    p.write_text(TRANSIT_DEMO.read_text() + "  max_position_excursion_m: {lee: 1.0}\n")
    with pytest.raises(ScenarioError, match="max_position_excursion_m"):
        load_scenario(p)


# ---------------------------------------------------------------- the recording of a restarted service


def test_a_restarted_services_topics_are_checked_against_its_last_instance():
    published = {"rov/m/njord/nav": 50, "rov/m/frigg/setpoint": 100}
    recorded = {"rov/m/njord/nav": 130, "rov/m/frigg/setpoint": 100}  # 80 from the killed instance
    strict = compare_counts(published, recorded)
    assert not strict["all_match"]
    ok = compare_counts(published, recorded, {"njord"})
    assert ok["all_match"] and ok["topics"]["rov/m/njord/nav"] == {
        "published": 50, "recorded": 130, "match": True, "partial": True
    }  # fmt: skip
    lost = compare_counts(published, {"rov/m/njord/nav": 49, "rov/m/frigg/setpoint": 100}, {"njord"})
    assert not lost["all_match"]  # the last instance's own samples must all be there
    # a topic only the killed instance published on: the last one published nothing there
    only_first = compare_counts(published, {**recorded, "rov/m/njord/thrusters": 80}, {"njord"})
    assert only_first["all_match"] and only_first["topics"]["rov/m/njord/thrusters"]["published"] is None
