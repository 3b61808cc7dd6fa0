"""The operator station's live bridge in a lockstep run (issue 17): a step's data arrives inside the ack or tick
that announces it, and the page must see each part as the newest sample of its own topic, as in real time."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from common.codec import encode
from common.messages import Ack, Clock, NavEstimate, Part, Sensors
from rov.gui.bridge import LiveBridge
from tests.common.test_carried import nav, sensors

NJORD_ACK = "rov/minerva/njord/ack"
CLOCK = "rov/minerva/verdandi/clock"


@dataclass
class _Payload:
    raw: bytes

    def to_bytes(self) -> bytes:
        return self.raw


@dataclass
class _Sample:
    """What the bridge reads of a zenoh sample: its key and its payload."""

    key_expr: str
    payload: _Payload


@pytest.fixture
def bridge() -> Iterator[LiveBridge]:
    """A viewer-only bridge on a zenoh peer session of its own (no router: samples are handed to it here)."""
    args = argparse.Namespace(vehicle="minerva", mode="peer", connect=None, listen=None, zenoh_config=None,
                              connect_timeout_s=1.0)  # fmt: skip
    b = LiveBridge(args, commands=False)
    yield b
    b.close()


def _put(b: LiveBridge, key: str, msg: object) -> None:
    b._on_sample(_Sample(key, _Payload(encode(msg))))  # type: ignore[arg-type]


def test_parts_are_the_newest_samples_of_their_topics(bridge: LiveBridge) -> None:
    part = Part(topic="rov/minerva/verdandi/sensors", data=encode(sensors(5)))
    _put(bridge, CLOCK, Clock(step=5, t_s=0.5, dt_s=0.1, lockstep=True, published=["sensors"], carried=[part]))
    _put(bridge, NJORD_ACK, Ack(service="njord", step=5, published=["nav"],
                                carried=[Part(topic="rov/minerva/njord/nav", data=encode(nav(5)))]))  # fmt: skip
    _put(bridge, NJORD_ACK, Ack(service="njord", step=6))  # a later ack without nav keeps step 5's nav
    samples, _events, _tokens = bridge.drain()
    assert NavEstimate.model_validate(samples["njord/nav"]).step == 5
    assert Sensors.model_validate(samples["verdandi/sensors"]) == sensors(5)
    assert samples["verdandi/clock"]["step"] == 5 and "carried" not in samples["verdandi/clock"]
    assert samples["njord/ack"]["step"] == 6
    assert bridge.decode_errors == 0


def test_a_carrier_with_another_services_topic_is_counted_and_its_parts_dropped(bridge: LiveBridge) -> None:
    forged = Ack(service="njord", step=1, carried=[Part(topic="rov/minerva/frigg/setpoint", data=b"\x80")])
    _put(bridge, NJORD_ACK, forged)
    samples, _events, _tokens = bridge.drain()
    assert "frigg/setpoint" not in samples
    assert bridge.decode_errors == 1
