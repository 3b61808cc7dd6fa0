"""The stack split over three hosts behind two linked routers (issue 16, part 2): Linux network namespaces
stand in for the hosts (tests/netns.py), veth pairs for the tether and the shore link.

- subsea: router B (linked to A over the tether), Verdandi and the VSLAM feed (it works on the vehicle's
  camera images, so it belongs with the vehicle);
- vessel: router A, Njord and Frigg (topside, as in the NTNU lab);
- shore: `rov monitor`, a client of the vessel's router over the shore link, writing the run's summary.

transit_demo in lockstep through them must give the summary a one-host `rov check` gives (the session's
shared run), apart from the wall-clock fields and what only `rov run` reports (see ONE_HOST_ONLY).
Where namespaces cannot be made the test is skipped, saying why; with CI set it fails instead.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from rov.monitor import WALL_CLOCK_FIELDS
from tests.conftest import TRANSIT_DEMO, CheckedRun
from tests.netns import NetnsUnavailable, check_available, sites, start_mission

pytestmark = pytest.mark.integration

#: what only `rov run` reports, because it owns the processes: their exit codes and restarts, and the
#: recording check, which waits for every service's final publish counts (sent when the services are
#: stopped, after `rov monitor` has written its summary; the monitor's own recording is checked below)
ONE_HOST_ONLY = ("exit_codes", "restarts", "recording")
#: the services' last words (their step costs and publish counts, two events each) are sent when they are
#: stopped: after the run for Verdandi (--exit-on-finish), so the monitor records them, but only after
#: `rov monitor` has written its summary for the others (`rov run` stops them first and waits for them).
#: Those two kinds are kept out of ``events`` and ``event_counts`` by design; only the topic counts differ.
LAST_WORDS = 2
STOPPED_AFTER_THE_MONITOR = ("njord", "frigg", "vslam")


def comparable(summary: dict[str, Any], last_words_missing: bool = False) -> dict[str, Any]:
    """The summary without the wall-clock fields and what only `rov run` reports; a monitor's event-topic
    counts (``last_words_missing``) are given the last words it could not see."""
    s = copy.deepcopy(summary)
    for f in (*WALL_CLOCK_FIELDS, *ONE_HOST_ONLY):
        s.pop(f, None)
    if last_words_missing:
        for svc in STOPPED_AFTER_THE_MONITOR:
            k = f"rov/minerva/{svc}/events"
            s["messages"][k] = s["messages"].get(k, 0) + LAST_WORDS
    return s


def skip_or_fail(exc: NetnsUnavailable) -> None:
    """Skip, saying why, where namespaces cannot be made, but never in CI (it runs as root): fail there."""
    if os.environ.get("CI"):
        pytest.fail(f"CI is set but network namespaces are unavailable: {exc}")
    pytest.skip(f"network namespaces unavailable: {exc}")


def netns_or_skip() -> None:
    """Before the baseline run is paid for: can this machine make namespaces at all?"""
    try:
        check_available()
    except NetnsUnavailable as exc:
        skip_or_fail(exc)


def tail(path: Path, n: int = 3000) -> str:
    return path.read_text(errors="replace")[-n:] if path.exists() else f"({path} not written)"


def test_transit_demo_over_three_sites_and_two_routers_matches_one_host(
    tmp_path: Path, transit_demo_check: CheckedRun
) -> None:
    netns_or_skip()
    logs, out = tmp_path / "logs", tmp_path / "out"
    logs.mkdir()
    try:
        with sites() as s:
            procs = start_mission(s, TRANSIT_DEMO, logs, out)
            try:
                code = procs["verdandi"].wait(timeout=300)
            except subprocess.TimeoutExpired:
                pytest.fail("verdandi did not finish in 300 s:\n" + tail(logs / "verdandi.log"))
            assert code == 0, tail(logs / "verdandi.log")
            assert procs["monitor_shore"].wait(timeout=60) == 0, tail(logs / "monitor_shore.log")
            for name in ("njord", "frigg", "vslam", "router_vessel", "router_subsea"):
                assert procs[name].poll() is None, f"{name} exited:\n" + tail(logs / f"{name}.log")
            # Verdandi (subsea) saw its peers' tokens come over the tether from the vessel's router
            assert "all services up; lockstep" in (logs / "verdandi.log").read_text()
    except NetnsUnavailable as exc:
        skip_or_fail(exc)
    shore = json.loads((out / "shore" / "summary.json").read_text())

    one = transit_demo_check.summary
    assert transit_demo_check.proc.returncode == 0, one
    assert shore["completed"] and shore["end_state"] == "completed", shore
    for topic in ("verdandi/truth", "njord/thrusters", "frigg/setpoint", "vslam/obstacle"):
        assert shore["messages"].get(f"rov/minerva/{topic}", 0) > 100, shore["messages"]
    rec = shore["recording"]
    assert not any(rec["undecodable"].values()) and rec["lost"] == 0 and not rec["error"], rec
    # Verdandi's counts are in (it reported before exiting): everything it published reached the shore
    assert rec["services_reported"] == ["verdandi"], rec
    verdandi = {k: v for k, v in rec["topics"].items() if k.startswith("rov/minerva/verdandi/")}
    assert len(verdandi) >= 6 and all(v["match"] for v in verdandi.values()), verdandi
    a, b = comparable(shore, last_words_missing=True), comparable(one)
    diff = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    assert not diff, {k: (a.get(k), b.get(k)) for k in diff}
