"""The one runner of the service contract (common.service): argument parsing, the zenoh session, the
subscriptions into a lockstep inbox, the publishers, the queryables, liveliness, lockstep vs real-time
input selection, the acks and the clean shutdown. Each ``services/<name>/__main__.py`` is
``sys.exit(run(TheService))``.

Fault tolerance (issue 13) lives here once for every service: the peer watcher (:class:`Watcher`:
liveliness and heartbeats, the clock, stray messages), the peers' idempotent answers to a re-sent tick,
and Verdandi's grace and re-sends for a lost lockstep peer (:class:`_ClockLoop`)."""

from __future__ import annotations

import argparse
import atexit
import functools
import logging
import os
import queue
import sys
import threading
import time
from collections import Counter, defaultdict, deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from common.alarms import AlarmEdge, AlarmLatch, Fault, alarm_data, alarm_key
from common.cli_types import positive_float
from common.lockstep import (
    DATA_AHEAD,
    DATA_AHEAD_OF_OWN_CLOCK,
    ClockWatch,
    Inbox,
    PeerEdge,
    PeerWatch,
    TickGate,
    Ticks,
    TickVerdict,
    step_too_far,
)
from common.messages import (
    LOCKSTEP_KEY,
    LOCKSTEP_PEERS,
    PUBLISHED_EVENT,
    VERDANDI,
    Ack,
    Clock,
    Event,
    LockstepWait,
    Message,
    Part,
    key,
)
from common.realtime import add_rt_priority_arg, use_rt_priority
from common.service import AnyService, ClockOwner, Input, Outbox, Service, StepInputs, interface
from common.session import (
    ALIVE,
    IDENTITY,
    Node,
    Publisher,
    StartError,
    add_scenario_args,
    add_zenoh_args,
    run_service,
    setup_logging,
    start_node,
    step_loop,
    wait_for_tokens,
)

#: lockstep Verdandi: a step is re-sent this often while a peer is lost, or after a peer's token changed
RESEND_S = 0.5
#: real time: a service that acked once and then says nothing for this long (and three tick periods) is lost
PEER_HEARTBEAT_S = 1.0
#: a token's loss is judged this long after it arrives: zenoh orders samples per key only, so a service's last
#: word (its ``published`` event) or Verdandi's final tick can arrive just after its token's DELETE, and a
#: clean stop must not read as a fault
TOKEN_SETTLE_S = 0.3
#: the watcher's poll period (heartbeats, the clock)
WATCH_POLL_S = 0.1
#: stray messages per key that are each an event (then every 100th); all are counted
STRAY_EVENTS = 5


