"""Pairing step-stamped inputs for the lockstep clock, without zenoh.

Zenoh keeps order per publisher, not across publishers, so a service cannot assume that another
service's step k-1 output arrived before Verdandi's step k tick. Each service therefore drops incoming
messages into an :class:`Inbox` by (input name, step) and, when it handles step k, waits until the
inputs it needs for k are there. In real-time mode it takes whatever is newest and never waits, like
the real vehicle.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any


class Inbox:
    """Thread-safe store of the last ``keep`` messages per input name, indexed by step (with the arrival
    time, so a restart can forget the old run's messages)."""

    def __init__(self, keep: int = 64) -> None:
        self._keep = keep
        self._by_name: dict[str, OrderedDict[int, Any]] = {}
        #: the distinct messages of one (name, step), for inputs with several samples per step (a sonar and a
        #: camera detection in one step): the announcer's ``published`` lists the topic once per sample
        self._distinct: dict[str, dict[int, list[Any]]] = {}
        #: the condition's own lock, taken directly where nothing waits (``get`` runs several times a step:
        #: the condition's Python-level ``__enter__`` was most of its cost)
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        #: the input names each blocked :meth:`wait_all` is waiting for: a put of another name wakes nobody
        #: (a woken waiter costs a thread switch and the GIL; a step gets many samples it does not wait for)
        self._waiting: list[frozenset[str]] = []

    def put(self, name: str, step: int, msg: Any) -> None:
        with self._lock:
            d = self._by_name.setdefault(name, OrderedDict())
            d[step] = (msg, time.monotonic())
            d.move_to_end(step)
            many = self._distinct.setdefault(name, {})
            same_step = many.setdefault(step, [])
            if msg not in same_step:  # a re-sent sample is the same message, not one more
                same_step.append(msg)
            while len(d) > self._keep:
                old, _ = d.popitem(last=False)
                many.pop(old, None)
            if any(name in w for w in self._waiting):
                self._cond.notify_all()

    def count(self, name: str, step: int) -> int:
        """How many distinct messages of ``name`` stamped ``step`` arrived."""
        with self._lock:
            return len(self._distinct.get(name, {}).get(step, ()))

    def get(self, name: str, step: int) -> Any | None:
        with self._lock:
            got = self._by_name.get(name, {}).get(step)
            return None if got is None else got[0]

    def latest(self, name: str) -> tuple[int, Any] | None:
        """The message with the highest step seen for ``name``."""
        with self._lock:
            d = self._by_name.get(name)
            if not d:
                return None
            k = max(d)
            return k, d[k][0]

    def reset(self, before: float, above_step: int) -> int:
        """Forget a finished run (a restarted Verdandi): every message that arrived before ``before``
        (monotonic) or is stamped after ``above_step``; the number dropped. The new run's data already in
        (published before its first tick) stays."""
        n = 0
        with self._cond:
            for d in self._by_name.values():
                old = [k for k, (_, at) in d.items() if at < before or k > above_step]
                for k in old:
                    del d[k]
                n += len(old)
            for name, many in self._distinct.items():
                kept = self._by_name.get(name, {})
                for k in [k for k in many if k not in kept]:
                    del many[k]
        return n

    def wait_all(self, needs: dict[str, int], timeout: float, counts: dict[str, int] | None = None) -> list[str]:
        """Block until every ``name -> step`` in ``needs`` is present (and, for a name in ``counts``, that many
        distinct messages of that step); return the names still missing."""
        deadline = time.monotonic() + timeout
        counts = counts or {}
        with self._cond:
            while True:
                missing = [
                    n
                    for n, k in needs.items()
                    if k not in self._by_name.get(n, {}) or len(self._distinct.get(n, {}).get(k, ())) < counts.get(n, 1)
                ]
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    return missing
                want = frozenset(missing)
                self._waiting.append(want)
                try:
                    self._cond.wait(left)
                finally:
                    self._waiting.remove(want)

    def wait_step(self, needs: dict[str, int], companions: dict[str, tuple[str, ...]], timeout: float) -> list[str]:
        """Like :meth:`wait_all`, then also wait for the data each ack in ``needs`` announces: for an
        ack name in ``companions``, those of its listed inputs that the ack's ``published`` names, as many
        samples of each as it lists (zenoh orders samples per key, not across keys, so the announcer can
        overtake the second of two samples of one step)."""
        deadline = time.monotonic() + timeout
        missing = self.wait_all(needs, timeout)
        if missing:
            return missing
        extra: dict[str, int] = {}
        counts: dict[str, int] = {}
        for ack_name, names in companions.items():
            if ack_name in needs:
                ack = self.get(ack_name, needs[ack_name])
                for n in names:
                    if n in ack.published:
                        extra[n] = needs[ack_name]
                        counts[n] = ack.published.count(n)
        return self.wait_all(extra, max(0.0, deadline - time.monotonic()), counts) if extra else []


# ---------------------------------------------------------------- fault tolerance (issue 13), pure parts
#
# The runner (common.service_runner) feeds these from zenoh's callbacks with ``time.monotonic()``; tests
# feed them an invented clock. None of them touches zenoh.

#: a tick more than this many steps after the last one is stray, not a jump of the run
CLOCK_WINDOW = 1000
#: a stepped input (sensors, an ack, a status) more than this many steps after the newest tick a peer has seen
#: is stray: in real time the newest-step input is the one in force, so one stamped far ahead would freeze
#: it. Generous, because zenoh orders samples per key only: under load a peer's clock callback can lag its
#: other inputs by many ticks (seen: 4 at 5x real time on a loaded machine)
DATA_AHEAD = CLOCK_WINDOW
#: Verdandi knows its step exactly, and no peer answers a step before its tick
DATA_AHEAD_OF_OWN_CLOCK = 1


@dataclass(frozen=True)
class PeerEdge:
    """A watched service was lost (``alive`` False) or came back. ``detected_after_s``: the silence before the
    detection (since its last sample, or its token, whichever was later): an upper bound of how long after
    the fault it was noticed. ``clean``: it left by itself (its last word, the ``published`` event, came
    before its token went), which is no fault."""

    service: str
    alive: bool
    why: str
    detected_after_s: float | None = None
    clean: bool = False


@dataclass
class _Peer:
    token: bool = False
    ever_up: bool = False
    up: bool = False
    last_sign: float | None = None  # the last sample or token PUT
    armed: bool = False  # the heartbeat counts once the service acked something
    leaving: bool = False
    why: str = ""


class PeerWatch:
    """Presence of the services one service depends on: the liveliness token (a dead process loses it at
    once) and, where a heartbeat is set, its samples (a hung process keeps its token for zenoh's lease, ~10
    s, but goes silent). Only edges are returned, and only once a service has been up: start-up is no
    fault. The heartbeat arms at the service's first ack (:meth:`beat` with ``ack=True``), so a test
    session standing in for one topic of a service is not watched for silence; :meth:`disarm` stops it
    (after the run's final tick, when everybody legitimately falls silent)."""

    def __init__(self, services: Iterable[str], heartbeat_s: float | None = None) -> None:
        self.heartbeat_s = heartbeat_s
        self._p = {s: _Peer() for s in services}

    @property
    def services(self) -> tuple[str, ...]:
        return tuple(self._p)

    def is_up(self, service: str) -> bool:
        p = self._p.get(service)
        return p is not None and p.up

    def token_present(self, service: str) -> bool:
        p = self._p.get(service)
        return p is not None and p.token

    def lost(self) -> list[str]:
        """Services that were up and are not (gone or silent)."""
        return [s for s, p in self._p.items() if p.ever_up and not p.up]

    def token(self, service: str, alive: bool, now: float) -> list[PeerEdge]:
        p = self._p.get(service)
        if p is None:
            return []
        if alive and not p.token:  # a (new) process: its heartbeat starts afresh
            p.armed, p.leaving, p.last_sign = False, False, now
        p.token = alive
        p.why = "" if alive else "its liveliness token is gone"
        return self._eval(service, p, now)

    def leaving(self, service: str) -> None:
        """The service said its last word (it is stopping cleanly): its token's loss is no fault."""
        p = self._p.get(service)
        if p is not None:
            p.leaving = True

    def beat(self, service: str, now: float, ack: bool = False) -> list[PeerEdge]:
        p = self._p.get(service)
        if p is None:
            return []
        p.last_sign = now
        p.armed = p.armed or ack
        return self._eval(service, p, now)

    def poll(self, now: float) -> list[PeerEdge]:
        out: list[PeerEdge] = []
        for s, p in self._p.items():
            out += self._eval(s, p, now)
        return out

    def disarm(self) -> None:
        for p in self._p.values():
            p.armed = False

    def is_leaving(self, service: str) -> bool:
        """Whether the service said its last word (a clean stop) since its token was declared."""
        p = self._p.get(service)
        return p is not None and p.leaving

    def _silent_s(self, p: _Peer, now: float) -> float | None:
        if self.heartbeat_s is None or not p.armed or p.last_sign is None:
            return None
        gap = now - p.last_sign
        return gap if gap > self.heartbeat_s else None

    def _eval(self, service: str, p: _Peer, now: float) -> list[PeerEdge]:
        silent = self._silent_s(p, now)
        up = p.token and silent is None
        if up == p.up:
            return []
        p.up = up
        if up:
            first, p.ever_up = not p.ever_up, True
            return [] if first else [PeerEdge(service, True, "back")]
        why = p.why if not p.token else f"silent for {silent:.1f} s"
        after = None if p.last_sign is None else max(0.0, now - p.last_sign)
        return [PeerEdge(service, False, why, after, clean=p.leaving and not p.token)]


class ClockWatch:
    """Is Verdandi's next tick overdue? (peer side). In real time a tick is due every period, so silence
    counts from the last tick (the timeout is at least three periods, for slow real-time factors). In
    lockstep Verdandi legitimately waits for the slowest peer, so silence counts from this service's own ack
    of the newest tick, and a slow peer is told apart from a lost Verdandi by asking Verdandi: once the
    silence reaches :data:`ASK_SHARE` of the timeout, :meth:`ask_due` says to query Verdandi's lockstep state
    (common.messages.LockstepWait), and an answer that it still waits for acks of this step restarts the
    silence (:meth:`waiting`). A hung or dead Verdandi does not answer, and the alarm comes one timeout after
    the ack. (Issue 17: the peers used to watch every other peer's ack for this, three routed samples a step.)
    Armed by the first tick, disarmed by a final one."""

    #: share of the timeout after which a silent Verdandi is asked, and between two questions
    ASK_SHARE = 0.4

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.armed = False
        self.lockstep = True
        self.step: int | None = None
        self.at: float | None = None
        self.period: float | None = None
        #: (step, when) of this service's first ack of its newest acked step
        self._acked: tuple[int, float] | None = None
        #: (step, when) of Verdandi's newest answer that it waits for that step's acks
        self._waiting: tuple[int, float] | None = None
        self._asked_at: float | None = None

    def tick(self, step: int, lockstep: bool, now: float, final: bool = False) -> None:
        if self.at is not None and self.step is not None and step == self.step + 1:
            gap = now - self.at
            self.period = gap if self.period is None else 0.9 * self.period + 0.1 * gap
        self.step, self.at, self.lockstep, self.armed = step, now, lockstep, not final
        self._asked_at = None

    def restart(self) -> None:
        """A new Verdandi: no period or acks of the old run count."""
        self.step = self.at = self.period = None
        self._acked = self._waiting = self._asked_at = None

    def ack(self, step: int, now: float) -> None:
        """This service acked ``step`` (a re-published ack does not move the moment)."""
        old = self._acked
        if old is None or step > old[0]:
            self._acked = (step, now)

    def waiting(self, step: int, now: float) -> None:
        """Verdandi answered that it is waiting for the acks of ``step``."""
        if self._waiting is None or step >= self._waiting[0]:
            self._waiting = (step, now)

    def owed_since(self) -> float | None:
        """Since when the next tick is Verdandi's to send (None: this service has not acked, or unarmed)."""
        if not self.armed or self.at is None or self.step is None:
            return None
        if not self.lockstep:
            return self.at
        if self._acked is None or self._acked[0] < self.step:
            return None
        since = max(self.at, self._acked[1])
        if self._waiting is not None and self._waiting[0] >= self.step:
            since = max(since, self._waiting[1])
        return since

    def ask_due(self, now: float) -> bool:
        """Lockstep: whether to ask Verdandi now if it is waiting for a peer (notes the question)."""
        since = self.owed_since()
        if not self.lockstep or since is None:
            return False
        gap = self.ASK_SHARE * self.timeout_s
        if now - since < gap or (self._asked_at is not None and now - self._asked_at < gap):
            return False
        self._asked_at = now
        return True

    def overdue(self, now: float) -> float | None:
        """The silence so far when it exceeds the timeout, else None."""
        since = self.owed_since()
        if since is None:
            return None
        limit = self.timeout_s if self.lockstep or self.period is None else max(self.timeout_s, 3 * self.period)
        return now - since if now - since > limit else None


class TickVerdict(StrEnum):
    NEW = "new"  #: handle it
    REPLAY = "replay"  #: a re-send of the step last accepted: re-publish what was published for it
    RESTART = "restart"  #: a new Verdandi (a new run): forget the old one's steps, then handle it
    STRAY = "stray"  #: not the clock this service follows: count it, never act on it


@dataclass
class TickGate:
    """Plausibility of Verdandi's ticks (peer side), so one stray message never ends, freezes or changes a run.

    Publisher identity: zenoh 1.10 fills no ``sample.source_info`` (it is None unless the sender sets it) and
    a liveliness sample carries no session id, so every runner publication carries its session's zid as an
    attachment and every runner service also declares an identity token ``rov/<vehicle>/<service>/@zid/<zid>``
    beside its ``alive`` one (``@`` keeps it out of ``rov/**`` wildcards). ``followed`` is the set of zids of
    Verdandi's identity tokens alive now: a tick from another publisher is stray. Neither is authenticated
    (a hostile client can forge both; access control at the router is what stops that); this stops mistakes:
    test or tool sessions, a second run on the same router, a replayed recording. With no identity token
    known (a test standing in for Verdandi without the runner), identity cannot be judged and is not.

    Steps: within one Verdandi session they rise; a step more than ``window`` after the last is stray, one
    before it is stray, the same step again is a re-send. A new session is a restart, whatever its step:
    another zid; without identities, Verdandi's token declared anew after a loss (:meth:`reborn`) or step 0
    again. The same zid after its token flapped is the same Verdandi (the router restarted): no restart."""

    window: int = CLOCK_WINDOW
    last: int | None = None
    session: str | None = None
    _reborn: bool = False

    def reborn(self) -> None:
        """Verdandi's token came back after a loss: the next tick starts a new run."""
        if self.last is not None:
            self._reborn = True

    def judge(self, step: int, source: str | None, followed: Iterable[str] = ()) -> tuple[TickVerdict, str]:
        fol = frozenset(followed)
        if fol and source not in fol:
            return TickVerdict.STRAY, f"publisher {source or '(no identity)'} is not the Verdandi this service follows"
        if self.last is None:
            return TickVerdict.NEW, ""
        if source is not None and self.session is not None:
            if source != self.session:
                return TickVerdict.RESTART, ""
        elif self._reborn or step == 0 < self.last:
            return TickVerdict.RESTART, ""  # no identity to tell: a token declared anew, or step 0 again
        if step == self.last:
            return TickVerdict.REPLAY, ""
        if step < self.last:
            return TickVerdict.STRAY, f"step {step} is before the last tick {self.last}"
        if step > self.last + self.window:
            return TickVerdict.STRAY, f"step {step} is more than {self.window} steps after the last tick {self.last}"
        return TickVerdict.NEW, ""

    def accept(self, step: int, source: str | None) -> None:
        self.last, self.session, self._reborn = step, source, False


def step_too_far(step: int, newest: int | None, ahead: int = DATA_AHEAD) -> bool:
    """A stepped input stamped more than ``ahead`` steps after the newest tick is stray (no tick yet: no
    judgement)."""
    return newest is not None and step > newest + ahead


@dataclass
class _Pending:
    step: int
    clock: Any
    restart: bool


class Ticks:
    """Accepted ticks for a peer's step loop: the newest one not yet taken (in real time older ones are
    skipped, as before) and whether Verdandi re-sent the step last accepted (re-publish it)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._pending: _Pending | None = None
        self._replay = False

    def offer(self, step: int, clock: Any, restart: bool = False) -> None:
        with self._cond:
            restart = restart or (self._pending is not None and self._pending.restart)
            self._pending = _Pending(step, clock, restart)
            self._cond.notify_all()

    def replay(self) -> None:
        with self._cond:
            self._replay = True
            self._cond.notify_all()

    def take_replay(self) -> bool:
        with self._cond:
            r, self._replay = self._replay, False
            return r

    def restart_pending(self) -> bool:
        with self._cond:
            return self._pending is not None and self._pending.restart

    def next(self, timeout: float) -> tuple[str, int, Any, bool] | None:
        """("replay", ...) first, else ("tick", step, clock, restart); None after ``timeout``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                if self._replay:
                    self._replay = False
                    return "replay", -1, None, False
                if self._pending is not None:
                    p, self._pending = self._pending, None
                    return "tick", p.step, p.clock, p.restart
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
