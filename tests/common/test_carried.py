"""Data carried by acks and ticks (issue 17): in lockstep a service's step outputs ride in its ack (Verdandi's
in its tick), one sample per service per step. What a receiver does with a part must be what it does with a
sample of the part's topic (decode, validate, deliver, count a bad one), a carrier may hold only its own
publisher's topics, and the log files every part under its topic."""

from __future__ import annotations

import argparse
import logging
import time

import msgpack
import pytest

from common.codec import DecodeError, encode, unpack_carried
from common.messages import (
    Ack,
    Clock,
    Measurement,
    NavEstimate,
    Part,
    Sensors,
    Setpoint,
    carried_topic_error,
    carrier_key,
)
from common.service import Output
from common.service_runner import _Recording
from common.session import Node
from rov.recorder import Recorder, read_log

CLOCK = "rov/minerva/verdandi/clock"
SENSORS = "rov/minerva/verdandi/sensors"
NJORD_ACK = "rov/minerva/njord/ack"
NAV = "rov/minerva/njord/nav"


def sensors(k: int) -> Sensors:
    m = Measurement(value=1.0, t_s=k * 0.1)
    return Sensors(step=k, t_s=k * 0.1, depth=m, altitude=m, heading=m, yaw_rate=m, north=m, east=m, surge=m, sway=m)


def nav(k: int) -> NavEstimate:
    return NavEstimate(step=k, t_s=k * 0.1, north=1.0, east=2.0, depth=3.0, heading=0.1, u=0.2, v=0.0, w=0.0, r=0.0,
                       quality=1.0)  # fmt: skip


def tick(k: int, *parts: Part) -> Clock:
    return Clock(step=k, t_s=k * 0.1, dt_s=0.1, lockstep=True, published=["sensors"], carried=list(parts))


@pytest.mark.parametrize(
    ("carrier", "part", "ok"),
    [
        (CLOCK, SENSORS, True),
        (NJORD_ACK, NAV, True),
        (NJORD_ACK, "rov/minerva/frigg/setpoint", False),  # another service's topic
        (CLOCK, "rov/other/verdandi/sensors", False),  # another vehicle's
        (NJORD_ACK, "rov/minerva/njord/ack", False),  # a carrier in a carrier
        (CLOCK, "rov/minerva/verdandi/clock", False),
        (NJORD_ACK, "rov/minerva/njord/x/y", False),  # not a topic key
        (NJORD_ACK, "rov/minerva/njord/", False),
    ],
)
def test_a_carrier_holds_only_its_own_publishers_topics(carrier: str, part: str, ok: bool) -> None:
    assert (carried_topic_error(carrier, part) == "") is ok


def test_the_carrier_of_a_topic_is_verdandis_tick_or_the_services_ack() -> None:
    assert carrier_key(SENSORS) == CLOCK
    assert carrier_key(NAV) == NJORD_ACK
    assert carrier_key("rov/v2/frigg/status") == "rov/v2/frigg/ack"


def test_unpack_carried_gives_the_parts_in_order_and_names_what_is_wrong() -> None:
    c = tick(3, Part(topic=SENSORS, data=encode(sensors(3))), Part(topic="rov/minerva/verdandi/truth", data=b"\x80"))
    assert [t for t, _ in unpack_carried(CLOCK, encode(c))] == [SENSORS, "rov/minerva/verdandi/truth"]
    assert unpack_carried(SENSORS, encode(sensors(1))) == []  # not a carrier
    assert unpack_carried(CLOCK, encode(tick(1))) == []
    forged = encode(tick(1, Part(topic="rov/minerva/frigg/status", data=b"\x80")))
    with pytest.raises(DecodeError, match=r"carried\.0\.topic.*not a topic of 'rov/minerva/verdandi'"):
        unpack_carried(CLOCK, forged)
    with pytest.raises(DecodeError, match="not valid msgpack"):
        unpack_carried(CLOCK, b"\xc1")
    bad_shape = msgpack.packb({"step": 1, "carried": [{"topic": SENSORS, "data": "text, not bytes"}]})
    with pytest.raises(DecodeError, match=r"carried\.0"):
        unpack_carried(CLOCK, bad_shape)


@pytest.fixture
def node() -> Node:
    """A real runner node on a zenoh peer session of its own (no router, no network: nothing is routed
    here, the test hands payloads to the node's handlers as zenoh would)."""
    args = argparse.Namespace(vehicle="minerva", mode="peer", connect=None, listen=None, zenoh_config=None,
                              connect_timeout_s=1.0)  # fmt: skip
    n = Node("frigg", args, logging.getLogger("test-carried"))
    yield n
    n.close(report=False)


