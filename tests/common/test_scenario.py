import json
import subprocess
import sys
from pathlib import Path

import pytest

from common.scenario import ScenarioError, load_scenario, parse_scenario, scenario_schema
from tests.conftest import ROOT, TRANSIT_DEMO

GOOD = TRANSIT_DEMO.read_text()


def test_transit_demo_loads():
    sc = load_scenario(TRANSIT_DEMO)
    assert sc.name == "transit_demo" and sc.seed == 1
    assert (sc.vehicle.start.north, sc.vehicle.start.east, sc.vehicle.start.depth) == (7036892, 570128, 10)
    assert sc.mission.end.depth == 0 and sc.world.seabed_depth == 40
    assert sc.limits.sim_time_s == 1200


def test_seed_override():
    assert load_scenario(TRANSIT_DEMO, seed=99).seed == 99


def test_unknown_key_names_file_line_and_field():
    text = GOOD.replace("seabed_depth: 40", "seabed_dpth: 40")
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "demo.yaml")
    msg = str(e.value)
    assert "world.seabed_dpth" in msg and "demo.yaml:" in msg
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "seabed_dpth" in ln)
    assert f"demo.yaml:{line}: world.seabed_dpth" in msg
    assert "world.seabed_depth: Field required" in msg


def test_bad_value_names_field():
    text = GOOD.replace("depth: 15}", "depth: -15}")
    with pytest.raises(ScenarioError, match=r"mission\.operation_site\.depth: Input should be greater than or equal"):
        parse_scenario(text, "x.yaml")


def test_below_seabed_names_the_field_and_its_line():
    text = GOOD.replace("seabed_depth: 40", "seabed_depth: 12")
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "operation_site" in ln)
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "x.yaml")
    assert f"x.yaml:{line}: mission.operation_site.depth: depth 15.0 is at or below the seabed (12.0 m)" in str(e.value)


def test_unknown_vehicle_model_is_bad_input():
    with pytest.raises(
        ScenarioError,
        match=r"vehicle\.model: vehicle 'nautilus': no such file.*known vehicles: bluerov2_heavy, minerva",
    ):
        parse_scenario(GOOD.replace("vehicle: {start:", "vehicle: {model: nautilus, start:"), "x.yaml")


def test_positions_inside_obstacles_and_obstacles_out_of_the_water():
    text = GOOD.replace(
        "obstacles: []",
        "obstacles: [{id: 4, north: 7036902, east: 570125, depth: 15, diameter: 2},"
        " {id: 5, north: 0, east: 0, depth: 45, diameter: 1}]",
    )
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "x.yaml")
    msg = str(e.value)
    assert "mission.operation_site: lies inside obstacle 4" in msg
    assert "world.obstacles.1.depth: obstacle 5 at depth 45.0 is not in the water" in msg


def test_yaml_syntax_error_has_line():
    with pytest.raises(ScenarioError, match=r"x\.yaml:\d+: not valid YAML"):
        parse_scenario("name: [unclosed\nseed: 1\n", "x.yaml")


def test_not_a_mapping():
    with pytest.raises(ScenarioError, match="must be a mapping"):
        parse_scenario("- 1\n- 2\n", "x.yaml")


def test_operations_are_validated_with_the_field_named():
    with pytest.raises(ScenarioError, match=r"mission\.operations\.0\.mapping\.mapping\.waypoints: Field required"):
        parse_scenario(GOOD.replace("operations: []", "operations: [{mapping: {}}]"), "x")
    sc = parse_scenario(
        GOOD.replace(
            "operations: []",
            "operations: [{mapping: {waypoints: [[1, 2, 3]]}}, {sampling: {center: [4, 5, 6], radius: 2}}]",
        ),
        "x",
    )
    assert sc.mission.operations[0].mapping.waypoints == [(1.0, 2.0, 3.0)]
    assert sc.mission.operations[1].sampling.radius == 2.0
    assert sc.mission.supervision == "run_lookahead" and sc.mission.local_method == "ffs"
    deep = GOOD.replace("operations: []", "operations: [{sampling: {center: [4, 5, 900], radius: 2}}]")
    with pytest.raises(ScenarioError, match=r"operations\.0\.sampling\.center: depth 900.0 is not in the water"):
        parse_scenario(deep, "x")


def test_duplicate_obstacle_ids():
    text = GOOD.replace(
        "obstacles: []",
        "obstacles: [{id: 1, north: 0, east: 0, depth: 5, diameter: 1},"
        " {id: 1, north: 1, east: 0, depth: 5, diameter: 1}]",
    )
    with pytest.raises(ScenarioError, match=r"repeated: \[1\]"):
        parse_scenario(text, "x")


def test_missing_file():
    with pytest.raises(ScenarioError, match="cannot read scenario"):
        load_scenario("/nonexistent/none.yaml")


def test_schema_is_json_with_the_top_level_fields():
    s = json.loads(scenario_schema())
    assert {"name", "seed", "vehicle", "mission", "world", "events", "limits"} <= set(s["properties"])


def test_rov_run_bad_input_exits_2_naming_the_field(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("heading: 0}", "heading: north}"))
    p = subprocess.run(
        [sys.executable, "-m", "rov.cli", "run", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert p.returncode == 2
    assert f"{bad}:3: vehicle.start.heading" in p.stderr


def test_rov_schema_command():
    p = subprocess.run(
        [sys.executable, "-m", "rov.cli", "schema", "scenario"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert p.returncode == 0 and "operation_site" in json.loads(p.stdout)["properties"]["mission"]["$ref"] + p.stdout


def test_global_method_is_one_of_the_planner_presets():
    from typing import get_args

    from common.scenario import PlanningMethod
    from planner.api import METHODS

    assert set(get_args(PlanningMethod)) == set(METHODS)
    assert parse_scenario(GOOD, "x").mission.global_method == "hps"
    with pytest.raises(ScenarioError, match=r"mission\.global_method: Input should be 'bfs', 'hps', 'ffs' or 'hffs'"):
        parse_scenario(GOOD.replace("operations: []", "operations: []\n  global_method: dfs"), "x")


def test_process_faults_need_at_s_and_name_a_service():
    import pytest

    from common.scenario import ScenarioError, parse_event

    assert parse_event({"event": "kill_service", "service": "njord", "at_s": 5}).service == "njord"
    with pytest.raises(ScenarioError, match="kill_service needs at_s"):
        parse_event({"event": "kill_service", "service": "njord"})
    with pytest.raises(ScenarioError, match="needs at_s"):
        parse_event({"event": "router_restart", "down_s": 2, "when": {"near": [0, 0, 0], "within_m": 1}})
    with pytest.raises(ScenarioError, match="service"):
        parse_event({"event": "hang_service", "service": "zeus", "duration_s": 1, "at_s": 1})
