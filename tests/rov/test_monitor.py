"""The mission monitor's summary: the final position is judged against the goal in force at the end, and
every goal change is on record (issue 11, item 2)."""

from __future__ import annotations

from typing import ClassVar

from common.messages import Event, GroundTruth
from common.scenario import load_scenario
from rov.monitor import MissionMonitor
from rov.report import render
from tests.conftest import TRANSIT_DEMO


def _truth(t: float, n: float, e: float, d: float) -> GroundTruth:
    return GroundTruth(
        step=int(t * 10), t_s=t, north=n, east=e, depth=d, heading=0, u=0, v=0, w=0, r=0, speed=0, altitude=5,
        thrust=[0.0] * 6,
    )  # fmt: skip


def _goal_changed(t: float, source: str, n: float, e: float, d: float) -> Event:
    data = {"source": source, "north": n, "east": e, "depth": d}
    return Event(source="frigg", kind="goal_changed", t_s=t, message="end moved", data=data)


def test_final_error_is_measured_against_the_goal_in_force():
    sc = load_scenario(TRANSIT_DEMO)
    end = sc.mission.end
    new = (end.north + 40.0, end.east - 50.0, 3.0)
    m = MissionMonitor(sc)
    m.feed(_truth(10.0, end.north, end.east, end.depth), 0.0)
    m.feed(_goal_changed(20.0, "scenario", end.north + 5.0, end.east, 0.0), 0.0)
    m.feed(_goal_changed(30.0, "operator", *new), 0.0)
    m.feed(_truth(90.0, new[0] + 0.003, new[1], new[2]), 0.0)
    s = m.summary(1.0, 0.1)
    assert s["final_position_error_m"] == 0.003
    assert s["final_goal"] == {"north": new[0], "east": new[1], "depth": new[2]}
    assert [(g["t_s"], g["source"]) for g in s["goal_changes"]] == [(20.0, "scenario"), (30.0, "operator")]
    assert s["goal_changes"][1]["end"] == s["final_goal"]


def test_without_goal_changes_the_scenario_end_is_the_goal():
    sc = load_scenario(TRANSIT_DEMO)
    end = sc.mission.end
    m = MissionMonitor(sc)
    m.feed(_truth(5.0, end.north + 3.0, end.east + 4.0, end.depth), 0.0)
    s = m.summary(1.0, 0.1)
    assert s["final_position_error_m"] == 5.0
    assert s["final_goal"] == {"north": end.north, "east": end.east, "depth": end.depth}
    assert s["goal_changes"] == []


def test_goal_changed_from_another_source_or_with_bad_numbers_is_ignored():
    sc = load_scenario(TRANSIT_DEMO)
    m = MissionMonitor(sc)
    m.feed(Event(source="verdandi", kind="goal_changed", t_s=1.0, data={"north": 0.0, "east": 0.0, "depth": 0.0}), 0)
    m.feed(Event(source="frigg", kind="goal_changed", t_s=2.0, data={"north": "x", "east": 0.0, "depth": 0.0}), 0)
    assert m.summary(1.0, 0.1)["goal_changes"] == []


def test_report_lists_the_goal_changes():
    sc = load_scenario(TRANSIT_DEMO)
    m = MissionMonitor(sc)
    m.feed(_goal_changed(30.0, "operator", 1.0, 2.0, 3.0), 0.0)
    m.feed(_truth(40.0, 1.0, 2.0, 3.0), 0.0)

    class _Log:  # the report reads the action timeline from the log's status rows
        status: ClassVar[list] = []

    text = render(m.summary(1.0, 0.1), _Log(), [])  # type: ignore[arg-type]
    assert "## Goal changes" in text and "t = 30.0 s by operator: end N 1.0 E 2.0 D 3.0" in text
    assert "final goal N 1.0 E 2.0 D 3.0 (after 1 goal change)" in text


def test_an_action_a_restarted_frigg_resumes_is_one_action_not_two():
    m = MissionMonitor(load_scenario(TRANSIT_DEMO))

    def ev(t: float, kind: str, **data: object) -> None:
        m.feed(Event(source="frigg", kind=kind, t_s=t, data={"action": "Mapping", "layer": "local", **data}), 0.0)

    ev(10.0, "action_started")
    ev(25.0, "action_started", resumed=True)  # Frigg was killed and came back from its journal
    ev(40.0, "action_finished")
    ev(50.0, "action_started", resumed=True)  # nothing open to resume: a new entry
    assert [(a["name"], a["start_s"], a["end_s"], a.get("resumed_s")) for a in m.actions] == [
        ("Mapping", 10.0, 40.0, [25.0]),
        ("Mapping", 50.0, None, None),
    ]


def test_a_reactive_action_open_when_frigg_died_ends_at_its_last_status_when_frigg_resumes():
    """The reactive layer is not journaled: a restarted Frigg starts it afresh, so the take-over that was in
    force ended with the process (at its last status); the deliberative action it resumes stays open."""
    from common.messages import MissionStatus

    m = MissionMonitor(load_scenario(TRANSIT_DEMO))

    def ev(t: float, kind: str, **data: object) -> None:
        m.feed(Event(source="frigg", kind=kind, t_s=t, data=dict(data)), 0.0)

    ev(10.0, "action_started", action="Transit", layer="global")
    ev(20.0, "action_started", action="ObstacleAvoidance", layer="reactive")
    status = {"layer": "reactive", "plan": [], "plan_index": 0, "north": 0.0, "east": 0.0, "depth": 5.0}
    m.feed(MissionStatus(step=230, t_s=23.0, state="running", action="Transit", **status), 0.0)
    ev(31.0, "resumed")  # killed after 23 s, back from its journal at 31 s
    ev(31.0, "action_started", action="Transit", layer="global", resumed=True)
    got = [(a["name"], a["start_s"], a["end_s"], a.get("interrupted")) for a in m.actions]
    assert got == [("Transit", 10.0, None, None), ("ObstacleAvoidance", 20.0, 23.0, "frigg restarted")]
