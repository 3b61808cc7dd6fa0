"""Replay: a finished run's log (written here with the real recorder) played through the same state as the
live page, with seeking."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from common.codec import encode
from common.messages import Clock, Event, MissionStatus
from rov.foxglove import FoxgloveConverter
from rov.gui.replay import ReplayError, ReplaySource
from rov.gui.server import Station, create_app
from rov.recorder import Recorder
from tests.gui.conftest import write_truth_log


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


SCENARIO = {"name": "r", "vehicle": {"start": {"north": 100.0, "east": 200.0}}, "mission": {}, "world": {}}


def status_clock_events(rec: Recorder, k: int) -> None:
    t = k * 0.1
    rec.submit(
        "rov/minerva/frigg/status",
        encode(
            MissionStatus(
                step=k,
                t_s=t,
                state="running",
                action="Transit" if k >= 50 else "Descent",
                layer="deliberative",
                plan=["Descent", "Transit"],
                plan_index=int(k >= 50),
                north=0,
                east=0,
                depth=0,
            )
        ),
    )
    rec.submit("rov/minerva/verdandi/clock", encode(Clock(step=k, t_s=t, dt_s=0.1, lockstep=True)))
    if k % 25 == 0:
        rec.submit("rov/minerva/frigg/events", encode(Event(source="frigg", kind=f"e{k}", t_s=t)))


def write_log(path: Path, steps: int = 100, derive: FoxgloveConverter | None = None) -> None:
    write_truth_log(path, SCENARIO, steps, each_step=status_clock_events, derive=derive)


@pytest.mark.parametrize("derived", [False, True], ids=["old-log", "with-foxglove-channels"])
def test_replay_plays_seeks_and_rebuilds_the_track(tmp_path, derived):
    # a log written now carries the Foxglove channels too: the replay must not mistake them for samples
    write_log(tmp_path / "mission.mcap", derive=FoxgloveConverter() if derived else None)
    clock = FakeClock()
    src = ReplaySource(tmp_path, clock=clock)  # a run directory is enough
    assert (src.t0, src.t_end) == (0.0, pytest.approx(9.9))
    st = Station(src, clock=clock)
    src.control("speed", {"x": 10})
    st.pump_once()
    assert st.builder.origin == (100.0, 200.0)
    clock.t = 0.5  # 5 s of the run at 10x
    st.pump_once()
    assert st.builder.latest["frigg/status"]["action"] == "Transit"
    assert st.builder.latest["verdandi/truth"]["t_s"] == pytest.approx(5.0)
    assert [e["kind"] for e in st.builder.events.items] == ["e0", "e25", "e50"]
    n_track = len(st.builder.track.points)
    assert n_track >= 20  # the track between the two pumps, not just the two ends
    epoch = st.builder.epoch
    src.control("seek", {"t_s": 2.0})
    st.pump_once()
    assert st.builder.latest["frigg/status"]["action"] == "Descent"
    assert [e["kind"] for e in st.builder.events.items] == ["e0"]
    assert st.builder.epoch == epoch + 1 and st.builder.track.points[-1][1] == pytest.approx(2.0, abs=0.2)
    src.control("pause", {})
    clock.t = 5.0
    st.pump_once()
    assert src.t == pytest.approx(2.0)
    src.control("seek", {"t_s": 1e9})
    st.pump_once()
    assert src.t == pytest.approx(9.9) and math.isclose(st.builder.latest["verdandi/truth"]["north"], 109.9)


def test_replay_is_a_viewer_and_serves_the_page(tmp_path):
    write_log(tmp_path / "mission.mcap", steps=20)
    with TestClient(create_app(Station(ReplaySource(tmp_path / "mission.mcap")))) as c:
        assert c.post("/api/mode", json={"mode": "manual"}).status_code == 403
        with c.websocket_connect("/ws") as ws:
            hello = ws.receive_json()
            assert hello["replay"] and not hello["commands"] and hello["map"]["name"] == "r"
            st = ws.receive_json()
            assert st["replay"]["t_end_s"] == pytest.approx(1.9)


def test_a_missing_or_foreign_log_is_a_clear_error(tmp_path):
    with pytest.raises(ReplayError, match="no such log"):
        ReplaySource(tmp_path)
    (tmp_path / "mission.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(ReplayError, match="cannot read the log"):
        ReplaySource(tmp_path)
