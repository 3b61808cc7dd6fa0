"""The service contract: what a service consumes, produces and serves, and a ``step`` over its inputs.

Modelled on MOOS-IvP's ``CMOOSApp`` (``OnStartUp`` / ``OnNewMail`` / ``Iterate``): a service is a class
that *declares* its inputs (model, step offset, whether lockstep waits for it), its outputs and its
queries, and implements :meth:`Service.step`. It never touches zenoh: the one runner
(:mod:`common.service_runner`) owns the session, the subscriptions, liveliness, the choice between
lockstep and real-time inputs, the acks and the clean shutdown. Verdandi, which owns the clock, is the
variant :class:`ClockOwner`. Because the declaration is data, ``--interface`` prints it (as MOOS apps
do) and tests can check it against what a service really publishes.

Faults (issue 13): the runner watches the services a service reads from and calls the hooks
:meth:`Service.on_peer`, :meth:`Service.on_clock_lost` and :meth:`Service.on_clock_back` (and
:meth:`ClockOwner.on_peer`); it raises the matching alarms itself, so a service only decides what to do.
"""

from __future__ import annotations

import argparse
import logging
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from pydantic import BaseModel

from common.lockstep import Inbox
from common.messages import Clock, Message


@dataclass(frozen=True)
class Input:
    """One subscription. Stored by step in the inbox under ``name``.

    ``offset``: the step of this input that step k uses (0 for Verdandi's data of step k, -1 for a peer's
    answer to step k-1). ``wait``: lockstep waits for it before stepping. ``announced_by``: the input
    (an ack, or the clock) whose ``published`` list says this one was sent, so lockstep waits for it only
    when it exists. ``mail``: also handed to :meth:`Service.on_mail` as it arrives (for inputs that are
    not one per step: joystick commands, events)."""

    name: str
    model: type[Message]
    offset: int = 0
    service: str | None = None
    wait: bool = False
    announced_by: str | None = None
    mail: bool = False

    def key(self, vehicle: str) -> str:
        from common.messages import key

        svc = self.service if self.service is not None else ("*" if "{service}" in self.model.KEY else None)
        return key(self.model, vehicle, svc)


@dataclass(frozen=True)
class Output:
    """One topic the service publishes (events are implied: every service has its events topic)."""

    model: type[Message]
    service: str | None = None

    def key(self, vehicle: str) -> str:
        from common.messages import key

        return key(self.model, vehicle, self.service)


@dataclass(frozen=True)
class Query:
    """A queryable: ``answer`` and ``refuse`` name methods of the service. ``answer(payload)`` returns the
    reply (raising ValueError for bad input); ``refuse(message)`` the error reply. Every query gets a
    reply."""

    key: str  # with {vehicle}
    reply: type[BaseModel]
    answer: str
    refuse: str
    request: str = ""  # what the payload is, for --interface

    def concrete(self, vehicle: str) -> str:
        return self.key.format(vehicle=vehicle)


class Context(Protocol):
    """What a running service may ask of the runner (never zenoh itself)."""

    vehicle: str
    log: logging.Logger

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        """Publish an event on the service's events topic."""
        ...

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        """Query another service (from a thread of the service's own); the replies' payloads."""
        ...


class StepInputs:
    """Step k's view of the inbox: in lockstep the input of step ``k + offset`` (already waited for);
    in real time the newest one, with its age."""

    def __init__(self, k: int, clock: Clock, inbox: Inbox, inputs: dict[str, Input]) -> None:
        self.k, self.clock, self._inbox, self._inputs = k, clock, inbox, inputs

    def get(self, name: str) -> Any | None:
        """:meth:`get_with_age`'s message (inlined: services call it several times a step)."""
        if self.clock.lockstep:
            return self._inbox.get(name, self.k + self._inputs[name].offset)
        got = self._inbox.latest(name)
        return None if got is None else got[1]

    def get_with_age(self, name: str) -> tuple[Any | None, int]:
        """The message and its age in steps behind step k (in lockstep: the step it must be, age ``-offset``)."""
        off = self._inputs[name].offset
        if self.clock.lockstep:
            return self._inbox.get(name, self.k + off), -off
        got = self._inbox.latest(name)
        if got is None:
            return None, 0
        return got[1], max(0, self.k - got[0])


