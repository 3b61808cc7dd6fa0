"""Several vehicles in one run (rov/fleet.py, issue 16 part 3): the fleet's validation and cross-vehicle check
as units, the CLI's refusals (exit 2, nothing started), and one real two-vehicle run through a router."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest
from mcap.reader import make_reader

from common.messages import SERVICES
from rov.fleet import FleetError, cross_vehicle_check, default_ids, load_fleet_file, plan_fleet
from rov.monitor import WALL_CLOCK_FIELDS
from tests.conftest import ROOT, TRANSIT_DEMO, CheckedRun

FLEET = ROOT / "tests" / "data" / "fleet"
BLUEROV2 = FLEET / "bluerov2_transit.yaml"


def rov(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rov.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)  # fmt: skip


# ------------------------------------------------------------------ ids and validation


def test_default_ids_come_from_the_vehicle_model_and_are_unique():
    members = plan_fleet([str(TRANSIT_DEMO), str(TRANSIT_DEMO), str(BLUEROV2)])
    assert [m.vehicle for m in members] == ["minerva", "minerva-2", "bluerov2_heavy"]
    assert default_ids([members[0].scenario] * 3) == ["minerva", "minerva-2", "minerva-3"]


def test_given_ids_are_kept_and_a_derived_id_never_takes_one_of_them():
    members = plan_fleet([str(TRANSIT_DEMO), str(TRANSIT_DEMO)], ["minerva-2", None])
    assert [m.vehicle for m in members] == ["minerva-2", "minerva"]
    members = plan_fleet([str(TRANSIT_DEMO), str(TRANSIT_DEMO)], [None, "minerva"])
    assert len({m.vehicle for m in members}) == 2 and members[1].vehicle == "minerva"


@pytest.mark.parametrize(
    ("ids", "says"),
    [
        (["minerva"], "names 1 vehicle id for 2 scenarios"),
        (["a", "b", "c"], "names 3 vehicle ids for 2 scenarios"),
        (["minerva", "minerva"], "'minerva' given more than once"),
        (["minerva", "a/b"], "'a/b' is not a vehicle id"),
        (["minerva", "rov*"], "'rov*' is not a vehicle id"),
        (["minerva", ""], "'' is not a vehicle id"),
        (["logs", "minerva"], "'logs' is reserved"),
    ],
)
def test_bad_vehicle_ids_are_refused_naming_the_problem(ids, says):
    with pytest.raises(FleetError, match="--vehicles") as exc:
        plan_fleet([str(TRANSIT_DEMO), str(TRANSIT_DEMO)], ids)
    assert says in str(exc.value)


def test_a_bad_scenario_in_a_fleet_is_named(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nseed: [1]\n")
    with pytest.raises(FleetError) as exc:
        plan_fleet([str(TRANSIT_DEMO), str(bad), str(tmp_path / "missing.yaml")])
    assert str(bad) in str(exc.value) and "missing.yaml: cannot read scenario" in str(exc.value)


def test_a_fleet_file_gives_paths_relative_to_itself_ids_and_seeds(tmp_path):
    members = load_fleet_file(str(FLEET / "two_vehicles.yaml"))
    assert [(m.vehicle, m.scenario.name, m.scenario.vehicle.model) for m in members] == [
        ("minerva", "transit_demo", "minerva"),
        ("bluerov2", "fleet_bluerov2_transit", "bluerov2_heavy"),
    ]
    f = tmp_path / "fleet.yaml"
    f.write_text(f"vehicles:\n  - {{scenario: {TRANSIT_DEMO}, seed: 5}}\n  - {{scenario: {TRANSIT_DEMO}}}\n")
    members = load_fleet_file(str(f), seed=9)  # --seed: for the entries that give none
    assert [(m.vehicle, m.scenario.seed) for m in members] == [("minerva", 5), ("minerva-2", 9)]


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("vehicles: []\n", "vehicles: List should have at least 1 item"),
        ("vehicles:\n  - {vehicle: a}\n", "vehicles.0.scenario: Field required"),
        ("vehicles:\n  - {scenario: s.yaml, speed: 2}\n", "vehicles.0.speed: Extra inputs are not permitted"),
        ("vehicles:\n  - {scenario: s.yaml, seed: x}\n", "vehicles.0.seed: Input should be a valid integer"),
        ("vehicles: []\nvehicles: []\n", ":2: not valid YAML: duplicate key 'vehicles' (first at line 1)"),
        ("- scenario: s.yaml\n", "(top level): Input should be a valid dictionary"),
        ("vehicles: [\n", "not valid YAML"),
    ],
)
def test_a_bad_fleet_file_is_refused_naming_the_field(tmp_path, text, says):
    f = tmp_path / "fleet.yaml"
    f.write_text(text)
    with pytest.raises(FleetError) as exc:
        load_fleet_file(str(f))
    assert str(f) in str(exc.value) and says in str(exc.value), str(exc.value)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        ([str(TRANSIT_DEMO), str(TRANSIT_DEMO), "--vehicles", "minerva"], "names 1 vehicle id for 2 scenarios"),
        ([str(TRANSIT_DEMO), str(TRANSIT_DEMO), "--vehicles", "x,x"], "'x' given more than once"),
        ([str(TRANSIT_DEMO), str(TRANSIT_DEMO), "--vehicle", "x"], "--vehicle is one vehicle's id"),
        ([str(TRANSIT_DEMO), str(TRANSIT_DEMO), "--gui"], "--gui is not supported for a fleet"),
        (["--fleet", str(FLEET / "two_vehicles.yaml"), str(TRANSIT_DEMO)], "give no SCENARIO and no --vehicles"),
        (["--fleet", "/nonexistent/fleet.yaml"], "/nonexistent/fleet.yaml: cannot read the fleet file"),
        ([], "rov run needs a SCENARIO"),
    ],
)
def test_the_cli_refuses_a_bad_fleet_with_exit_2_before_anything_starts(tmp_path, args, says):
    p = rov("run", *args, "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and says in p.stderr, p.stderr
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ the cross-vehicle check


def _clean() -> tuple[list[str], dict[str, int], dict[str, dict[str, int]], set[str]]:
    ids = ["a", "b"]
    recorded = {f"rov/{v}/{t}": 10 for v in ids for t in ("verdandi/clock", "njord/nav")}
    published = {v: {f"rov/{v}/{t}": 10 for t in ("verdandi/clock", "njord/nav")} for v in ids}
    tokens = {f"rov/{v}/{s}/alive" for v in ids for s in SERVICES}
    return ids, recorded, published, tokens


def test_a_clean_fleet_has_no_cross_vehicle_messages():
    ids, recorded, published, tokens = _clean()
    c = cross_vehicle_check(ids, recorded, published, tokens, {"a": 0, "b": 0})
    assert c["cross_vehicle_messages"] == 0 and c["tokens_ok"]
    assert c["keys_per_vehicle"] == {"a": {"keys": 2, "samples": 20}, "b": {"keys": 2, "samples": 20}}


def test_each_kind_of_crossing_is_counted():
    ids, recorded, published, tokens = _clean()
    recorded["rov/c/verdandi/clock"] = 3  # a vehicle not in the fleet
    recorded["rov/b/njord/nav"] = 14  # 4 more than b's Njord published: someone else's
    published["a"]["rov/b/frigg/setpoint"] = 2  # a's service published under b's prefix
    c = cross_vehicle_check(ids, recorded, published, tokens, {"a": 5, "b": 0})  # a refused 5 strays
    assert c["foreign_samples"] == {"rov/c/verdandi/clock": 3}
    assert c["extra_samples"] == {"rov/b/njord/nav": 4}
    assert c["misplaced_samples"] == {"a: rov/b/frigg/setpoint": 2}
    assert c["refused"] == {"a": 5}
    assert c["cross_vehicle_messages"] == 3 + 4 + 2 + 5


def test_a_restarted_service_is_not_judged_on_extra_samples():
    ids, recorded, published, tokens = _clean()
    recorded["rov/b/njord/nav"] = 14  # a killed Njord never reported its first instance's samples
    c = cross_vehicle_check(ids, recorded, published, tokens, {}, {"b": {"njord"}})
    assert c["cross_vehicle_messages"] == 0


def test_liveliness_tokens_must_be_each_vehicles_four_and_none_foreign():
    ids, recorded, published, tokens = _clean()
    c = cross_vehicle_check(ids, recorded, published, tokens | {"rov/c/njord/alive"}, {})
    assert not c["tokens_ok"] and c["foreign_tokens"] == ["rov/c/njord/alive"]
    c = cross_vehicle_check(ids, recorded, published, tokens - {"rov/b/vslam/alive"}, {})
    assert not c["tokens_ok"] and c["tokens"]["b"] == ["frigg", "njord", "verdandi"]


# ------------------------------------------------------------------ a real two-vehicle run


@pytest.mark.integration
def test_two_vehicles_complete_with_no_cross_vehicle_messages(tmp_path, transit_demo_check: CheckedRun):
    """Minerva on transit_demo and a BlueROV2 Heavy beside it, on one router (~100 s on 2 cores). Minerva's
    summary equals its run alone (the session's transit_demo check: same scenario, seed and vehicle id)."""
    out = tmp_path / "fleet"
    p = rov("run", "--fleet", str(FLEET / "two_vehicles.yaml"), "--out", str(out), timeout=900)
    fleet = json.loads((out / "summary.json").read_text())
    assert p.returncode == 0 and fleet["exit_code"] == 0 and fleet["completed"], p.stdout[-3000:] + p.stderr
    assert list(fleet["vehicles"]) == ["minerva", "bluerov2"]
    assert all(v["completed"] and v["recording_all_match"] and v["expectations_passed"]
               for v in fleet["vehicles"].values()), fleet["vehicles"]  # fmt: skip
    cross = fleet["cross_vehicle"]
    assert fleet["cross_vehicle_messages"] == 0 and cross["tokens_ok"], cross
    assert cross["tokens"] == {v: sorted(SERVICES) for v in ("minerva", "bluerov2")}

    # the log itself: every channel is one of the two vehicles' keys, and both vehicles' keys are there
    with open(out / "mission.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic for c in summary.channels.values()}
    counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
    assert all(t.startswith(("rov/minerva/", "rov/bluerov2/")) for t in topics), topics
    for v in ("minerva", "bluerov2"):
        mine = {t for t in topics if t.startswith(f"rov/{v}/")}
        assert {t.split("/")[2] for t in mine} == set(SERVICES)
        assert cross["keys_per_vehicle"][v] == {"keys": len(mine), "samples": sum(counts[t] for t in mine)}

    solo = copy.deepcopy(transit_demo_check.summary)
    mine = json.loads((out / "minerva" / "summary.json").read_text())
    assert mine["recording"].pop("path") == "../mission.mcap" and solo["recording"].pop("path") == "mission.mcap"
    for f in WALL_CLOCK_FIELDS:
        solo.pop(f), mine.pop(f)
    assert mine == solo
    blue = json.loads((out / "bluerov2" / "summary.json").read_text())
    assert blue["scenario"] == "fleet_bluerov2_transit" and blue["recording"]["all_match"]
    assert set(blue["messages"]) == {k.replace("rov/minerva/", "rov/bluerov2/") for k in mine["messages"]}

    for name in ("trajectory_ne.png", "trajectory_3d.png", "report.md"):
        assert (out / name).stat().st_size > 0
    for v in ("minerva", "bluerov2"):
        for name in ("trajectory_ne.png", "trajectory_3d.png", "states.png", "report.md"):
            assert (out / v / name).stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "cross-vehicle messages: **0**" in report
    assert "| minerva | transit_demo | 1 | completed" in report
    assert "| bluerov2 | fleet_bluerov2_transit | 2 | completed" in report
