"""Foxglove's channels for a log written before the recorder carried them: ``python -m rov.gui.foxglove DIR``
reads ``DIR/mission.mcap`` and writes ``DIR/foxglove.mcap``.

A ``mission.mcap`` written now already carries these channels (``/tf``, ``/rov/pose``, ``/scene``, ...:
rov/foxglove.py, run live by the recorder), so this is for older logs only. It feeds the same converter
with the log's samples on the sim-time axis (the replay's reading of the log), so the exported file's time
axis is sim time where the live channels' is the wall clock. Pure Python: no zenoh."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mcap.writer import Writer

from rov.foxglove import CHANNELS, SCHEMAS, Derived, FoxgloveConverter
from rov.gui.replay import ReplayError, ReplaySource

#: the series the converter uses, in the order they are fed at equal times (the truth first: a plan event
#: takes its depth from it)
_SERIES = ("verdandi/truth", "njord/nav", "vslam/obstacle")


def convert(src: ReplaySource) -> list[Derived]:
    """The converter's messages for a whole log, their log time the sample's sim time, in time order."""
    conv = FoxgloveConverter(src.vehicle)
    prefix = f"rov/{src.vehicle}/"
    t0 = round(src.t0 * 1e9)
    out = conv.start(src.scenario, t0)
    feed: list[tuple[float, int, str, bytes]] = []
    for order, topic in enumerate(_SERIES):
        s = src.series[topic]
        feed += [(t, order, prefix + topic, raw) for t, raw in zip(s.t, s.raw, strict=True)]
    feed += [(t, len(_SERIES), "", raw) for t, raw in zip(src.events.t, src.events.raw, strict=True)]
    feed.sort(key=lambda r: (r[0], r[1]))
    for t, _order, topic, raw in feed:
        m = json.loads(raw)
        if not topic:  # the replay keeps events without their key: the event names its service
            topic = f"{prefix}{m.get('source')}/events"
        out += conv.feed(topic, round(t * 1e9), m)
    out.sort(key=lambda r: r[2])
    return out


def export(run: str | Path, out: str | Path | None = None) -> tuple[Path, dict[str, int]]:
    """Write the foxglove MCAP of a run (its directory or mission.mcap); its path and messages per channel."""
    src = ReplaySource(run)
    path = Path(out) if out is not None else src.path.with_name("foxglove.mcap")
    counts = dict.fromkeys(CHANNELS, 0)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="rov-autonomy foxglove export")
        sids = {n: w.register_schema(n, "jsonschema", json.dumps(s).encode()) for n, s in SCHEMAS.items()}
        chans = {c: w.register_channel(c, "json", sids[s]) for c, s in CHANNELS.items()}
        for channel, _schema, ns, msg in convert(src):
            w.add_message(chans[channel], ns, json.dumps(msg).encode(), ns, counts[channel])
            counts[channel] += 1
        w.finish()
    return path, counts


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rov.gui.foxglove", description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run's directory or its mission.mcap")
    p.add_argument("--out", help="output file (default foxglove.mcap beside the log)")
    a = p.parse_args(argv)
    try:
        path, counts = export(a.run, a.out)
    except ReplayError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{path}: " + ", ".join(f"{c} {n}" for c, n in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
