"""The shared peer watcher and lockstep recovery (issue 13) through a real router, with the four services as real
processes: a stray clock or a forged mission status changes nothing; a second Verdandi with the same vehicle
id is refused; a SIGKILLed or SIGSTOPped lockstep peer is named within 2 s, rejoins when restarted (or
woken) within the grace, and ends the run with "peer lost: njord" when it is not."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml
import zenoh

from common.codec import decode, encode
from common.messages import Clock, Event, MissionStatus
from common.session import make_config
from tests.conftest import ROOT, TRANSIT_DEMO

pytestmark = pytest.mark.integration

MODULES = {
    "verdandi": "services.verdandi_sim",
    "njord": "services.njord_control",
    "frigg": "services.frigg_autonomy",
    "vslam": "services.vslam_obstacles",
}
START_S = 90.0  # four Python services on a loaded 2-core machine take their time


def _scenario(path: Path, grace_s: float, **faults: float) -> Path:
    """transit_demo with a far end (the mission lasts well beyond the test), the given grace and faults."""
    sc = yaml.safe_load(TRANSIT_DEMO.read_text())
    sc["mission"]["end"]["north"] += 400
    sc["expect"] = {}
    sc["faults"] = {"peer_grace_s": grace_s, **faults}
    path.write_text(yaml.safe_dump(sc))
    return path


@dataclass
class Run:
    """One lockstep run: a router, the services, and what a test session sees of it."""

    endpoint: str
    scenario: Path
    logs: Path
    session: zenoh.Session
    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    steps: list[tuple[float, int]] = field(default_factory=list)  # (wall, step) of Verdandi's ticks
    final: list[Clock] = field(default_factory=list)
    events: list[tuple[float, Event]] = field(default_factory=list)
    cond: threading.Condition = field(default_factory=threading.Condition)

    def start(self, name: str, *extra: str) -> subprocess.Popen[bytes]:
        log = (self.logs / f"{name}.log").open("ab")
        cmd = [sys.executable, "-m", MODULES[name], "--scenario", str(self.scenario), "--connect", self.endpoint]
        p = subprocess.Popen([*cmd, *extra], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        log.close()
        self.procs[name] = p
        return p

    def step(self) -> int:
        with self.cond:
            return self.steps[-1][1] if self.steps else -1

    def wait(self, pred: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.2))
            return True

    def alarms(self, source: str, kind: str, subject: str | None) -> list[tuple[float, Event]]:
        with self.cond:
            return [(t, e) for t, e in self.events if e.source == source and e.kind == kind
                    and e.data.get("subject") == subject]  # fmt: skip

    def strays(self, source: str, topic: str) -> list[Event]:
        with self.cond:
            return [e for _, e in self.events if e.source == source and e.kind == "stray_message"
                    and e.data.get("topic") == topic]  # fmt: skip

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")[-3000:]


def _router(logs: Path) -> tuple[subprocess.Popen[bytes], str]:
    from rov.runner import free_endpoint

    ep = free_endpoint()
    log = (logs / "router.log").open("wb")
    p = subprocess.Popen([sys.executable, "-m", "rov.cli", "router", "--listen", ep], stdout=log, stderr=log)
    log.close()
    deadline = time.monotonic() + 30
    while True:
        try:
            zenoh.open(make_config("client", [ep], None, 1.0)).close()
            return p, ep
        except zenoh.ZError:
            if time.monotonic() > deadline or p.poll() is not None:
                p.kill()
                raise RuntimeError("router did not come up") from None
            time.sleep(0.1)


def _stop(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def _lockstep_run(tmp: Path, grace_s: float, **faults: float) -> Iterator[Run]:
    logs = tmp / "logs"
    logs.mkdir()
    router, ep = _router(logs)
    session = zenoh.open(make_config("client", [ep]))
    run = Run(ep, _scenario(tmp / "scenario.yaml", grace_s, **faults), logs, session)

    def on_clock(s: zenoh.Sample) -> None:
        c = decode(s.payload.to_bytes(), Clock)
        if s.attachment is None:  # our own stray ticks
            return
        with run.cond:
            (run.final.append(c) if c.final else run.steps.append((time.monotonic(), c.step)))
            run.cond.notify_all()

    def on_event(s: zenoh.Sample) -> None:
        e = decode(s.payload.to_bytes(), Event)
        with run.cond:
            run.events.append((time.monotonic(), e))
            run.cond.notify_all()

    subs = [session.declare_subscriber("rov/minerva/verdandi/clock", on_clock),
            session.declare_subscriber("rov/minerva/*/events", on_event)]  # fmt: skip
    try:
        for name in ("njord", "frigg", "vslam"):
            run.start(name)
        run.start("verdandi")
        assert run.wait(lambda: run.step() >= 20, START_S), run.log("verdandi")
        yield run
    finally:
        for p in run.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in run.procs.values():
            _stop(p)
        for s in subs:
            s.undeclare()
        session.close()
        _stop(router)


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    """A long lockstep run with a grace long enough for a restarted Njord to come up on a loaded machine."""
    yield from _lockstep_run(tmp_path_factory.mktemp("lockstep"), grace_s=40.0)


def _keeps_stepping(run: Run, steps: int, timeout: float = 30.0) -> bool:
    k0 = run.step()
    return run.wait(lambda: run.step() >= k0 + steps, timeout) and not run.final


def test_a_stray_clock_with_a_huge_step_freezes_nobody(lockstep: Run):
    k = lockstep.step()
    for step in (10**6, k + 1):  # far ahead, and plausible in step but not from Verdandi's session
        lockstep.session.put("rov/minerva/verdandi/clock", encode(Clock(step=step, t_s=step * 0.1, dt_s=0.1,
                             lockstep=True)), congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
    assert _keeps_stepping(lockstep, 30), lockstep.log("njord")
    for peer in ("njord", "frigg", "vslam"):
        assert lockstep.wait(lambda p=peer: len(lockstep.strays(p, "rov/minerva/verdandi/clock")) >= 2, 10), peer
    why = [e.data["why"] for e in lockstep.strays("njord", "rov/minerva/verdandi/clock")]
    assert all("is not the Verdandi this service follows" in str(w) for w in why), why


def test_a_forged_mission_status_completed_does_not_end_a_lockstep_run(lockstep: Run):
    k = lockstep.step()
    for step in range(k, k + 3):
        forged = MissionStatus(step=step, t_s=step * 0.1, state="completed", action="Transit", layer="deliberative",
                               plan=[], plan_index=0, north=0, east=0, depth=0, end_state="completed")  # fmt: skip
        lockstep.session.put("rov/minerva/frigg/status", encode(forged),
                             congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
    assert _keeps_stepping(lockstep, 30), lockstep.log("verdandi")
    assert lockstep.wait(lambda: len(lockstep.strays("verdandi", "rov/minerva/frigg/status")) >= 1, 10)
    assert "is not frigg's session" in str(lockstep.strays("verdandi", "rov/minerva/frigg/status")[0].data["why"])


def test_a_second_verdandi_with_the_same_vehicle_id_is_refused(lockstep: Run, tmp_path: Path):
    cmd = [sys.executable, "-m", MODULES["verdandi"], "--scenario", str(lockstep.scenario), "--connect",
           lockstep.endpoint]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "'minerva'" in p.stderr and "--vehicle" in p.stderr and "already running" in p.stderr
    assert _keeps_stepping(lockstep, 20)  # the first run never noticed


def test_a_killed_lockstep_peer_is_named_within_2_s_and_rejoins_when_restarted(lockstep: Run):
    k_kill = lockstep.step()
    t_kill = time.monotonic()
    lockstep.procs["njord"].send_signal(signal.SIGKILL)
    assert lockstep.wait(lambda: bool(lockstep.alarms("verdandi", "alarm", "njord")), 5), lockstep.log("verdandi")
    t_alarm, alarm = lockstep.alarms("verdandi", "alarm", "njord")[0]
    assert t_alarm - t_kill < 2.0
    assert alarm.data["code"] == "peer_lost" and "njord" in alarm.message
    time.sleep(1.0)
    stalled_at = lockstep.step()
    assert stalled_at <= k_kill + 2  # lockstep waits for the lost peer
    lockstep.procs["njord"].wait(5)
    lockstep.start("njord")  # a new process, inside the grace: it joins the step in flight
    assert lockstep.wait(lambda: lockstep.step() >= stalled_at + 30, 60), lockstep.log("njord")
    assert not lockstep.final, lockstep.final
    assert lockstep.alarms("verdandi", "alarm_cleared", "njord")
    assert len(lockstep.alarms("verdandi", "alarm", "njord")) == 1  # raised once, never re-sent


def test_a_hung_lockstep_peer_is_named_within_2_s_and_rejoins_when_it_wakes(lockstep: Run):
    """SIGSTOP keeps the process and its socket: only the link lease (common.session.LINK_LEASE_MS) ends its
    session and its token. On SIGCONT the service finds its session gone, reconnects, re-declares its token
    and answers the step Verdandi has been re-sending."""
    t_stop = time.monotonic()
    lockstep.procs["njord"].send_signal(signal.SIGSTOP)
    try:
        assert lockstep.wait(lambda: bool(lockstep.alarms("verdandi", "alarm", "njord")), 8), lockstep.log("verdandi")
        t_alarm, alarm = lockstep.alarms("verdandi", "alarm", "njord")[0]
        assert t_alarm - t_stop < 2.0, t_alarm - t_stop
        assert alarm.data["code"] == "peer_lost"
        stalled_at = lockstep.step()
    finally:
        lockstep.procs["njord"].send_signal(signal.SIGCONT)
    assert lockstep.wait(lambda: lockstep.step() >= stalled_at + 30, 60), lockstep.log("njord")
    assert not lockstep.final, lockstep.final
    assert lockstep.alarms("verdandi", "alarm_cleared", "njord")
    assert len(lockstep.alarms("verdandi", "alarm", "njord")) == 1


def test_peers_waiting_on_a_slow_peer_do_not_take_it_for_a_lost_clock(tmp_path: Path):
    """Frigg stopped for 0.8 s, under the link lease (1 s), so its token stays and Verdandi only waits (no
    re-sends). Njord and VSLAM acked the step and hear no tick for over twice their sensor timeout (0.3 s
    here): they ask Verdandi (its lockstep queryable), which answers that it waits for Frigg, so no
    sensors_lost. Without the question both raise it."""
    for run in _lockstep_run(tmp_path, grace_s=40.0, sensor_timeout_s=0.3):
        for _ in range(3):
            stalled_at = run.step()
            run.procs["frigg"].send_signal(signal.SIGSTOP)
            try:
                time.sleep(0.8)
            finally:
                run.procs["frigg"].send_signal(signal.SIGCONT)
            assert run.wait(lambda k=stalled_at, r=run: r.step() >= k + 20, 60), run.log("frigg")
        for p in ("njord", "vslam"):
            lost = [e for _, e in run.alarms(p, "alarm", None) if e.data.get("code") == "sensors_lost"]
            assert not lost, (p, lost)
        assert not run.alarms("verdandi", "alarm", "frigg") and not run.final, run.final


@pytest.fixture
def short_grace(tmp_path: Path) -> Iterator[Run]:
    yield from _lockstep_run(tmp_path, grace_s=3.0)


def test_a_lockstep_peer_that_does_not_return_ends_the_run_with_the_reason(short_grace: Run):
    run = short_grace
    t_kill = time.monotonic()
    run.procs["njord"].send_signal(signal.SIGKILL)
    assert run.wait(lambda: bool(run.final), 20), run.log("verdandi")
    took = time.monotonic() - t_kill
    assert run.final[0].reason == "peer lost: njord"
    assert 3.0 <= took < 8.0, took  # the grace, not --step-timeout-s (30 s)

    def finished() -> list[Event]:
        return [e for _, e in run.events if e.source == "verdandi" and e.kind == "finished"]

    assert run.wait(lambda: bool(finished()), 5)
    assert finished()[0].message == "peer lost: njord"
    assert [e.data.get("subject") for _, e in run.events if e.source == "verdandi" and e.kind == "alarm"] == ["njord"]


def test_peers_report_sensors_lost_when_verdandi_dies_and_follow_a_restarted_one(short_grace: Run):
    run = short_grace
    t_kill = time.monotonic()
    run.procs["verdandi"].send_signal(signal.SIGKILL)
    run.procs["verdandi"].wait(5)
    peers = ("njord", "frigg", "vslam")
    assert run.wait(lambda: all(run.alarms(p, "alarm", None) for p in peers), 10), run.log("njord")
    for p in peers:
        t_alarm, alarm = run.alarms(p, "alarm", None)[0]
        assert alarm.data["code"] == "sensors_lost" and t_alarm - t_kill < 1.0, (p, t_alarm - t_kill, alarm)
    n_before = len(run.steps)
    run.start("verdandi")  # a new run: its steps start again at 0

    def new_steps() -> list[int]:
        return [k for _, k in run.steps[n_before:]]

    assert run.wait(lambda: len(new_steps()) >= 30, 90), run.log("verdandi")
    assert new_steps()[:3] == [0, 1, 2]  # every peer answered the new run's first ticks
    assert run.wait(lambda: all(run.alarms(p, "alarm_cleared", None) for p in peers), 10)
    assert not any(run.strays(p, "rov/minerva/verdandi/clock") for p in peers)  # a restart is not stray
