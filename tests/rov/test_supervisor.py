"""`rov run`'s process supervisor with real child processes (plain shells, no zenoh): on-failure restarts
with bounded retries, a clear give-up, scripted kills, hangs (SIGSTOP/SIGCONT) and their records."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from common.scenario import parse_event
from rov.faults import FaultPlan, RestartPolicy
from rov.supervisor import ROUTER, Supervisor

SLEEP = ["/bin/sh", "-c", "exec sleep 60"]


def make(tmp_path: Path, retries: int, events: list[dict[str, Any]] = ()) -> tuple[Supervisor, list[dict]]:  # type: ignore[assignment]
    notes: list[dict[str, Any]] = []
    plan = FaultPlan.from_events([parse_event(e) for e in events])
    sup = Supervisor(tmp_path, RestartPolicy(retries, base_s=0.05, cap_s=0.1), plan, notes.append,
                     lambda *_a: None, time.monotonic())  # fmt: skip
    return sup, notes


def poll_until(sup: Supervisor, cond: Any, timeout_s: float = 20.0) -> str | None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        why = sup.poll()
        if why or cond():
            return why
        time.sleep(0.02)
    raise AssertionError("timed out")


def state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def kinds(notes: list[dict[str, Any]], service: str) -> list[str]:
    return [n["kind"] for n in notes if n["service"] == service]


def test_a_service_that_keeps_crashing_is_restarted_up_to_the_retries_then_given_up(tmp_path):
    sup, notes = make(tmp_path, retries=2)
    sup.start("njord", ["/bin/sh", "-c", "echo started; exit 1"])
    try:
        why = poll_until(sup, lambda: False)
        assert why is not None and "njord keeps failing: exit 1 after 2 restarts" in why and "gave up" in why
        assert "faults.restart_retries 2" in why
        assert kinds(notes, "njord") == ["exit", "restart", "exit", "restart", "exit", "gave_up"]
        assert [n["attempt"] for n in notes if n["kind"] == "restart"] == [1, 2]
        assert (tmp_path / "njord.log").read_text().count("started") == 3  # one log, appended to
        assert sup.restarted() == {"njord": 3}
    finally:
        sup.stop()


def test_bad_input_is_not_retried(tmp_path):
    sup, notes = make(tmp_path, retries=3)
    sup.start("vslam", ["/bin/sh", "-c", "exit 2"])
    try:
        why = poll_until(sup, lambda: False)
        assert why == "vslam exited with code 2 (bad input); not restarted"
        assert kinds(notes, "vslam") == ["exit", "gave_up"]
    finally:
        sup.stop()


def test_a_sigkilled_service_is_restarted_with_the_same_arguments(tmp_path):
    sup, notes = make(tmp_path, retries=1)
    sup.start("frigg", ["/bin/sh", "-c", "echo args $0 $1; exec sleep 60", "a", "b"])
    try:
        first = sup.managed["frigg"].proc.popen
        poll_until(sup, lambda: "args a b" in (tmp_path / "frigg.log").read_text(), 10)
        first.kill()
        poll_until(sup, lambda: sup.managed["frigg"].proc.popen is not first and not sup.managed["frigg"].down)
        assert kinds(notes, "frigg") == ["exit", "restart"]
        assert notes[0]["returncode"] == -9 and notes[0]["scripted"] is False
        poll_until(sup, lambda: (tmp_path / "frigg.log").read_text().count("args a b") == 2, 10)
        assert sup.managed["frigg"].proc.popen.poll() is None
    finally:
        sup.stop()


def test_scripted_kill_restarts_after_its_delay_without_using_a_retry(tmp_path):
    sup, notes = make(tmp_path, retries=0, events=[
        {"at_s": 2.0, "event": "kill_service", "service": "njord", "restart_after_s": 0.3},
    ])  # fmt: skip
    sup.start("njord", SLEEP)
    try:
        first = sup.managed["njord"].proc.popen
        sup.on_clock(1.9)
        assert first.poll() is None and notes == []
        sup.on_clock(2.0)
        t_kill = time.monotonic()
        assert first.wait(5) == -9
        poll_until(sup, lambda: not sup.managed["njord"].down and sup.managed["njord"].proc.popen is not first)
        assert time.monotonic() - t_kill >= 0.3
        assert kinds(notes, "njord") == ["kill_service", "exit", "restart"]
        assert notes[0]["t_s"] == 2.0 and notes[0]["at_s"] == 2.0 and notes[0]["restart_after_s"] == 0.3
        assert notes[1]["scripted"] is True and notes[2]["scripted"] is True
        assert sup.managed["njord"].restarts == 0  # retries 0, yet restarted: scripted restarts are not retries
    finally:
        sup.stop()


def test_scripted_kill_without_delay_follows_the_policy(tmp_path):
    sup, _ = make(tmp_path, retries=0, events=[{"at_s": 1.0, "event": "kill_service", "service": "vslam"}])
    sup.start("vslam", SLEEP)
    try:
        sup.on_clock(1.0)
        why = poll_until(sup, lambda: False)
        assert why is not None and "vslam keeps failing: killed by SIGKILL after 0 restarts" in why
    finally:
        sup.stop()


def test_hang_stops_the_process_for_its_duration_then_continues_it(tmp_path):
    sup, notes = make(tmp_path, retries=0, events=[
        {"at_s": 1.0, "event": "hang_service", "service": "frigg", "duration_s": 0.5},
    ])  # fmt: skip
    sup.start("frigg", SLEEP)
    try:
        pid = sup.managed["frigg"].proc.popen.pid
        sup.on_clock(1.05)
        t0 = time.monotonic()
        while state(pid) != "T" and time.monotonic() - t0 < 0.3:  # the signal takes a moment to land
            time.sleep(0.01)
        assert state(pid) == "T"
        poll_until(sup, lambda: "resumed" in kinds(notes, "frigg"), 10)
        assert time.monotonic() - t0 >= 0.45
        assert state(pid) in ("S", "R")
        assert kinds(notes, "frigg") == ["hang_service", "resumed"]
        assert notes[1]["wall_s"] - notes[0]["wall_s"] == pytest.approx(0.5, abs=0.25)
    finally:
        sup.stop()


def test_router_restart_without_an_embedded_router_is_skipped_and_said(tmp_path):
    sup, notes = make(tmp_path, retries=0, events=[{"at_s": 0.5, "event": "router_restart", "down_s": 1}])
    sup.on_clock(0.5)
    assert [(n["kind"], n["service"]) for n in notes] == [("skipped", ROUTER)]
    assert "no embedded router" in notes[0]["message"]


#: a stand-in router: says when it was told to listen (SIGUSR1, as `rov router --standby` waits for)
ROUTER_SH = ["/bin/sh", "-c", "trap 'echo listening' USR1; echo started; while true; do sleep 0.02; done"]


def test_router_restart_brings_a_standby_router_back_after_down_s(tmp_path):
    sup, notes = make(tmp_path, retries=0, events=[{"at_s": 0.5, "event": "router_restart", "down_s": 0.4}])
    sup.start(ROUTER, ROUTER_SH)
    try:
        first = sup.managed[ROUTER].proc.popen
        standby = sup.managed[ROUTER].standby
        assert standby is not None and standby.popen.args[-1] == "--standby"  # started with the router
        poll_until(sup, lambda: (tmp_path / "router.log").read_text().count("started") == 2, 10)
        sup.on_clock(0.6)
        t0 = time.monotonic()
        poll_until(sup, lambda: sup.managed[ROUTER].proc.popen is standby.popen and not sup.managed[ROUTER].down)
        assert time.monotonic() - t0 >= 0.35 and first.poll() == -9
        poll_until(sup, lambda: "listening" in (tmp_path / "router.log").read_text(), 10)
        assert kinds(notes, ROUTER) == ["router_restart", "exit", "restart"]
        assert "the standby router" in notes[2]["message"]
        assert sup.managed[ROUTER].standby is None  # no router_restart left: no new standby
    finally:
        sup.stop()


def test_verdandi_ending_without_its_final_clock_ends_the_run_and_is_not_restarted(tmp_path, monkeypatch):
    monkeypatch.setattr("rov.supervisor.END_GRACE_S", 0.2)
    sup, notes = make(tmp_path, retries=3)
    sup.start("verdandi", ["/bin/sh", "-c", "exit 1"])
    try:
        why = poll_until(sup, lambda: False)
        assert why == "verdandi (exit 1) ended the run, but its final clock never arrived"
        assert kinds(notes, "verdandi") == ["exit"] and not sup.gave_up
    finally:
        sup.stop()


def test_verdandis_normal_end_is_not_restarted_and_nothing_restarts_after_stop(tmp_path):
    sup, notes = make(tmp_path, retries=3)
    sup.start("verdandi", ["/bin/sh", "-c", "exit 0"])
    sup.managed["verdandi"].proc.popen.wait(5)
    for _ in range(10):
        assert sup.poll() is None
        time.sleep(0.02)
    assert notes == [] and not sup.managed["verdandi"].down  # waiting for the final clock (END_GRACE_S)
    sup.start("njord", ["/bin/sh", "-c", "exit 1"])
    sup.stop()
    assert sup.poll() is None and kinds(notes, "njord") == []
