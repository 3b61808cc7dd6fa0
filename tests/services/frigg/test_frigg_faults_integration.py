"""Frigg's fault promises (issue 13) with real processes behind a real router, in real time, asserted from
the truth topic and the events:

- Frigg is SIGKILLed during Mapping and restarted with the same --state-dir: it says it resumed, finishes
  the interrupted Mapping from where it was and never repeats what it had finished (Launch once, Mapping
  finished once), and the mission completes;
- the obstacle feed is SIGKILLed mid-transit: the vehicle stops (excursion <= 1 m at ~0.3 m/s) with one
  feed_lost alarm, and goes on once the feed is back (the alarm cleared once).

The Frigg restart runs in lockstep (Verdandi waits for the killed peer and re-sends the tick in flight: the
runner's part of issue 13) and in real time; the feed loss is a real-time promise (in lockstep the feed's
report cannot be late: the step waits for it)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml
import zenoh

from common.codec import decode
from common.messages import Event, GroundTruth, MissionStatus, ObstacleReport
from common.session import make_config, observe
from rov.runner import SERVICE_MODULES
from tests.conftest import ROOT

pytestmark = pytest.mark.integration

N0, E0 = 7036892.0, 570128.0
MAPPING = [[N0, E0, 10.0], [N0 + 6, E0, 10.0], [N0 + 6, E0 + 4, 10.0]]
#: Launch at the site, then Mapping (10 m of survey lines): ~60 s of vehicle time
MAPPING_SCENARIO = {
    "name": "frigg_restart_itest",
    "seed": 11,
    "vehicle": {"start": {"north": N0, "east": E0, "depth": 10.0, "heading": 0}},
    "mission": {
        "operation_site": {"north": N0, "east": E0, "depth": 10.0},
        "end": {"north": N0 + 6, "east": E0 + 4, "depth": 10.0},
        "operations": [{"mapping": {"waypoints": MAPPING}}],
    },
    "world": {"seabed_depth": 30, "obstacles": []},
    "faults": {"peer_grace_s": 60},  # lockstep: Verdandi waits this long (wall) for the killed Frigg
    "limits": {"sim_time_s": 400},
}
#: Launch, then 30 m of transit north at 0.3 m/s
TRANSIT_SCENARIO = {
    "name": "frigg_feed_itest",
    "seed": 12,
    "vehicle": {"start": {"north": N0, "east": E0, "depth": 10.0, "heading": 0}},
    "mission": {
        "operation_site": {"north": N0 + 30, "east": E0, "depth": 10.0},
        "end": {"north": N0 + 30, "east": E0, "depth": 10.0},
        "operations": [],
    },
    "world": {"seabed_depth": 30, "obstacles": []},
    "limits": {"sim_time_s": 400},
}


#: Launch, then a Descent from 10 m to 16 m; the depth sensor freezes (Verdandi repeats its value) during it
FREEZE_SCENARIO = {
    "name": "frigg_freeze_itest",
    "seed": 13,
    "vehicle": {"start": {"north": N0, "east": E0, "depth": 10.0, "heading": 0}},
    "mission": {
        "operation_site": {"north": N0, "east": E0, "depth": 16.0},
        "end": {"north": N0, "east": E0, "depth": 16.0},
        "operations": [],
    },
    "world": {"seabed_depth": 40, "obstacles": []},
    "events": [{"at_s": 16.0, "event": "freeze_sensor", "sensor": "depth", "duration_s": 12.0}],
    "limits": {"sim_time_s": 300},
}


class Run:
    """The four services as processes on one router, and what the test sees of the run."""

    def __init__(self, endpoint: str, tmp: Path, scenario: dict, realtime: float | None) -> None:
        self.endpoint, self.tmp, self.realtime = endpoint, tmp, realtime
        self.scenario = tmp / f"{scenario['name']}.yaml"
        self.scenario.write_text(yaml.safe_dump(scenario))
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.lives: dict[str, int] = {}
        self.lock = threading.RLock()  # wait() holds it while its condition reads the record
        self.truth: list[GroundTruth] = []
        self.events: list[Event] = []
        self.status: MissionStatus | None = None
        self.last_obstacle_t: float | None = None
        self.session = zenoh.open(make_config("client", [endpoint]))
        self.subs = [
            *self._sub("rov/minerva/verdandi/truth", GroundTruth, self.truth.append),
            *self._sub("rov/minerva/*/events", Event, self.events.append),
            *self._sub("rov/minerva/frigg/status", MissionStatus, self._on_status),
            *self._sub("rov/minerva/vslam/obstacle", ObstacleReport, self._on_obstacle),
        ]

    def _sub(self, key: str, model: type, sink: Callable[[object], None]) -> list[zenoh.Subscriber]:
        """Samples of ``key``, also those carried by acks and ticks in lockstep (events are never carried)."""

        def on(_topic: str, raw: bytes) -> None:
            msg = decode(raw, model, key)
            with self.lock:
                sink(msg)

        if "*" in key:
            return [self.session.declare_subscriber(key, lambda s: on(key, s.payload.to_bytes()))]
        return observe(self.session, key, on)

    def _on_status(self, m: object) -> None:
        self.status = m  # type: ignore[assignment]

    def _on_obstacle(self, m: object) -> None:
        self.last_obstacle_t = m.t_s  # type: ignore[attr-defined]

    def start(self, name: str, *extra: str) -> None:
        n = self.lives[name] = self.lives.get(name, 0) + 1
        argv = [sys.executable, "-m", SERVICE_MODULES[name], "--scenario", str(self.scenario), "--connect",
                self.endpoint, *extra]  # fmt: skip
        if name == "verdandi" and self.realtime is not None:
            argv += ["--realtime", str(self.realtime)]
        log = (self.tmp / f"{name}.{n}.log").open("wb")
        self.procs[f"{name}.{n}"] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        log.close()

    def kill(self, name: str) -> None:
        self.procs[f"{name}.{self.lives[name]}"].send_signal(signal.SIGKILL)
        self.procs[f"{name}.{self.lives[name]}"].wait(10)

    def wait(self, what: Callable[[Run], bool], timeout: float, why: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if what(self):
                    return
            dead = [n for n, p in self.procs.items() if p.poll() not in (None, -signal.SIGKILL)]
            assert not dead, f"{dead} exited: " + self.logs()
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {why}; status {self.status}\n" + self.logs())

    def logs(self) -> str:
        return "\n".join(
            f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}" for p in sorted(self.tmp.glob("*.log"))
        )

    def frigg_events(self, kind: str) -> list[Event]:
        with self.lock:
            return [e for e in self.events if e.source == "frigg" and e.kind == kind]

    def feed_alarms(self, kind: str) -> list[Event]:
        return [e for e in self.frigg_events(kind) if e.data.get("code") == "feed_lost"]

    def truth_between(self, t0: float, t1: float) -> list[GroundTruth]:
        with self.lock:
            return [m for m in self.truth if t0 <= m.t_s <= t1]

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        for s in self.subs:
            s.undeclare()
        self.session.close()


@pytest.fixture
def run_factory(router_endpoint: str, tmp_path: Path) -> Iterator[Callable[[dict, float | None], Run]]:
    runs: list[Run] = []

    def make(scenario: dict, realtime: float | None) -> Run:
        runs.append(Run(router_endpoint, tmp_path, scenario, realtime))
        return runs[-1]

    yield make
    for r in runs:
        r.close()


def _action(run: Run) -> str:
    return run.status.action if run.status is not None else ""


@pytest.mark.parametrize("realtime", [None, 3.0], ids=["lockstep", "realtime"])
def test_a_frigg_killed_during_mapping_resumes_from_its_journal_and_maps_once(run_factory, tmp_path, realtime):
    """Lockstep: Verdandi waits for the killed peer (faults.peer_grace_s) and re-sends the tick in flight, so
    the restarted Frigg rejoins the step; real time: Njord keeps station meanwhile."""
    run = run_factory(MAPPING_SCENARIO, realtime)
    frigg_args = ("--state-dir", str(tmp_path / "frigg-state"), "--run-id", "itest")
    for name in ("njord", "vslam"):
        run.start(name)
    run.start("frigg", *frigg_args)
    run.start("verdandi")
    # kill it on the first survey line, once Mapping has run a few seconds
    run.wait(lambda r: _action(r) == "Mapping" and r.status.t_s > 16.0, 90, "Mapping")
    killed_at = run.status.t_s
    run.kill("frigg")
    time.sleep(0.5)
    run.start("frigg", *frigg_args)
    run.wait(lambda r: r.status is not None and r.status.end_state is not None, 90, "the end of the mission")
    assert run.status.end_state == "completed", run.status.reason + run.logs()
    resumed = run.frigg_events("resumed")
    assert len(resumed) == 1, resumed
    r = resumed[0]
    assert r.data["actions_done"] == "Launch" and r.data["local_action"] == "Mapping" and r.t_s > killed_at
    started = [(e.data["action"], e.t_s, e.data.get("resumed")) for e in run.frigg_events("action_started")]
    assert [a for a, _, _ in started].count("Launch") == 1  # never launched again
    assert [(a, res) for a, t, res in started if t > killed_at] == [("Operation", True), ("Mapping", True)]
    finished = [e.data["action"] for e in run.frigg_events("action_finished") if not e.message]
    assert finished.count("Mapping") == 1 and finished.count("Operation") == 1 and finished.count("Launch") == 1
    # the survey was flown: every setpoint visited (the vehicle, from the truth topic)
    track = [(m.north, m.east, m.depth) for m in run.truth_between(0.0, math.inf)]
    for wp in MAPPING:
        assert min(math.dist(p, wp) for p in track) < 1.0, wp


def test_a_killed_obstacle_feed_stops_the_vehicle_with_one_alarm_until_it_returns(run_factory):
    run = run_factory(TRANSIT_SCENARIO, 4.0)
    for name in ("njord", "vslam", "frigg", "verdandi"):
        run.start(name)
    cruising = lambda r: _action(r) == "Transit" and r.truth and r.truth[-1].speed >= 0.25  # noqa: E731
    run.wait(cruising, 90, "the transit at cruising speed")
    run.kill("vslam")
    time.sleep(0.3)  # let the last report land
    with run.lock:
        t_kill = run.last_obstacle_t
        before = [m for m in run.truth if m.t_s <= t_kill]
    assert t_kill is not None and before
    at_kill = before[-1]
    assert 0.2 <= at_kill.speed <= 0.4  # cruising at the deliberative speed
    run.wait(lambda r: r.status.t_s > t_kill + 12.0, 30, "12 s of vehicle time without the feed")
    held = run.truth_between(t_kill, t_kill + 12.0)
    excursion = max(math.dist((m.north, m.east, m.depth), (at_kill.north, at_kill.east, at_kill.depth)) for m in held)
    assert excursion <= 1.0, excursion
    assert max(m.speed for m in run.truth_between(t_kill + 8.0, t_kill + 12.0)) < 0.05  # stopped
    alarms = run.feed_alarms("alarm")  # (the runner also raises peer_lost/vslam on Frigg's events)
    assert [(a.data["code"], a.data.get("subject"), a.data["action"]) for a in alarms] == [
        ("feed_lost", "vslam", "station_keeping")
    ]
    assert alarms[0].t_s - t_kill <= 1.0 + 0.5  # the timeout (vehicle time) and a step or two of real-time lag
    assert _action(run) == "StationKeeping" and run.status.behaviour == "feed_loss"

    run.start("vslam")  # the feed is back: the alarm clears once and the transit goes on
    run.wait(lambda r: r.feed_alarms("alarm_cleared"), 30, "the alarm to clear")
    t_back = run.feed_alarms("alarm_cleared")[0].t_s
    run.wait(lambda r: r.status.t_s > t_back + 10.0, 30, "10 s more")
    moved = run.truth_between(t_back, t_back + 10.0)
    assert moved[-1].north - moved[0].north > 1.5  # going north again
    assert len(run.feed_alarms("alarm")) == 1 and len(run.feed_alarms("alarm_cleared")) == 1


def test_a_frozen_depth_sensor_stops_the_descent_until_njord_has_it_back(run_factory):
    """Lockstep: Njord drops the frozen depth sensor (its alarm, on its status); the Descent, which needs it,
    stops naming it and the vehicle keeps its depth; once the sensor is back the mission replans and ends."""
    run = run_factory(FREEZE_SCENARIO, None)
    for name in ("njord", "vslam", "frigg", "verdandi"):
        run.start(name)
    run.wait(lambda r: r.status is not None and r.status.end_state is not None, 120, "the end of the mission")
    assert run.status.end_state == "completed", run.status.reason
    failed = [(e.data["action"], e.message, e.t_s) for e in run.frigg_events("action_failed")]
    assert [(a, m) for a, m, _ in failed] == [("Descent", "Descent stopped: Njord dropped the depth sensor it needs")]
    t_stop = failed[0][2]
    with run.lock:
        cleared = [e.t_s for e in run.events if e.source == "njord" and e.kind == "alarm_cleared"
                   and e.data.get("code") == "sensor_frozen"]  # fmt: skip
    assert len(cleared) == 1 and 16.0 < t_stop < 18.0 < cleared[0]
    back = [e for e in run.frigg_events("plan") if e.data.get("reason") == "sensors_back"]
    assert len(back) == 1 and cleared[0] <= back[0].t_s <= cleared[0] + 0.5
    held = [m.depth for m in run.truth_between(t_stop + 2.0, cleared[0])]  # the vehicle, from the truth topic
    assert held and max(held) - min(held) < 0.2, (min(held), max(held))  # no descending on a frozen depth
    assert [e.data["action"] for e in run.frigg_events("action_started")].count("Descent") == 2
