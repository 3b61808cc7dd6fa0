"""Zenoh session helpers: configs from flags or environment, and the service runner.

Every endpoint is configurable so the services can run on different hosts behind one or more routers:
``--connect`` / ``ROV_CONNECT`` (comma-separated), ``--listen`` / ``ROV_LISTEN``, ``--mode`` /
``ROV_MODE``, ``--vehicle`` / ``ROV_VEHICLE``. Multicast scouting is always off: it does not cross
Docker networks and we want explicit, reproducible topologies.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from time import perf_counter
from typing import Any, Generic, TypeVar

import zenoh

from common.alarms import RAISED_WALL, AlarmEdge, EventHold
from common.cli_types import timeout_or_forever
from common.codec import DecodeError, decode, encode, unpack_carried
from common.messages import (
    CARRIERS,
    DEFAULT_VEHICLE,
    PUBLISHED_EVENT,
    Event,
    Message,
    Part,
    carried_topic_error,
    carrier_key,
    key,
    model_for_key,
)

M = TypeVar("M", bound=Message)
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
ALIVE = "rov/{vehicle}/{service}/alive"
#: a runner service's identity token beside its ALIVE one: which zenoh session (zid) speaks for the service.
#: The ``@`` chunk is verbatim: ``rov/**`` and ``rov/<vehicle>/*/alive`` never match it.
IDENTITY = "rov/{vehicle}/{service}/@zid/{zid}"
#: set by `rov run` to its own pid in each child's environment: the child stops when that parent is gone
PARENT_PID_ENV = "ROV_PARENT_PID"
#: how often a child checks that its parent is still alive
PARENT_POLL_S = 0.25
#: how often a client checks its router link (events are held while it is down)
LINK_POLL_S = 0.1


def _env_list(name: str) -> list[str]:
    return [x.strip() for x in os.environ.get(name, "").split(",") if x.strip()]


def add_zenoh_args(p: argparse.ArgumentParser, default_mode: str = "client") -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"router endpoint(s) to connect to (repeatable; env ROV_CONNECT; default {DEFAULT_CONNECT})",
    )
    g.add_argument("--listen", action="append", metavar="ENDPOINT", help="endpoint(s) to listen on (env ROV_LISTEN)")
    g.add_argument(
        "--mode",
        choices=("client", "peer", "router"),
        default=os.environ.get("ROV_MODE", default_mode),
        help=f"zenoh session mode (env ROV_MODE; default {default_mode})",
    )
    g.add_argument(
        "--vehicle",
        default=os.environ.get("ROV_VEHICLE", DEFAULT_VEHICLE),
        help=f"vehicle id in key expressions rov/<vehicle>/... (env ROV_VEHICLE; default {DEFAULT_VEHICLE})",
    )
    g.add_argument(
        "--zenoh-config",
        metavar="FILE",
        default=os.environ.get(ZENOH_CONFIG_ENV) or None,
        help=f"this program's identity: a client configuration from `rov secure init` (JSON5; env {ZENOH_CONFIG_ENV}); "
        "validated at start, never ignored; --connect still overrides its endpoints",
    )
    g.add_argument(
        "--connect-timeout-s",
        type=timeout_or_forever,
        default=os.environ.get("ROV_CONNECT_TIMEOUT_S", "30"),  # a string: argparse validates it with `type`
        help="how long to wait for the router at start-up, -1 for ever (env ROV_CONNECT_TIMEOUT_S; default 30)",
    )


#: reconnection to a restarted router (zenoh's connect/retry): back within a tenth of a second, not after
#: zenoh's default 1 s doubling to 4 s, which loses every tick, alarm and final clock published meanwhile
RECONNECT_RETRY = '{"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}'


#: zenoh's link lease (transport/link/tx/lease): a session that has sent nothing, not even a keep-alive, for
#: this long is closed by the other side and its liveliness tokens vanish. zenoh's 10 s default leaves a hung
#: (SIGSTOPped) service present for 9.5 s; 1 s drops it in about 0.75 s (measured on this router), inside the
#: 2 s in which a lost lockstep peer must be named. Keep-alives are sent by zenoh's own threads (a quarter
#: of the lease), so a busy Python loop does not trip it; only a stopped or frozen process does.
LINK_LEASE_MS = 1000


#: every publisher is express: zenoh sends each sample at once instead of holding it to batch it with the
#: link's next ones. Every sample here is a step's message that some process is waiting for, so batching only
#: delays it: bench/latency.py, 1 min at 20 Hz with --rt-priority, sensor-to-thruster p99 3.27 / 3.32 ms
#: batched, 1.54 / 1.42 ms express; the lockstep full mission is unchanged (46.2 / 47.2x against 43.3 / 51.5x)
EXPRESS = True

#: set (not "0"): every session stamps its own puts (zenoh's ``timestamping/enabled``; a router stamps what
#: arrives unstamped anyway). bench/latency.py sets it to time Verdandi's put to Njord's put on the
#: publishers' own clocks; off by default, since a stamp is 24 bytes more on every sample
TIMESTAMPS_ENV = "ROV_ZENOH_TIMESTAMPS"
#: the environment variable naming a program's zenoh configuration file (``--zenoh-config``)
ZENOH_CONFIG_ENV = "ROV_ZENOH_CONFIG"
#: the sections of a configuration file that the security checks read (common.security)
_CHECKED = ("mode", "connect/endpoints", "listen/endpoints", "transport/auth/usrpwd", "transport/link/tls",
            "access_control")  # fmt: skip


def _pruned(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _pruned(x) for k, x in v.items() if x is not None}
    return v


def load_zenoh_file(path: str, identities: tuple[str, ...] = (), router: bool = False) -> tuple[zenoh.Config, str]:
    """A configuration file loaded by zenoh itself (JSON5), then validated (common.security): a client's must
    hold one of ``identities`` with a rule, its certificates must match their keys and be valid; a router's
    must deny by default and name its dictionary. Returns (config, identity or "router"); raises
    SecurityError naming the file. Never a fallback: a missing file is an error, not an unsecured session."""
    from common.security import SecurityError, check_client, check_router

    p = Path(path)
    if not p.is_file():
        raise SecurityError(f"{p}: zenoh configuration file not found")
    if not os.access(p, os.R_OK):
        raise SecurityError(f"{p}: zenoh configuration file is not readable")
    try:
        c = zenoh.Config.from_file(str(p))
    except zenoh.ZError as exc:
        raise SecurityError(f"{p}: zenoh cannot load it: {str(exc).split(' at /')[0]}") from None
    conf: dict[str, Any] = {}
    for k in _CHECKED:
        head, _, tail = k.rpartition("/")
        node = conf
        for part in head.split("/") if head else ():
            node = node.setdefault(part, {})
        node[tail] = _pruned(json.loads(c.get_json(k)))
    if router:
        check_router(conf, p)
        return c, "router"
    return c, check_client(conf, p, identities)


def is_loopback_host(host: str) -> bool:
    """``localhost`` or an address on this machine's loopback (127.0.0.0/8, ``::1``, brackets allowed): what
    only processes on this machine can reach."""
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def make_config(
    mode: str = "client",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    connect_timeout_s: float = 30.0,
    base: zenoh.Config | None = None,
) -> zenoh.Config:
    """Our settings (no multicast scouting, a short lease, fast reconnection, the endpoints) on ``base`` (a
    loaded configuration file) or on zenoh's defaults."""
    c = base if base is not None else zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/link/tx/lease", str(LINK_LEASE_MS))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(connect))
        ms = -1 if connect_timeout_s < 0 else int(connect_timeout_s * 1000)
        c.insert_json5("connect/timeout_ms", str(ms))
        c.insert_json5("connect/retry", RECONNECT_RETRY)
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(listen))
    if os.environ.get(TIMESTAMPS_ENV, "") not in ("", "0"):
        c.insert_json5("timestamping/enabled", "true")
    return c


