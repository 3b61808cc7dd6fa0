"""The mission log: every sample on ``rov/**`` into one MCAP file that Foxglove Studio opens.

Each topic gets a channel with message encoding ``json`` and a ``jsonschema`` schema generated from its
pydantic model; each sample is decoded with the codec and written as JSON. A sample that does not decode
(or has no model) is still written, as its raw msgpack bytes on a schemaless channel of the same topic
(message encoding ``msgpack``, metadata ``undecodable: true``), and counted. JSON has no NaN: a
non-finite number (a faulty sensor's NaN) is written as null.

Zenoh callbacks must never block (one stalled queue stalls the whole session), so :meth:`Recorder.submit`
only appends to an unbounded queue; a writer thread decodes, hands each decoded message to an optional
consumer (the mission monitor) and writes. No zenoh import: the runner does the subscribing.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
from mcap.reader import make_reader
from mcap.writer import Writer
from pydantic import ValidationError

from common.messages import Message, model_for_key

#: consumer(key, decoded message or None if it did not decode, monotonic receive time)
Consumer = Callable[[str, Message | None, float], None]


def inline_refs(schema: dict[str, Any]) -> dict[str, Any]:
    """A pydantic JSON schema with every ``#/$defs/X`` reference replaced by its definition, for viewers
    that do not follow references."""
    defs = schema.get("$defs", {})

    def walk(x: Any) -> Any:
        if isinstance(x, dict):
            ref = x.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return walk(defs[ref.removeprefix("#/$defs/")])
            return {k: walk(v) for k, v in x.items() if k != "$defs"}
        if isinstance(x, list):
            return [walk(v) for v in x]
        return x

    return walk(schema)


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def to_json(obj: Any) -> bytes:
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:
        return json.dumps(_finite(obj), separators=(",", ":")).encode()


@dataclass
class Sample:
    key: str
    payload: bytes
    log_time_ns: int
    wall: float


@dataclass
class Attachment:
    name: str
    media_type: str
    data: bytes


class Recorder:
    """Thread-safe front (:meth:`submit`), single writer thread behind it."""

    def __init__(self, path: str | Path, consumer: Consumer | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="rov-autonomy recorder")
        self._consumer = consumer
        self._queue: queue.SimpleQueue[Sample | Attachment | None] = queue.SimpleQueue()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, bool], int] = {}
        self._cond = threading.Condition()
        self.recorded: Counter[str] = Counter()
        self.undecodable: Counter[str] = Counter()
        self.consumer_errors = 0
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        self._closed = False

    # ------------------------------------------------------------ front
    def submit(self, key: str, payload: bytes, wall: float | None = None) -> None:
        """Queue one sample; never blocks (called on zenoh's threads)."""
        self._queue.put(Sample(key, payload, time.time_ns(), time.monotonic() if wall is None else wall))

    def attach(self, name: str, media_type: str, data: bytes) -> None:
        """Store a file in the log (e.g. the scenario, so the log alone is enough to plot the run)."""
        self._queue.put(Attachment(name, media_type, data))

    def wait_for(self, counts: dict[str, int], timeout_s: float) -> bool:
        """Block until at least ``counts[key]`` samples of each key are written; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while any(self.recorded[k] < n for k, n in counts.items()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
            return True

    def total(self) -> int:
        with self._cond:
            return sum(self.recorded.values())

    def close(self) -> dict[str, Any]:
        """Write what is queued, finish the file (summary and index); return per-topic statistics."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)
            self._thread.join()
            self._writer.finish()
            self._file.close()
        with self._cond:
            return {
                "path": str(self.path),
                "recorded": dict(sorted(self.recorded.items())),
                "undecodable": dict(sorted(self.undecodable.items())),
            }

    # ------------------------------------------------------------ writer thread
    def _channel(self, key: str, model: type[Message] | None) -> int:
        raw = model is None
        ch = self._channels.get((key, raw))
        if ch is not None:
            return ch
        if model is None:
            ch = self._writer.register_channel(key, "msgpack", 0, {"undecodable": "true"})
        else:
            sid = self._schemas.get(model.__name__)
            if sid is None:
                schema = inline_refs(model.model_json_schema())
                sid = self._writer.register_schema(model.__name__, "jsonschema", json.dumps(schema).encode())
                self._schemas[model.__name__] = sid
            ch = self._writer.register_channel(key, "json", sid, {})
        self._channels[(key, raw)] = ch
        return ch

    def _decode(self, s: Sample) -> tuple[type[Message], Message, Any] | None:
        model = model_for_key(s.key)
        if model is None:
            return None
        try:
            obj = msgpack.unpackb(s.payload, raw=False, strict_map_key=True)
        except Exception:  # msgpack raises several unrelated types
            return None
        if not isinstance(obj, dict):
            return None
        try:
            return model, model.model_validate(obj), obj
        except ValidationError:
            return None

    def _run(self) -> None:
        seq = 0
        while True:
            s = self._queue.get()
            if s is None:
                return
            if isinstance(s, Attachment):
                now = time.time_ns()
                self._writer.add_attachment(now, now, s.name, s.media_type, s.data)
                continue
            got = self._decode(s)
            seq += 1
            if got is None:
                self._writer.add_message(self._channel(s.key, None), s.log_time_ns, s.payload, s.log_time_ns, seq)
            else:
                model, _msg, obj = got
                self._writer.add_message(self._channel(s.key, model), s.log_time_ns, to_json(obj), s.log_time_ns, seq)
            with self._cond:
                self.recorded[s.key] += 1
                if got is None:
                    self.undecodable[s.key] += 1
                self._cond.notify_all()
            if self._consumer is not None:
                try:
                    self._consumer(s.key, got[1] if got is not None else None, s.wall)
                except Exception:  # a consumer bug must not stop the recording
                    self.consumer_errors += 1


def compare_counts(published: dict[str, int], recorded: dict[str, int]) -> dict[str, Any]:
    """Per topic {published, recorded, match}: ``published`` from the services' final reports (None for a
    topic no report covers, e.g. an outside publisher's)."""
    topics = {}
    for k in sorted(set(published) | set(recorded)):
        p, r = published.get(k), recorded.get(k, 0)
        topics[k] = {"published": p, "recorded": r, "match": p == r}
    return {"all_match": all(t["match"] for t in topics.values()) and bool(topics), "topics": topics}


def read_attachment(path: str | Path, name: str) -> bytes | None:
    """The data of the first attachment called ``name`` in an MCAP log, or None."""
    with open(path, "rb") as f:
        for att in make_reader(f).iter_attachments():
            if att.name == name:
                return bytes(att.data)
    return None


def read_log(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time ns, decoded JSON) of every JSON message in an MCAP log, in log-time order;
    ``topics`` filters by the key's last two chunks (e.g. {"verdandi/truth", "njord/nav"})."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding != "json":
                continue
            if topics is not None and "/".join(channel.topic.split("/")[-2:]) not in topics:
                continue
            yield channel.topic, message.log_time, json.loads(message.data)
