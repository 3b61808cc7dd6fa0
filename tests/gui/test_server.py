"""The server with a fake source (no zenoh): commands validated before anything is sent (422 naming the
field), replies passed back, viewer-only refusal, the WebSocket's hello and state, one manual holder, and
the dead-man when the page goes away."""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from rov.gui.server import Station, create_app


class FakeSource:
    replay = False

    def __init__(self, commands: bool = True, reply: dict[str, Any] | None = None) -> None:
        self.vehicle = "minerva"
        self.commands = commands
        self.scenario: dict[str, Any] | None = {
            "name": "fake",
            "vehicle": {"start": {"north": 0, "east": 0}},
            "mission": {},
            "world": {},
        }
        self.last_wall: float | None = None
        self.reply = reply
        self.queries: list[tuple[str, dict[str, Any]]] = []
        self.manual: list[dict[str, float]] = []
        self.pending: list[dict[str, Any]] = []
        self.identity: list[bool] = []
        self.lock = threading.Lock()

    def manual_identity(self, on: bool) -> None:
        if not self.identity or self.identity[-1] != on:
            self.identity.append(on)

    def drain(self):
        with self.lock:
            evs, self.pending = self.pending, []
        self.last_wall = time.monotonic()
        samples = {"verdandi/clock": {"step": 1, "t_s": 0.1, "dt_s": 0.1, "lockstep": False}}
        return samples, evs, [("rov/minerva/njord/alive", True)]

    def query(self, key_template: str, payload: bytes, timeout_s: float = 3.0):
        with self.lock:
            self.queries.append((key_template, json.loads(payload)))
        return self.reply

    def publish_manual(self, cmd: dict[str, float]) -> None:
        with self.lock:
            self.manual.append(cmd)

    def close(self) -> None:
        pass


def client(src: FakeSource) -> TestClient:
    return TestClient(create_app(Station(src, rate_hz=20.0)))


def test_a_malformed_command_is_a_422_naming_the_field_and_sends_nothing():
    src = FakeSource(reply={"ok": True, "mode": "manual", "message": "x"})
    with client(src) as c:
        r = c.post("/api/mode", json={"mode": "warp"})
        assert r.status_code == 422 and r.json()["detail"].startswith("mode:")
        r = c.post("/api/goal", json={"end": {"east": 1, "depth": 0}})
        assert r.status_code == 422 and "end.north" in r.json()["detail"]
        r = c.post("/api/inject", json={"event": "cable_snag", "duration_s": -1})
        assert r.status_code == 422 and "duration_s" in r.json()["detail"]
        r = c.post("/api/mode", content=b"{not json", headers={"content-type": "application/json"})
        assert r.status_code == 422 and "JSON" in r.json()["detail"]
    assert src.queries == []


def test_a_good_command_is_a_query_and_the_reply_comes_back():
    src = FakeSource(reply={"ok": True, "mode": "station_keeping", "message": "switching to station_keeping"})
    with client(src) as c:
        r = c.post("/api/mode", json={"mode": "station_keeping"})
        assert r.status_code == 200
        assert r.json()["ok"] and r.json()["message"] == "switching to station_keeping"
    assert src.queries == [("rov/{vehicle}/njord/mode", {"mode": "station_keeping"})]


def test_a_refusal_shows_the_services_reason():
    src = FakeSource(reply={"accepted": False, "request": "delete_operation", "message": "no operation 7"})
    with client(src) as c:
        r = c.post("/api/goal", json={"delete_operation": 7})
        assert r.status_code == 200 and r.json() == {
            "ok": False,
            "message": "no operation 7",
            "reply": src.reply,
            "sent": True,
        }


def test_commands_must_be_json_and_pages_of_other_sites_cannot_connect():
    src = FakeSource(reply={"ok": True, "mode": "manual", "message": "x"})
    with client(src) as c:
        r = c.post("/api/mode", content=b'{"mode": "manual"}', headers={"content-type": "text/plain"})
        assert r.status_code == 415
        with (
            pytest.raises(WebSocketDisconnect),
            c.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws,
        ):
            ws.receive_json()
        with c.websocket_connect("/ws", headers={"origin": "http://testserver"}) as ws:
            assert ws.receive_json()["type"] == "hello"
    assert src.queries == []


def test_no_reply_is_a_504_and_a_viewer_refuses_with_403():
    with client(FakeSource(reply=None)) as c:
        r = c.post("/api/inject", json={"event": "low_battery"})
        assert r.status_code == 504 and "verdandi" in r.json()["detail"]
    src = FakeSource(commands=False)
    with client(src) as c:
        assert c.post("/api/mode", json={"mode": "manual"}).status_code == 403
    assert src.queries == []


def test_the_page_and_its_static_files_are_served():
    with client(FakeSource()) as c:
        assert "operator station" in c.get("/").text
        for f in ("app.js", "map.js", "gauges.js", "style.css"):
            assert c.get(f"/static/{f}").status_code == 200
        st = c.get("/api/state").json()
        assert st["type"] == "state" and st["services"] == {"njord": True}


