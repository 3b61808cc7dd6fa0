"""The alarm edge rule (common.alarms): news when raised and when cleared, by code, whatever the message."""

from common.alarms import AlarmEdge, AlarmLatch


def test_a_persisting_alarm_with_a_changing_message_is_one_event():
    latch = AlarmLatch()
    edges = []
    for i in range(100):
        edges += latch.set("setpoint_timeout", f"no setpoint for {1 + i / 10:.1f} s")
    edges += latch.set("", "")
    assert [(e.edge, e.code) for e in edges] == [
        (AlarmEdge.RAISED, "setpoint_timeout"),
        (AlarmEdge.CLEARED, "setpoint_timeout"),
    ]
    assert edges[1].message == "no setpoint for 10.9 s"  # the clear carries the last state


def test_a_changed_code_clears_the_old_alarm_and_raises_the_new():
    latch = AlarmLatch()
    latch.set("no_nav_fix", "no navigation fix yet")
    edges = latch.set("setpoint_timeout", "no setpoint")
    assert [(e.edge, e.code) for e in edges] == [
        (AlarmEdge.CLEARED, "no_nav_fix"),
        (AlarmEdge.RAISED, "setpoint_timeout"),
    ]


def test_several_alarms_at_once():
    latch = AlarmLatch()
    assert len(latch.update({"a": "1", "b": "2"})) == 2
    assert latch.update({"a": "1.1", "b": "2.2"}) == []
    assert [(e.edge, e.code) for e in latch.update({"b": "2"})] == [(AlarmEdge.CLEARED, "a")]


def _ev(kind: str, code: str, subject: str = "", t: float = 0.0):
    from common.messages import Event

    data = {"code": code, **({"subject": subject} if subject else {})}
    return Event(source="njord", kind=kind, t_s=t, message=code, data=data)


def test_events_are_held_while_the_router_link_is_down_and_active_alarms_re_raised_when_it_is_back():
    from common.alarms import EventHold

    hold = EventHold()
    sent_before = _ev("alarm", "setpoint_timeout", t=1.0)
    assert hold.offer(sent_before)  # link up: sent at once
    assert hold.link(False) == []
    during = [
        _ev("alarm", "peer_lost", "frigg", 2.0),
        _ev("mode", "", t=2.5),
        _ev("alarm_cleared", "peer_lost", "frigg", 3.0),
    ]
    assert [hold.offer(e) for e in during] == [False, False, False]
    out = hold.link(True)
    # the held events in order, then the alarm still active from before the outage, marked re-raised
    assert [(e.kind, e.data.get("code"), e.t_s) for e in out] == [
        ("alarm", "peer_lost", 2.0), ("mode", "", 2.5), ("alarm_cleared", "peer_lost", 3.0),
        ("alarm", "setpoint_timeout", 1.0),
    ]  # fmt: skip
    assert out[-1].data["republished"] is True and "republished" not in sent_before.data
    assert hold.link(True) == []  # no change, nothing to send


def test_the_hold_is_bounded_and_counts_what_it_drops():
    from common.alarms import EventHold

    hold = EventHold(limit=3)
    hold.link(False)
    for i in range(5):
        hold.offer(_ev("note", "x", t=float(i)))
    assert hold.dropped == 2 and len(hold.link(True)) == 3


def test_a_re_raised_alarm_the_monitor_holds_open_is_not_a_second_fault():
    from rov.faults import FaultLog

    log = FaultLog()
    log.add("alarm", "njord", 1.0, "m", {"code": "setpoint_timeout"}, 0.0)
    log.add("alarm", "njord", 1.0, "m", {"code": "setpoint_timeout", "republished": True}, 0.5)
    assert len(log.entries) == 1
    log.add("alarm", "njord", 4.0, "m", {"code": "peer_lost", "subject": "x", "republished": True}, 0.6)
    assert len(log.entries) == 2  # its first raise was lost: this one counts


def test_toggle_raises_and_clears_one_alarm_and_leaves_the_others():
    latch = AlarmLatch()

    def edges(code: str, message: str) -> list[tuple[AlarmEdge, str]]:
        return [(e.edge, e.code) for e in latch.toggle(code, message)]

    assert edges("peer_lost/njord", "gone") == [(AlarmEdge.RAISED, "peer_lost/njord")]
    assert edges("sensors_lost", "no ticks") == [(AlarmEdge.RAISED, "sensors_lost")]
    assert edges("peer_lost/njord", "still gone") == []
    assert edges("peer_lost/njord", "") == [(AlarmEdge.CLEARED, "peer_lost/njord")]
    assert list(latch.active) == ["sensors_lost"] and latch.toggle("peer_lost/njord", "") == []


def test_quiet_steps_then_an_alarm_is_still_one_raised_edge():
    """The empty fast path (nothing active, nothing now) keeps no state that hides a later edge."""
    latch = AlarmLatch()
    assert all(latch.update({}) == [] for _ in range(5)) and latch.active == {}
    now = {"feed_lost/vslam": "silent"}
    assert [(e.edge, e.code) for e in latch.update(now)] == [(AlarmEdge.RAISED, "feed_lost/vslam")]
    now.clear()  # the latch keeps its own copy
    assert latch.active == {"feed_lost/vslam": "silent"}
    assert [e.edge for e in latch.update({})] == [AlarmEdge.CLEARED] and latch.update({}) == []
