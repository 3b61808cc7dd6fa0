"""Expectations: parsing from the scenario (with located errors) and evaluation against a summary."""

from __future__ import annotations

import pytest

from common.expect import CHECKS, Compare, Expectations, describe, evaluate, is_subsequence
from common.scenario import ScenarioError, parse_scenario
from tests.conftest import TRANSIT_DEMO

BASE = TRANSIT_DEMO.read_text().split("\nexpect:")[0] + "\n"

SUMMARY = {
    "completed": True,
    "end_state": "completed",
    "obstacles_detected": [1, 2, 3],
    "collisions": 0,
    "min_clearance_m": 1.2,
    "final_position_error_m": 0.4,
    "actions": [{"name": n} for n in ("Launch", "Descent", "Transit", "Operation", "Transit", "Descent")],
    "replans": [{"reason": "obstacle"}, {"reason": "low_battery"}, {"reason": "obstacle"}],
    "max_speed_mps": 0.31,
    "final_position": {"north": 10.0, "east": 20.0, "depth": 5.0},
}


def with_expect(block: str, extra_world: str = "") -> str:
    text = BASE
    if extra_world:
        text = text.replace("  obstacles: []\n", extra_world)
    return text + "expect:\n" + block


def test_every_expectation_field_has_a_check_and_back():
    assert set(Expectations.model_fields) == set(CHECKS)


def test_transit_demo_has_an_expect_block():
    sc = parse_scenario(TRANSIT_DEMO.read_text())
    assert sc.expect is not None and sc.expect.completed is True


@pytest.mark.parametrize(
    ("spec", "value", "ok"),
    [
        (0, 0, True),
        (0, 1, False),
        ({"le": 1.0}, 1.0, True),
        ({"lt": 1.0}, 1.0, False),
        ({"gt": 0.5}, 0.6, True),
        ({"ge": 0.5, "le": 0.7}, 0.8, False),
        ({"eq": 2}, 2.0, True),
        ({"le": 1.0}, None, False),
        ({"le": 1.0}, True, False),
    ],
)
def test_compare(spec, value, ok):
    assert Compare.model_validate(spec).holds(value) is ok


def test_compare_rejects_booleans_and_empty_mappings():
    with pytest.raises(ValueError, match="boolean"):
        Compare.model_validate(True)
    with pytest.raises(ValueError, match="at least one"):
        Compare.model_validate({})


def test_all_pass_on_a_matching_summary():
    exp = Expectations.model_validate(
        {
            "completed": True,
            "end_state": "completed",
            "obstacles_detected": [1, 3],
            "obstacles_not_detected": [4],
            "collisions": 0,
            "min_clearance_m": {"gt": 0.5},
            "final_position_error_m": {"le": 1.0},
            "actions_include": ["Launch", "Transit", "Descent"],
            "replans_include": ["obstacle", "obstacle", "low_battery"],
            "max_speed_mps": {"le": 0.35},
            "final_position_near": {"north": 11.0, "east": 20.0, "depth": 5.0, "within_m": 1.5},
        }
    )
    res = evaluate(exp, SUMMARY)
    given = exp.model_dump(exclude_none=True)
    assert [r["name"] for r in res] == [f for f in Expectations.model_fields if f in given]  # in the model's order
    assert all(r["passed"] for r in res), res
    assert res[5] == {"name": "min_clearance_m", "expected": {"gt": 0.5}, "actual": 1.2, "passed": True}
    assert describe(res[6]) == "PASS  final_position_error_m: expected le 1, got 0.4"


@pytest.mark.parametrize(
    ("block", "name"),
    [
        ({"completed": False}, "completed"),
        ({"end_state": "failed"}, "end_state"),
        ({"obstacles_detected": [4]}, "obstacles_detected"),
        ({"obstacles_not_detected": [2]}, "obstacles_not_detected"),
        ({"collisions": {"ge": 1}}, "collisions"),
        ({"min_clearance_m": {"gt": 2.0}}, "min_clearance_m"),
        ({"final_position_error_m": 0.3}, "final_position_error_m"),
        ({"actions_include": ["Operation", "Launch"]}, "actions_include"),  # out of order
        ({"replans_include": ["obstacle", "obstacle", "obstacle"]}, "replans_include"),  # only two
        ({"max_speed_mps": {"lt": 0.3}}, "max_speed_mps"),
        ({"final_position_near": {"north": 12.0, "east": 20.0, "depth": 5.0, "within_m": 1.5}}, "final_position_near"),
    ],
)
def test_each_expectation_can_fail(block, name):
    (res,) = evaluate(Expectations.model_validate(block), SUMMARY)
    assert res["name"] == name and res["passed"] is False


def test_final_position_near_reports_the_distance_and_reads_well():
    exp = Expectations.model_validate({"final_position_near": {"north": 13, "east": 24, "depth": 5, "within_m": 5}})
    (res,) = evaluate(exp, SUMMARY)
    assert res["actual"] == 5.0 and res["passed"] is True
    assert res["expected"] == {"north": 13, "east": 24, "depth": 5, "within_m": 5}
    assert describe(res) == "PASS  final_position_near: expected within 5 m of (13, 24, 5), got 5.0"
    (res,) = evaluate(exp, {**SUMMARY, "final_position": None})
    assert res["passed"] is False
    with pytest.raises(ValueError, match="within_m"):
        Expectations.model_validate({"final_position_near": {"north": 1, "east": 2, "depth": 3, "within_m": 0}})


def test_subsequence():
    assert is_subsequence(["a", "c"], ["a", "b", "c"])
    assert not is_subsequence(["c", "a"], ["a", "b", "c"])
    assert not is_subsequence(["a", "a"], ["a"])


def test_no_block_means_nothing_to_evaluate():
    assert evaluate(None, SUMMARY) == []


def test_unknown_expectation_is_a_scenario_error_at_its_line():
    text = with_expect("  completed: true\n  colisions: 0\n")
    line = text.splitlines().index("  colisions: 0") + 1
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(text, "x.yaml")
    assert f"x.yaml:{line}: expect.colisions: unknown expectation 'colisions'" in str(ei.value)


def test_bad_comparison_and_unknown_obstacle_are_located():
    with pytest.raises(ScenarioError, match=r"expect\.min_clearance_m\.lte"):
        parse_scenario(with_expect("  min_clearance_m: {lte: 1}\n"), "x.yaml")
    with pytest.raises(ScenarioError, match=r"expect\.obstacles_detected\.0: obstacle 9 is not in the scenario"):
        parse_scenario(with_expect("  obstacles_detected: [9]\n"), "x.yaml")
    world = "  obstacles: [{id: 9, north: 7036950, east: 570100, depth: 10, diameter: 1}]\n"
    sc = parse_scenario(with_expect("  obstacles_detected: [9]\n", world), "x.yaml")
    assert sc.expect is not None and sc.expect.obstacles_detected == [9]


def test_obstacles_from_new_obstacle_events_may_be_expected():
    text = BASE.replace(
        "events: []",
        "events:\n  - {at_s: 5, event: new_obstacle, obstacle: {id: 5, north: 7036950, east: 570100, depth: 10, "
        "diameter: 1}}",
    )
    sc = parse_scenario(text + "expect:\n  obstacles_not_detected: [5]\n")
    assert sc.expect is not None and sc.expect.obstacles_not_detected == [5]
