"""Validation of the operator's commands before anything is sent: the request models the services use
themselves (NjordModeRequest; Frigg's goal parser; the scenario's event union for injections), so a
malformed command is refused here with the field named (HTTP 422) and never reaches zenoh. Pure: no
zenoh, no HTTP."""

from __future__ import annotations

import json
from typing import Any

from pydantic import ValidationError

from common.messages import FRIGG_GOAL_KEY, INJECT_KEY, NJORD_MODE_KEY, NjordModeRequest
from common.scenario import ScenarioError, parse_event


class CommandError(ValueError):
    """A command that does not validate; the message names the field."""


def describe_validation(exc: ValidationError) -> str:
    """pydantic's errors as 'field.sub: message; ...' (the same form the services use)."""
    return "; ".join(f"{'.'.join(map(str, e['loc'])) or '(body)'}: {e['msg']}" for e in exc.errors())


def mode_request(body: Any) -> bytes:
    """A Njord mode request (NjordModeRequest) as the query payload."""
    try:
        req = NjordModeRequest.model_validate(body)
    except ValidationError as exc:
        raise CommandError(describe_validation(exc)) from None
    return req.model_dump_json(exclude_none=True).encode()


def goal_request(body: Any) -> bytes:
    """A Frigg goal request ({end: {north, east, depth}}, {delete_operation: i} or {change_operation: ...}),
    checked with Frigg's own parser, as the query payload."""
    from services.frigg_autonomy.goals import parse_goal_request  # pure: the scenario models only

    try:
        parse_goal_request(body)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    return json.dumps(body).encode()


def inject_request(body: Any) -> bytes:
    """One scenario event (docs/scenarios.md) for Verdandi's injection queryable. Process faults
    (kill_service, ...) are well-formed and go through: Verdandi refuses them with its reason."""
    try:
        parse_event(body)
    except ScenarioError as exc:
        raise CommandError(str(exc)) from None
    return json.dumps(body).encode()


#: command name -> (key template, validator, the service that answers)
COMMANDS = {
    "mode": (NJORD_MODE_KEY, mode_request, "njord"),
    "goal": (FRIGG_GOAL_KEY, goal_request, "frigg"),
    "inject": (INJECT_KEY, inject_request, "verdandi"),
}


def reply_ok(command: str, reply: dict[str, Any]) -> tuple[bool, str]:
    """Whether the service accepted, and its words: NjordModeReply (ok, message), FriggGoalReply (accepted,
    request, message), InjectReply (accepted, event, error)."""
    ok = bool(reply.get("ok", reply.get("accepted", False)))
    text = reply.get("message") or reply.get("error") or reply.get("event") or ""
    return ok, str(text)


#: the thesis's event buttons (Frigg GUI): label -> the injection they send. Sonar detection has no event of
#: its own in the scenario format; it is the sonar seeing a new obstacle 4 m ahead (``new_obstacle``), which
#: the page fills in from the vehicle's pose.
EVENT_BUTTONS = {
    "Cable Tension": {"event": "cable_snag", "duration_s": 30},
    "LOW BATTERY": {"event": "low_battery"},
    "Sonar detection": {
        "event": "new_obstacle",
        "obstacle": {"id": 900, "north": 0, "east": 0, "depth": 0, "diameter": 1.0},
    },
}

#: a template per event type of the scenario format, for the injection form (docs/scenarios.md)
EVENT_TEMPLATES: dict[str, dict[str, Any]] = {
    "cable_snag": {"event": "cable_snag", "duration_s": 30},
    "low_battery": {"event": "low_battery", "soc": 0.15},
    "sensor_dropout": {"event": "sensor_dropout", "sensor": "dvl", "duration_s": 10},
    "sensor_nan": {"event": "sensor_nan", "sensor": "depth", "duration_s": 5},
    "thruster_failure": {"event": "thruster_failure", "thruster": 1, "duration_s": 20},
    "current_change": {"event": "current_change", "current": {"north": 0.1, "east": 0.0, "down": 0.0}},
    "new_obstacle": {
        "event": "new_obstacle",
        "obstacle": {"id": 901, "north": 0, "east": 0, "depth": 10, "diameter": 1.0},
    },
    "freeze_sensor": {"event": "freeze_sensor", "sensor": "compass", "duration_s": 10},
    "sensor_jump": {"event": "sensor_jump", "sensor": "usbl", "offset": 5.0, "duration_s": 5},
    "goal_change": {"event": "goal_change", "end": {"north": 0, "east": 0, "depth": 0}},
    "delete_operation": {"event": "delete_operation", "index": 0},
    "kill_service": {"event": "kill_service", "service": "frigg", "at_s": 0},
    "hang_service": {"event": "hang_service", "service": "frigg", "duration_s": 2, "at_s": 0},
    "router_restart": {"event": "router_restart", "down_s": 1, "at_s": 0},
}