def config_from_args(args: argparse.Namespace, identities: tuple[str, ...] = ()) -> zenoh.Config:
    """The session's configuration from the flags and environment; with ``--zenoh-config``, from that file
    (validated for one of ``identities``; SecurityError if it is unusable), the flags' endpoints overriding."""
    connect = args.connect or _env_list("ROV_CONNECT")
    listen = args.listen or _env_list("ROV_LISTEN")
    path = getattr(args, "zenoh_config", None)
    base = None
    if path:
        from common.security import SecurityError

        router = args.mode == "router"
        if args.mode == "peer":
            raise SecurityError(f"{path}: --mode peer with a security configuration: peers bypass the router's "
                                "access control; run as a client")  # fmt: skip
        base, _ = load_zenoh_file(path, identities, router=router)
        if not connect and not router:
            connect = json.loads(base.get_json("connect/endpoints")) or []
        if router and not listen:
            listen = json.loads(base.get_json("listen/endpoints")) or []
    if args.mode == "client" and not connect:
        connect = [DEFAULT_CONNECT]
    return make_config(args.mode, connect, listen, args.connect_timeout_s, base)


def setup_logging(name: str, level: str | None = None) -> logging.Logger:
    logging.basicConfig(
        level=(level or os.environ.get("ROV_LOG", "INFO")).upper(),
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    return logging.getLogger(name)


#: Event kind of a service's step-cost account (:class:`StepCosts`), sent just before its last word.
COSTS_EVENT = "step_costs"


class StepCosts:
    """Where a service's wall time goes, summed over the run (issue 17's breakdown): encoding and putting
    what it publishes, decoding and validating what it receives and its handlers (on zenoh's threads),
    waiting for a step's inputs, the step itself (``handle``, which includes its own publishing), and idle
    time waiting for the next tick. Sums of ``perf_counter`` differences: a float add per sample, no lock
    (a lost add under a race costs a few microseconds of accuracy, never a wrong result). ``cpu``: the
    process's CPU time (every thread: zenoh's too) since the account was opened; on a loaded machine the
    wall-time parts include time spent waiting for a core, the CPU time does not."""

    FIELDS = ("encode", "put", "decode", "callback", "wait_inputs", "handle", "idle")
    #: zenoh samples put and received, and the messages they carried (lockstep: a step's data rides in its ack
    #: or tick, so a sample is not a message)
    COUNTS = ("samples_out", "carried_out", "samples_in", "carried_in")

    def __init__(self) -> None:
        self.steps = 0
        self.samples_out = 0
        self.carried_out = 0
        self.samples_in = 0
        self.carried_in = 0
        self._cpu0 = time.process_time()
        for f in self.FIELDS:
            setattr(self, f, 0.0)

    def report(self) -> dict[str, float | int]:
        """Per-step milliseconds of each part (totals / steps), the process's CPU per step, and the counts."""
        n = max(self.steps, 1)
        cpu = time.process_time() - self._cpu0
        out: dict[str, float | int] = {"steps": self.steps, **{c: getattr(self, c) for c in self.COUNTS}}
        out.update(cpu_s=round(cpu, 3), process_cpu_s=round(time.process_time(), 3))
        for f in self.FIELDS:
            out[f"{f}_ms"] = round(1000.0 * getattr(self, f) / n, 4)
        out["cpu_ms"] = round(1000.0 * cpu / n, 4)
        return out


class Publisher(Generic[M]):
    """One topic's put (``publisher(msg)``), and :meth:`pack` for a message an ack or tick carries instead.
    Every put is counted per key (:meth:`Node.report_published`), and so is every part a put carries: the
    recorder files a part under its topic, so its publish count must say it was sent (a re-sent carrier
    counts its parts again, as a re-put sample would)."""

    def __init__(self, node: Node, ke: str, pub: Any) -> None:
        self.key, self._node, self._pub = ke, node, pub

    def __call__(self, msg: M) -> None:
        node, costs, clock = self._node, self._node.costs, perf_counter
        t0 = clock()
        data = encode(msg)
        t1 = clock()
        self._pub.put(data, attachment=node._zid_bytes)
        costs.encode += t1 - t0
        costs.put += clock() - t1
        parts = getattr(msg, "carried", None)
        with node._count_lock:
            node.published[self.key] += 1
            costs.samples_out += 1
            for p in parts or ():
                node.published[p.topic] += 1
                costs.carried_out += 1

    def pack(self, msg: M) -> Part:
        """``msg`` encoded for a carrier (not put, not yet counted: the carrier's put counts it)."""
        t0 = perf_counter()
        part = Part(topic=self.key, data=encode(msg))
        self._node.costs.encode += perf_counter() - t0
        return part


class Node:
    """One service's zenoh session: typed publishers and subscribers, decode-error accounting,
    a liveliness token, and a clean stop on SIGINT/SIGTERM (the session is always closed, or the
    process would hang at exit)."""

    def __init__(self, service: str, args: argparse.Namespace, log: logging.Logger | None = None) -> None:
        self.service = service
        self.vehicle: str = args.vehicle
        self.log = log or logging.getLogger(service)
        self.stop = threading.Event()
        self.decode_errors: Counter[str] = Counter()
        #: samples put per key expression, reported by :meth:`report_published` so a recorder can
        #: prove it lost nothing
        self.published: Counter[str] = Counter()
        self._count_lock = threading.Lock()  # events are also put from zenoh's threads
        self.costs = StepCosts()
        self._token: Any = None
        self._identity: Any = None
        self._decl: list[Any] = []
        #: concrete key -> the payload handlers of its subscriptions, for data carried by acks and ticks
        self._routes: dict[str, list[Callable[..., None]]] = {}
        #: the wildcard key expressions subscribed to (they receive carriers but are not routes)
        self._wild: list[zenoh.KeyExpr] = []
        self.install_signal_handlers()  # before anything a peer can see, e.g. our liveliness token
        watch_parent(self.stop, self.log)
        self.log.info("opening zenoh session (mode %s)", args.mode)
        self.session = zenoh.open(config_from_args(args, (service,)))
        #: this session's id, attached to every publication so receivers can tell who published
        self.zid = str(self.session.info.zid())
        self._zid_bytes = self.zid.encode()
        self._events = self.publisher(Event, service=service)
        self._hold = EventHold()
        self._hold_lock = threading.Lock()
        if args.mode == "client":
            threading.Thread(target=self._watch_link, name=f"{service}-link", daemon=True).start()

    def _watch_link(self) -> None:
        """Follow the router link (a client has one): events are held while it is down and sent, with the
        active alarms re-raised, when it is back (:class:`common.alarms.EventHold`)."""
        while not self.stop.wait(LINK_POLL_S):
            try:
                up = bool(self.session.info.routers_zid())
            except Exception:  # the session is closing
                return
            with self._hold_lock:
                if up == self._hold.connected:
                    continue
                self.log.warning("router link %s", "back" if up else "lost: holding events until it is back")
                for ev in self._hold.link(up):
                    self._put_event(ev)

    # ----------------------------------------------------------- pub/sub
    def key(self, model: type[Message], service: str | None = None) -> str:
        return key(model, self.vehicle, service)

    def publisher(self, model: type[M], service: str | None = None) -> Publisher[M]:
        """A put function for ``model``'s topic. Congestion control BLOCK: in this system a lost
        command or tick is a bug, never an acceptable drop. Express (:data:`EXPRESS`)."""
        ke = self.key(model, service)
        pub = self.session.declare_publisher(ke, congestion_control=zenoh.CongestionControl.BLOCK, express=EXPRESS)
        self._decl.append(pub)
        return Publisher(self, ke, pub)

    def subscribe(
        self,
        model: type[M],
        callback: Callable[..., None],
        service: str | None = None,
        key_expr: str | None = None,
        with_source: bool = False,
    ) -> None:
        """Decode every sample as ``model``; a bad payload is counted, logged and reported as an event,
        and the service carries on. Callbacks run on zenoh's threads: keep them short. ``with_source``:
        the callback is ``callback(msg, topic, source)`` with the publisher's zid from the attachment
        (None when the publisher is not a runner service). The callback runs on a Python thread of zenoh's,
        not on its receiving thread (``handlers.Callback(indirect=False)``): a receiving thread waiting for the
        GIL on a loaded machine stopped a session's keep-alives long enough for the router to drop it (seen:
        njord's token lost for 1 s at load 14, issue 17).

        A concrete key is also a route for carried data (:class:`common.messages.Part`): a part on this topic
        inside an ack or tick this node receives takes the same path, decode, validation and callback, with
        the carrier's source; so lockstep's one sample per service per step changes nothing downstream."""
        ke = key_expr or self.key(
            model, service if service is not None else ("*" if "{service}" in model.KEY else None)
        )
        on_payload = self._payload_handler(model, callback, with_source)
        if "*" not in ke:
            self._routes.setdefault(ke, []).append(on_payload)
        else:
            self._wild.append(zenoh.KeyExpr(ke))

        def on_sample(sample: zenoh.Sample) -> None:
            on_payload(sample.payload.to_bytes(), str(sample.key_expr), source_of(sample))

        self._decl.append(self.session.declare_subscriber(ke, on_sample))

    def follow_carriers(self) -> list[str]:
        """Subscribe to the carrier (:func:`common.messages.carrier_key`) of every concrete topic subscribed to
        whose carrier is not received yet, so a topic's data reaches its subscriber in lockstep too, whatever
        else the service reads; the carrier itself is not handed on. Not followed: a carrier a wildcard
        subscription already receives (a second subscription would deliver each part twice), and the node's own
        (a topic in its key space that it reads, e.g. Njord's manual commands, is somebody else's and never rides
        in its ack). Call after the last subscription; returns the carriers it added (none for today's
        services: each reads the ack or tick that announces its data)."""
        added: list[str] = []
        own = carrier_key(self._events.key)  # the carrier of the node's own topics
        for ke in list(self._routes):
            last = ke.rpartition("/")[2]
            carrier = carrier_key(ke)
            model = model_for_key(carrier)
            if last in CARRIERS or carrier in self._routes or model is None:
                continue
            if carrier == own or any(w.includes(zenoh.KeyExpr(carrier)) for w in self._wild):
                continue
            self.subscribe(model, lambda *_a: None, key_expr=carrier, with_source=True)
            added.append(carrier)
        return added

    def _payload_handler(
        self, model: type[M], callback: Callable[..., None], with_source: bool
    ) -> Callable[..., None]:
        """``on_payload(raw, topic, source, carried=False)``: decode, check, deliver; ``carried``: a part of an ack
        or tick (counted apart from zenoh samples)."""
        costs, clock = self.costs, perf_counter

        def on_payload(raw: bytes, topic: str, source: str | None, carried: bool = False) -> None:
            t0 = clock()
            try:
                msg = decode(raw, model, topic)
                parts = getattr(msg, "carried", None)
                if parts:
                    self._check_carried(topic, parts)
            except DecodeError as exc:
                self._decode_error(topic, exc)
                return
            t1 = clock()
            if parts:  # the step's data first, then its carrier (as when each was a sample of its own)
                for part in parts:
                    for route in self._routes.get(part.topic, ()):
                        route(part.data, part.topic, source, True)
                msg.carried = []  # delivered: the carrier is kept (inboxes, re-sends) without them
            t2 = clock()
            try:
                if with_source:
                    callback(msg, topic, source)
                else:
                    callback(msg)
            except Exception:  # a handler bug must not kill zenoh's thread silently
                self.log.exception("handler for %s failed", topic)
            costs.decode += t1 - t0
            costs.callback += clock() - t2
            if carried:
                costs.carried_in += 1
            else:
                costs.samples_in += 1

        return on_payload

    @staticmethod
    def _check_carried(topic: str, parts: list[Any]) -> None:
        for i, part in enumerate(parts):
            why = carried_topic_error(topic, part.topic)
            if why:
                raise DecodeError(topic, f"carried.{i}.topic", why)

    def _decode_error(self, topic: str, exc: DecodeError) -> None:
        self.decode_errors[topic] += 1
        n = self.decode_errors[topic]
        if n <= 5 or n % 100 == 0:
            self.log.warning("rejected payload #%d: %s", n, exc)
            self.event("decode_error", str(exc), topic=topic, count=n)

    def watch_liveliness(self, key_expr: str, callback: Callable[[str, bool], None]) -> None:
        """``callback(key, alive)`` for every liveliness token matching ``key_expr``: those already declared
        (history), then each declaration and loss. Runs on zenoh's threads: keep it short."""

        def on(sample: zenoh.Sample) -> None:
            try:
                callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                self.log.exception("liveliness handler for %s failed", key_expr)

        self._decl.append(self.session.liveliness().declare_subscriber(key_expr, on, history=True))

    def serve(
        self,
        key_expr: str,
        answer: Callable[[bytes | None], Message],
        refuse: Callable[[str], Message],
    ) -> None:
        """A queryable that always replies: ``answer(payload)`` gives the reply; a DecodeError or
        ValueError becomes ``refuse(message)``, and so does any other failure (hostile input must never
        leave a query unanswered or raise into zenoh's thread)."""

        def on_query(q: zenoh.Query) -> None:
            try:
                payload = q.payload.to_bytes() if q.payload is not None else None
                try:
                    reply = answer(payload)
                except ValueError as exc:  # DecodeError and pydantic's ValidationError are ValueErrors
                    reply = refuse(str(exc))
                except Exception as exc:
                    self.log.exception("query on %s failed", key_expr)
                    reply = refuse(f"internal error: {type(exc).__name__}")
                q.reply(q.key_expr, reply.model_dump_json().encode())
            except Exception:
                self.log.exception("could not answer a query on %s", key_expr)

        self._decl.append(self.session.declare_queryable(key_expr, on_query))

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        if kind == AlarmEdge.RAISED.value:
            # when it was raised, on this host's clock: an alarm held over a router outage arrives late, and
            # detection is measured from here (rov.faults), not from its arrival
            data = {**data, RAISED_WALL: round(time.time(), 3)}
        try:
            ev = Event(source=self.service, kind=kind, t_s=t_s, step=step, message=message, data=data)
        except Exception:
            self.log.exception("could not build event %s", kind)
            return
        with self._hold_lock:
            if self._hold.offer(ev):
                self._put_event(ev)

    def _put_event(self, ev: Event) -> None:
        try:
            self._events(ev)
        except Exception:
            self.log.exception("could not publish event %s", ev.kind)

    def report_published(self) -> None:
        """Publish the event ``published``: samples put so far per key expression, this event included.
        :meth:`close` sends it last, so it covers everything the service ever published."""
        with self._count_lock:
            counts = dict(self.published)
        ev_key = key(Event, self.vehicle, self.service)
        counts[ev_key] = counts.get(ev_key, 0) + 1
        self.event(PUBLISHED_EVENT, f"{sum(counts.values())} samples on {len(counts)} keys", **counts)

    @property
    def total_decode_errors(self) -> int:
        return sum(self.decode_errors.values())

    # ----------------------------------------------------------- lifecycle
    def declare_alive(self) -> None:
        """Announce readiness: declare this after every subscriber, so a peer that sees the token can
        rely on our routes existing."""
        live = self.session.liveliness()
        self._identity = live.declare_token(IDENTITY.format(vehicle=self.vehicle, service=self.service, zid=self.zid))
        self._token = live.declare_token(ALIVE.format(vehicle=self.vehicle, service=self.service))
        self.log.info("ready: liveliness token %s", ALIVE.format(vehicle=self.vehicle, service=self.service))

    def install_signal_handlers(self) -> None:
        stop_on_signals(self.stop, self.log)

    def wait(self) -> None:
        """Block the main thread until a signal (or a worker) sets ``stop``."""
        while not self.stop.wait(0.1):
            pass

    def close(self, deadline_s: float = 1.5, report: bool = True) -> None:
        """Undeclare and close the session within ``deadline_s``; hard-exit if zenoh hangs. ``report``:
        say the last word (:meth:`report_published`); a service refused at start never spoke."""
        self.stop.set()

        def _close() -> None:
            try:
                if report:
                    self.event(COSTS_EVENT, f"{self.costs.steps} steps", **self.costs.report())
                    self.report_published()
                for tok in (self._token, self._identity):
                    if tok is not None:
                        tok.undeclare()
                for d in reversed(self._decl):
                    d.undeclare()
                self.session.close()
            except Exception as exc:
                self.log.warning("error while closing: %s", exc)

        t = threading.Thread(target=_close, daemon=True)
        t.start()
        t.join(deadline_s)
        if t.is_alive():
            self.log.error("zenoh session did not close in %.1f s; exiting hard", deadline_s)
            logging.shutdown()
            os._exit(0)
        self.log.info("stopped")


def source_of(sample: zenoh.Sample) -> str | None:
    """The publishing session's zid, from the attachment every runner publication carries (zenoh 1.10
    leaves ``sample.source_info`` empty unless the sender fills it in)."""
    att = sample.attachment
    if att is None:
        return None
    try:
        raw = att.to_bytes()
        return raw.decode("ascii") if 0 < len(raw) <= 64 else None
    except (UnicodeDecodeError, ValueError):
        return None


def observe(session: zenoh.Session, topic: str, on_payload: Callable[[str, bytes], None]) -> list[zenoh.Subscriber]:
    """An outside observer's subscription to one concrete topic in either mode: ``on_payload(topic, raw)`` for
    each of its own samples (real time) and each part its publisher's ack or tick carries (lockstep, issue
    17). A carrier that does not parse is skipped here: the services that consume it count it."""

    def own(sample: zenoh.Sample) -> None:
        on_payload(topic, sample.payload.to_bytes())

    def carried(sample: zenoh.Sample) -> None:
        try:
            parts = unpack_carried(str(sample.key_expr), sample.payload.to_bytes())
        except DecodeError:
            return
        for t, raw in parts:
            if t == topic:
                on_payload(t, raw)

    return [session.declare_subscriber(topic, own), session.declare_subscriber(carrier_key(topic), carried)]


def watch_parent(stop: threading.Event, log: logging.Logger, env: str = PARENT_PID_ENV) -> bool:
    """If ``env`` names our parent's pid, set ``stop`` once that parent is gone (we were re-parented), so a
    SIGKILLed `rov run` leaves no service behind. The runner also asks the kernel for SIGTERM on its death
    (PR_SET_PDEATHSIG), but that fires when the spawning *thread* ends, and not at all for a parent that
    died before the child started; this poll covers both. Returns whether a watch was started."""
    raw = os.environ.get(env, "").strip()
    if not raw:
        return False
    try:
        parent = int(raw)
    except ValueError:
        log.warning("%s=%r is not a pid; not watching the parent", env, raw)
        return False

    def poll() -> None:
        while True:
            if os.getppid() != parent:
                log.warning("parent process %d is gone: stopping", parent)
                stop.set()
                return
            if stop.wait(PARENT_POLL_S):
                return

    threading.Thread(target=poll, name="parent-watch", daemon=True).start()
    return True


def on_signals(
    action: Callable[[int], None], signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
) -> Callable[[], None]:
    """Call ``action(signum)`` for each of ``signals``, from a thread of its own; returns a function that puts
    the previous handlers back. A Python handler runs between two bytecodes of the main thread, which may be
    inside ``Event.set()`` or ``Event.wait()`` holding the event's lock: a handler that set an event itself
    deadlocked the process on a second signal (seen: the kernel's SIGTERM on the runner's death arriving
    twice, issue 17's CI). The handler only puts the signal on a SimpleQueue, whose put is reentrant; the
    relay thread does the rest. The one way this project handles signals."""
    queued: queue.SimpleQueue[int | None] = queue.SimpleQueue()

    def relay() -> None:
        while (signum := queued.get()) is not None:
            try:
                action(signum)
            except Exception:  # an action's bug must not end the relay: the next signal still counts
                logging.getLogger(__name__).exception("signal %d: handler failed", signum)

    def handler(signum: int, _frame: object) -> None:
        queued.put(signum)

    threading.Thread(target=relay, name="signals", daemon=True).start()
    old = {s: signal.signal(s, handler) for s in signals}

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)
        queued.put(None)  # the relay ends after any signal still queued

    return restore


