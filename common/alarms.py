"""Alarm edges: an alarm is news twice, when it is raised and when it clears. While it persists its state
belongs on the service's status topic, never in the event log (an alarm re-sent every step floods the
record: 677 events in 65 s before this existed). Pure; every service that raises alarms uses it."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from common.messages import Event


class AlarmEdge(StrEnum):
    RAISED = "alarm"
    CLEARED = "alarm_cleared"


@dataclass(frozen=True)
class AlarmChange:
    edge: AlarmEdge
    code: str
    message: str


@dataclass
class AlarmLatch:
    """Tracks which alarms are active, by a stable code; :meth:`update` returns only the edges.

    The message may change while the alarm persists (e.g. "no setpoint for 1.3 s", "... 1.4 s"); that is
    state, not news, so only the code decides whether anything happened."""

    active: dict[str, str] = field(default_factory=dict)

    def update(self, now: dict[str, str]) -> list[AlarmChange]:
        """``now`` maps the codes active this step to their current message."""
        if not now and not self.active:  # nothing raised, nothing to clear: most steps of most services
            self.active = {}
            return []
        out = [AlarmChange(AlarmEdge.CLEARED, c, m) for c, m in self.active.items() if c not in now]
        out += [AlarmChange(AlarmEdge.RAISED, c, m) for c, m in now.items() if c not in self.active]
        self.active = dict(now)
        return out

    def set(self, code: str, message: str) -> list[AlarmChange]:
        """One alarm slot: ``code`` '' means none is active."""
        return self.update({code: message} if code else {})

    def toggle(self, code: str, message: str) -> list[AlarmChange]:
        """One alarm among several: raise ``code`` (``message``) or clear it (''), the others unchanged."""
        now = dict(self.active)
        if message:
            now[code] = message
        else:
            now.pop(code, None)
        return self.update(now)


class Fault(StrEnum):
    """The faults the stack detects (issue 13), one stable code each. A fault is an alarm: raised once,
    cleared once (:class:`AlarmLatch`), published as an ``alarm`` / ``alarm_cleared`` event by the service
    that detected it, with the data of :func:`alarm_data`; the monitor lists every raised alarm in
    ``summary.json``'s ``faults``. Service-specific alarms (e.g. Njord's ``NjordAlarm``) follow the same
    rule with their own codes."""

    #: Verdandi: no fresh thruster command for the ESC timeout; the thrusters are at zero rpm
    ESC_WATCHDOG = "esc_watchdog"
    #: a service's liveliness token vanished, or its heartbeat (any sample) stopped; ``subject`` names it
    PEER_LOST = "peer_lost"
    #: Njord/Frigg: no sensor data / clock from Verdandi (the vehicle side) within the timeout
    SENSORS_LOST = "sensors_lost"
    #: Frigg: the obstacle feed is silent; the vehicle keeps station until it returns
    FEED_LOST = "feed_lost"
    #: Njord's observer: a sensor repeats the same value (frozen) or jumps implausibly; ``subject`` names it
    SENSOR_FROZEN = "sensor_frozen"
    SENSOR_JUMP = "sensor_jump"


def alarm_key(code: str, subject: str = "") -> str:
    """The latch key of an alarm about one subject (``peer_lost/njord``), so two subjects are two alarms."""
    return f"{code}/{subject}" if subject else code


#: event data key: the Unix time (s) at which a service raised an alarm (Node.event stamps it); the monitor
#: takes it out of the summary (it differs run to run) and measures detection from it
RAISED_WALL = "raised_wall_unix"


def alarm_data(change: AlarmChange, action: str = "", detected_after_s: float | None = None) -> dict[str, object]:
    """The event data every alarm carries: its ``code`` and ``subject`` (split from the latch key), what the
    service did about it (``action``) and, when known, how long after the fault it was detected."""
    code, _, subject = change.code.partition("/")
    data: dict[str, object] = {"code": code}
    if subject:
        data["subject"] = subject
    if action:
        data["action"] = action
    if detected_after_s is not None:
        data["detected_after_s"] = round(float(detected_after_s), 3)
    return data


@dataclass
class EventHold:
    """What a service's events topic does about a lost router link: a client's put made while its router
    is down is lost without an error (zenoh), and an alarm raised, or cleared, during a router outage is
    exactly the news that must not vanish. While the link is down, events are held (up to ``limit``; the
    excess is counted); when it is back, the held ones go out, then every alarm still active that was
    raised before the outage is re-raised with ``republished: True`` (its first raise may have been lost
    in flight; the monitor ignores a re-raise of an alarm it already holds open). Pure: the Node feeds it."""

    limit: int = 1000
    connected: bool = True
    held: list[Event] = field(default_factory=list)
    dropped: int = 0
    #: the active alarms by (code, subject): the raise that opened each, and whether it was sent
    active: dict[tuple[str, str], tuple[Event, bool]] = field(default_factory=dict)

    def offer(self, ev: Event) -> bool:
        """True: send ``ev`` now; False: held (or dropped) until the link is back."""
        key = (str(ev.data.get("code", "")), str(ev.data.get("subject", "")))
        if ev.kind == AlarmEdge.RAISED.value:
            self.active[key] = (ev, self.connected)
        elif ev.kind == AlarmEdge.CLEARED.value:
            self.active.pop(key, None)
        if self.connected:
            return True
        if len(self.held) < self.limit:
            self.held.append(ev)
        else:
            self.dropped += 1
        return False

    def link(self, up: bool) -> list[Event]:
        """The router link went down (``up`` False) or came back: the events to send now."""
        if up == self.connected:
            return []
        self.connected = up
        if not up:
            return []
        out, self.held = self.held, []
        held_ids = {id(e) for e in out}
        for raised, sent in self.active.values():
            if sent and id(raised) not in held_ids:
                out.append(raised.model_copy(update={"data": {**raised.data, "republished": True}}))
        return out