class Outbox:
    """The step's publishers: :meth:`publish` routes by model and records the topic for the ack (the last
    chunk of its key, as peers' ``companions`` name it), once per sample, so a peer waits for all of them."""

    def __init__(self, put: Callable[[Message], None]) -> None:
        self._put = put
        self.published: list[str] = []

    def publish(self, msg: Message) -> None:
        self._put(msg)
        self.published.append(type(msg).KEY.rsplit("/", 1)[-1])


class Service(ABC):
    """A lockstep peer: handles each of Verdandi's ticks once (:meth:`step`) and acknowledges it with
    what it published. Subclasses declare ``NAME``, ``INPUTS``, ``OUTPUTS`` and ``QUERIES``."""

    NAME: ClassVar[str]
    DESCRIPTION: ClassVar[str] = ""
    INPUTS: ClassVar[tuple[Input, ...]] = ()
    OUTPUTS: ClassVar[tuple[Output, ...]] = ()
    QUERIES: ClassVar[tuple[Query, ...]] = ()
    #: key templates (with {vehicle}) this service queries through ``Context.ask``: declared so the access
    #: rules (common.security) can allow exactly these queries
    ASKS: ClassVar[tuple[str, ...]] = ()
    #: a Verdandi tick is always an input of a peer; it comes first
    CLOCK: ClassVar[Input] = Input("clock", Clock, wait=True)

    def __init__(self, scenario: Any, args: argparse.Namespace, ctx: Context) -> None:
        self.scenario, self.args, self.ctx = scenario, args, ctx

    @classmethod  # noqa: B027 - an optional hook
    def add_arguments(cls, p: argparse.ArgumentParser) -> None:
        """The service's own options (zenoh and scenario options are the runner's)."""

    @classmethod
    def all_inputs(cls) -> tuple[Input, ...]:
        return (cls.CLOCK, *cls.INPUTS)

    def on_mail(self, name: str, msg: Message) -> None:  # noqa: B027 - optional hook
        """An input declared with ``mail=True`` arrived. Runs on zenoh's thread: keep it short."""

    @abstractmethod
    def step(self, x: StepInputs, out: Outbox) -> None:
        """Handle step ``x.k``: read the inputs, publish through ``out``."""

    def finished(self, clock: Clock) -> None:  # noqa: B027 - an optional hook
        """The run ended (Verdandi's final tick)."""

    def on_peer(self, service: str, alive: bool) -> None:  # noqa: B027 - an optional hook
        """A service this one reads from was lost (its liveliness token vanished, or in real time it fell
        silent) or came back. The runner has already raised or cleared the ``peer_lost/<service>`` alarm;
        this is for what the service does about it. Called on a runner thread: keep it short, thread-safe."""

    def on_clock_lost(self) -> None:  # noqa: B027 - an optional hook
        """No tick from Verdandi for ``faults.sensor_timeout_s`` wall seconds while one was due (or its token
        vanished). The runner raised ``sensors_lost``; nothing is stepped until ticks return. Runner thread."""

    def on_clock_back(self, restarted: bool) -> None:  # noqa: B027 - an optional hook
        """Ticks are back (the runner cleared ``sensors_lost``), called before the first step of the return.
        ``restarted``: a new Verdandi session whose steps start again (a new run): re-initialise from fresh
        data. Also called with ``restarted`` True after a restart that was too quick to be seen as a loss."""