def _deliver(node: Node, topic: str, raw: bytes, source: str = "zid-verdandi") -> None:
    for handler in node._routes[topic]:
        handler(raw, topic, source)


def test_a_carried_part_takes_the_same_path_as_a_sample_of_its_topic(node: Node) -> None:
    got: list[tuple[str, object, str | None]] = []
    node.subscribe(Sensors, lambda m, t, s: got.append((t, m, s)), key_expr=SENSORS, with_source=True)
    node.subscribe(Clock, lambda m, t, s: got.append((t, m, s)), key_expr=CLOCK, with_source=True)
    _deliver(node, CLOCK, encode(tick(7, Part(topic=SENSORS, data=encode(sensors(7))))))
    assert [t for t, _, _ in got] == [SENSORS, CLOCK]  # the data first, then its carrier
    assert got[0][1] == sensors(7) and got[0][2] == "zid-verdandi"  # with the carrier's source
    assert got[1][1].carried == [] and got[1][1].step == 7  # the carrier is kept without its parts
    assert node.total_decode_errors == 0
    assert (node.costs.samples_in, node.costs.carried_in) == (1, 1)  # one sample, one message carried by it


def test_a_bad_part_is_a_decode_error_of_its_topic_and_the_rest_is_delivered(node: Node) -> None:
    got: list[str] = []
    node.subscribe(Sensors, lambda m, t, s: got.append(t), key_expr=SENSORS, with_source=True)
    node.subscribe(Clock, lambda m, t, s: got.append(t), key_expr=CLOCK, with_source=True)
    bad = msgpack.packb({**sensors(2).model_dump(), "step": "two"}, use_bin_type=True)
    _deliver(node, CLOCK, encode(tick(2, Part(topic=SENSORS, data=bad))))
    assert got == [CLOCK]
    assert node.decode_errors == {SENSORS: 1}


def test_a_carrier_with_another_services_topic_delivers_nothing(node: Node) -> None:
    got: list[str] = []
    node.subscribe(Setpoint, lambda m, t, s: got.append(t), key_expr="rov/minerva/frigg/setpoint", with_source=True)
    node.subscribe(NavEstimate, lambda m, t, s: got.append(t), key_expr=NAV, with_source=True)
    node.subscribe(Ack, lambda m, t, s: got.append(t), key_expr=NJORD_ACK, with_source=True)
    sp = Setpoint(step=1, t_s=0.1, action="Hold", north=0, east=0, depth=1, heading=0, surge=0)
    parts = [Part(topic=NAV, data=encode(nav(1))), Part(topic="rov/minerva/frigg/setpoint", data=encode(sp))]
    forged = Ack(service="njord", step=1, carried=parts)
    _deliver(node, NJORD_ACK, encode(forged), source="zid-njord")
    assert got == []  # not even the part that was njord's: the whole sample is refused
    assert node.decode_errors == {NJORD_ACK: 1}


def test_parts_nobody_here_subscribes_to_are_skipped(node: Node) -> None:
    got: list[str] = []
    node.subscribe(Clock, lambda m, t, s: got.append(t), key_expr=CLOCK, with_source=True)
    _deliver(node, CLOCK, encode(tick(1, Part(topic=SENSORS, data=b"not even msgpack \xc1"))))
    assert got == [CLOCK] and node.total_decode_errors == 0  # a part is decoded only by a subscriber of its topic


def test_a_put_counts_every_part_it_carries(node: Node) -> None:
    pub = node.publisher(Clock)
    part = node.publisher(Sensors).pack(sensors(1))
    assert part.topic == SENSORS and node.published[SENSORS] == 0  # packing is not publishing
    pub(tick(1, part))
    pub(tick(1, part))  # a re-sent step counts its parts again: the recorder files them again
    assert node.published[CLOCK] == 2 and node.published[SENSORS] == 2
    assert (node.costs.samples_out, node.costs.carried_out) == (2, 2)


