"""The mission log: every sample on ``rov/**`` into one MCAP file that Foxglove Studio opens.

Each topic gets a channel with message encoding ``json`` and a ``jsonschema`` schema generated from its
pydantic model; each sample is decoded with the codec and written as JSON. A sample that does not decode
(or has no model) is still written, as its raw msgpack bytes on a schemaless channel of the same topic
(message encoding ``msgpack``, metadata ``undecodable: true``), and counted. JSON has no NaN: a
non-finite number (a faulty sensor's NaN) is written as null.

Zenoh callbacks must never block (one stalled queue stalls the whole session), so :meth:`Recorder.submit`
only appends to an unbounded queue; a writer thread decodes, hands each decoded message to an optional
consumer (the mission monitor) and writes. No zenoh import: the runner does the subscribing.

A failed write (disk full, file-size limit) must neither kill the writer thread silently (the monitor is fed
from it, so the run would go blind) nor leave an unreadable file. The writer cuts its own chunks (every
:data:`CHUNK_BYTES` or :data:`FLUSH_S`) and remembers where each complete one ends; on a failure it cuts the
file back to the last such end, closes it with a footer (a reader then scans it linearly), records the error,
tells ``on_error`` at once and goes on feeding the consumer without writing.

An optional ``derive`` (rov/foxglove.py's converter: the run in Foxglove's well-known schemas) is fed each
attachment and each decoded sample after it is written, and its messages go on channels of their own
(topics starting with ``/``, metadata ``derived``), so the log opens in Foxglove's 3D panel with no set-up.
They are not samples: they are not counted in ``recorded`` (the recording check compares those with what
the services published) and :func:`read_log` skips them. A converter that raises on some input is counted in
``derive_errors`` and logged once; the recording goes on.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import math
import os
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import msgpack
import orjson
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import DataEnd, Footer
from mcap.writer import MCAP0_MAGIC, Writer
from pydantic import ValidationError

from common.messages import Message, carried_topic_error, model_for_key

#: consumer(key, decoded message or None if it did not decode, monotonic receive time)
Consumer = Callable[[str, Message | None, float], None]
#: what a deriver returns: (channel topic, schema name, log time ns, JSON-able message)
Derived = tuple[str, str, int, Any]
#: channel metadata key of derived channels (its value names the deriver)
DERIVED = "derived"

log = logging.getLogger(__name__)


class Derive(Protocol):
    """Messages computed from the recorded ones (rov.foxglove.FoxgloveConverter). Called on the writer
    thread only, in log order; it must not keep or change the dicts it is given."""

    #: the ``derived`` metadata of its channels
    name: str
    #: its schemas (jsonschema) by name
    schemas: dict[str, dict[str, Any]]

    def attachment(self, name: str, data: bytes, log_time_ns: int) -> list[Derived]: ...

    def feed(self, topic: str, log_time_ns: int, obj: dict[str, Any]) -> list[Derived]: ...


#: a chunk is written after this many bytes of message data, or when a sample arrives FLUSH_S after the last
#: write: at most that much is lost to a full disk or a crash
CHUNK_BYTES = 1024 * 1024
FLUSH_S = 2.0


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
    """Compact JSON with NaN and infinities as null (JSON has neither). orjson does both at a tenth of the
    standard library's cost (the recorder encodes every sample of the run); what it refuses (an integer
    beyond 64 bits) goes through the standard library."""
    try:
        return orjson.dumps(obj)
    except TypeError:
        pass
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


def _closing_tail() -> bytes:
    """DataEnd, a Footer without summary, the magic: what makes a cut-off data section a valid MCAP file."""
    b = RecordBuilder()
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    return b.end() + MCAP0_MAGIC


def describe_os_error(exc: BaseException) -> str:
    """'No space left on device (ENOSPC)' for an OSError, 'Type: message' for anything else."""
    if isinstance(exc, OSError) and exc.errno is not None:
        return f"{exc.strerror or exc} ({errno.errorcode.get(exc.errno, exc.errno)})"
    return f"{type(exc).__name__}: {exc}"


class _Sink:
    """The log file, unbuffered, with the offset where the last complete write ended. The mcap writer hands
    over whole records in each write(), so that offset is always a record boundary to cut back to."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 - closed by close()
        self.end = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            if not n:
                raise OSError(errno.EIO, "write made no progress")
            view = view[n:]
        self.end += len(data)
        return len(data)

    def tell(self) -> int:
        return self.end

    def flush(self) -> None:
        """Nothing to flush: writes are unbuffered."""

    def cut(self, offset: int) -> None:
        """Drop everything after ``offset`` (e.g. the part of a failed write that landed)."""
        self._f.truncate(offset)
        self._f.seek(offset)
        self.end = offset

    def close(self) -> None:
        self._f.close()