class ClockOwner(ABC):
    """The variant that owns the clock (Verdandi): each step it publishes its data (:meth:`publish_step`),
    the runner ticks, waits for the peers' acks (lockstep) or the wall clock (real time), then
    :meth:`advance` integrates under the commands in force and says whether the run ended."""

    NAME: ClassVar[str]
    DESCRIPTION: ClassVar[str] = ""
    INPUTS: ClassVar[tuple[Input, ...]] = ()
    OUTPUTS: ClassVar[tuple[Output, ...]] = ()
    QUERIES: ClassVar[tuple[Query, ...]] = ()
    #: key templates this service queries (see :attr:`Service.ASKS`)
    ASKS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, scenario: Any, args: argparse.Namespace, ctx: Context) -> None:
        self.scenario, self.args, self.ctx = scenario, args, ctx

    @classmethod  # noqa: B027 - an optional hook
    def add_arguments(cls, p: argparse.ArgumentParser) -> None:
        """The service's own options."""

    @classmethod
    def all_inputs(cls) -> tuple[Input, ...]:
        return cls.INPUTS

    def on_mail(self, name: str, msg: Message) -> None:  # noqa: B027 - optional hook
        """An input declared with ``mail=True`` arrived (zenoh's thread: keep it short)."""

    @property
    @abstractmethod
    def step_index(self) -> int: ...

    @property
    @abstractmethod
    def t(self) -> float: ...

    @property
    @abstractmethod
    def dt(self) -> float: ...

    @abstractmethod
    def publish_step(self, out: Outbox) -> None:
        """Publish step ``step_index``'s data: carried in its tick in lockstep, put just after it in real time
        (the runner holds it until the tick that names it is out)."""

    @abstractmethod
    def advance(self, x: StepInputs) -> str:
        """Apply the step's inputs and integrate to the next step; a non-empty reason ends the run."""

    def started(self) -> None:  # noqa: B027 - an optional hook
        """Every peer is up; the first tick follows."""

    def on_peer(self, service: str, alive: bool) -> None:  # noqa: B027 - an optional hook
        """A service this one reads from was lost (its liveliness token vanished, or in real time it fell
        silent) or came back. The runner has already raised or cleared the ``peer_lost/<service>`` alarm;
        this is for what the service does about it. Called on a runner thread: keep it short, thread-safe."""


AnyService = type[Service] | type[ClockOwner]


def interface(cls: AnyService, vehicle: str = "<vehicle>") -> str:
    """The service's declaration as text: what it subscribes to, publishes and serves (``--interface``)."""
    from common.messages import Event, key

    lines = [f"{cls.NAME}: {cls.DESCRIPTION}".rstrip(": "), "", "subscribes to:"]
    for i in cls.all_inputs():
        how = [] if i.mail and not i.wait and not i.announced_by else [f"step k{i.offset:+d}" if i.offset else "step k"]
        if i.wait:
            how.append("lockstep waits for it")
        if i.announced_by:
            how.append(f"waited for when {i.announced_by} lists it")
        if i.mail:
            how.append("handled on arrival")
        lines.append(f"  {i.key(vehicle):<40} {i.model.__name__:<18} {', '.join(how)}")
    lines += ["", "publishes:"]
    outs = [*cls.OUTPUTS, Output(Event, cls.NAME)]
    if issubclass(cls, Service):
        from common.messages import Ack

        outs.append(Output(Ack, cls.NAME))
    lines += [f"  {o.key(vehicle):<40} {o.model.__name__}" for o in outs]
    lines.append(f"  {'rov/' + vehicle + '/' + cls.NAME + '/alive':<40} liveliness token")
    lines.append(f"  {'rov/' + vehicle + '/' + cls.NAME + '/@zid/<zid>':<40} identity token (its session id)")
    lines += ["", "serves (queries):"]
    lines += [f"  {q.concrete(vehicle):<40} {q.request or 'JSON'} -> {q.reply.__name__}" for q in cls.QUERIES]
    if not cls.QUERIES:
        lines.append("  (none)")
    del key
    return "\n".join(lines)
