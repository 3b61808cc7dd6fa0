"""Njord's alarms through a real router (issue 11, item 3): with no Frigg the setpoint watchdog raises its
alarm once, clears it once when setpoints come, raises it once more when they stop. The ongoing state is on
the status topic, never re-sent as an event every step (it was: 677 events in 65 s)."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest
import zenoh

from common.codec import decode, encode
from common.messages import Clock, Event, NjordStatus, Setpoint
from common.scenario import load_scenario
from common.session import make_config
from tests.conftest import ROOT, TRANSIT_DEMO

pytestmark = pytest.mark.integration

SETPOINTS_FROM_S, SETPOINTS_UNTIL_S, RUN_UNTIL_S = 10.0, 20.0, 32.0


def _code(m: NjordStatus) -> tuple[float, str]:
    return m.t_s, m.alarm_code


def test_setpoint_watchdog_alarm_is_an_event_only_when_raised_and_cleared(router_endpoint, tmp_path):
    sc = load_scenario(TRANSIT_DEMO)
    start = sc.vehicle.start
    session = zenoh.open(make_config("client", [router_endpoint]))
    events: list[Event] = []
    statuses: list[tuple[float, str]] = []
    done = threading.Event()
    pub_sp = session.declare_publisher("rov/minerva/frigg/setpoint", congestion_control=zenoh.CongestionControl.BLOCK)

    def on_clock(s: zenoh.Sample) -> None:
        c = decode(s.payload.to_bytes(), Clock)
        if SETPOINTS_FROM_S <= c.t_s < SETPOINTS_UNTIL_S:  # Frigg's part, for ten seconds only
            sp = Setpoint(step=c.step, t_s=c.t_s, action="Hold", north=start.north, east=start.east,
                          depth=start.depth, heading=start.heading, surge=0.1)  # fmt: skip
            pub_sp.put(encode(sp))
        if c.t_s >= RUN_UNTIL_S:
            done.set()

    subs = [
        session.declare_subscriber("rov/minerva/verdandi/clock", on_clock),
        session.declare_subscriber(
            "rov/minerva/njord/events", lambda s: events.append(decode(s.payload.to_bytes(), Event))
        ),
        session.declare_subscriber(
            "rov/minerva/njord/status",
            lambda s: statuses.append(_code(decode(s.payload.to_bytes(), NjordStatus))),
        ),
    ]
    # stand in for Frigg's and the feed's presence, so Verdandi starts ticking
    tokens = [session.liveliness().declare_token(f"rov/minerva/{s}/alive") for s in ("frigg", "vslam")]
    common = ["--scenario", str(TRANSIT_DEMO), "--connect", router_endpoint]
    logs = [(tmp_path / f"{n}.log").open("wb") for n in ("verdandi", "njord")]
    procs = [
        subprocess.Popen([sys.executable, "-m", "services.njord_control", *common], stdout=logs[1],
                         stderr=subprocess.STDOUT, cwd=ROOT),
        subprocess.Popen([sys.executable, "-m", "services.verdandi_sim", *common, "--realtime", "20"],
                         stdout=logs[0], stderr=subprocess.STDOUT, cwd=ROOT),
    ]  # fmt: skip
    try:
        assert done.wait(90), (tmp_path / "verdandi.log").read_text()[-2000:]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        for t in tokens:
            t.undeclare()
        for s in subs:
            s.undeclare()
        for f in logs:
            f.close()
        session.close()
    kinds = [(e.kind, e.data.get("code")) for e in events if e.kind in ("alarm", "alarm_cleared")]
    assert kinds == [
        ("alarm", "setpoint_timeout"),
        ("alarm_cleared", "setpoint_timeout"),
        ("alarm", "setpoint_timeout"),
    ], [(e.t_s, e.kind, e.message) for e in events]
    # ... while the status topic carried the alarm on every step it lasted (about 9 s + 11 s at 10 Hz; at 20x
    # real time on a busy machine Njord may skip steps, so: every status in the windows, and many of them)
    edges = [e.t_s for e in events if e.kind in ("alarm", "alarm_cleared")]
    windows = [(edges[0], edges[1]), (edges[2], RUN_UNTIL_S)]
    inside = [c for t, c in statuses if any(a <= t < b for a, b in windows)]
    outside = [c for t, c in statuses if edges[1] <= t < edges[2]]
    assert len(inside) > 60 and set(inside) == {"setpoint_timeout"} and set(outside) == {""}
