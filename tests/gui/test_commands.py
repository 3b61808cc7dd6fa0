"""Commands are validated with the services' own request models before anything is sent."""

from __future__ import annotations

import json

import pytest

from rov.gui.commands import (
    EVENT_BUTTONS,
    EVENT_TEMPLATES,
    CommandError,
    goal_request,
    inject_request,
    mode_request,
    reply_ok,
)


def test_mode_requests():
    assert json.loads(mode_request({"mode": "station_keeping"})) == {"mode": "station_keeping"}
    wp = json.loads(mode_request({"mode": "waypoint", "waypoints": [[1, 2, 3]], "speed": 0.3}))
    assert wp["waypoints"] == [[1.0, 2.0, 3.0]]
    with pytest.raises(CommandError, match=r"^mode: Input should be"):
        mode_request({"mode": "warp"})
    with pytest.raises(CommandError, match="waypoints"):
        mode_request({"mode": "waypoint", "waypoints": [[1, 2]]})
    with pytest.raises(CommandError, match=r"^speed"):
        mode_request({"mode": "waypoint", "waypoints": [[1, 2, 3]], "speed": 9})
    with pytest.raises(CommandError, match=r"^turbo: Extra inputs"):
        mode_request({"mode": "manual", "turbo": 1})


def test_goal_requests_use_friggs_parser():
    assert json.loads(goal_request({"end": {"north": 1, "east": 2, "depth": 0}}))["end"]["north"] == 1
    assert json.loads(goal_request({"delete_operation": 0})) == {"delete_operation": 0}
    with pytest.raises(CommandError, match=r"end\.north"):
        goal_request({"end": {"east": 2, "depth": 0}})
    with pytest.raises(CommandError, match=r"end\.depth"):
        goal_request({"end": {"north": 1, "east": 2, "depth": -3}})
    with pytest.raises(CommandError):
        goal_request({"delete_operation": -1})
    with pytest.raises(CommandError):
        goal_request([1, 2])


def test_inject_requests_use_the_scenario_event_union():
    assert json.loads(inject_request({"event": "cable_snag", "duration_s": 5}))["event"] == "cable_snag"
    with pytest.raises(CommandError, match="duration_s"):
        inject_request({"event": "cable_snag", "duration_s": -1})
    with pytest.raises(CommandError):
        inject_request({"event": "warp_drive"})


@pytest.mark.parametrize("name", sorted(EVENT_TEMPLATES))
def test_every_template_is_a_valid_event(name):
    inject_request(EVENT_TEMPLATES[name])


def test_event_buttons_are_valid_events():
    for body in EVENT_BUTTONS.values():
        inject_request(body)


def test_event_templates_cover_every_event_type_of_the_scenario_format():
    from typing import get_args

    from common.scenario import EventSpec

    union = get_args(get_args(EventSpec)[0])
    kinds = {get_args(m.model_fields["event"].annotation)[0] for m in union}
    assert kinds == set(EVENT_TEMPLATES)


def test_reply_ok_reads_each_reply_model():
    assert reply_ok("mode", {"ok": True, "mode": "manual", "message": "switching"}) == (True, "switching")
    assert reply_ok("goal", {"accepted": False, "request": "end", "message": "no"}) == (False, "no")
    assert reply_ok("inject", {"accepted": False, "event": "", "error": "bad"}) == (False, "bad")
    assert reply_ok("inject", {"accepted": True, "event": "cable_snag", "error": ""}) == (True, "cable_snag")
