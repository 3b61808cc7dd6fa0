"""The operator station's only zenoh code: one client session that watches ``rov/<vehicle>/**`` and the
services' liveliness tokens, asks the services' queryables, and publishes manual commands.

Zenoh's callbacks never block: a sample's raw bytes are stored as the latest of its key (one dict
assignment), an event's are appended to a list; decoding happens on the server's 10 Hz pump, in
:meth:`LiveBridge.drain`. The GUI declares no acks and no ``alive`` token, so it never takes part in the
lockstep and Verdandi never waits for it.

Manual commands: ``njord/manual`` is published by the operator role (``ManualCommand.PUBLISHER``), and
Njord's runner accepts a sample there only from a session that holds a ``rov/<v>/operator/@zid/<zid>``
identity token once any operator holds one (issue 13's stray-message check). A commanding station declares
that identity for its whole life, so while it runs, nobody else's manual commands move the vehicle."""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from typing import Any

import zenoh

from common.codec import DecodeError, decode, encode, unpack_carried
from common.messages import OPERATOR, Event, ManualCommand, key, model_for_key
from common.session import ALIVE, EXPRESS, IDENTITY, SCENARIO_KEY, config_from_args
from rov.gui.state import topic_of

log = logging.getLogger("gui")
#: how long after declaring the identity token manual commands start (the token reaches Njord first)
IDENTITY_SETTLE_S = 0.2
#: a carrier's parts are samples of their own topics (:meth:`LiveBridge._on_sample`), not fields of it
_CARRIED = {"carried"}


class LiveBridge:
    """A live system through a router. ``commands``: serve the command endpoints (else a viewer only)."""

    replay = False

    def __init__(self, args: argparse.Namespace, commands: bool = True) -> None:
        self.vehicle: str = args.vehicle
        self.commands = commands
        from common.security import ENGINEER

        self.session = zenoh.open(config_from_args(args, (OPERATOR, ENGINEER)))  # the operator's identity
        self.zid = str(self.session.info.zid())
        self._zid_bytes = self.zid.encode()
        self._lock = threading.Lock()
        self._raw: dict[str, bytes] = {}
        self._events: list[tuple[str, bytes]] = []
        self._tokens: list[tuple[str, bool]] = []
        self.samples = 0  # received so far (for the bench and the status line)
        self.decode_errors = 0
        self.last_wall: float | None = None
        self.scenario: dict[str, Any] | None = None
        self._decl: list[Any] = []
        prefix = f"rov/{self.vehicle}/"
        self._decl.append(self.session.declare_subscriber(prefix + "**", self._on_sample))
        self._decl.append(
            self.session.liveliness().declare_subscriber(
                ALIVE.format(vehicle=self.vehicle, service="*"), self._on_token, history=True
            )
        )
        self._manual_pub = None
        self._identity: Any = None
        self._identity_since = 0.0
        if commands:
            self.manual_identity(True)
            self._manual_pub = self.session.declare_publisher(
                key(ManualCommand, self.vehicle), congestion_control=zenoh.CongestionControl.BLOCK, express=EXPRESS
            )
        threading.Thread(target=self._fetch_scenario, name="gui-scenario", daemon=True).start()

    # ------------------------------------------------------------------ zenoh's threads: cheap only
    def _on_sample(self, sample: zenoh.Sample) -> None:
        k = str(sample.key_expr)
        raw = sample.payload.to_bytes()
        self.last_wall = time.monotonic()
        try:  # in lockstep a step's data rides in its ack or tick (issue 17): each part is a sample of its topic
            parts = unpack_carried(k, raw)
        except DecodeError:
            parts = []
            with self._lock:
                self.decode_errors += 1
        with self._lock:
            self.samples += 1
            for pk, pdata in parts:
                self._raw[pk] = pdata
            if k.endswith("/events"):
                self._events.append((k, raw))
            else:
                self._raw[k] = raw

    def _on_token(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._tokens.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def _fetch_scenario(self) -> None:
        """Ask Verdandi for the scenario until it answers (the map's obstacles, dock, end, origin)."""
        ke = SCENARIO_KEY.format(vehicle=self.vehicle)
        while self.scenario is None:
            try:
                for r in self.session.get(ke, timeout=2.0):
                    if r.ok is not None:
                        data = json.loads(r.ok.payload.to_bytes())
                        if isinstance(data, dict) and "world" in data:
                            self.scenario = data
                            return
            except Exception as exc:  # the session is closing, or a bad reply: try again later
                log.debug("scenario query: %s", exc)
            time.sleep(1.0)

    # ------------------------------------------------------------------ the server's pump
    def drain(self) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]], list[tuple[str, bool]]]:
        """What arrived since the last drain: newest sample per topic (decoded), every event, token edges."""
        with self._lock:
            raw, self._raw = self._raw, {}
            events, self._events = self._events, []
            tokens, self._tokens = self._tokens, []
        samples: dict[str, dict[str, Any]] = {}
        for k, data in raw.items():
            model = model_for_key(k)
            if model is None:
                continue
            try:
                samples[topic_of(k)] = decode(data, model, k).model_dump(mode="json", exclude=_CARRIED)
            except DecodeError:
                self.decode_errors += 1
        evs: list[dict[str, Any]] = []
        for k, data in events:
            try:
                evs.append(decode(data, Event, k).model_dump(mode="json"))
            except DecodeError as exc:
                self.decode_errors += 1
                evs.append(
                    {"source": k.split("/")[2], "kind": "gui_decode_error", "t_s": 0.0, "message": str(exc), "data": {}}
                )
        return samples, evs, tokens

    # ------------------------------------------------------------------ commands (blocking: off the event loop)
    def query(self, key_template: str, payload: bytes, timeout_s: float = 3.0) -> dict[str, Any] | None:
        """Ask a service's queryable; its reply as a dict, or None when nobody answered in time."""
        ke = key_template.format(vehicle=self.vehicle)
        for r in self.session.get(ke, payload=payload, timeout=timeout_s):
            if r.ok is not None:
                try:
                    out = json.loads(r.ok.payload.to_bytes())
                except ValueError:
                    return {"ok": False, "message": "the reply is not JSON"}
                return out if isinstance(out, dict) else {"ok": False, "message": "the reply is not an object"}
        return None

    def manual_identity(self, on: bool) -> None:
        """Make sure the operator identity Njord checks ``njord/manual`` against is declared (see the module
        docstring). It is kept when no page holds control (``on`` False): released, it would let any
        session's manual commands through again."""
        if not self.commands or not on or self._identity is not None:
            return
        key_expr = IDENTITY.format(vehicle=self.vehicle, service=OPERATOR, zid=self.zid)
        self._identity = self.session.liveliness().declare_token(key_expr)
        self._identity_since = time.monotonic()

    def publish_manual(self, cmd: dict[str, float]) -> None:
        """Put one manual command; held back until the identity token has had time to reach Njord (else the
        first commands would be counted stray)."""
        if self._manual_pub is None or self._identity is None:
            return
        if time.monotonic() - self._identity_since < IDENTITY_SETTLE_S:
            return
        self._manual_pub.put(encode(ManualCommand(**cmd)), attachment=self._zid_bytes)

    def close(self) -> None:
        def _close() -> None:
            try:
                if self._identity is not None:
                    self._identity.undeclare()
                for d in reversed(self._decl):
                    d.undeclare()
                if self._manual_pub is not None:
                    self._manual_pub.undeclare()
                self.session.close()
            except Exception as exc:
                log.warning("error while closing the zenoh session: %s", exc)

        t = threading.Thread(target=_close, daemon=True)
        t.start()
        t.join(2.0)
