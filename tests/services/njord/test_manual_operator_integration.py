"""Manual driving comes from the operator (issue 14's station, a joystick driver): ``njord/manual`` is
published by the operator role, not by Njord (``ManualCommand.PUBLISHER``), so the stray-message check
compares the sample's session with the operator's identity token. Through a real router with Njord and
Verdandi as real processes in real time: the operator's commands drive the vehicle; a second session's
commands on the same key are counted as stray and never act."""

from __future__ import annotations

import json
import threading
import time

import pytest
import zenoh

from common.codec import encode
from common.messages import NJORD_MODE_KEY, OPERATOR, ManualCommand, key
from common.session import IDENTITY, make_config
from tests.services.njord.test_njord_fault_integration import REALTIME, Run, _scenario

pytestmark = pytest.mark.integration


def _driver(session: zenoh.Session, cmd: ManualCommand, stop: threading.Event) -> threading.Thread:
    """Publish ``cmd`` at 10 Hz with the session's zid attached, as every runner publication carries it."""
    pub = session.declare_publisher(key(ManualCommand, "minerva"), congestion_control=zenoh.CongestionControl.BLOCK)
    zid = str(session.info.zid()).encode()

    def run() -> None:
        while not stop.is_set():
            pub.put(encode(cmd), attachment=zid)
            time.sleep(0.1)
        pub.undeclare()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_the_operators_manual_commands_drive_and_a_strangers_are_stray(router_endpoint, tmp_path):
    scenario = _scenario(tmp_path, [])
    r = Run(router_endpoint, tmp_path)
    stranger = zenoh.open(make_config("client", [router_endpoint]))
    stop = threading.Event()
    r.tokens.append(r.session.liveliness().declare_token(
        IDENTITY.format(vehicle="minerva", service=OPERATOR, zid=str(r.session.info.zid()))))  # fmt: skip
    r.tokens += [r.session.liveliness().declare_token(f"rov/minerva/{s}/alive") for s in ("frigg", "vslam")]
    try:
        r.start("njord", "services.njord_control", scenario)
        r.start("verdandi", "services.verdandi_sim", scenario, "--realtime", REALTIME)
        r.wait_until(lambda: r.t >= 2.0, 60, "the run to start")
        replies = list(r.session.get(NJORD_MODE_KEY.format(vehicle="minerva"), payload=json.dumps({"mode": "manual"}),
                                     timeout=10.0))  # fmt: skip
        assert replies and replies[0].ok is not None and json.loads(replies[0].ok.payload.to_bytes())["ok"]
        # the stranger: hard to starboard at full yaw rate; the operator: ahead at 0.3 m/s
        _driver(stranger, ManualCommand(yaw_rate=0.5), stop)
        with r.lock:
            t0 = r.t
            p0 = r.truth[max(r.truth)]
        _driver(r.session, ManualCommand(surge=0.3), stop)
        r.wait_until(lambda: r.t >= t0 + 20.0, 60, "20 s of manual driving")
        with r.lock:
            p1 = r.truth[max(r.truth)]
            stray = [e for e in r.events if e.kind == "stray_message" and e.data.get("topic", "").endswith("/manual")]
    finally:
        stop.set()
        time.sleep(0.2)
        stranger.close()
        r.close()
    assert p1.north - p0.north > 2.0, (p0.north, p1.north)  # ahead under the operator's command
    assert abs(p1.heading - p0.heading) < 10.0, (p0.heading, p1.heading)  # the stranger's turn never acted
    assert stray and "is not operator's session" in stray[0].data["why"], stray[:1]
