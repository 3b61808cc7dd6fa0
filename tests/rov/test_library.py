"""The scenario library (issue 7): every experiment in scenarios/ runs through a real router in lockstep
and meets its own expect: block; its log is lossless and its figures are real images. A new scenario file
is covered by adding it to the directory."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.scenario import load_scenario
from tests.conftest import ROOT, TRANSIT_DEMO, rov_check

#: fault scenarios (issue 13) whose promise is not implemented yet by the services they exercise: they load
#: and state their expectations (checked below) but are not run until their parts land
PENDING: dict[str, str] = {}  # name -> what it waits for; all five fault scenarios pass (issue 13)
ALL = sorted(p for p in (ROOT / "scenarios").glob("*.yaml") if not p.name.startswith("_"))
LIBRARY = [p for p in ALL if p.stem not in PENDING]


def test_every_library_scenario_states_its_expectations():
    assert LIBRARY, "no scenarios"
    assert set(PENDING) <= {p.stem for p in ALL}, "a pending scenario that does not exist"
    for p in ALL:
        assert load_scenario(p).expect is not None, f"{p.name} has no expect: block"


@pytest.mark.integration
@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.stem)
def test_library_scenario_meets_its_expectations(path: Path, tmp_path: Path, request: pytest.FixtureRequest):
    # transit_demo's run is the session's shared one (tests/conftest.py), judged here like any other
    run = request.getfixturevalue("transit_demo_check") if path == TRANSIT_DEMO else rov_check(path, tmp_path / "runs")
    p, d, s = run
    failed = [r for r in s["expectations"] if not r["passed"]]
    assert p.returncode == 0 and not failed, f"{failed}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    rec = s["recording"]
    if rec.get("router_down"):  # what was published while the router was down is lost, never more
        assert all(t["recorded"] <= (t["published"] or 0) or t["match"] for t in rec["topics"].values()), rec
    else:
        assert rec["all_match"] is True, rec
    for f in ("trajectory_ne.png", "trajectory_3d.png", "states.png"):
        assert (d / f).read_bytes()[:4] == b"\x89PNG", f
    assert (d / "report.md").read_text().startswith("# Run report")