@dataclass
class _Commit:
    """The file up to ``end`` is complete and holds these counts."""

    end: int
    recorded: dict[str, int]
    undecodable: dict[str, int]
    derived: dict[str, int]


#: how much lower (a nice increment) the writer thread runs than the rest of its process. The writer is queued
#: from zenoh's callback, so it can fall behind and catch up; running at the services' priority, it took a core
#: from them in the middle of a step (lockstep on two cores: the full mission +8 % with it lowered, issue 17)
WRITER_NICE = 10


class Recorder:
    """Thread-safe front (:meth:`submit`), single writer thread behind it. ``on_error(message)`` is called
    once, at once, if the log cannot be written (from the writer thread, or from :meth:`close`)."""

    def __init__(
        self,
        path: str | Path,
        consumer: Consumer | None = None,
        on_error: Callable[[str], None] | None = None,
        derive: Derive | None = None,
        nice: int = WRITER_NICE,
    ) -> None:
        self.path = Path(path)
        self._nice = nice
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._sink = _Sink(self.path)
        try:
            # chunks are cut by _commit, never by the writer itself, so we know what each write holds
            self._writer = Writer(self._sink, chunk_size=1 << 62)
            self._writer.start(profile="", library="rov-autonomy recorder")
        except BaseException:
            self._sink.close()
            raise
        self._base = _Commit(self._sink.end, {}, {}, {})
        self._commits: deque[_Commit] = deque(maxlen=4)
        self._chunk_bytes = 0
        self._last_write = time.monotonic()
        self._on_error = on_error
        #: why the log could not be written (None while all is well)
        self.error: str | None = None
        #: samples of each key that are not in the log: in the chunk that failed, or arrived after
        self.lost: Counter[str] = Counter()
        self._consumer = consumer
        self._queue: queue.SimpleQueue[Sample | Attachment | None] = queue.SimpleQueue()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, bool], int] = {}
        self._cond = threading.Condition()
        self.recorded: Counter[str] = Counter()
        self.undecodable: Counter[str] = Counter()
        self.consumer_errors = 0
        self._derive = derive
        self._derived_channels: dict[str, int] = {}
        self._derived_seq = 0
        #: messages written per derived channel
        self.derived: Counter[str] = Counter()
        #: samples (or attachments) on which the deriver raised; their source is recorded all the same
        self.derive_errors = 0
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
                if left <= 0 or self.error is not None:
                    return False
                self._cond.wait(min(left, 0.1))
            return True

    def total(self) -> int:
        with self._cond:
            return sum(self.recorded.values())

    def close(self) -> dict[str, Any]:
        """Write what is queued, finish the file (summary and index); return per-topic statistics, with
        ``error`` (None if the log is complete) and ``lost`` (samples per key missing from the log)."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)
            self._thread.join()
            if self.error is None:
                try:
                    self._commit()  # the last chunk first: if the summary then fails, the data is kept
                    self._writer.finish()
                except Exception as exc:
                    self._fail(exc)
            self._sink.close()
        with self._cond:
            return {
                "path": str(self.path),
                "recorded": dict(sorted(self.recorded.items())),
                "undecodable": dict(sorted(self.undecodable.items())),
                "error": self.error,
                "lost": dict(sorted((k, n) for k, n in self.lost.items() if n)),
                "derived": dict(sorted(self.derived.items())),
                "derive_errors": self.derive_errors,
            }

    # ------------------------------------------------------------ failure
    def _commit(self) -> None:
        """Write the chunk in progress; remember that the file is complete up to here."""
        self._writer.flush()
        self._chunk_bytes, self._last_write = 0, time.monotonic()
        with self._cond:
            self._commits.append(
                _Commit(self._sink.end, dict(self.recorded), dict(self.undecodable), dict(self.derived))
            )

    def _salvage(self) -> tuple[_Commit, bool]:
        """Cut the file back to the newest complete state that still leaves room for the closing tail;
        (that state, whether the file is now readable)."""
        tail = _closing_tail()
        for c in [*reversed(self._commits), self._base]:
            try:
                self._sink.cut(c.end)
                self._sink.write(tail)
                return c, True
            except OSError:
                continue
        return self._base, False

    def _fail(self, exc: BaseException) -> None:
        """Stop writing, keep the file readable up to the failure, account for what is lost, say so."""
        if self.error is not None:
            return
        kept, readable = self._salvage()
        n = sum(kept.recorded.values())
        kept_what = (
            f"it keeps the {n} samples written before the failure and is readable"
            if readable
            else "it could not be closed and is not readable"
        )
        with self._cond:
            self.error = f"cannot write {self.path}: {describe_os_error(exc)}; {kept_what}"
            for k, got in self.recorded.items():
                self.lost[k] += got - kept.recorded.get(k, 0)
            self.recorded = Counter(kept.recorded)
            self.undecodable = Counter(kept.undecodable)
            self.derived = Counter(kept.derived)
            self._cond.notify_all()
        if self._on_error is not None:
            with contextlib.suppress(Exception):  # the warning must not stop the writer thread either
                self._on_error(self.error)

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

    def _write_attachment(self, a: Attachment) -> None:
        self._commit()  # the messages before it, so the commit after it covers them too
        now = time.time_ns()
        self._writer.add_attachment(now, now, a.name, a.media_type, a.data)
        if self._derive is not None:
            try:
                rows = [(c, sn, ns, to_json(m)) for c, sn, ns, m in self._derive.attachment(a.name, a.data, now)]
            except Exception:
                rows = self._derive_failed(a.name)
            self._write_derived(rows)
        self._commit()

    def _derive_failed(self, what: str) -> list[tuple[str, str, int, bytes]]:
        """The deriver (or serialising its output) raised: its bugs, or input it does not expect, cost its
        own output only, never the recording. Counted; logged the first time."""
        self.derive_errors += 1
        if self.derive_errors == 1:
            name = self._derive.name if self._derive is not None else "derived"
            log.warning("the %s channels skip %s (said once only)", name, what, exc_info=True)
        return []

    def _derived_channel(self, topic: str, schema_name: str) -> int:
        ch = self._derived_channels.get(topic)
        if ch is None:
            assert self._derive is not None
            sid = self._schemas.get(schema_name)
            if sid is None:
                data = json.dumps(self._derive.schemas[schema_name]).encode()
                sid = self._schemas[schema_name] = self._writer.register_schema(schema_name, "jsonschema", data)
            ch = self._writer.register_channel(topic, "json", sid, {DERIVED: self._derive.name})
            self._derived_channels[topic] = ch
        return ch

    def _write_derived(self, rows: list[tuple[str, str, int, bytes]]) -> None:
        for topic, schema_name, ns, data in rows:
            self._derived_seq += 1
            self._writer.add_message(self._derived_channel(topic, schema_name), ns, data, ns, self._derived_seq)
            self.derived[topic] += 1
            self._chunk_bytes += len(data)

    def _write_message(self, s: Sample, got: tuple[type[Message], Message, Any] | None, seq: int) -> None:
        if got is None:
            data = s.payload
            self._writer.add_message(self._channel(s.key, None), s.log_time_ns, data, s.log_time_ns, seq)
        else:
            data = to_json(got[2])
            self._writer.add_message(self._channel(s.key, got[0]), s.log_time_ns, data, s.log_time_ns, seq)
        with self._cond:
            self.recorded[s.key] += 1
            if got is None:
                self.undecodable[s.key] += 1
            self._cond.notify_all()
        self._chunk_bytes += len(data)
        if self._chunk_bytes >= CHUNK_BYTES or time.monotonic() - self._last_write >= FLUSH_S:
            self._commit()

    def _run(self) -> None:
        if self._nice:  # a thread is a task of its own on Linux: this lowers the writer only, not zenoh's threads
            me = threading.get_native_id()
            with contextlib.suppress(OSError, AttributeError):  # not Linux, or refused: the process's priority
                os.setpriority(os.PRIO_PROCESS, me, os.getpriority(os.PRIO_PROCESS, me) + self._nice)
        seq = 0
        while True:
            s = self._queue.get()
            if s is None:
                return
            if isinstance(s, Attachment):
                if self.error is None:
                    try:
                        self._write_attachment(s)
                    except Exception as exc:
                        self._fail(exc)
                continue
            got = self._decode(s)
            parts = _carried(s, got) if got is not None else []
            if parts is None:
                got = None  # a carrier with a part that is not its publisher's: kept raw, its parts not filed
            for part in parts or ():
                seq = self._record(part, self._decode(part), seq)
            seq = self._record(s, got, seq)

    def _record(self, s: Sample, got: tuple[type[Message], Message, Any] | None, seq: int) -> int:
        """Write one sample, derive from it, feed it to the consumer; the next sequence number."""
        seq += 1
        if self.error is None:
            try:
                self._write_message(s, got, seq)
                if self._derive is not None and got is not None:
                    try:  # most samples give nothing: no list built for them
                        out = self._derive.feed(s.key, s.log_time_ns, got[2])
                        rows = [(c, sn, ns, to_json(m)) for c, sn, ns, m in out] if out else []
                    except Exception:
                        rows = self._derive_failed(s.key)
                    if rows:
                        self._write_derived(rows)
            except Exception as exc:  # disk full, file too large, or a bug: loudly, never silently
                self._fail(exc)
        else:
            with self._cond:
                self.lost[s.key] += 1
        if self._consumer is not None:
            try:
                self._consumer(s.key, got[1] if got is not None else None, s.wall)
            except Exception:  # a consumer bug must not stop the recording
                self.consumer_errors += 1
        return seq


def _carried(s: Sample, got: tuple[type[Message], Message, Any]) -> list[Sample] | None:
    """The parts an ack or tick carries (lockstep, issue 17) as samples of their own topics, first; the carrier
    is then written without them (each part is in the log once, under its topic). None if a part may not ride
    in this carrier (common.messages.carried_topic_error): the carrier is then kept as it came."""
    obj = got[2]
    raw = obj.get("carried")
    if not raw:
        return []
    out: list[Sample] = []
    for p in raw:
        topic = p.get("topic") if isinstance(p, dict) else None
        data = p.get("data") if isinstance(p, dict) else None
        if not isinstance(topic, str) or not isinstance(data, bytes) or carried_topic_error(s.key, topic):
            return None
        out.append(Sample(topic, data, s.log_time_ns, s.wall))
    obj["carried"] = []
    got[1].carried = []  # type: ignore[attr-defined]
    return out


def compare_counts(
    published: dict[str, int], recorded: dict[str, int], partial: set[str] | frozenset[str] = frozenset()
) -> dict[str, Any]:
    """Per topic {published, recorded, match}: ``published`` from the services' final reports (None for a
    topic no report covers, e.g. an outside publisher's). ``partial``: services restarted during the run;
    a killed instance never reports, so their topics match when recorded >= what the last instance
    published (nothing, if it published nothing there), and carry ``partial: true``."""
    topics: dict[str, dict[str, Any]] = {}
    for k in sorted(set(published) | set(recorded)):
        p, r = published.get(k), recorded.get(k, 0)
        parts = k.split("/")
        if len(parts) > 2 and parts[2] in partial:
            topics[k] = {"published": p, "recorded": r, "match": r >= (p or 0), "partial": True}
        else:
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
    """(topic, log time ns, decoded JSON) of every recorded JSON message in an MCAP log (not the derived
    channels), in log-time order; ``topics`` filters by the key's last two chunks (e.g. {"verdandi/truth",
    "njord/nav"})."""
    # In file order, then one stable sort by log time: the reader's own log-time ordering merges with a
    # heap whose comparisons are Python calls, most of the cost of reading a long run back.
    keep: dict[int, bool] = {}
    rows: list[tuple[int, str, bytes]] = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            wanted = keep.get(channel.id)
            if wanted is None:
                wanted = keep[channel.id] = (
                    channel.message_encoding == "json"
                    and DERIVED not in channel.metadata
                    and (topics is None or "/".join(channel.topic.split("/")[-2:]) in topics)
                )
            if wanted:
                rows.append((message.log_time, channel.topic, message.data))
    rows.sort(key=lambda r: r[0])
    for log_time, topic, data in rows:
        yield topic, log_time, json.loads(data)
