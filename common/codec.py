"""The one codec: model -> msgpack bytes -> model. Bad payloads raise :class:`DecodeError` naming the
topic and the offending field, so a service can count, log and carry on."""

from __future__ import annotations

from typing import TypeVar

import msgpack
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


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
    except Exception as exc:  # msgpack raises several unrelated types
        raise DecodeError(topic, "", f"not valid msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise DecodeError(topic, "", f"expected a map, got {type(obj).__name__}")
    try:
        return model.model_validate(obj)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"])
        extra = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise DecodeError(topic, field, f"{err['msg']}{extra}") from None
