"""The real page in headless Chromium against a real router, the four services and a real-time mission
(`rov run tests/gui/gui_mission.yaml --realtime 5 --gui`): one mission shared by the tests, in order."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import ROOT
from tests.gui.conftest import chromium_or_skip

pytestmark = pytest.mark.integration
SCENARIO = Path(__file__).with_name("gui_mission.yaml")
REALTIME = 5.0


class Station:
    def __init__(self, url: str, proc: subprocess.Popen[str], out: Path, lines: list[str]) -> None:
        self.url, self.proc, self.out, self.lines = url, proc, out, lines

    def state(self) -> dict[str, Any]:
        with urllib.request.urlopen(self.url + "api/state", timeout=5) as r:
            return json.loads(r.read())

    def post(self, path: str, body: Any) -> tuple[int, dict[str, Any]]:
        req = urllib.request.Request(
            self.url + path, data=json.dumps(body).encode(), method="POST", headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    def wait(self, pred: Any, timeout: float, what: str) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        st: dict[str, Any] = {}
        while time.monotonic() < deadline:
            try:
                st = self.state()
                if pred(st):
                    return st
            except OSError:
                pass
            time.sleep(0.1)
        raise AssertionError(
            f"{what}: not within {timeout} s; last state {json.dumps(st)[:800]}\n" + "".join(self.lines[-30:])
        )


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    chromium_or_skip()  # no mission for nothing
    from rov.runner import free_endpoint

    port = int(free_endpoint().rsplit(":", 1)[1])
    out = tmp_path_factory.mktemp("gui_run")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rov.cli",
            "run",
            str(SCENARIO),
            "--realtime",
            str(REALTIME),
            "--no-plot",
            "--out",
            str(out),
            "--gui",
            f"127.0.0.1:{port}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        # a headless Chromium on a loaded 2-core machine skips its 10 Hz keep-alive timer for 0.3-0.6 s at
        # times (measured: the server gets each one the moment it is sent); the 0.5 s default dead-man is
        # tested in tests/gui/test_server.py, and here by closing the page (a lost WebSocket acts at once)
        env={**os.environ, "ROV_GUI_DEADMAN_S": "1.5"},
    )
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()  # type: ignore[union-attr]
    st = Station(f"http://127.0.0.1:{port}/", proc, out, lines)
    try:
        st.wait(
            lambda s: s["sim"]["t_s"] and all(s["services"].get(x) for x in ("verdandi", "njord", "frigg", "vslam")),
            90,
            "the mission running",
        )
        assert any(f"operator station on http://127.0.0.1:{port}/" in ln for ln in lines), lines
        yield st
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()


def pos(st: dict[str, Any]) -> tuple[float, float]:
    return st["truth"]["north"], st["truth"]["east"]


def open_page(page: Any, station: Station) -> Any:
    page.set_default_timeout(45000)
    page.goto(station.url)
    page.wait_for_function("() => !document.getElementById('vehicle-true').classList.contains('hidden') && ui.fitted")
    return page


def marker(page: Any) -> tuple[float, float]:
    n, e = page.eval_on_selector("#vehicle-true", "g => [g.dataset.north, g.dataset.east]")
    return float(n), float(e)


def test_vehicle_marker_moves_on_the_map(page, station):
    open_page(page, station)
    n0, e0 = marker(page)
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and math.dist((n0, e0), marker(page)) < 1.0:
        time.sleep(0.2)
    assert math.dist((n0, e0), marker(page)) >= 1.0, "the marker did not move 1 m"
    assert page.eval_on_selector("#track", "l => l.points.numberOfItems") >= 3  # the track is drawn
    assert page.locator("#layer-static circle.safety").count() == 1  # the scenario's obstacle, with its circle
    for s in ("verdandi", "njord", "frigg", "vslam"):
        assert "ok" in page.get_attribute(f"#svc-{s}", "class")


def test_plan_panel_shows_the_action_in_force(page, station):
    open_page(page, station)
    page.wait_for_function(
        "() => { const c = document.querySelector('#plan-steps li.current');"
        " return c && c.textContent === document.getElementById('plan-action').textContent; }"
    )
    action = page.text_content("#plan-action")
    st = station.state()
    assert action in st["mission"]["plan"] and page.text_content("#plan-layer") in ("deliberative", "reactive")
    assert page.locator("#plan-steps li").count() == len(st["mission"]["plan"])
    page.eval_on_selector("#replans-box", "d => { d.open = true; }")
    assert page.locator("#replans tbody tr").count() >= 1  # the initial plan and its statistics


def test_injected_fault_appears_in_the_event_log(page, station):
    open_page(page, station)
    page.eval_on_selector("#inject-box", "d => { d.open = true; }")
    page.select_option("#inject-type", "freeze_sensor")
    assert json.loads(page.input_value("#inject-json"))["sensor"] == "compass"
    page.click("#inject-send")
    page.wait_for_function("() => document.getElementById('cmd-result').textContent.startsWith('accepted')")
    # Njord's observer notices the frozen compass: an alarm, on every page's log
    page.wait_for_selector("#event-log .ev.k-alarm[data-source=njord] >> text=compass", timeout=30000)


def test_a_bad_request_shows_its_error(page, station):
    open_page(page, station)
    page.eval_on_selector("#inject-box", "d => { d.open = true; }")
    page.fill("#inject-json", '{"event": "cable_snag", "duration_s": -5}')
    page.click("#inject-send")
    page.wait_for_function("() => document.getElementById('cmd-result').textContent.includes('422')")
    assert "duration_s" in page.text_content("#cmd-result")
    code, body = station.post("api/mode", {"mode": "warp"})
    assert code == 422 and body["detail"].startswith("mode:") and body["sent"] is False


def test_manual_driving_holding_a_key_moves_and_releasing_stops(page, station):
    open_page(page, station)
    page.click("#mode-buttons [data-mode=manual]")
    page.wait_for_function("() => document.getElementById('njord-mode').textContent === 'manual'")
    page.wait_for_function("() => document.getElementById('manual-indicator').textContent.includes('you drive')")
    p0 = pos(station.state())
    page.keyboard.down("w")
    # waits, not fixed sleeps: on a loaded machine the real-time run lags the wall clock
    station.wait(lambda s: math.dist(p0, pos(s)) > 0.8, 10, "the vehicle to move ahead while the key is held")
    page.keyboard.up("w")
    station.wait(lambda s: s["gauges"]["speed"] < 0.06, 10, "the vehicle to stop after the key is released")
    s2 = station.state()
    time.sleep(1.0)
    st = station.state()
    # unpowered, the vehicle only slows down: it goes no farther than its speed at s2 for the simulated time
    # between the two states (at 5x real time and more or less: the run lags the wall clock on a loaded machine,
    # and catches up), plus 0.05 m of slack; a key still held would drive it on at ~0.5 m/s
    v2, dt = s2["gauges"]["speed"], st["sim"]["t_s"] - s2["sim"]["t_s"]
    moved = math.dist(pos(s2), pos(st))
    assert moved < v2 * dt + 0.05 and st["gauges"]["speed"] < 0.06, (moved, v2, dt, st["gauges"]["speed"])
    assert st["njord"]["mode"] == "manual" and st["manual"]["holder"] is not None


def test_manual_driving_from_a_gamepad_moves_and_centring_the_stick_stops(browser, station):
    # the Gamepad API needs a real device; the page reads navigator.getGamepads() every 100 ms, so a
    # stand-in pad whose axes the test sets drives the same code path as a physical stick
    ctx = browser.new_context()
    ctx.add_init_script(
        "window.__pad = {connected: true, axes: [0, 0, 0, 0], buttons: []};"
        "navigator.getGamepads = () => [window.__pad];"
    )
    page = open_page(ctx.new_page(), station)
    try:
        page.click("#mode-buttons [data-mode=manual]")
        page.wait_for_function("() => document.getElementById('manual-indicator').textContent.includes('you drive')")
        p0 = pos(station.state())
        page.evaluate("() => { window.__pad.axes[1] = -1.0; }")  # left stick fully forward
        page.wait_for_function("() => document.getElementById('manual-cmd').textContent.includes('surge 0.50')")
        station.wait(lambda s: math.dist(p0, pos(s)) > 0.8, 10, "the vehicle to move ahead on the stick")
        page.evaluate("() => { window.__pad.axes[1] = 0.05; }")  # back to the centre, inside the dead zone
        page.wait_for_function("() => document.getElementById('manual-cmd').textContent === '0'")
        station.wait(lambda s: s["gauges"]["speed"] < 0.06, 10, "the vehicle to stop with the stick centred")
    finally:
        ctx.close()


def test_closing_the_page_while_driving_stops_the_vehicle(browser, station):
    ctx = browser.new_context()
    page = open_page(ctx.new_page(), station)
    page.click("#mode-buttons [data-mode=manual]")
    page.wait_for_function("() => document.getElementById('manual-indicator').textContent.includes('you drive')")
    page.keyboard.down("w")
    time.sleep(1.5)
    t_close = time.monotonic()
    ctx.close()  # the key still held
    st = station.wait(
        lambda s: s["njord"]["mode"] == "station_keeping" and s["manual"]["holder"] is None,
        5,
        "station keeping after the page closed",
    )
    assert time.monotonic() - t_close < 3.0
    assert st["manual"]["last_release"] == "page disconnected"
    time.sleep(2.5)
    p = pos(station.state())
    time.sleep(1.0)
    assert math.dist(p, pos(station.state())) < 0.2


def test_clicked_and_confirmed_end_point_ends_the_mission_there(page, station):
    open_page(page, station)
    page.click("#mode-buttons [data-mode=autonomy]")
    page.wait_for_function("() => document.getElementById('njord-mode').textContent === 'autonomy'")
    for _ in range(4):  # closer (the fitted view spans the whole 400 m transit), following the vehicle
        page.click("#btn-zoom-in")
    if "on" not in (page.get_attribute("#btn-follow", "class") or ""):
        page.click("#btn-follow")
    time.sleep(0.5)
    page.click("#btn-follow")  # off: the view must not re-centre between computing the point and clicking it
    st = station.state()
    n, e = st["nav"]["north"] + 4.0, st["nav"]["east"]
    for attempt in range(2):  # the layout can shift between computing the point and the click: one retry
        x, y, box = page.evaluate(  # box: metres per pixel
            "([n, e]) => { const svg = document.getElementById('map'); const p = svg.createSVGPoint();"
            " p.x = e; p.y = -n; const s = p.matrixTransform(svg.getScreenCTM());"
            " return [s.x, s.y, svg.viewBox.baseVal.width / svg.clientWidth]; }",
            [n, e],
        )
        tol = max(0.3, 2.5 * box)  # metres: to a couple of pixels
        page.mouse.click(x, y)
        page.wait_for_selector("#confirm:not(.hidden)")
        text = page.text_content("#confirm-text")  # "N 78.0 m, E -0.2 m"
        cn, ce = (float(v.split()[1]) for v in text.split(", "))
        if math.dist((cn, ce), (n, e)) < tol:  # where we clicked
            break
        print(f"attempt {attempt}: clicked ({x:.0f}, {y:.0f}) for N {n:.1f} E {e:.1f}, got {text}; {box} m/px")
        page.click("#confirm-cancel")
    assert math.dist((cn, ce), (n, e)) < tol, (text, n, e, box)
    page.fill("#confirm-depth", "12")
    page.click("#confirm-send")
    page.wait_for_function("() => document.getElementById('cmd-result').textContent.startsWith('accepted')")
    page.wait_for_selector("#event-log .ev[data-kind=goal_request]")
    page.wait_for_function(
        "() => document.getElementById('mission-state').textContent.startsWith('completed')", timeout=60000
    )
    final = page.eval_on_selector("#vehicle-true", "g => [Number(g.dataset.north), Number(g.dataset.east)]")
    assert math.dist(final, (cn, ce)) < 1.5, (final, (cn, ce))
    station.proc.wait(60)
    assert station.proc.returncode == 0, "".join(station.lines[-30:])
    summary = json.loads((station.out / "summary.json").read_text())
    assert summary["end_state"] == "completed"