def test_the_log_files_each_part_under_its_topic(tmp_path) -> None:
    fed: list[tuple[str, object]] = []
    rec = Recorder(tmp_path / "log.mcap", lambda k, m, _w: fed.append((k, m)))
    for k in range(3):
        rec.submit(CLOCK, encode(tick(k, Part(topic=SENSORS, data=encode(sensors(k))))))
    rec.submit(CLOCK, encode(tick(3, Part(topic="rov/minerva/njord/thrusters", data=b"\x80"))))  # forged
    stats = rec.close()
    assert stats["recorded"] == {CLOCK: 4, SENSORS: 3}
    assert stats["undecodable"] == {CLOCK: 1}  # kept as it came, raw; its part is not filed
    assert [k for k, _ in fed] == [SENSORS, CLOCK] * 3 + [CLOCK]
    rows = list(read_log(tmp_path / "log.mcap"))
    clocks = [o for t, _, o in rows if t == CLOCK and isinstance(o, dict)]
    assert all(c["carried"] == [] for c in clocks)  # each part is in the log once
    assert [o["step"] for t, _, o in rows if t == SENSORS] == [0, 1, 2]


def test_a_topic_read_without_its_carrier_gets_the_carrier_followed(node: Node) -> None:
    """In lockstep a topic's data comes only inside its carrier: a service that reads Verdandi's sensors but
    not the tick must still get them."""
    got: list[str] = []
    node.subscribe(Sensors, lambda m, t, s: got.append(t), key_expr=SENSORS, with_source=True)
    node.subscribe(NavEstimate, lambda m, t, s: got.append(t), key_expr=NAV, with_source=True)
    assert sorted(node.follow_carriers()) == [NJORD_ACK, CLOCK]
    assert node.follow_carriers() == []  # once
    _deliver(node, CLOCK, encode(tick(4, Part(topic=SENSORS, data=encode(sensors(4))))))
    assert got == [SENSORS]  # the part; the carrier itself is nobody's input here


def test_no_carrier_is_followed_twice_nor_the_nodes_own(node: Node) -> None:
    """A topic in the node's own key space that it reads is another's (e.g. the operator's manual commands
    under njord/): its own ack never carries it. And a carrier a wildcard subscription receives already
    (the watcher's ack/*) would deliver every part twice if it were followed as well."""
    got: list[str] = []
    node.subscribe(Setpoint, lambda m, t, s: got.append(t), key_expr="rov/minerva/frigg/setpoint", with_source=True)
    node.subscribe(Ack, lambda *_a: None, key_expr="rov/minerva/*/ack", with_source=True)
    node.subscribe(NavEstimate, lambda m, t, s: got.append(t), key_expr=NAV, with_source=True)
    assert node.follow_carriers() == []
    node.session.put(NJORD_ACK, encode(Ack(service="njord", step=3, carried=[Part(topic=NAV, data=encode(nav(3)))])))
    deadline = time.monotonic() + 5.0
    while not got and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)  # a second delivery, if any, would be here by now
    assert got == [NAV]  # once, through the wildcard


class _Owner:
    """The declaration _Recording reads: the clock owner's outputs."""

    OUTPUTS = (Output(Sensors), Output(Setpoint))


def test_a_real_time_clock_owner_holds_its_data_until_the_tick_is_out(node: Node) -> None:
    """Real time: Verdandi's step data is held (``defer``) while its tick, which names it, is put; then put
    in the order published. The names are known before anything is put, so the tick can carry them."""
    rec = _Recording(node, _Owner())  # type: ignore[arg-type]
    rec.begin(carry=False, defer=True)
    sp = Setpoint(step=1, t_s=0.1, action="goto", north=0.0, east=0.0, depth=1.0, heading=0.0, surge=0.3)
    rec.out.publish(sensors(1))
    rec.out.publish(sp)
    assert rec.out.published == ["sensors", "setpoint"]
    assert node.published[SENSORS] == 0 and rec.sent == []  # nothing put yet: the tick goes first
    rec.flush()
    assert node.published[SENSORS] == 1 and rec.sent == [sensors(1), sp] and rec.held == []
    rec.flush()  # flushing again puts nothing twice
    assert node.published[SENSORS] == 1


def test_lockstep_carries_the_data_whatever_defer_says(node: Node) -> None:
    rec = _Recording(node, _Owner())  # type: ignore[arg-type]
    rec.begin(carry=True, defer=True)
    rec.out.publish(sensors(2))
    rec.flush()
    assert [p.topic for p in rec.parts] == [SENSORS] and rec.sent == [] and node.published[SENSORS] == 0
    rec.begin(carry=False)  # a peer in real time: each message is put at once
    rec.out.publish(sensors(3))
    assert node.published[SENSORS] == 1 and rec.sent == [sensors(3)]