def test_websocket_hello_then_states_with_every_event():
    src = FakeSource()
    with client(src) as c, c.websocket_connect("/ws") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["commands"] and "Cable Tension" in hello["buttons"]
        with src.lock:
            src.pending += [
                {"source": "frigg", "kind": f"k{i}", "t_s": 0.1, "message": "", "data": {}} for i in range(5)
            ]
        kinds: list[str] = []
        deadline = time.monotonic() + 5
        while len(kinds) < 5 and time.monotonic() < deadline:
            st = ws.receive_json()
            assert st["type"] == "state" and st["sim"]["step"] == 1
            kinds += [e["kind"] for e in st["events"]]
        assert kinds == [f"k{i}" for i in range(5)]


def test_one_manual_holder_and_the_dead_man_when_the_page_goes():
    src = FakeSource(reply={"ok": True, "mode": "station_keeping", "message": "switching"})
    with client(src) as c:
        with c.websocket_connect("/ws") as a, c.websocket_connect("/ws") as b:
            a.receive_json()
            b.receive_json()
            a.send_json({"type": "take"})
            assert _reply(a)["ok"]
            b.send_json({"type": "take"})
            r = _reply(b)
            assert not r["ok"] and "another" in r["message"]
            for _ in range(5):
                a.send_json({"type": "drive", "cmd": {"surge": 0.3}})
                time.sleep(0.05)
            with src.lock:
                assert {"surge": 0.3, "sway": 0.0, "heave": 0.0, "yaw_rate": 0.0} in src.manual
        # both pages closed: the holder's went without a release
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and not src.queries:
            time.sleep(0.05)
        with src.lock:
            assert src.queries == [("rov/{vehicle}/njord/mode", {"mode": "station_keeping"})]
            assert src.manual[-1] == {"surge": 0.0, "sway": 0.0, "heave": 0.0, "yaw_rate": 0.0}


def test_the_dead_man_fires_when_keep_alives_stop_on_an_open_page():
    src = FakeSource(reply={"ok": True, "mode": "station_keeping", "message": "switching"})
    with client(src) as c, c.websocket_connect("/ws") as a:
        a.receive_json()
        a.send_json({"type": "take"})
        assert _reply(a)["ok"]
        a.send_json({"type": "drive", "cmd": {"surge": 0.3}})
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3 and not src.queries:
            time.sleep(0.02)
        took = time.monotonic() - t0
        assert src.queries and 0.45 < took < 1.5, took
        with src.lock:
            n = len(src.manual)
        time.sleep(0.3)
        with src.lock:
            assert len(src.manual) == n and src.manual[-1]["surge"] == 0.0  # zero, then nothing: released
            assert src.identity == [True]  # "a page drives by hand": kept a moment for the last zero
        time.sleep(1.2)
        assert src.identity == [True, False]


def test_a_bad_drive_command_is_an_error_and_changes_nothing():
    src = FakeSource()
    with client(src) as c, c.websocket_connect("/ws") as a:
        a.receive_json()
        a.send_json({"type": "take"})
        assert _reply(a)["ok"]
        a.send_json({"type": "drive", "cmd": {"surge": "fast"}})
        r = _reply(a, "error")
        assert r["message"].startswith("drive: surge")


def _reply(ws: Any, kind: str = "manual_reply") -> dict[str, Any]:
    for _ in range(200):
        m = ws.receive_json()
        if m["type"] == kind:
            return m
    pytest.fail(f"no {kind}")


def test_a_secured_station_shows_and_commands_nothing_before_login():
    from rov.gui.server import SESSION_COOKIE, Auth

    src = FakeSource(reply={"ok": True, "mode": "manual", "message": "switching to manual"})
    token = "t" * 32
    with TestClient(create_app(Station(src, rate_hz=20.0), Auth(token))) as c:
        r = c.get("/", follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == "/login"
        assert c.post("/api/mode", json={"mode": "manual"}).status_code == 401
        assert c.get("/api/state").status_code == 401
        with pytest.raises(WebSocketDisconnect), c.websocket_connect("/ws") as ws:
            ws.receive_json()
        assert src.queries == []
        bad = c.post("/login", data={"token": "wrong"}, follow_redirects=False)
        assert bad.status_code == 401 and SESSION_COOKIE not in c.cookies
        ok = c.post("/login", data={"token": token}, follow_redirects=False)
        assert ok.status_code == 303 and c.cookies.get(SESSION_COOKIE)
        assert c.get("/").status_code == 200
        assert c.post("/api/mode", json={"mode": "manual"}).status_code == 200
        assert len(src.queries) == 1
    with TestClient(create_app(Station(FakeSource(), rate_hz=20.0), Auth(token))) as c:  # a script: the bearer
        assert c.get("/api/state", headers={"Authorization": f"Bearer {token}"}).status_code == 200


def test_a_secured_station_takes_its_deployments_token_and_never_opens_without_one(tmp_path):
    import argparse

    from common import security as sec
    from rov.gui.main import login_token

    d = sec.init_security(tmp_path / "conf", sec.Options())
    a = argparse.Namespace(login_token_file=None, zenoh_config=str(sec.identity_config(d, sec.OPERATOR)))
    assert login_token(a) == (d / sec.GUI_TOKEN).read_text().strip()
    (d / sec.GUI_TOKEN).unlink()
    with pytest.raises(ValueError, match=r"gui-token\.txt"):
        login_token(a)
    assert login_token(argparse.Namespace(login_token_file=None, zenoh_config=None)) is None  # unsecured: no login