def stop_on_signals(stop: threading.Event, log: logging.Logger) -> Callable[[], None]:
    """SIGINT and SIGTERM set ``stop`` (:func:`on_signals`, which says why from a thread of their own)."""

    def act(signum: int) -> None:
        log.info("signal %d: stopping", signum)
        stop.set()

    return on_signals(act)


def run_service(node: Node, worker: Callable[[], None] | None = None) -> int:
    """Run ``worker`` on a thread until it returns or a signal arrives; then close cleanly."""
    errors: list[BaseException] = []

    def _work() -> None:
        try:
            if worker is not None:
                worker()
        except BaseException as exc:
            errors.append(exc)
            node.log.exception("worker failed")
        finally:
            if worker is not None:
                node.stop.set()

    t = threading.Thread(target=_work, name=f"{node.service}-worker", daemon=True)
    t.start()
    node.wait()
    t.join(0.5)
    node.close()
    return 1 if errors else 0


def wait_for_tokens(
    session: zenoh.Session, vehicle: str, services: tuple[str, ...], timeout_s: float, stop: threading.Event
) -> list[str]:
    """Wait until every service in ``services`` has declared its liveliness token; return the missing."""
    seen: set[str] = set()
    lock = threading.Condition()

    def on_token(sample: zenoh.Sample) -> None:
        svc = str(sample.key_expr).split("/")[2]
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                seen.add(svc)
            else:
                seen.discard(svc)
            lock.notify_all()

    sub = session.liveliness().declare_subscriber(ALIVE.format(vehicle=vehicle, service="*"), on_token, history=True)
    deadline = time.monotonic() + timeout_s
    try:
        with lock:
            while not stop.is_set():
                missing = [s for s in services if s not in seen]
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    return missing
                lock.wait(min(left, 0.2))
            return [s for s in services if s not in seen]
    finally:
        sub.undeclare()


