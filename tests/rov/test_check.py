"""`rov check` through a real router on transit_demo (the session's shared run): expectations judged, the log
lossless (published = recorded on every topic) and carrying the Foxglove channels, figures and report
written; a copy that misses its expectations fails; and the verdict logic (several scenarios, exit codes) on
its own."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from mcap.reader import make_reader

import rov.runner as runner
from rov.foxglove import CHANNELS
from rov.recorder import read_log
from tests.conftest import ROOT, TRANSIT_DEMO, CheckedRun


def rov(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rov.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout
    )


@pytest.mark.integration
def test_rov_check_passes_transit_demo(transit_demo_check: CheckedRun):
    p, d, s = transit_demo_check
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"PASS {TRANSIT_DEMO}" in p.stdout
    assert s["completed"] and s["expectations"] and all(r["passed"] for r in s["expectations"])
    names = [r["name"] for r in s["expectations"]]
    assert names[:2] == ["completed", "end_state"] and "final_position_error_m" in names
    rec = s["recording"]
    assert rec["all_match"] is True and rec["services_reported"] == ["frigg", "njord", "verdandi", "vslam"]
    for topic, t in rec["topics"].items():
        assert t["published"] == t["recorded"] > 0, topic
    assert rec["samples"] == sum(t["recorded"] for t in rec["topics"].values())
    assert rec["topics"]["rov/minerva/verdandi/clock"]["recorded"] == s["messages"]["rov/minerva/verdandi/clock"]
    assert not any(k.startswith("/") for k in rec["topics"])  # the Foxglove channels are not samples
    assert (d / "mission.mcap").stat().st_size > 10_000
    # the log opens in Foxglove as it is: the recorder wrote its channels live, one per truth step
    derived: dict[str, list[bytes]] = {}
    with open(d / "mission.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.metadata.get("derived") == "foxglove":
                assert schema.name == CHANNELS[channel.topic] and channel.message_encoding == "json"
                derived.setdefault(channel.topic, []).append(message.data)
    truth = rec["topics"]["rov/minerva/verdandi/truth"]["recorded"]
    assert len(derived["/tf"]) == len(derived["/rov/pose"]) == truth
    ((_, _, first), *_) = read_log(d / "mission.mcap", {"verdandi/truth"})
    pose0 = json.loads(derived["/rov/pose"][0])["pose"]["position"]
    assert pose0 == pytest.approx({"x": 0.0, "y": 0.0, "z": -first["depth"]}, abs=0.05)  # world: from the start
    assert json.loads(derived["/tf"][0])["child_frame_id"] == "rov"
    scene = json.loads(derived["/scene"][0])
    assert {"end", "operation_site", "vessel"} <= {e["id"] for e in scene["entities"]}
    for f in ("trajectory_ne.png", "trajectory_3d.png", "states.png"):
        assert (d / f).read_bytes()[:4] == b"\x89PNG", f
    report = (d / "report.md").read_text()
    assert "## Action timeline" in report and "| Transit | deliberative |" in report


@pytest.mark.integration
def test_rov_check_fails_a_copy_that_misses_its_expectations(tmp_path):
    failing = tmp_path / "transit_strict.yaml"
    failing.write_text(
        TRANSIT_DEMO.read_text()
        .replace("name: transit_demo", "name: transit_strict")
        .replace("final_position_error_m: {le: 1.0}", "final_position_error_m: {lt: 0.0001}")
        .replace("limits: {sim_time_s: 1200}", "limits: {sim_time_s: 30}")  # it fails anyway: no need to finish
    )
    p = rov("check", str(failing), "--out-root", str(tmp_path / "runs"))
    assert p.returncode == 1, p.stdout + p.stderr
    assert f"FAIL {failing}" in p.stdout
    strict = json.loads((tmp_path / "runs" / "transit_strict" / "summary.json").read_text())
    bad = {r["name"]: r for r in strict["expectations"] if not r["passed"]}
    assert {"completed", "end_state", "final_position_error_m"} <= set(bad), bad  # timed out after 30 s
    assert bad["final_position_error_m"]["expected"] == {"lt": 0.0001}
    assert strict["end_state"] == "timed_out"


def test_rov_check_bad_expectation_is_bad_input_before_any_run(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(TRANSIT_DEMO.read_text().replace("  collisions: 0", "  colisions: 0"))
    p = rov("check", str(TRANSIT_DEMO), str(bad), "--out-root", str(tmp_path / "runs"), timeout=60)
    assert p.returncode == 2
    assert "expect.colisions: unknown expectation 'colisions'" in p.stderr
    assert not (tmp_path / "runs").exists()


def test_verdicts(monkeypatch, tmp_path, capsys):
    results = {
        "pass.yaml": (0, {"expectations": [{"name": "completed", "passed": True}]}),
        "none.yaml": (0, {"expectations": []}),
        "fail.yaml": (1, {"expectations": [{"name": "collisions", "passed": False}]}),
        "crash.yaml": (1, None),
    }
    monkeypatch.setattr(runner, "load_scenario", lambda *_a: None)
    monkeypatch.setattr(runner, "run_mission", lambda p, *_a, **_k: results[p])
    assert runner.check_scenarios(["pass.yaml", "none.yaml"], str(tmp_path)) == 0
    assert "warning: no expect: block" in capsys.readouterr().out
    assert runner.check_scenarios(["pass.yaml", "fail.yaml"], str(tmp_path)) == 1
    assert "FAIL fail.yaml  (1 of 1: collisions)" in capsys.readouterr().out
    assert runner.check_scenarios(["crash.yaml"], str(tmp_path)) == 1
