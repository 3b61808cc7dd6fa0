"""Through a real zenoh router, with the services as real processes: no mocked transport."""

from __future__ import annotations

import copy
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest
import zenoh

from common.codec import decode
from common.messages import Event
from common.session import make_config
from rov.monitor import WALL_CLOCK_FIELDS
from rov.runner import SERVICE_MODULES
from tests.conftest import ROOT, TRANSIT_DEMO, CheckedRun

pytestmark = pytest.mark.integration


def start_service(module: str, endpoint: str, log: Path, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", module, "--scenario", str(TRANSIT_DEMO), "--connect", endpoint, *extra],
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
        cwd=ROOT,
    )


def wait_token(session: zenoh.Session, service: str, timeout: float) -> bool:
    seen = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()

    sub = session.liveliness().declare_subscriber(f"rov/minerva/{service}/alive", on, history=True)
    try:
        return seen.wait(timeout)
    finally:
        sub.undeclare()


def stop_within(p: subprocess.Popen[bytes], seconds: float) -> float:
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    return time.monotonic() - t0


@pytest.mark.parametrize("name", list(SERVICE_MODULES))
def test_service_help(name):
    p = subprocess.run(
        [sys.executable, "-m", SERVICE_MODULES[name], "--help"], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert p.returncode == 0 and "--connect" in p.stdout and "--vehicle" in p.stdout


@pytest.mark.parametrize("name", list(SERVICE_MODULES))
def test_service_alone_declares_its_token_and_stops_on_sigterm(name, router_endpoint, tmp_path):
    session = zenoh.open(make_config("client", [router_endpoint]))
    p = start_service(SERVICE_MODULES[name], router_endpoint, tmp_path / f"{name}.log")
    try:
        assert wait_token(session, name, 30), (tmp_path / f"{name}.log").read_text()
        assert p.poll() is None
        took = stop_within(p, 2.0)
        assert p.returncode == 0, (tmp_path / f"{name}.log").read_text()
        assert took < 2.0, f"{name} took {took:.2f} s to stop"
    finally:
        if p.poll() is None:
            p.kill()
        session.close()


def test_bad_payloads_are_counted_and_the_service_keeps_running(router_endpoint, tmp_path):
    session = zenoh.open(make_config("client", [router_endpoint]))
    events: list[Event] = []
    sub = session.declare_subscriber(
        "rov/minerva/njord/events", lambda s: events.append(decode(s.payload.to_bytes(), Event))
    )
    p = start_service("services.njord_control", router_endpoint, tmp_path / "njord.log")
    try:
        assert wait_token(session, "njord", 30)
        session.put(
            "rov/minerva/verdandi/sensors", b"\x00\xffnot msgpack", congestion_control=zenoh.CongestionControl.BLOCK
        )
        session.put(
            "rov/minerva/verdandi/clock",
            msgpack.packb({"step": -1, "t_s": 0, "dt_s": 0.1, "lockstep": True}),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        deadline = time.monotonic() + 10
        while len(events) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        msgs = sorted(e.message for e in events if e.kind == "decode_error")
        assert len(msgs) == 2
        assert msgs[0].startswith("rov/minerva/verdandi/clock: field 'step'")
        assert msgs[1].startswith("rov/minerva/verdandi/sensors: payload: not valid msgpack")
        assert p.poll() is None
        assert stop_within(p, 2.0) < 2.0 and p.returncode == 0
    finally:
        sub.undeclare()
        if p.poll() is None:
            p.kill()
        session.close()


def rov_run(out: Path, *extra: str) -> tuple[int, dict]:
    p = subprocess.run(
        [sys.executable, "-m", "rov.cli", "run", str(TRANSIT_DEMO), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    summary = json.loads((out / "summary.json").read_text())
    return p.returncode, summary


def test_transit_demo_lockstep_completes_and_is_deterministic(tmp_path, transit_demo_check: CheckedRun):
    # the first run is the session's shared `rov check` of transit_demo: the same mission code as `rov run`
    code1, s1 = transit_demo_check.proc.returncode, copy.deepcopy(transit_demo_check.summary)
    code2, s2 = rov_run(tmp_path / "b", "--no-plot")  # the figures are test_plot's and the library's question
    assert code1 == 0, s1
    assert s1["completed"] is True and s1["end_state"] == "completed"
    assert s1["final_position_error_m"] <= 1.0
    assert s1["max_speed_mps"] <= 0.35
    assert s1["plan"] == ["Launch", "Descent", "Transit", "Operation", "Transit", "Descent"]
    assert [a["name"] for a in s1["actions"]] == s1["plan"]
    assert s1["collisions"] == 0 and not any(s1["decode_errors"].values())
    assert s1["messages"]["rov/minerva/verdandi/clock"] == s1["messages"]["rov/minerva/njord/thrusters"] + 1
    costs = s1["step_costs"]  # each service's account of its wall time (issue 17's breakdown)
    assert sorted(costs) == ["frigg", "njord", "verdandi", "vslam"], costs
    assert all(c["steps"] > 100 and c["handle_ms"] > 0 and c["samples_out"] > 0 for c in costs.values()), costs
    assert costs["verdandi"]["wait_inputs_ms"] > 0  # lockstep: it waits for the acks every step
    for f in WALL_CLOCK_FIELDS:
        s1.pop(f), s2.pop(f)
    assert code2 == code1 and s2 == s1

    _, s3 = rov_run(tmp_path / "c", "--seed", "7", "--no-plot")
    assert s3["seed"] == 7 and s3["completed"] and s3["final_position"] != s1["final_position"]


def test_realtime_mode_through_a_running_router(router_endpoint, tmp_path):
    # 10x leaves the services headroom on a 2-core machine (lockstep runs at ~30-40x), so the pacing, not
    # the machine's load, sets the speed.
    code, s = rov_run(tmp_path / "rt", "--realtime", "10", "--connect", router_endpoint)
    assert code == 0 and s["completed"], s
    assert s["final_position_error_m"] <= 1.0
    assert 7 <= s["real_time_factor"] <= 10.5  # paced by the wall clock, not by the services


def test_peer_links_give_the_same_run_with_the_samples_off_the_router(tmp_path, transit_demo_check: CheckedRun):
    """--peer-links: the services link to each other directly (the router's gossip names them), the recorder
    still gets everything through the router, and the run is the one through the router exactly."""
    s1 = copy.deepcopy(transit_demo_check.summary)
    code, s2 = rov_run(tmp_path / "p", "--peer-links", "--no-plot")
    assert code == 0 and s2["completed"], s2
    log = (tmp_path / "p" / "logs" / "njord.log").read_text()
    assert "mode peer" in log
    assert s2["recording"]["error"] is None and all(t["match"] for t in s2["recording"]["topics"].values())
    for f in WALL_CLOCK_FIELDS:
        s1.pop(f), s2.pop(f)
    assert s2 == s1


@pytest.mark.parametrize(
    ("extra", "why"), [(("--secure",), "--secure"), (("--connect", "tcp/192.0.2.1:7447"), "tcp/192.0.2.1:7447")]
)
def test_peer_links_are_refused_where_they_cannot_hold(tmp_path, extra: tuple[str, ...], why: str) -> None:
    p = subprocess.run(
        [sys.executable, "-m", "rov.cli", "run", str(TRANSIT_DEMO), "--out", str(tmp_path / "x"), "--peer-links",
         *extra],
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )  # fmt: skip
    assert p.returncode == 2 and "--peer-links" in p.stderr and why in p.stderr, p.stderr
    assert not (tmp_path / "x" / "summary.json").exists()
