"""Garbage on any key (issue 13): whatever arrives on a key a service subscribes to, or as the payload of a
query it serves, is refused with a clear error or accepted as a valid message; nothing else escapes. The
runner counts a DecodeError (common.session.Node.subscribe) and turns a ValueError into the query's refusal
(Node.serve), so these two outcomes are exactly the ones a service survives. Built from each service's
declaration, so a new input or query is fuzzed without a change here."""

from __future__ import annotations

import logging
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from common.codec import DecodeError, decode
from common.scenario import load_scenario
from common.service_runner import parser
from services.frigg_autonomy.__main__ import FriggService
from services.njord_control.__main__ import Njord
from services.verdandi_sim.__main__ import Verdandi
from services.vslam_obstacles.__main__ import VslamFeed
from tests.conftest import TRANSIT_DEMO

CLASSES = (Verdandi, Njord, FriggService, VslamFeed)
INPUTS = [(c.NAME, i) for c in CLASSES for i in c.all_inputs()]
QUERIES = [(c, q) for c in CLASSES for q in c.QUERIES]

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20), st.binary(max_size=20),
)  # fmt: skip
values = st.recursive(scalars, lambda v: st.lists(v, max_size=4) | st.dictionaries(st.text(max_size=8), v, max_size=4),
                      max_leaves=12)  # fmt: skip


def field_maps(model: type[BaseModel]) -> st.SearchStrategy[dict[str, Any]]:
    """Mappings with the model's own field names and arbitrary values: they get past the shape, so the
    fields' validation is what is exercised."""
    names = list(model.model_fields)
    return st.dictionaries(st.sampled_from(names), values, max_size=len(names)) if names else st.just({})


def payloads(model: type[BaseModel]) -> st.SearchStrategy[bytes]:
    packed = st.one_of(values, field_maps(model)).map(lambda v: msgpack.packb(v, use_bin_type=True))
    return st.one_of(st.binary(max_size=200), packed)


@pytest.mark.parametrize(("service", "inp"), INPUTS, ids=[f"{s}:{i.name}" for s, i in INPUTS])
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_garbage_on_a_subscribed_key_is_a_decode_error_or_a_valid_message(service: str, inp: Any, data: Any) -> None:
    raw = data.draw(payloads(inp.model))
    try:
        msg = decode(raw, inp.model, inp.key("minerva"))
    except DecodeError as exc:
        assert str(exc)  # names what is wrong
    else:
        assert isinstance(msg, inp.model)


class _Ctx:
    vehicle = "minerva"
    log = logging.getLogger("fuzz")

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        pass

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        return []


@pytest.fixture(scope="module")
def services() -> dict[type, Any]:
    sc = load_scenario(TRANSIT_DEMO)
    out = {}
    for cls in {c for c, _ in QUERIES}:
        args = parser(cls, "fuzz").parse_args(["--scenario", str(TRANSIT_DEMO)])
        out[cls] = cls(sc, args, _Ctx())
    return out


def json_payloads() -> st.SearchStrategy[bytes | None]:
    import json

    as_json = values.map(lambda v: json.dumps(v, default=repr).encode())
    return st.one_of(st.none(), st.binary(max_size=200), as_json, st.text(max_size=50).map(str.encode))


@pytest.mark.parametrize(("cls", "q"), QUERIES, ids=[f"{c.NAME}:{q.key}" for c, q in QUERIES])
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])  # fmt: skip
@given(payload=json_payloads())
def test_garbage_in_a_query_is_answered_or_refused_with_a_reason(
    services: dict[type, Any], cls: type, q: Any, payload: bytes | None
) -> None:
    svc = services[cls]
    try:
        reply = getattr(svc, q.answer)(payload)
    except ValueError as exc:  # the runner's Node.serve turns this into getattr(svc, q.refuse)(message)
        refused = getattr(svc, q.refuse)(str(exc))
        assert isinstance(refused, q.reply | BaseModel)
    else:
        assert isinstance(reply, BaseModel)