class NodeContext:
    """The runner's side of :class:`common.service.Context`."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self.vehicle = node.vehicle
        self.log: logging.Logger = node.log

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        self._node.event(kind, message, t_s=t_s, step=step, **data)

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        replies = self._node.session.get(key, payload=payload, timeout=timeout_s)
        return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]


def parser(cls: AnyService, prog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=cls.DESCRIPTION)
    add_scenario_args(p)  # the clock owner's --scenario is required unless --interface (checked in run)
    cls.add_arguments(p)
    if issubclass(cls, ClockOwner):
        add_clock_arguments(p)
    add_zenoh_args(p)
    add_rt_priority_arg(p)
    p.add_argument(
        "--interface",
        action="store_true",
        help="print what the service subscribes to, publishes and serves (from its declaration) and exit",
    )
    return p


def add_clock_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--realtime", type=positive_float, metavar="FACTOR", help="run at FACTOR x real time instead of lockstep"
    )
    p.add_argument("--peer-timeout-s", type=positive_float, default=60.0, help="wait this long for the other services")
    p.add_argument(
        "--step-timeout-s", type=positive_float, default=30.0, help="lockstep: give up when a peer is silent this long"
    )
    p.add_argument(
        "--exit-on-finish",
        action="store_true",
        help="exit when the run ends instead of idling: 0 if the mission completed, 1 if not",
    )
    p.add_argument(
        "--also-wait",
        action="append",
        default=[],
        metavar="SERVICE",
        help="also wait for this liveliness token before ticking (e.g. monitor, for `rov monitor`)",
    )


def run(cls: AnyService, argv: list[str] | None = None, prog: str | None = None) -> int:
    """Parse the arguments, start the service and run it until it ends or a signal stops it."""
    p = parser(cls, prog or f"python -m {_package_of(cls)}")
    args = p.parse_args(argv)
    if issubclass(cls, ClockOwner) and not args.scenario and not args.interface:
        p.error("the following arguments are required: --scenario")
    if args.interface:
        try:
            print(interface(cls, args.vehicle))
        except BrokenPipeError:  # e.g. `--interface | head`
            sys.stderr.close()
        return 0
    log = setup_logging(cls.NAME)
    profile_if_asked(cls.NAME, log)
    use_rt_priority(args.rt_priority, log)  # before zenoh's threads start: they inherit it
    try:
        node, scenario = start_node(cls.NAME, args, log)
    except StartError as exc:
        log.error("%s", exc)
        return exc.code
    try:
        svc = cls(scenario, args, NodeContext(node))
    except ValueError as exc:  # the scenario validated; what is left is a bad option combination
        log.error("cannot start: %s", exc)
        node.close()
        return 2
    inbox = Inbox()
    watcher = Watcher(node, svc, inbox)
    inputs = _wire(node, svc, inbox, watcher)
    if isinstance(svc, ClockOwner):
        return _run_clock(node, svc, inbox, inputs, watcher)
    return _run_peer(node, svc, inbox, inputs, watcher)


#: a directory: each service profiles every thread of its process (CPU clock) with yappi and writes
#: ``<dir>/<service>.pstat`` (pstats format) at exit; e.g. ``ROV_PROFILE_DIR=/tmp/p rov run ...`` then
#: ``python -m pstats /tmp/p/njord.pstat``. cProfile sees one thread only; a step's cost is spread over
#: zenoh's callback threads and the step loop. yappi is the ``profile`` extra.
PROFILE_ENV = "ROV_PROFILE_DIR"


def profile_if_asked(name: str, log: logging.Logger) -> None:
    """Start the whole-process profiler when :data:`PROFILE_ENV` is set (issue 17: where a step goes)."""
    out = os.environ.get(PROFILE_ENV)
    if not out:
        return
    try:
        import yappi  # type: ignore[import-not-found]
    except ImportError:
        log.warning("%s is set but yappi is not installed (pip install -e '.[profile]'): not profiling", PROFILE_ENV)
        return
    yappi.set_clock_type("cpu")
    yappi.start()

    def save() -> None:
        yappi.stop()
        path = os.path.join(out, f"{name}.pstat")
        try:
            os.makedirs(out, exist_ok=True)
            yappi.get_func_stats().save(path, type="pstat")
        except OSError as exc:
            log.warning("cannot write the profile %s: %s", path, exc)

    atexit.register(save)
    log.info("profiling every thread into %s/%s.pstat", out, name)


def _package_of(cls: AnyService) -> str:
    """The package a service runs as (``python -m services.njord_control``), also when its module is __main__."""
    mod = cls.__module__
    if mod == "__main__":
        spec = getattr(sys.modules["__main__"], "__spec__", None)
        mod = spec.name if spec is not None else mod
    return mod.removesuffix(".__main__")


def watched_services(cls: AnyService) -> tuple[str, ...]:
    """The services whose outputs this one reads (the owners of its inputs' keys): the ones it watches."""
    out: list[str] = []
    for i in cls.all_inputs():
        owner = i.service or i.model.KEY.split("/")[2]
        if owner not in ("{service}", "*", cls.NAME) and owner not in out:
            out.append(owner)
    return tuple(out)


@functools.lru_cache(maxsize=512)
def _owner(topic: str) -> str:
    """The service chunk of a key (``rov/<vehicle>/<service>/...``); cached: it runs on every sample."""
    parts = topic.split("/")
    return parts[2] if len(parts) > 2 else ""


class Watcher:
    """The one peer watcher (issue 13), in every service: presence of the services it reads from, the
    plausibility of what arrives, and, in a peer, the clock.

    Presence: a liveliness subscriber on ``rov/<vehicle>/*/alive`` (with history) and a heartbeat: any
    sample from a service counts. Heartbeats count in real time only (a service that acked once and then
    says nothing for :data:`PEER_HEARTBEAT_S`, and at least three tick periods, is lost: a SIGSTOPped
    process keeps its token for zenoh's lease, ~10 s). In lockstep nobody speaks unprompted and a peer
    legitimately computes for as long as it needs, so silence proves nothing and only the token counts
    (a hung lockstep peer stops time; ``--step-timeout-s`` is the final give-up). Loss and return are the
    ``peer_lost/<service>`` alarm, raised and cleared once, then :meth:`Service.on_peer`. A service whose
    last word (the ``published`` event) came before its token went stopped cleanly: no alarm.

    The clock (peers): no tick for ``faults.sensor_timeout_s`` wall seconds while one is due
    (:class:`common.lockstep.ClockWatch`: in lockstep, counted from its own ack of the newest tick, and
    Verdandi's lockstep queryable asked whether it waits for a slower peer, so a slow peer is never taken for
    a lost Verdandi), or Verdandi's token gone: the
    ``sensors_lost`` alarm and :meth:`Service.on_clock_lost`; the next tick clears it and calls
    :meth:`Service.on_clock_back` before it is stepped. Ticks pass :class:`common.lockstep.TickGate`
    (identity, step window, re-sends, restarts) into :class:`common.lockstep.Ticks` for the step loop.

    Stray messages (another publisher than the session of the service that owns the key, a step far ahead,
    an ack naming another service) are counted, the first few as ``stray_message`` events; never acted on.
    After the run's final tick (or a stop) nothing is raised: everybody falls silent then."""

    def __init__(self, node: Node, svc: Service | ClockOwner, inbox: Inbox) -> None:
        self.node, self.svc, self.inbox = node, svc, inbox
        self.clock_owner = isinstance(svc, ClockOwner)
        self.faults = svc.scenario.faults
        self.lock = threading.RLock()
        self.peers = PeerWatch(watched_services(type(svc)))
        self.identity: dict[str, set[str]] = defaultdict(set)
        self.alarms = AlarmLatch()  # peer_lost/<service>, sensors_lost: raised and cleared once
        self.stray: Counter[str] = Counter()
        self.armed = True  # False after the run's final tick
        #: lockstep peers' token events so far (Verdandi re-sends the step in flight on a change)
        self.token_changes = 0
        self._edges: queue.SimpleQueue[PeerEdge] = queue.SimpleQueue()
        #: token losses waiting out :data:`TOKEN_SETTLE_S` (edge, when it may be judged)
        self._settling: list[tuple[PeerEdge, float]] = []
        self._wake = threading.Event()
        # the clock, in a peer
        self.gate = TickGate()
        self.ticks = Ticks()
        self.clock = ClockWatch(self.faults.sensor_timeout_s)
        self.clock_lost = False
        self._restarted = False  # a restart seen; on_clock_back(True) is owed before the next step
        self._last_tick: Clock | None = None
        self._last_tick_at = 0.0
        self._old_run_until = 0.0

    # ------------------------------------------------------------------ wiring
    def start(self) -> None:
        """Subscriptions (before the service's token, so peers that see us can rely on them) and the poll."""
        v = self.node.vehicle
        self.node.watch_liveliness(ALIVE.format(vehicle=v, service="*"), self._on_alive)
        self.node.watch_liveliness(IDENTITY.format(vehicle=v, service="*", zid="*"), self._on_identity)
        for s in self.peers.services:
            self.node.subscribe(Event, self._on_event, key_expr=key(Event, v, s), with_source=True)
        threading.Thread(target=self._poll_loop, name=f"{self.node.service}-watch", daemon=True).start()

    def sim_time(self) -> tuple[float, int | None]:
        if isinstance(self.svc, ClockOwner):
            return self.svc.t, self.svc.step_index
        c = self._last_tick
        return (c.t_s, c.step) if c is not None else (0.0, None)

    def finish(self) -> None:
        """The run ended: everybody goes quiet now, which is no fault."""
        with self.lock:
            self.armed = False
            self.peers.disarm()
            self.clock.armed = False

    def set_heartbeat(self, lockstep: bool, period_s: float | None) -> None:
        with self.lock:
            self.peers.heartbeat_s = None if lockstep else max(PEER_HEARTBEAT_S, 3 * (period_s or 0.0))

    # ------------------------------------------------------------------ liveliness (zenoh's threads)
    def _on_alive(self, ke: str, alive: bool) -> None:
        service = _owner(ke)
        with self.lock:
            if service in LOCKSTEP_PEERS and service in self.peers.services:
                self.token_changes += 1
            if service == VERDANDI and alive and not self.clock_owner:
                self.gate.reborn()  # a no-op before any tick
            self._queue(self.peers.token(service, alive, time.monotonic()))

    def _on_identity(self, ke: str, alive: bool) -> None:
        parts = ke.split("/")
        if len(parts) != 5:
            return
        with self.lock:
            (self.identity[parts[2]].add if alive else self.identity[parts[2]].discard)(parts[4])

    def _queue(self, edges: list[PeerEdge]) -> None:
        for e in edges:
            self._edges.put(e)
        if edges:
            self._wake.set()

    # ------------------------------------------------------------------ samples (zenoh's threads)
    def check(self, msg: Message, topic: str, source: str | None) -> bool:
        """Whether a sample is plausible (else it is counted as stray); a plausible one is a heartbeat.
        On every sample of every input: one lock, no copies."""
        owner = msg.PUBLISHER or _owner(topic)
        now = time.monotonic()
        with self.lock:
            why = self._implausible(msg, owner, source)
            if not why:
                edges = self.peers.beat(owner, now, ack=type(msg) is Ack and owner != VERDANDI)
                if edges:
                    self._queue(edges)
                return True
        self.stray_message(topic, why)
        return False

    def _implausible(self, msg: Message, owner: str, source: str | None) -> str:
        with self.lock:  # per sample: no copies (re-entrant: check holds it already)
            ids = self.identity.get(owner)
            foreign = bool(ids) and source not in ids  # type: ignore[operator]
            if self.clock_owner:
                newest, ahead = self.svc.step_index, DATA_AHEAD_OF_OWN_CLOCK  # type: ignore[union-attr]
            else:
                newest, ahead = self.gate.last, DATA_AHEAD
        if foreign:
            return f"publisher {source or '(no identity)'} is not {owner}'s session"
        if isinstance(msg, Ack) and msg.service != owner:
            return f"an ack of {msg.service!r} on {owner}'s key"
        step = getattr(msg, "step", None)
        if isinstance(step, int) and step_too_far(step, newest, ahead):
            return f"step {step} is ahead of the clock (step {newest})"
        return ""

    def stray_message(self, topic: str, why: str) -> None:
        with self.lock:
            self.stray[topic] += 1
            n, total = self.stray[topic], sum(self.stray.values())
        if n <= STRAY_EVENTS or n % 100 == 0:
            self.node.log.warning("stray message #%d on %s ignored: %s", n, topic, why)
            t, k = self.sim_time()
            self.node.event("stray_message", f"{topic}: {why}", t_s=t, step=k, topic=topic, why=why, count=n,
                            total=total)  # fmt: skip

    def _on_event(self, msg: Event, topic: str, source: str | None) -> None:
        if not self.check(msg, topic, source):
            return
        if msg.kind == PUBLISHED_EVENT:  # the service's last word: it is stopping cleanly
            with self.lock:
                self.peers.leaving(_owner(topic))

    def own_ack(self, ack: Ack) -> None:
        """Our own ack, as it is published: from here the next tick is owed (or Verdandi waits for others)."""
        if self.node.service in LOCKSTEP_PEERS:
            with self.lock:
                self.clock.ack(ack.step, time.monotonic())

    def _ask_clock(self) -> None:
        """Ask Verdandi (its lockstep queryable) whether it still waits for a peer's acks; an answer that it does
        restarts the silence. Asynchronous: the poll never blocks on it, and no answer is the finding."""
        ke = LOCKSTEP_KEY.format(vehicle=self.node.vehicle)

        def on_reply(reply: Any) -> None:
            try:
                if reply.ok is None:
                    return
                ans = LockstepWait.model_validate_json(reply.ok.payload.to_bytes())
            except Exception as exc:  # a malformed answer proves nothing: the silence goes on
                self.node.log.warning("unusable answer on %s: %s", ke, exc)
                return
            if ans.waiting_for:
                with self.lock:
                    self.clock.waiting(ans.step, time.monotonic())

        try:
            self.node.session.get(ke, on_reply, timeout=ClockWatch.ASK_SHARE * self.faults.sensor_timeout_s)
        except Exception as exc:  # a closing session: the poll's next round decides
            self.node.log.debug("could not ask %s: %s", ke, exc)

    def on_clock(self, msg: Clock, topic: str, source: str | None) -> None:
        """A tick (peer side): judged, then into the inbox and the step loop's queue."""
        now = time.monotonic()
        with self.lock:
            verdict, why = self.gate.judge(msg.step, source, self.identity.get(VERDANDI, ()))
        if verdict is TickVerdict.STRAY:
            self.stray_message(topic, why)
            return
        with self.lock:
            self._queue(self.peers.beat(VERDANDI, now))
            if verdict is TickVerdict.RESTART:
                self._old_run_until = self._last_tick_at
                self.clock.restart()
                self.node.log.warning("a new Verdandi (restarted): following its run from step %d", msg.step)
            self.gate.accept(msg.step, source)
            self.clock.tick(msg.step, msg.lockstep, now, final=msg.final)
            self._last_tick, self._last_tick_at = msg, now
            self.armed = not msg.final
            if msg.final:
                self.peers.disarm()
        self.set_heartbeat(msg.lockstep, self.clock.period)
        self.inbox.put("clock", msg.step, msg)
        if verdict is TickVerdict.REPLAY:
            self.ticks.replay()
        else:
            self.ticks.offer(msg.step, msg, restart=verdict is TickVerdict.RESTART)

    # ------------------------------------------------------------------ the step loop's side (peers)
    def restarted(self, k: int) -> None:
        """A new Verdandi's first tick is next: forget the old run's inputs."""
        with self.lock:
            self._restarted = True
        dropped = self.inbox.reset(self._old_run_until + 1e-6, k)
        self.node.log.info("new run from step %d: %d old inputs dropped", k, dropped)

    def before_step(self, clock: Clock) -> None:
        """Ticks are back (or a new run begins): clear the alarm, tell the service, then it steps."""
        with self.lock:
            lost, restarted = self.clock_lost, self._restarted
            self.clock_lost, self._restarted = False, False
        if lost:
            self._alarm(alarm_key(Fault.SENSORS_LOST), "", "ticks are back" + (" (a new run)" if restarted else ""))
        if lost or restarted:
            self._hook(lambda: self.svc.on_clock_back(restarted))  # type: ignore[union-attr]

    # ------------------------------------------------------------------ the poll (a runner thread)
    def _poll_loop(self) -> None:
        while not self.node.stop.is_set():
            self._wake.wait(WATCH_POLL_S)
            self._wake.clear()
            if self.node.stop.is_set():
                return
            try:
                self.poll(time.monotonic())
            except Exception:
                self.node.log.exception("peer watch failed")

    def poll(self, now: float) -> None:
        with self.lock:
            self._queue(self.peers.poll(now))
        while True:
            try:
                edge = self._edges.get_nowait()
            except queue.Empty:
                break
            if not edge.alive and not edge.clean:
                self._settling.append((edge, now + TOKEN_SETTLE_S))
            else:
                self._apply(edge)
        due = [e for e, at in self._settling if at <= now]
        self._settling = [(e, at) for e, at in self._settling if at > now]
        for edge in due:
            with self.lock:
                clean = self.peers.is_leaving(edge.service)
                back = self.peers.is_up(edge.service)
            if not back:
                self._apply(replace(edge, clean=True) if clean else edge)
        if not self.clock_owner:
            self._poll_clock(now)

    def _apply(self, e: PeerEdge) -> None:
        if e.service == VERDANDI and not e.alive and e.clean and not self.clock_owner:
            with self.lock:
                self.clock.armed = False  # Verdandi was stopped: no tick is due
        with self.lock:
            armed = self.armed and not self.node.stop.is_set()
        if not armed or e.clean:
            self.node.log.info("%s %s%s", e.service, "is back" if e.alive else "stopped", "" if armed else
                               " (after the run)")  # fmt: skip
        else:
            k = alarm_key(Fault.PEER_LOST, e.service)
            msg = f"{e.service} is back" if e.alive else f"{e.service} lost: {e.why}"
            self._alarm(k, "" if e.alive else msg, msg, e.detected_after_s, self._peer_action(e.service))
        self._hook(lambda: self.svc.on_peer(e.service, e.alive))

    def _peer_action(self, service: str) -> str:
        if isinstance(self.svc, ClockOwner) and service in LOCKSTEP_PEERS and self.svc.args.realtime is None:
            return f"waiting up to {self.faults.peer_grace_s:g} s for it, re-sending the step"
        return "reported"

    def _poll_clock(self, now: float) -> None:
        with self.lock:
            if self.clock_lost or not self.armed or not self.clock.armed:
                return
            gone = VERDANDI in self.peers.lost() and not any(e.service == VERDANDI for e, _ in self._settling)
            silent = self.clock.overdue(now)
            quiet = not gone and silent is None
            ask = quiet and self.clock.ask_due(now)
            if not quiet:
                self.clock_lost = True
                since = self.clock.owed_since() or self._last_tick_at
        if quiet:
            if ask:
                self._ask_clock()
            return
        why = "its liveliness token is gone" if gone else f"no tick for {silent:.1f} s"
        self._alarm(alarm_key(Fault.SENSORS_LOST), f"sensors lost: {why}", f"sensors lost: {why}", now - since,
                    "waiting for the clock")  # fmt: skip
        self._hook(self.svc.on_clock_lost)  # type: ignore[union-attr]

    def _alarm(self, code: str, now_msg: str, text: str, after: float | None = None, action: str = "") -> None:
        """Raise (``now_msg``) or clear ("") the alarm ``code`` once; publish its edge as an event."""
        with self.lock:
            changes = self.alarms.toggle(code, now_msg)
        t, k = self.sim_time()
        for ch in changes:
            self.node.log.warning("%s: %s", ch.edge.value, text)
            data = alarm_data(ch, action=action, detected_after_s=after if ch.edge is AlarmEdge.RAISED else None)
            self.node.event(ch.edge.value, text, t_s=t, step=k, **data)  # type: ignore[arg-type]

    def _hook(self, fn: Callable[[], None]) -> None:
        try:
            fn()
        except Exception:  # a service's hook must not stop the watcher
            self.node.log.exception("hook failed")


def _wire(node: Node, svc: Service | ClockOwner, inbox: Inbox, watcher: Watcher) -> dict[str, Input]:
    """Subscriptions and queryables from the declaration (liveliness is declared after them)."""
    inputs = {i.name: i for i in svc.all_inputs()}
    for i in inputs.values():
        deliver = _deliver(svc, inbox, i, watcher)
        node.subscribe(i.model, deliver, service=i.service, with_source=True)
    for q in svc.QUERIES:
        node.serve(q.concrete(node.vehicle), getattr(svc, q.answer), getattr(svc, q.refuse))
    watcher.start()
    for carrier in node.follow_carriers():
        node.log.info("following %s: it carries data this service reads", carrier)
    return inputs


def _deliver(svc: Service | ClockOwner, inbox: Inbox, i: Input, watcher: Watcher) -> Callable[..., None]:
    if isinstance(svc, Service) and i is svc.CLOCK:
        return watcher.on_clock
    if i.mail:

        def both(m: Message, topic: str, source: str | None) -> None:
            if not watcher.check(m, topic, source):
                return
            step = getattr(m, "step", None)
            if isinstance(step, int):  # stepped mail (detections) can also be waited for in lockstep
                inbox.put(i.name, step, m)
            svc.on_mail(i.name, m)

        return both

    def put(m: Message, topic: str, source: str | None) -> None:
        if watcher.check(m, topic, source):
            inbox.put(i.name, m.step, m)  # type: ignore[attr-defined]

    return put


def _publishers(node: Node, svc: Service | ClockOwner) -> dict[type[Message], Publisher[Any]]:
    return {o.model: node.publisher(o.model, service=o.service) for o in svc.OUTPUTS}


class _Recording:
    """The step's Outbox. In lockstep (``carry``) its messages are packed for the step's ack or tick to carry
    (issue 17: one sample per service per step, not one per topic); in real time each is put on its topic at
    once, and kept, so a step can be re-published exactly (a second ``publish_step`` or ``step`` would
    consume random numbers and state: no longer deterministic). A carried step is re-sent by re-putting its
    carrier. ``defer`` (the clock owner in real time): the messages are held until :meth:`flush`, so the tick
    that names them goes out first and a peer starts its step while the data it reads is on its way, instead
    of after every other topic's encode and put (sensor-to-thruster latency, bench/latency.py)."""

    def __init__(self, node: Node, svc: Service | ClockOwner) -> None:
        self.pubs = _publishers(node, svc)
        self.sent: list[Message] = []
        self.parts: list[Part] = []
        self.held: list[Message] = []
        self.carry = False
        self.defer = False
        self.out = Outbox(self._put)

    def _put(self, msg: Message) -> None:
        if self.carry:
            self.parts.append(self.pubs[type(msg)].pack(msg))
        elif self.defer:
            self.held.append(msg)
        else:
            self._send(msg)

    def _send(self, msg: Message) -> None:
        self.pubs[type(msg)](msg)
        self.sent.append(msg)

    def begin(self, carry: bool, defer: bool = False) -> None:
        self.out.published, self.sent, self.parts, self.held = [], [], [], []
        self.carry, self.defer = carry, defer  # carry wins in _put: lockstep data rides in the tick

    def flush(self) -> None:
        """Put what ``defer`` held, in the order it was published."""
        held, self.held = self.held, []
        for m in held:
            self._send(m)

    def again(self, msgs: list[Message]) -> None:
        for m in msgs:
            self.pubs[type(m)](m)


def _companions(inputs: dict[str, Input]) -> dict[str, tuple[str, ...]]:
    """announcer (an ack, the clock) -> the inputs whose arrival its ``published`` list promises."""
    out: dict[str, tuple[str, ...]] = {}
    for n, i in inputs.items():
        if i.announced_by:
            out[i.announced_by] = (*out.get(i.announced_by, ()), n)
    return out


def _run_peer(node: Node, svc: Service, inbox: Inbox, inputs: dict[str, Input], watcher: Watcher) -> int:
    rec = _Recording(node, svc)
    pub_ack = node.publisher(Ack, service=svc.NAME)
    needs = {n: i.offset for n, i in inputs.items() if i.wait}
    companions = _companions(inputs)
    #: the last two steps handled, for re-sends: (what was published, the ack)
    done: deque[tuple[list[Message], Ack]] = deque(maxlen=2)

    def handle(k: int, clock: Clock) -> None:
        watcher.before_step(clock)
        rec.begin(carry=clock.lockstep)
        try:
            svc.step(StepInputs(k, clock, inbox, inputs), rec.out)
        except Exception:  # a bug costs one step's output, never the service
            node.log.exception("step %d failed", k)
        ack = Ack(service=svc.NAME, step=k, published=rec.out.published, decode_errors=node.total_decode_errors,
                  carried=rec.parts)  # fmt: skip
        pub_ack(ack)
        watcher.own_ack(ack)
        done.append((list(rec.sent), ack))

    def replay() -> None:
        """Verdandi re-sent its tick: our answers may have been lost (a router restart); publish them again."""
        for msgs, ack in list(done):
            rec.again(msgs)
            pub_ack(ack)

    def restart(k: int) -> None:
        done.clear()
        watcher.restarted(k)

    def final(clock: Clock) -> None:
        watcher.finish()
        svc.finished(clock)

    def work() -> None:
        step_loop(node, watcher.ticks, inbox, needs, handle, companions, on_final=final, replay=replay,
                  on_restart=restart)  # fmt: skip

    node.declare_alive()
    return run_service(node, work)


class _ClockLoop:
    """The clock owner's loop: publish step k, tick, wait for the peers (lockstep) or the wall clock
    (real time), advance; a final tick with the reason when the run ends.

    Lockstep recovery (issue 13): a lockstep peer whose token vanished is named at once (the watcher's
    alarm, and the log here); Verdandi waits ``faults.peer_grace_s`` wall seconds for it while re-sending
    step k (the same data, kept from ``publish_step``, and the tick) every :data:`RESEND_S`, so a restarted
    peer joins; then the run ends with "peer lost: <service>". Any token change of a lockstep peer during
    step k (a restart, or the router going: every token flaps) starts the re-sends too, until the step
    completes: a router restart loses the puts made while it was down, and the peers answer a re-sent
    tick by re-publishing, never by stepping twice. A slow but present peer is never re-sent to (that
    would double its records and counts; a lost put needs a lost link, which liveliness shows).
    ``--step-timeout-s`` stays the final give-up for a peer that is present but silent."""

    def __init__(self, node: Node, svc: ClockOwner, inbox: Inbox, inputs: dict[str, Input], watcher: Watcher) -> None:
        self.node, self.svc, self.inbox, self.inputs, self.watcher = node, svc, inbox, inputs, watcher
        self.args = svc.args
        self.rec = _Recording(node, svc)
        self.pub_clock = node.publisher(Clock)
        self.lockstep = self.args.realtime is None
        self.companions = _companions(inputs)
        self.outcome: list[int] = []
        self._published: list[str] = []
        #: the lockstep step in flight and the inputs still missing, for the peers' question (LOCKSTEP_KEY)
        self.waiting: tuple[int, list[str]] = (0, [])
        watcher.set_heartbeat(self.lockstep, None if self.lockstep else svc.dt / self.args.realtime)

    def tick(self, k: int, t: float, final: bool = False, reason: str = "", published: list[str] | None = None,
             carried: list[Part] | None = None) -> None:  # fmt: skip
        self.pub_clock(Clock(step=k, t_s=t, dt_s=self.svc.dt, lockstep=self.lockstep, final=final, reason=reason,
                             decode_errors=self.node.total_decode_errors, published=published or [],
                             carried=carried or []))  # fmt: skip

    def resend(self, k: int, t: float) -> None:
        """Step k again, exactly: its data as first published (or carried), then its tick."""
        self.rec.again(self.rec.sent)
        self.tick(k, t, published=list(self._published), carried=self.rec.parts)

    def answer_waiting(self, payload: bytes | None) -> LockstepWait:
        """The peers' question (zenoh's thread): the step in flight and what it still waits for."""
        k, late = self.waiting  # one tuple, replaced whole by the loop: read at once
        return LockstepWait(step=k, waiting_for=late)

    def refuse_waiting(self, why: str) -> LockstepWait:
        return self.answer_waiting(None)  # the question has no input to refuse

    def peers_up(self) -> bool:
        peers = (*LOCKSTEP_PEERS, *self.args.also_wait)
        missing = wait_for_tokens(self.node.session, self.node.vehicle, peers, self.args.peer_timeout_s, self.node.stop)
        if missing and not self.node.stop.is_set():
            why = f"services missing: {', '.join(missing)}"
            self.node.log.error(
                "no liveliness token from %s after %.0f s", ", ".join(missing), self.args.peer_timeout_s
            )
            self.node.event("aborted", why)
            self.tick(0, 0.0, final=True, reason=why)
            self.outcome.append(1)
        return not missing and not self.node.stop.is_set()

    def wait_peers(self, k: int, t: float) -> str:
        """Lockstep: wait for step k's acks (and what they announce); "" when complete (or stopped), else
        the reason the run ends."""
        needs = {f"ack/{s}": k for s in LOCKSTEP_PEERS}
        self.waiting = (k, list(needs))  # until the inbox is first looked at
        grace = self.svc.scenario.faults.peer_grace_s
        w, log = self.watcher, self.node.log
        changes = w.token_changes
        progress = time.monotonic()  # the step timeout counts from here (the tick, or a peer's return)
        lost_since: float | None = None
        resend_at: float | None = None
        while True:
            late = self.inbox.wait_step(needs, self.companions, WATCH_POLL_S)
            self.waiting = (k, late)
            if not late or self.node.stop.is_set():
                return ""
            now = time.monotonic()
            lost = [s for s in LOCKSTEP_PEERS if not w.peers.token_present(s)]
            if w.token_changes != changes:
                changes = w.token_changes
                resend_at = now
                if not lost:
                    progress = now
            if lost and lost_since is None:
                lost_since = now
                log.warning("step %d: %s lost (liveliness); waiting up to %g s for it, re-sending the step", k,
                            ", ".join(lost), grace)  # fmt: skip
            elif not lost and lost_since is not None:
                lost_since = None
                log.info("step %d: every peer is back; resuming", k)
            if lost_since is not None and now - lost_since >= grace:
                log.error("step %d: %s did not come back within %g s", k, ", ".join(lost), grace)
                return f"peer lost: {', '.join(lost)}"
            if resend_at is not None and now >= resend_at:
                self.resend(k, t)
                resend_at = now + RESEND_S
            if now - progress >= self.args.step_timeout_s:
                log.error("stalled: no answer for step %d from %s", k, ", ".join(late))
                return f"stalled: no answer for step {k} from {', '.join(late)}"

    def loop(self) -> str:
        """Step until the run ends (its reason) or a signal stops it ("")."""
        svc, node, wall0 = self.svc, self.node, time.monotonic()
        costs, now = node.costs, time.perf_counter
        while not node.stop.is_set():
            t0 = now()
            k, t = svc.step_index, svc.t
            self.rec.begin(carry=self.lockstep, defer=True)  # real time: the tick first, then its data
            svc.publish_step(self.rec.out)
            self._published = list(self.rec.out.published)
            self.tick(k, t, published=self._published, carried=self.rec.parts)
            self.rec.flush()
            t1 = now()
            if self.lockstep:
                reason = self.wait_peers(k, t)
                costs.wait_inputs += now() - t1
                if node.stop.is_set():
                    return ""
                if reason:
                    return reason
            else:
                time.sleep(max(0.0, wall0 + (k + 1) * svc.dt / self.args.realtime - time.monotonic()))
                costs.idle += now() - t1
            t2 = now()
            clock = Clock(step=k, t_s=t, dt_s=svc.dt, lockstep=self.lockstep)
            reason = svc.advance(StepInputs(k, clock, self.inbox, self.inputs))
            costs.handle += (t1 - t0) + (now() - t2)  # publishing step k and advancing to k+1
            costs.steps += 1
            if reason:
                return reason
        return ""

    def _await_router(self, timeout_s: float = 30.0) -> None:
        """A client publishes through its router, and a put made while the router is down is lost without
        an error: the final tick, the one sample that ends the run, waits (bounded) for a router link."""
        if self.args.mode != "client":
            return
        deadline = time.monotonic() + timeout_s
        while not self.node.session.info.routers_zid() and time.monotonic() < deadline and not self.node.stop.is_set():
            time.sleep(0.05)

    def work(self) -> None:
        if not self.peers_up():
            self.watcher.finish()
            return
        self.svc.started()
        reason = self.loop()
        self.watcher.finish()
        if not reason:  # stopped by a signal, not by the run's end
            return
        svc = self.svc
        self._await_router()
        self.tick(svc.step_index + 1, round((svc.step_index + 1) * svc.dt, 9), final=True, reason=reason)
        self.node.event("finished", reason, t_s=svc.t, step=svc.step_index)
        self.node.log.info("run finished at t=%.1f s: %s", svc.t, reason)
        self.outcome.append(0 if reason.startswith("mission completed") else 1)
        if not self.args.exit_on_finish:
            self.node.stop.wait()


def _run_clock(node: Node, svc: ClockOwner, inbox: Inbox, inputs: dict[str, Input], watcher: Watcher) -> int:
    loop = _ClockLoop(node, svc, inbox, inputs, watcher)
    node.serve(LOCKSTEP_KEY.format(vehicle=node.vehicle), loop.answer_waiting, loop.refuse_waiting)
    node.declare_alive()
    rc = run_service(node, loop.work)
    return rc or (loop.outcome[0] if loop.outcome and svc.args.exit_on_finish else 0)
