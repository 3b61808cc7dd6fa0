"""Njord's fault promises (issue 13) through a real router with real processes in real time, judged from the
truth topic: a frozen depth sensor is dropped with one alarm and the estimate stays on the truth; a hung Frigg
(SIGSTOP) leaves the vehicle keeping station within 1 s with one alarm, cleared once when Frigg continues."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from common.codec import decode, encode
from common.messages import Clock, Event, GroundTruth, NavEstimate, NjordStatus, Setpoint
from common.scenario import load_scenario
from common.session import make_config
from rov.runner import SERVICE_MODULES
from tests.conftest import ROOT, TRANSIT_DEMO

pytestmark = pytest.mark.integration

REALTIME = "5"


class Run:
    """A client session that records what the test needs, by key, decoded; and the service processes."""

    def __init__(self, endpoint: str, tmp: Path) -> None:
        self.session = zenoh.open(make_config("client", [endpoint]))
        self.endpoint, self.tmp = endpoint, tmp
        self.lock = threading.Lock()
        self.truth: dict[int, GroundTruth] = {}
        self.nav: dict[int, NavEstimate] = {}
        self.status: list[NjordStatus] = []
        self.events: list[Event] = []
        self.t = 0.0
        self.subs: list[Any] = []
        self.tokens: list[Any] = []
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: list[Any] = []
        self._on("verdandi/truth", GroundTruth, self._truth)
        self._on("njord/nav", NavEstimate, lambda m: self.nav.__setitem__(m.step, m))
        self._on("njord/status", NjordStatus, self.status.append)
        self._on("njord/events", Event, self.events.append)

    def _on(self, topic: str, model: type, handle: Callable[[Any], None]) -> None:
        def cb(s: zenoh.Sample) -> None:
            msg = decode(s.payload.to_bytes(), model)
            with self.lock:
                handle(msg)

        self.subs.append(self.session.declare_subscriber(f"rov/minerva/{topic}", cb))

    def _truth(self, m: GroundTruth) -> None:
        self.truth[m.step] = m
        self.t = max(self.t, m.t_s)

    def start(self, name: str, module: str, scenario: Path, *extra: str) -> subprocess.Popen[bytes]:
        log = (self.tmp / f"{name}.log").open("wb")
        self.logs.append(log)
        cmd = [sys.executable, "-m", module, "--scenario", str(scenario), "--connect", self.endpoint, *extra]
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        self.procs[name] = p
        return p

    def wait_until(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if cond():
                    return
            time.sleep(0.02)
        logs = {n: (self.tmp / f"{n}.log").read_text()[-1500:] for n in self.procs}
        raise AssertionError(f"timed out waiting for {what} (t={self.t:.1f} s): {logs}")

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        for x in (*self.tokens, *self.subs):
            x.undeclare()
        for f in self.logs:
            f.close()
        self.session.close()

    def alarms(self, prefix: str) -> list[Event]:
        return [e for e in self.events if e.kind in ("alarm", "alarm_cleared") and str(e.data.get("code")) == prefix]


def _scenario(tmp: Path, events: list[dict[str, Any]]) -> Path:
    doc = yaml.safe_load(TRANSIT_DEMO.read_text())
    doc["events"] = events
    path = tmp / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    load_scenario(path)  # valid
    return path


def test_a_frozen_depth_sensor_is_dropped_with_one_alarm_and_the_estimate_stays_on_the_truth(router_endpoint, tmp_path):
    freeze_at, freeze_s, until = 8.0, 10.0, 26.0
    scenario = _scenario(tmp_path, [{"at_s": freeze_at, "event": "freeze_sensor", "sensor": "depth",
                                     "duration_s": freeze_s}])  # fmt: skip
    s0 = load_scenario(scenario).vehicle.start
    r = Run(router_endpoint, tmp_path)
    pub_sp = r.session.declare_publisher("rov/minerva/frigg/setpoint", congestion_control=zenoh.CongestionControl.BLOCK)

    def on_clock(s: zenoh.Sample) -> None:  # Frigg's part: 8 m north and 3 m down, so the depth changes
        c = decode(s.payload.to_bytes(), Clock)
        pub_sp.put(encode(Setpoint(step=c.step, t_s=c.t_s, action="Descent", north=s0.north + 8, east=s0.east,
                                   depth=s0.depth + 3, heading=0.0, surge=0.3, heave=0.2)))  # fmt: skip

    r.subs.append(r.session.declare_subscriber("rov/minerva/verdandi/clock", on_clock))
    r.tokens = [r.session.liveliness().declare_token(f"rov/minerva/{s}/alive") for s in ("frigg", "vslam")]
    try:
        r.start("njord", "services.njord_control", scenario)
        r.start("verdandi", "services.verdandi_sim", scenario, "--realtime", REALTIME)
        r.wait_until(lambda: r.t >= until, 60, f"t = {until} s")
    finally:
        r.close()
    frozen = r.alarms("sensor_frozen")
    assert [(e.kind, e.data.get("subject")) for e in frozen] == [("alarm", "depth"), ("alarm_cleared", "depth")], [
        (e.t_s, e.kind, e.message) for e in r.events
    ]
    raised, cleared = frozen
    assert freeze_at < raised.t_s <= freeze_at + 1.0 and 0.0 < float(raised.data["detected_after_s"]) <= 1.0
    assert raised.data["action"] == "sensor dropped"
    assert freeze_at + freeze_s < cleared.t_s <= freeze_at + freeze_s + 3.0
    assert not r.alarms("sensor_jump")  # one fault, one alarm
    during = [s for s in r.status if raised.t_s <= s.t_s < cleared.t_s]
    assert during and all("depth frozen" in s.alarm for s in during)  # the state, every step, on the status topic
    steps = sorted(set(r.truth) & set(r.nav))
    errors = [abs(r.truth[k].depth - r.nav[k].depth) for k in steps if r.truth[k].t_s >= 2.0]
    after = raised.data["detected_after_s"]
    print(f"freeze: raised {raised.t_s:.1f} s (after {after} s), cleared {cleared.t_s:.1f} s, "
          f"max |nav - truth| depth {max(errors):.3f} m over {len(errors)} steps")  # fmt: skip
    assert len(errors) > 150 and max(errors) < 0.3, max(errors)
    moved = [r.truth[k].depth for k in steps if freeze_at <= r.truth[k].t_s < freeze_at + freeze_s]
    assert max(moved) - min(moved) > 0.5  # the depth changed under the frozen reading: it did matter


def test_a_hung_frigg_leaves_njord_keeping_station_within_a_second_with_one_alarm(router_endpoint, tmp_path):
    hang_s = 12.0
    r = Run(router_endpoint, tmp_path)
    setpoints: list[Setpoint] = []
    r._on("frigg/setpoint", Setpoint, setpoints.append)
    try:
        for name in ("njord", "frigg", "vslam"):
            r.start(name, SERVICE_MODULES[name], TRANSIT_DEMO)
        r.start("verdandi", SERVICE_MODULES["verdandi"], TRANSIT_DEMO, "--realtime", REALTIME)
        # under way in the descent to the operation site
        r.wait_until(lambda: r.t >= 15.0 and r.truth[max(r.truth)].speed > 0.15, 90, "the vehicle under way")
        os.kill(r.procs["frigg"].pid, signal.SIGSTOP)
        with r.lock:
            t_stop = r.t
            at_stop = r.truth[max(r.truth)]
        r.wait_until(lambda: r.t >= t_stop + hang_s, 30, "the hang")
        before_cont = list(setpoints)  # after SIGCONT, Frigg can still put setpoints of steps before the hang
        os.kill(r.procs["frigg"].pid, signal.SIGCONT)
        t_cont = r.t
        back = lambda: any(e.kind == "alarm_cleared" and e.t_s > t_cont for e in r.alarms("setpoint_timeout"))  # noqa: E731
        r.wait_until(lambda: back() or r.t >= t_cont + 15.0, 30, "Frigg back")
    finally:
        r.close()
    # (a Frigg slow to start, planning on a busy machine, may have been waited for the same way at the start)
    timeouts = [e for e in r.alarms("setpoint_timeout") if e.t_s >= t_stop]
    assert [e.kind for e in timeouts] == ["alarm", "alarm_cleared"], [(e.t_s, e.kind, e.message) for e in r.events]
    raised, cleared = timeouts
    last_sp = max(sp.t_s for sp in before_cont)  # the last one Frigg put before it hung
    # station keeping at the timeout, 1 s of vehicle time after the last setpoint: at the first step Njord
    # handled from then on (in real time it steps on the newest tick, so a loaded machine can make it skip one)
    due = min(s.t_s for s in r.status if s.t_s >= last_sp + 1.0 - 1e-6)
    assert raised.t_s == pytest.approx(due) and due - last_sp <= 1.0 + 0.3, (last_sp, due, raised.t_s)
    assert raised.t_s - t_stop <= 1.0 + 0.3  # and of the hang (one step of real-time slack each side)
    assert raised.data["action"] == "station keeping" and cleared.t_s > t_cont
    during = [s for s in r.status if raised.t_s <= s.t_s < t_cont]
    assert during and all(s.alarm_code == "setpoint_timeout" and s.mode == "station_keeping" for s in during)
    hold = [t for t in r.truth.values() if raised.t_s <= t.t_s <= t_cont]
    p_raise = min(hold, key=lambda t: t.t_s)
    excursion = max(math.dist((t.north, t.east, t.depth), (p_raise.north, p_raise.east, p_raise.depth)) for t in hold)
    from_stop = max(math.dist((t.north, t.east, t.depth), (at_stop.north, at_stop.east, at_stop.depth)) for t in hold)
    print(
        f"hang at {t_stop:.1f} s ({at_stop.speed:.2f} m/s), last setpoint {last_sp:.1f} s, alarm {raised.t_s:.1f} s, "
        f"cleared {cleared.t_s:.1f} s; excursion from the hold {excursion:.2f} m, from the hang {from_stop:.2f} m"
    )
    assert excursion < 0.6 and from_stop < 1.0, (excursion, from_stop)
    assert max(t.speed for t in hold if t.t_s >= raised.t_s + 5.0) < 0.06  # stopped, and holding
