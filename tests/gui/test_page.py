"""The page in headless Chromium against the real server with a fake source (no zenoh, no mission): the
waypoint editor and the mode request it sends, the thesis's Sonar button, and two pages sharing one log."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import uvicorn

from rov.gui.server import Station, create_app
from tests.gui.conftest import chromium_or_skip
from tests.gui.test_server import FakeSource

ORIGIN = {"north": 1000.0, "east": 2000.0}


class PoseSource(FakeSource):
    """A vehicle at rest 5 m north of the start, heading east."""

    def drain(self):
        samples, evs, tokens = super().drain()
        pose = {
            "step": 1,
            "t_s": 0.1,
            "north": 1005.0,
            "east": 2000.0,
            "depth": 10.0,
            "heading": 1.5707963,
            "u": 0.0,
            "v": 0.0,
            "w": 0.0,
            "r": 0.0,
        }
        samples["njord/nav"] = {**pose, "quality": 1.0}
        samples["verdandi/truth"] = {**pose, "speed": 0.0, "altitude": 20.0, "thrust": [0.0] * 5}
        return samples, evs, tokens


@pytest.fixture(scope="module")
def served() -> Iterator[tuple[str, PoseSource]]:
    chromium_or_skip()
    from rov.runner import free_endpoint

    src = PoseSource(reply={"ok": True, "accepted": True, "mode": "waypoint", "message": "fine"})
    src.scenario = {"name": "page", "vehicle": {"start": dict(ORIGIN)}, "mission": {}, "world": {}}
    port = int(free_endpoint().rsplit(":", 1)[1])
    server = uvicorn.Server(uvicorn.Config(create_app(Station(src)), host="127.0.0.1", port=port, log_level="warning"))
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    while not server.started:
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}/", src
    server.should_exit = True
    t.join(10)


def screen(page: Any, n: float, e: float) -> tuple[float, float]:
    return page.evaluate(
        "([n, e]) => { const svg = document.getElementById('map'); const p = svg.createSVGPoint();"
        " p.x = e; p.y = -n; const s = p.matrixTransform(svg.getScreenCTM()); return [s.x, s.y]; }",
        [n, e],
    )


def ready(page: Any, url: str) -> None:
    page.set_default_timeout(20000)
    page.goto(url)
    page.wait_for_function("() => ui.state && ui.state.nav && ui.fitted")
    if "on" in (page.get_attribute("#btn-follow", "class") or ""):
        page.click("#btn-follow")


def test_waypoints_are_placed_dragged_deleted_and_sent(page, served):
    url, src = served
    ready(page, url)
    page.select_option("#click-mode", "waypoint")
    for n, e in ((7.0, 2.0), (8.0, -2.0), (4.0, -3.0)):  # in the view (the map is small: no scenario)
        page.mouse.click(*screen(page, n, e))
    assert page.text_content("#wp-count") == "3"
    x, y = screen(page, 8.0, -2.0)  # drag the second one 3 m east
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(*screen(page, 8.0, 1.0), steps=5)
    page.mouse.up()
    assert page.text_content("#wp-count") == "3"  # a drag adds none
    page.click(".wp[data-index='2']", button="right")  # delete the third
    assert page.text_content("#wp-count") == "2"
    page.fill("#wp-depth", "12")
    with src.lock:
        src.queries.clear()
    page.click("#mode-buttons [data-mode=waypoint]")
    page.wait_for_function("() => document.getElementById('mode-result').textContent.startsWith('accepted')")
    with src.lock:
        ((key, body),) = src.queries
    assert key == "rov/{vehicle}/njord/mode" and body["mode"] == "waypoint" and body["speed"] == 0.3
    (n1, e1, d1), (n2, e2, d2) = body["waypoints"]
    assert (n1 - 1000.0, e1 - 2000.0, d1) == pytest.approx((7.0, 2.0, 12.0), abs=0.3)
    assert (n2 - 1000.0, e2 - 2000.0, d2) == pytest.approx((8.0, 1.0, 12.0), abs=0.3)  # where it was dragged


def test_sonar_button_injects_an_obstacle_ahead_of_the_vehicle(page, served):
    url, src = served
    ready(page, url)
    with src.lock:
        src.queries.clear()
    page.click("#event-buttons [data-event=new_obstacle]")
    page.wait_for_function("() => document.getElementById('cmd-result').textContent.startsWith('accepted')")
    with src.lock:
        ((key, body),) = src.queries
    assert key == "rov/{vehicle}/verdandi/inject" and body["event"] == "new_obstacle"
    ob = body["obstacle"]
    assert (ob["north"], ob["east"], ob["depth"]) == pytest.approx((1005.0, 2004.0, 10.0), abs=1e-3)  # 4 m ahead


def test_two_pages_share_the_event_log(browser, served):
    url, src = served
    a, b = browser.new_page(), browser.new_page()
    for p in (a, b):
        ready(p, url)
    with src.lock:
        src.pending.append({"source": "njord", "kind": "alarm", "t_s": 0.1, "message": "shared", "data": {}})
    for p in (a, b):
        p.wait_for_selector("#event-log .ev.k-alarm >> text=shared")
    a.close()
    b.close()
