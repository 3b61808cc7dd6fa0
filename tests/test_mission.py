"""Frigg's fixed global-navigation sequence and its action conditions."""

import math

from common.messages import NavEstimate
from common.scenario import load_scenario
from services.frigg_autonomy.mission import Inputs, Launch, Mission, Transit, global_plan
from tests.conftest import TRANSIT_DEMO

SC = load_scenario(TRANSIT_DEMO)


def nav(n, e, d, psi=0.0, q=1.0) -> NavEstimate:
    return NavEstimate(step=0, t_s=0, north=n, east=e, depth=d, heading=psi, u=0, v=0, w=0, r=0, quality=q)


def x(t, nv, fresh=True) -> Inputs:
    return Inputs(t=t, nav=nv, obstacle=None, nav_fresh=fresh, feed_fresh=fresh)


def test_transit_demo_plan_is_the_thesis_sequence():
    assert [a.name for a in global_plan(SC).actions] == [
        "Launch",
        "Descent",
        "Transit",
        "Operation",
        "Transit",
        "Descent",
    ]


def test_one_metre_rule_drops_unneeded_moves():
    start = SC.vehicle.start.model_copy(update={"depth": 14.5})
    m = SC.mission.model_copy(update={"end": SC.mission.operation_site.model_copy(update={"north": 7036902.5})})
    sc = SC.model_copy(update={"vehicle": SC.vehicle.model_copy(update={"start": start}), "mission": m})
    assert [a.name for a in global_plan(sc).actions] == ["Launch", "Transit", "Operation"]


def test_launch_restarts_its_ten_seconds_on_a_failed_check():
    la = Launch()
    la.start(x(0.0, nav(0, 0, 10)))
    for t in range(0, 6):
        assert la.update(x(float(t), nav(0, 0, 10)))[1] == "running"
    assert la.update(x(6.0, nav(0, 0, 10, q=0.5)))[1] == "running"  # a sensor is bad: restart
    assert la.update(x(7.0, nav(0, 0, 10)))[1] == "running"
    assert la.update(x(16.5, nav(0, 0, 10)))[1] == "running"
    assert la.update(x(17.0, nav(0, 0, 10)))[1] == "finished"
    assert la.restarts == 1


def test_transit_finishes_within_one_metre_and_points_along_the_motion():
    tr = Transit(10.0, 10.0, 15.0)
    tr.start(x(0, nav(0, 0, 15)))
    cmd, st = tr.update(x(1, nav(0, 0, 15)))
    assert st == "running" and math.degrees(cmd.heading) == 45.0 and cmd.surge == 0.3
    assert tr.update(x(2, nav(9.4, 9.4, 15)))[1] == "finished"


def test_mission_runs_the_plan_and_holds_station_at_the_end():
    m = Mission(global_plan(SC).actions)
    cmd, ev = m.step(x(0.0, None, fresh=False))
    assert cmd is None and m.state == "waiting"
    site, end = SC.mission.operation_site, SC.mission.end
    s = SC.vehicle.start
    t = 0.1
    cmd, ev = m.step(x(t, nav(s.north, s.east, s.depth)))
    assert m.action == "Launch" and [e.kind for e in ev] == ["action_started"]
    poses = (
        [(s.north, s.east, s.depth)] * 101
        + [(s.north, s.east, site.depth)]
        + [(site.north, site.east, site.depth)] * 2
        + [(end.north, end.east, site.depth), (end.north, end.east, end.depth)]
    )
    seen = []
    for p in poses:
        t += 0.1
        cmd, ev = m.step(x(t, nav(*p)))
        seen += [(e.kind, e.action) for e in ev]
    assert m.state == "completed" and m.end_state == "completed"
    assert [a for k, a in seen if k == "action_finished"] == [
        "Launch",
        "Descent",
        "Transit",
        "Operation",
        "Transit",
        "Descent",
    ]
    assert cmd.action == "StationKeeping" and (cmd.north, cmd.east, cmd.depth) == (end.north, end.east, end.depth)


def test_the_global_plan_comes_from_the_planner_with_the_scenario_method():
    for method in ("bfs", "hps", "ffs", "hffs"):
        sc = SC.model_copy(update={"mission": SC.mission.model_copy(update={"global_method": method})})
        gp = global_plan(sc)
        assert gp.method == method and len(gp.steps) == 6
        assert gp.steps[0] == "(launch rov)" and gp.steps[-1] == "(descent rov v2 v3)"
    site, end = SC.mission.operation_site, SC.mission.end
    acts = global_plan(SC).actions
    assert (acts[1].depth, acts[1].at) == (site.depth, (SC.vehicle.start.north, SC.vehicle.start.east))
    assert (acts[2].north, acts[2].east, acts[2].depth) == (site.north, site.east, site.depth)
    assert (acts[4].north, acts[4].east, acts[4].depth) == (end.north, end.east, site.depth)
    assert (acts[5].depth, acts[5].at) == (end.depth, (end.north, end.east))


def test_a_mission_without_a_plan_fails_safely_and_keeps_station():
    m = Mission([], state="failed", end_state="failed", reason="no global plan")
    cmd, ev = m.step(x(1.0, nav(5, 6, 7)))
    assert cmd is not None and cmd.action == "StationKeeping" and (cmd.north, cmd.east, cmd.depth) == (5, 6, 7)
    assert m.end_state == "failed" and ev == []
