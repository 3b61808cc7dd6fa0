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
from typing import Any


class Inbox:
    """Thread-safe store of the last ``keep`` messages per input name, indexed by step."""

    def __init__(self, keep: int = 64) -> None:
        self._keep = keep
        self._by_name: dict[str, OrderedDict[int, Any]] = {}
        self._cond = threading.Condition()

    def put(self, name: str, step: int, msg: Any) -> None:
        with self._cond:
            d = self._by_name.setdefault(name, OrderedDict())
            d[step] = msg
            d.move_to_end(step)
            while len(d) > self._keep:
                d.popitem(last=False)
            self._cond.notify_all()

    def get(self, name: str, step: int) -> Any | None:
        with self._cond:
            return self._by_name.get(name, {}).get(step)

    def latest(self, name: str) -> tuple[int, Any] | None:
        """The message with the highest step seen for ``name``."""
        with self._cond:
            d = self._by_name.get(name)
            if not d:
                return None
            k = max(d)
            return k, d[k]

    def wait_newer(self, name: str, after: int, timeout: float) -> tuple[int, Any] | None:
        """Block until a message for ``name`` with step > ``after`` exists; return the newest."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                d = self._by_name.get(name)
                if d:
                    k = max(d)
                    if k > after:
                        return k, d[k]
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def wait_all(self, needs: dict[str, int], timeout: float) -> list[str]:
        """Block until every ``name -> step`` in ``needs`` is present; return the names still missing."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                missing = [n for n, k in needs.items() if k not in self._by_name.get(n, {})]
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    return missing
                self._cond.wait(left)

    def wait_step(self, needs: dict[str, int], companions: dict[str, tuple[str, ...]], timeout: float) -> list[str]:
        """Like :meth:`wait_all`, then also wait for the data each ack in ``needs`` announces: for an
        ack name in ``companions``, those of its listed inputs that the ack's ``published`` names."""
        deadline = time.monotonic() + timeout
        missing = self.wait_all(needs, timeout)
        if missing:
            return missing
        extra: dict[str, int] = {}
        for ack_name, names in companions.items():
            if ack_name in needs:
                ack = self.get(ack_name, needs[ack_name])
                extra.update({n: needs[ack_name] for n in names if n in ack.published})
        return self.wait_all(extra, max(0.0, deadline - time.monotonic())) if extra else []
