"""`rov run` under process faults (issue 13), for real: a router, the four services as processes, real time.
A service the test SIGKILLs is restarted and the run ends normally; one that keeps dying ends the run with
exit code 4 and says why; the scenario's process events are applied at their sim time."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import ROOT, TRANSIT_DEMO
from tests.rov.test_runner_hardening import alive, children, cmdline, kill_quietly, log_has, wait_for

pytestmark = pytest.mark.integration


def scenario(tmp_path: Path, sim_time_s: float, extra: str = "", events: str = "[]") -> Path:
    """transit_demo ended by its time limit, with ``events`` and extra top-level YAML."""
    text = TRANSIT_DEMO.read_text()
    text = text.replace("limits: {sim_time_s: 1200}", f"limits: {{sim_time_s: {sim_time_s}}}\n{extra}")
    text = text.replace("events: []", f"events: {events}")
    p = tmp_path / "fault_run.yaml"
    p.write_text(text)
    return p


def start_run(path: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "rov.cli", "run", str(path), "--out", str(out), "--no-plot", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def service_pid(run_pid: int, module: str) -> int | None:
    found = [k for k in children(run_pid) if f"-m {module} " in cmdline(k) + " " and alive(k)]
    return found[0] if found else None


def kinds(summary: dict[str, Any], service: str) -> list[str]:
    return [p["kind"] for p in summary["process_faults"] if p["service"] == service]


def finish(p: subprocess.Popen[str], timeout_s: float = 120) -> tuple[int, str, str]:
    try:
        out, err = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise AssertionError(f"rov run did not end\n{out[-2000:]}\n{err[-2000:]}") from None
    return p.returncode, out, err


def test_a_service_killed_during_a_realtime_run_is_restarted_and_the_run_ends_normally(tmp_path):
    out = tmp_path / "run"
    p = start_run(scenario(tmp_path, 90), out, "--realtime", "5")
    kids: list[int] = []
    try:
        wait_for(lambda: log_has(out / "logs" / "verdandi.log", "all services up"), 90, "the services")
        time.sleep(2.0)  # ~10 s of sim time: Launch under way
        first = service_pid(p.pid, "services.njord_control")
        assert first is not None
        kids = [first]
        subprocess.run(["kill", "-KILL", str(first)], check=True)
        wait_for(lambda: service_pid(p.pid, "services.njord_control") not in (None, first), 30, "a new njord")
        njord_log = out / "logs" / "njord.log"
        wait_for(lambda: njord_log.read_text().count("ready: liveliness token") == 2, 60, "the new njord ready")
        assert p.poll() is None, "the run ended before the restarted Njord was up"
        code, stdout, stderr = finish(p)
    finally:
        if p.poll() is None:
            p.kill()
        kill_quietly(kids)
    s = json.loads((out / "summary.json").read_text())
    assert code in (0, 1) and not s["end_reason"].startswith("aborted"), (s["end_reason"], stderr[-2000:])
    assert s["end_reason"].startswith("time limit"), s["end_reason"]
    assert kinds(s, "njord") == ["exit", "restart"]
    exit_, restart = (x for x in s["process_faults"] if x["service"] == "njord")
    assert exit_["returncode"] == -9 and exit_["scripted"] is False and restart["attempt"] == 1
    assert 0.2 <= restart["wall_s"] - exit_["wall_s"] <= 2.0  # the first backoff, 0.25 s
    assert s["restarts"] == {"njord": 1} and s["exit_codes"]["njord"] == 0  # the new one stopped cleanly
    assert "rov run: exit: njord ended: killed by SIGKILL" in stdout and "rov run: restart: njord started" in stdout
    # the restarted Njord is in charge again: it published thrusters for most of the run after its restart
    assert s["recording"]["topics"]["rov/minerva/njord/thrusters"]["partial"] is True


def test_a_service_that_keeps_crashing_ends_the_run_with_exit_4_and_says_why(tmp_path):
    out = tmp_path / "run"
    p = start_run(scenario(tmp_path, 300, "faults: {restart_retries: 1}"), out, "--realtime", "5")
    killed: list[int] = []
    try:
        wait_for(lambda: log_has(out / "logs" / "verdandi.log", "all services up"), 90, "the services")
        for _ in range(2):
            wait_for(lambda: service_pid(p.pid, "services.vslam_obstacles") not in (None, *killed), 30, "vslam")
            pid = service_pid(p.pid, "services.vslam_obstacles")
            assert pid is not None
            subprocess.run(["kill", "-KILL", str(pid)], check=True)
            killed.append(pid)
        code, _stdout, stderr = finish(p)
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
        kill_quietly(killed)
    why = "vslam keeps failing: killed by SIGKILL after 1 restart (faults.restart_retries 1); gave up"
    assert code == 4, (code, stderr[-2000:])
    assert f"error: rov run: {why}" in stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["end_reason"] == f"aborted: {why}" and s["completed"] is False
    assert kinds(s, "vslam") == ["exit", "restart", "exit", "gave_up"]


def test_process_events_are_applied_at_their_sim_time(tmp_path):
    events = (
        "[{at_s: 6, event: hang_service, service: frigg, duration_s: 1.0},"
        " {at_s: 10, event: kill_service, service: vslam, restart_after_s: 0.5},"
        " {at_s: 14, event: router_restart, down_s: 1.0}]"
    )
    out = tmp_path / "run"
    p = start_run(scenario(tmp_path, 26, events=events), out, "--realtime", "5")
    try:
        code, _stdout, stderr = finish(p, 180)
    finally:
        if p.poll() is None:
            p.kill()
    s = json.loads((out / "summary.json").read_text())
    assert code in (0, 1), stderr[-2000:]
    pf = {(x["kind"], x["service"]): x for x in s["process_faults"]}
    applied = (("hang_service", "frigg", 6), ("kill_service", "vslam", 10), ("router_restart", "router", 14))
    for kind, service, at in applied:
        x = pf[(kind, service)]
        assert x["at_s"] == at and at <= x["t_s"] <= at + 0.3, x  # the first tick at or after at_s
    assert pf[("resumed", "frigg")]["wall_s"] - pf[("hang_service", "frigg")]["wall_s"] == pytest.approx(1.0, abs=0.3)
    assert pf[("restart", "vslam")]["wall_s"] - pf[("kill_service", "vslam")]["wall_s"] >= 0.5
    assert pf[("restart", "router")]["wall_s"] - pf[("router_restart", "router")]["wall_s"] >= 1.0
    assert pf[("restart", "vslam")]["scripted"] is True and s["restarts"] == {"router": 1, "vslam": 1}
    # the run went on through the router restart to its time limit: the recorder and Verdandi reconnected
    assert s["end_reason"].startswith("time limit") and s["sim_time_s"] >= 25.9, s["end_reason"]
    assert s["recording"]["router_down"] == 1
