"""The ESC watchdog through the real system (issue 13, row 1): Verdandi, Njord, Frigg and the obstacle feed
as real processes on a real router, in real time, running transit_demo. Njord is SIGKILLed mid-transit:
within ``faults.esc_timeout_s`` (0.5 s of vehicle time) of Njord's last command the vehicle's own failsafe
must brake it to rest (within a metre of where it was) and stop the rotors, nothing drive it on, and
Verdandi publish one esc_watchdog alarm. Before that,
a hang (SIGSTOP, which keeps the liveliness token) raises it once and SIGCONT clears it once. Everything
about the vehicle is read from the truth topic."""

from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
import zenoh

from common.codec import decode
from common.messages import Event, GroundTruth, MissionStatus, ThrusterCommand
from common.session import make_config
from tests.conftest import ROOT, TRANSIT_DEMO

pytestmark = pytest.mark.integration

REALTIME = 2.0  # 0.5 s of vehicle time is 250 ms of wall time: slack for a loaded machine
ESC_TIMEOUT_S = 0.5  # the default of faults.esc_timeout_s (transit_demo has no faults: block)
SPIN_DOWN_S = 1.0  # rotor lag (0.2 s time constant): five time constants to stop from full speed


class Watch:
    """What the test sees on the router: truth samples, Njord's last command, Verdandi's events, Frigg's action."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.truth: list[GroundTruth] = []
        self.last_cmd: ThrusterCommand | None = None
        self.events: list[Event] = []
        self.action = ""

        def on_truth(s: zenoh.Sample) -> None:
            with self.lock:
                self.truth.append(decode(s.payload.to_bytes(), GroundTruth))

        def on_cmd(s: zenoh.Sample) -> None:
            self.last_cmd = decode(s.payload.to_bytes(), ThrusterCommand)

        def on_event(s: zenoh.Sample) -> None:
            with self.lock:
                self.events.append(decode(s.payload.to_bytes(), Event))

        def on_status(s: zenoh.Sample) -> None:
            self.action = decode(s.payload.to_bytes(), MissionStatus).action

        self.subs = [
            session.declare_subscriber("rov/minerva/verdandi/truth", on_truth),
            session.declare_subscriber("rov/minerva/njord/thrusters", on_cmd),
            session.declare_subscriber("rov/minerva/verdandi/events", on_event),
            session.declare_subscriber("rov/minerva/frigg/status", on_status),
        ]

    @property
    def t(self) -> float:
        with self.lock:
            return self.truth[-1].t_s if self.truth else -1.0

    def until(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            assert time.monotonic() < deadline, f"timed out waiting for {what} (t = {self.t:.1f} s)"
            time.sleep(0.02)

    def alarms(self) -> list[tuple[str, float]]:
        with self.lock:
            return [(e.kind, e.t_s) for e in self.events
                    if e.kind in ("alarm", "alarm_cleared") and e.data.get("code") == "esc_watchdog"]  # fmt: skip

    def esc_clear(self) -> bool:
        """The watchdog's alarm is not active (never raised, or cleared since)."""
        a = self.alarms()
        return not a or a[-1][0] == "alarm_cleared"

    def truth_between(self, t0: float, t1: float = math.inf) -> list[GroundTruth]:
        with self.lock:
            return [g for g in self.truth if t0 <= g.t_s <= t1]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def spawn(module: str, endpoint: str, log: Path, *extra: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", module, "--connect", endpoint, *extra],
                            stdout=log.open("ab"), stderr=subprocess.STDOUT, cwd=ROOT, env=env)  # fmt: skip