# ---------------------------------------------------------------- scenario distribution

SCENARIO_KEY = "rov/{vehicle}/verdandi/scenario"


def add_scenario_args(p: argparse.ArgumentParser, required: bool = False) -> None:
    p.add_argument(
        "--scenario",
        required=required,
        help="scenario YAML file" + ("" if required else "; without it, fetched from Verdandi over zenoh"),
    )
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")


class StartError(Exception):
    """A service cannot start; ``code`` is its exit status (2 bad input, 1 anything else)."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


def refuse_duplicate(node: Node, timeout_s: float = 2.0) -> None:
    """One service of a name per vehicle: if ``rov/<vehicle>/<service>/alive`` is already declared on this
    router, another run uses the same vehicle id (two Verdandis would interleave their clocks, two Friggs
    their setpoints). Raises StartError(2) naming the vehicle. Asked before anything of ours is declared."""
    ke = ALIVE.format(vehicle=node.vehicle, service=node.service)
    try:
        replies = list(node.session.liveliness().get(ke, timeout=timeout_s))
    except zenoh.ZError as exc:  # cannot tell: start, as before this check existed
        node.log.warning("could not check for another %s on %s: %s", node.service, ke, exc)
        return
    if any(r.ok is not None for r in replies):
        raise StartError(
            2,
            f"another {node.service} for vehicle {node.vehicle!r} is already running on this router (its token "
            f"{ke} is declared): one per vehicle. Stop it, or give this run another vehicle id with --vehicle "
            f"(or ROV_VEHICLE)",
        )


def start_node(
    service: str, args: argparse.Namespace, log: logging.Logger, fetch_timeout_s: float = 60.0
) -> tuple[Node, Any]:
    """Open the service's session and get its scenario: from ``--scenario`` (read before any network,
    so a bad file is reported even with no router), or else from Verdandi's queryable, retrying until
    Verdandi answers. Raises StartError with a clear message."""
    from common.scenario import Scenario, ScenarioError, load_scenario

    try:
        sc = load_scenario(args.scenario, args.seed) if args.scenario else None
    except ScenarioError as exc:
        raise StartError(2, str(exc)) from None
    from common.security import SecurityError

    try:
        node = Node(service, args, log)
    except SecurityError as exc:
        raise StartError(2, f"security configuration: {exc}") from None
    except zenoh.ZError as exc:
        where = ", ".join(args.connect or _env_list("ROV_CONNECT") or [DEFAULT_CONNECT])
        raise StartError(1, f"cannot open a zenoh session ({args.mode}, connect {where}): {exc}") from None
    try:
        refuse_duplicate(node)
    except StartError:
        node.close(report=False)
        raise
    if sc is not None:
        return node, sc
    ke = SCENARIO_KEY.format(vehicle=node.vehicle)
    deadline = time.monotonic() + fetch_timeout_s
    log.info("no --scenario: asking Verdandi on %s", ke)
    while time.monotonic() < deadline and not node.stop.is_set():
        for reply in node.session.get(ke, timeout=2.0):
            if reply.ok is None:
                continue
            try:
                sc = Scenario.model_validate_json(reply.ok.payload.to_bytes())
            except ValueError as exc:
                node.close()
                raise StartError(2, f"{ke}: Verdandi's scenario does not validate: {exc}") from None
            return node, (sc.model_copy(update={"seed": args.seed}) if args.seed is not None else sc)
        time.sleep(0.2)
    node.close()
    raise StartError(1, f"{ke}: no scenario from Verdandi within {fetch_timeout_s:.0f} s (give --scenario)")


# ---------------------------------------------------------------- the lockstep loop of a service


#: real time: a peer waits at most this share of the tick interval for the data of the tick's step
REALTIME_WAIT_SHARE = 0.25
#: ... and this long on the first tick, before it has seen an interval
REALTIME_FIRST_WAIT_S = 0.005


def step_loop(
    node: Node,
    ticks: Any,
    inbox: Any,
    needs: dict[str, int],
    handle: Callable[[int, Any], None],
    companions: dict[str, tuple[str, ...]] | None = None,
    input_timeout_s: float = 30.0,
    on_final: Callable[[Any], None] | None = None,
    replay: Callable[[], None] | None = None,
    on_restart: Callable[[int], None] | None = None,
) -> None:
    """Handle each of Verdandi's ticks once (``ticks``: a :class:`common.lockstep.Ticks` the runner fills
    with the ticks its plausibility checks accepted). In lockstep, first wait until every input ``name`` of
    step ``k + offset`` is in the inbox (``needs`` maps names to offsets: 0 for Verdandi's data of the same
    step, -1 for a peer's answer to the previous one), plus the data those acks announce (``companions``:
    ack name -> input names); in real time, take the newest tick, and wait a little for the data Verdandi
    published for it (offset-0 inputs, and those its ``published`` list names) when any is not in yet: zenoh
    orders samples per key only, so under load a tick can overtake the step's sensors, and a step taken at once
    would control on the previous step's. The wait is bounded by :data:`REALTIME_WAIT_SHARE` of the last
    interval between ticks (the wall period as this loop sees it); then the step goes on with the newest.

    Recovery (issue 13): a re-sent tick of a step already handled calls ``replay`` (re-publish, never step
    twice), also while waiting, so two peers each missing the other's lost answer cannot deadlock; a tick
    of a new Verdandi calls ``on_restart(k)`` first; the first step this loop handles (a peer that joined a
    run, or after a restart) does not wait for answers to a step before it saw any tick (offset < 0): it
    can never get them."""
    first = True
    costs, now = node.costs, perf_counter
    same_step = tuple(n for n, off in needs.items() if off == 0)
    from_clock = {"clock": companions["clock"]} if companions and "clock" in companions else {}
    last_tick, period = None, REALTIME_FIRST_WAIT_S / REALTIME_WAIT_SHARE
    while not node.stop.is_set():
        t0 = now()
        got = ticks.next(0.2)
        t1 = now()
        costs.idle += t1 - t0
        if got is None:
            continue
        what, k, clock, restart = got
        if what == "tick" and not clock.lockstep:
            if last_tick is not None:
                period = t1 - last_tick
            last_tick = t1
        if what == "replay":
            if replay is not None:
                replay()
            continue
        if restart:
            if on_restart is not None:
                on_restart(k)
            first = True
        if clock.final:
            node.log.info("simulation finished at t=%.1f s: %s", clock.t_s, clock.reason)
            if on_final is not None:
                on_final(clock)
            continue
        if clock.lockstep:
            want = {n: k + off for n, off in needs.items() if k + off >= 0 and (off >= 0 or not first)}
            t0 = now()
            missing = _wait_inputs(node, ticks, inbox, want, companions or {}, k, input_timeout_s, replay)
            costs.wait_inputs += now() - t0
            if missing is None:  # stopped, or a new Verdandi took over while we waited
                continue
            if missing:
                node.log.error("step %d: going on without %s", k, ", ".join(missing))
        else:
            t0 = now()
            inbox.wait_step({n: k for n in same_step}, from_clock, REALTIME_WAIT_SHARE * period)
            costs.wait_inputs += now() - t0
        t0 = now()
        handle(k, clock)
        costs.handle += now() - t0
        costs.steps += 1
        first = False


def _wait_inputs(
    node: Node,
    ticks: Any,
    inbox: Any,
    want: dict[str, int],
    companions: dict[str, tuple[str, ...]],
    k: int,
    timeout_s: float,
    replay: Callable[[], None] | None,
) -> list[str] | None:
    """Wait for step ``k``'s inputs; the names still missing after ``timeout_s``, or None to give the step up."""
    waited, said = 0.0, 0.0
    while True:
        missing = inbox.wait_step(want, companions, 0.25)
        if not missing:
            return []
        if node.stop.is_set() or ticks.restart_pending():
            return None
        if ticks.take_replay() and replay is not None:
            replay()
        waited += 0.25
        if waited >= timeout_s:
            return missing
        if waited - said >= 1.0:
            said = waited
            node.log.warning("step %d: still waiting for %s", k, ", ".join(missing))
