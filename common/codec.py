"""The one codec: model -> msgpack bytes -> model, and the JSON of query payloads. Bad payloads raise
:class:`DecodeError` naming the topic and the offending field, so a service can count, log and carry on.

Wire data is validated strictly: no type coercion (``step: true`` is not step 1, ``"1e3"`` is not a
number), since a peer that sends the wrong type is broken or hostile, and guessing what it meant hides
that. Nesting is bounded (pydantic-core's parser stops at a recursion limit), so a hostile payload is an
error, never a RecursionError in zenoh's thread."""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack
import pydantic_core
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)

#: largest query payload (JSON) a service parses; commands are small, anything bigger is refused unread
MAX_QUERY_BYTES = 256 * 1024


class DecodeError(ValueError):
    """A payload that is not msgpack or does not validate against its topic's model."""

    def __init__(self, topic: str, field: str, reason: str) -> None:
        self.topic, self.field, self.reason = topic, field, reason
        where = f"field '{field}'" if field else "payload"
        super().__init__(f"{topic}: {where}: {reason}")


def encode(msg: BaseModel) -> bytes:
    """Serialise a model to msgpack bytes."""
    return msgpack.packb(msg.model_dump(mode="python"), use_bin_type=True)


def decode(data: bytes | bytearray | memoryview, model: type[M], topic: str = "") -> M:
    """Parse msgpack bytes into ``model``; raise DecodeError naming topic and field on any problem."""
    topic = topic or model.__name__
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except RecursionError:
        raise DecodeError(topic, "", "not valid msgpack (nested too deeply)") from None
    except Exception as exc:  # msgpack raises several unrelated types
        raise DecodeError(topic, "", f"not valid msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise DecodeError(topic, "", f"expected a map, got {type(obj).__name__}")
    try:
        return model.model_validate(obj, strict=True)
    except ValidationError as exc:
        raise _decode_error(topic, exc) from None
    except RecursionError:
        raise DecodeError(topic, "", "nested too deeply") from None


def _decode_error(topic: str, exc: ValidationError) -> DecodeError:
    err = exc.errors()[0]
    field = ".".join(str(p) for p in err["loc"])
    extra = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
    return DecodeError(topic, field, f"{err['msg']}{extra}")


def parse_json(raw: bytes | bytearray | memoryview | None, topic: str, max_bytes: int = MAX_QUERY_BYTES) -> Any:
    """A query payload as JSON data (None when empty). DecodeError names the topic on oversize, bad UTF-8,
    bad JSON and nesting beyond the parser's recursion limit."""
    if raw is None or not bytes(raw).strip():
        return None
    if len(raw) > max_bytes:
        raise DecodeError(topic, "", f"payload of {len(raw)} bytes exceeds the {max_bytes}-byte limit")
    try:
        return pydantic_core.from_json(bytes(raw))
    except ValueError as exc:  # invalid JSON, invalid UTF-8, recursion limit exceeded
        raise DecodeError(topic, "", f"not valid JSON ({exc})") from None


def decode_json(raw: bytes | bytearray | memoryview | None, model: type[M], topic: str = "") -> M:
    """A JSON query payload into ``model``, strictly, with the same errors as :func:`decode`."""
    topic = topic or model.__name__
    obj = parse_json(raw, topic)
    if not isinstance(obj, dict):
        got = type(obj).__name__ if obj is not None else "nothing"
        raise DecodeError(topic, "", f"expected a JSON object, got {got}")
    try:
        return model.model_validate(obj, strict=True)
    except ValidationError as exc:
        raise _decode_error(topic, exc) from None


def unpack_carried(topic: str, data: bytes | bytearray | memoryview) -> list[tuple[str, bytes]]:
    """The parts a raw ack or tick carries (lockstep, issue 17), as (topic, payload) pairs, for observers
    that keep raw samples (the operator station's bridge, tests): [] when it carries none or is not a
    carrier, DecodeError when it does not parse or a part is not its publisher's topic. Each payload is
    still a sample of its topic to decode and validate as such."""
    from common.messages import CARRIERS, carried_topic_error

    if topic.rpartition("/")[2] not in CARRIERS:
        return []
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types (RecursionError included)
        raise DecodeError(topic, "", f"not valid msgpack ({type(exc).__name__})") from None
    parts = obj.get("carried") if isinstance(obj, dict) else None
    if not parts:
        return []
    if not isinstance(parts, list):
        raise DecodeError(topic, "carried", "not a list")
    out: list[tuple[str, bytes]] = []
    for i, p in enumerate(parts):
        t = p.get("topic") if isinstance(p, dict) else None
        d = p.get("data") if isinstance(p, dict) else None
        if not isinstance(t, str) or not isinstance(d, bytes):
            raise DecodeError(topic, f"carried.{i}", "expected a map with a topic (str) and data (bytes)")
        why = carried_topic_error(topic, t)
        if why:
            raise DecodeError(topic, f"carried.{i}.topic", why)
        out.append((t, d))
    return out
