"""Replay of a finished run's ``mission.mcap`` through the same page, with a time scrubber: a source for
the server like the live bridge, but reading the log (rov/recorder.py writes it: one JSON channel per key)
and playing it at an adjustable speed on the sim-time axis. Commands are refused (a viewer only). Pure
Python: no zenoh."""

from __future__ import annotations

import bisect
import json
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from common.messages import SERVICES
from rov.gui.state import STATE_TOPICS, topic_of

SCENARIO_ATTACHMENT = "scenario.json"
_T_S = re.compile(rb'"t_s":\s*(-?[0-9.eE+-]+)')
#: a truth sample per this many is enough for the track when a seek rebuilds it
TRACK_EVERY = 5


class ReplayError(ValueError):
    """The log cannot be replayed; the message names the file."""


class Series:
    """One topic's samples on the sim-time axis: times and the raw JSON (decoded only when shown)."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.raw: list[bytes] = []

    def add(self, t: float, raw: bytes) -> None:
        if self.t and t < self.t[-1]:  # a restarted Verdandi starts over: keep the axis monotonic
            t = self.t[-1]
        self.t.append(t)
        self.raw.append(raw)

    def index_at(self, t: float) -> int:
        """Index of the last sample at or before ``t`` (-1 if none)."""
        return bisect.bisect_right(self.t, t) - 1


class ReplaySource:
    """Reads the whole log once (state topics and events; not sensors, acks or thrusters), then plays it."""

    replay = True
    commands = False

    def __init__(self, path: str | Path, vehicle: str = "minerva", clock: Callable[[], float] = time.monotonic) -> None:
        p = Path(path)
        if p.is_dir():
            p = p / "mission.mcap"
        if not p.is_file():
            raise ReplayError(f"{p}: no such log (give a run's mission.mcap or its directory)")
        self.path = p
        self.vehicle = vehicle
        self.clock = clock
        self.series: dict[str, Series] = {t: Series() for t in STATE_TOPICS}
        self.events = Series()
        self.scenario: dict[str, Any] | None = None
        try:
            self._load()
        except ReplayError:
            raise
        except Exception as exc:  # a truncated or foreign file
            raise ReplayError(f"{p}: cannot read the log: {type(exc).__name__}: {exc}") from None
        ts = [s.t[0] for s in self.series.values() if s.t] + ([self.events.t[0]] if self.events.t else [])
        te = [s.t[-1] for s in self.series.values() if s.t] + ([self.events.t[-1]] if self.events.t else [])
        if not ts:
            raise ReplayError(f"{p}: no samples of rov/{vehicle}/** in the log")
        self.t0, self.t_end = min(ts), max(te)
        self.t = self.t0
        self.speed = 5.0
        self.playing = True
        self._wall = clock()
        self._pos: dict[str, int] = {k: -1 for k in self.series}
        self._ev_pos = 0
        self._seeked = True  # the first drain builds from the start
        self.last_wall: float | None = None
        #: truth samples between two drains (or up to a seek), for the track: the station feeds them first
        self.pending_track: list[dict[str, Any]] = []
        self.reset: Callable[[], None] | None = None  # set by the station: start the page state afresh

    def _load(self) -> None:
        """Only the channels the page shows are read (not sensors, acks, thrusters), each in its own order."""
        prefix = f"rov/{self.vehicle}/"
        wanted = [prefix + t for t in self.series] + [f"{prefix}{s}/events" for s in SERVICES]
        events: list[tuple[float, int, bytes]] = []
        with open(self.path, "rb") as f:
            reader = make_reader(f)
            for att in reader.iter_attachments():
                if att.name == SCENARIO_ATTACHMENT:
                    self.scenario = json.loads(bytes(att.data))
            f.seek(0)
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=False):
                if channel.message_encoding != "json":
                    continue
                raw = bytes(message.data)
                if channel.topic.endswith("/events"):
                    ev = json.loads(raw)
                    t = ev.get("t_s")
                    if isinstance(t, int | float) and ev.get("kind") != "published":  # publish counts: no news
                        events.append((float(t), message.log_time, raw))
                    continue
                m = _T_S.search(raw)  # the models put t_s first or second: no need to parse the whole sample
                if m is not None:
                    self.series[topic_of(channel.topic)].add(float(m[1]), raw)
        for t, _, raw in sorted(events, key=lambda x: (x[1], x[0])):
            self.events.add(t, raw)

    # ------------------------------------------------------------------ the page's controls
    def control(self, kind: str, msg: dict[str, Any]) -> None:
        self._advance()
        if kind == "play":
            if self.t >= self.t_end:
                self.seek(self.t0)
            self.playing = True
        elif kind == "pause":
            self.playing = False
        elif kind == "speed":
            x = msg.get("x")
            if isinstance(x, int | float) and 0 < x <= 1000:
                self.speed = float(x)
        elif kind == "seek":
            t = msg.get("t_s")
            if isinstance(t, int | float):
                self.seek(float(t))

    def seek(self, t: float) -> None:
        self.t = min(max(t, self.t0), self.t_end)
        self._seeked = True

    def replay_info(self) -> dict[str, Any]:
        return {
            "t_s": self.t,
            "t0_s": self.t0,
            "t_end_s": self.t_end,
            "playing": self.playing,
            "speed": self.speed,
            "path": str(self.path),
        }

    def _advance(self) -> None:
        now = self.clock()
        if self.playing:
            self.t = min(self.t_end, self.t + (now - self._wall) * self.speed)
            if self.t >= self.t_end:
                self.playing = False
        self._wall = now

    # ------------------------------------------------------------------ the server's pump
    def drain(self) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]], list[tuple[str, bool]]]:
        """Like the live bridge: the newest sample per topic up to the playback time, the events since the
        last drain; after a seek, the state starts afresh and the track and events are rebuilt up to there."""
        self._advance()
        self.last_wall = self.clock()
        tokens = [(f"rov/{self.vehicle}/{s}/alive", True) for s in ("verdandi", "njord", "frigg", "vslam")]
        if self._seeked:
            self._seeked = False
            if self.reset is not None:
                self.reset()
            self._pos = {k: -1 for k in self.series}
            self._ev_pos = 0
            rows = self._track_upto(self.t)
        else:
            rows = self._truth_between(self._pos["verdandi/truth"], self.t)
        samples: dict[str, dict[str, Any]] = {}
        for topic, s in self.series.items():
            i = s.index_at(self.t)
            if i >= 0 and i != self._pos[topic]:
                samples[topic] = json.loads(s.raw[i])
            self._pos[topic] = i
        j = self.events.index_at(self.t) + 1
        events = [json.loads(r) for r in self.events.raw[self._ev_pos : j]]
        self._ev_pos = max(self._ev_pos, j)
        self.pending_track = rows
        return samples, events, tokens

    def _truth_between(self, after: int, t: float) -> list[dict[str, Any]]:
        s = self.series["verdandi/truth"]
        j = s.index_at(t)
        return [json.loads(s.raw[i]) for i in range(max(0, after + 1), j, 2)]  # the last one comes as the sample

    def _track_upto(self, t: float) -> list[dict[str, Any]]:
        """After a seek: every TRACK_EVERY-th truth sample up to ``t``, for the track."""
        s = self.series["verdandi/truth"]
        j = s.index_at(t)
        self._pos["verdandi/truth"] = max(-1, j - 1)
        return [json.loads(s.raw[i]) for i in range(0, max(0, j), TRACK_EVERY)]

    def query(self, key_template: str, payload: bytes, timeout_s: float = 3.0) -> dict[str, Any] | None:
        return None  # never called: commands are refused before (a viewer only)

    def publish_manual(self, cmd: dict[str, float]) -> None:
        """A replay drives nothing."""

    def close(self) -> None:
        """Nothing to close: the log was read at start."""