def transit_demo_at_depth(tmp_path: Path) -> Path:
    """transit_demo starting at its transit depth (15 m), so the transit begins after the launch, ~15 s in,
    not after a 40 s descent: the same mission, a shorter test."""
    sc = yaml.safe_load(TRANSIT_DEMO.read_text())
    sc["vehicle"]["start"]["depth"] = sc["mission"]["operation_site"]["depth"]
    path = tmp_path / "transit_demo.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def test_thrusters_stop_when_njord_dies_or_hangs(router_endpoint, tmp_path):
    scenario = transit_demo_at_depth(tmp_path)
    session = zenoh.open(make_config("client", [router_endpoint]))
    w = Watch(session)
    logs = {n: tmp_path / f"{n}.log" for n in ("verdandi", "njord", "frigg", "vslam")}
    procs = {
        "njord": spawn("services.njord_control", router_endpoint, logs["njord"]),
        "frigg": spawn("services.frigg_autonomy", router_endpoint, logs["frigg"]),
        "vslam": spawn("services.vslam_obstacles", router_endpoint, logs["vslam"]),
        "verdandi": spawn(
            "services.verdandi_sim",
            router_endpoint,
            logs["verdandi"],
            "--scenario",
            str(scenario),
            "--realtime",
            str(REALTIME),
        ),
    }

    def tail() -> str:
        return "\n".join(f"--- {n}\n{p.read_text()[-1500:]}" for n, p in logs.items())

    try:
        # On a machine this loaded (2 cores, several test runs at once) a Njord starved of CPU for 250 ms of wall
        # time is a stale command stream as far as an ESC can tell, and the watchdog rightly trips; such trips
        # must clear on their own. The lockstep tests prove that a healthy run never trips it; here each fault
        # is judged by the alarms from its own start, with the latch clear when it begins.
        def ready() -> bool:
            return w.action == "Transit" and bool(w.truth) and w.truth[-1].speed > 0.2 and w.esc_clear()

        w.until(ready, 120, "the transit at cruise speed")

        # ---- mid-transit, a hang: SIGSTOP keeps the liveliness token; the command stream stops all the same
        base = len(w.alarms())
        procs["njord"].send_signal(signal.SIGSTOP)
        time.sleep(0.3)  # its last command, if still on the way, has landed by now
        assert w.last_cmd is not None
        hang_last_t = w.last_cmd.t_s
        time.sleep(2.7)  # 6 s of vehicle time in all
        stalled, cont_t = w.alarms()[base:], w.t
        procs["njord"].send_signal(signal.SIGCONT)
        assert [k for k, _ in stalled] == ["alarm"], stalled
        assert stalled[0][1] == pytest.approx(hang_last_t + ESC_TIMEOUT_S, abs=0.11)  # the step it tripped
        # the vehicle's failsafe brakes it to rest (about 2.5 s from cruise), then the rotors stop
        hung = w.truth_between(cont_t - 1.0, cont_t)
        assert hung and max(abs(f) for g in hung for f in g.thrust) < 0.5  # stopped while Njord hangs
        assert max(g.speed for g in hung) < 0.06, [g.speed for g in hung]
        w.until(lambda: len(w.alarms()) >= base + 2, 20, "the alarm to clear after SIGCONT")
        assert [k for k, _ in w.alarms()[base:]] == ["alarm", "alarm_cleared"]
        w.until(ready, 60, "the transit to go on")

        # ---- at cruise speed again: SIGKILL Njord
        base = len(w.alarms())
        procs["njord"].send_signal(signal.SIGKILL)
        procs["njord"].wait(5)
        kill_t = w.t
        time.sleep(0.3)
        last_t = w.last_cmd.t_s
        w.until(lambda: w.t >= last_t + 8.0, 30, "8 s of vehicle time after the kill")
        raised = w.alarms()[base:]
        assert [k for k, _ in raised] == ["alarm"], raised  # once, never re-sent
        assert raised[0][1] == pytest.approx(last_t + ESC_TIMEOUT_S, abs=0.11)
        event = [e for e in w.events if e.kind == "alarm" and e.data.get("code") == "esc_watchdog"][-1]
        assert event.data["action"] == "braking to rest, then zero rpm"
        assert event.data["detected_after_s"] <= ESC_TIMEOUT_S
        before = w.truth_between(last_t - 1.0, last_t)
        assert max(abs(f) for g in before for f in g.thrust) > 5.0  # it was driving (so zero below means stopped)
        # From the kill: at most ~0.5 s on the old rpm, then the vehicle's own brake (astern against its
        # velocity) brings it to rest and the rotors stop. Coasting with the rotors stopped would run on ~3 m
        # from 0.3 m/s (Minerva with added mass is ~750 kg in surge against 29 N/(m/s) of linear damping).
        after = w.truth_between(kill_t)
        p0 = after[0]
        excursion = max(math.hypot(g.north - p0.north, g.east - p0.east) for g in after)
        assert excursion < 1.0, excursion
        braking = w.truth_between(last_t + ESC_TIMEOUT_S + SPIN_DOWN_S)
        assert all(b.speed <= a.speed + 0.01 for a, b in itertools.pairwise(braking))  # never driven on
        tail_ = w.truth_between(last_t + 7.0)
        assert tail_ and max(abs(f) for g in tail_ for f in g.thrust) < 0.5, [g.thrust for g in tail_[:3]]
        assert max(g.speed for g in tail_) < 0.06, (p0.speed, [g.speed for g in tail_])
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{tail()}") from None
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.terminate()
        for p in procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        w.close()
        session.close()
