"""The ESC watchdog (issue 13, row 1): no fresh thruster command for ``faults.esc_timeout_s`` of vehicle time
means zero rpm and one alarm; fresh commands clear it; a healthy stream (one fresh command per step, as in
lockstep) never trips it; the start-up wait for the first command is no fault."""

from __future__ import annotations

import argparse
import logging
import math
from typing import Any

import pytest
import yaml

from common.lockstep import Inbox
from common.messages import Clock, ThrusterCommand
from common.scenario import Scenario
from common.service import StepInputs
from services.verdandi_sim.__main__ import Verdandi
from services.verdandi_sim.esc import EscWatchdog
from tests.conftest import TRANSIT_DEMO

DT = 0.1
BASE = yaml.safe_load(TRANSIT_DEMO.read_text())
FWD = [0.0, 0.0, 0.0, 800.0, 800.0]


# ---------------------------------------------------------------- the pure watchdog


def test_trips_after_the_timeout_of_stale_commands_and_only_then():
    w = EscWatchdog(0.5, DT)
    assert w.update(10, 10).apply
    verdicts = [w.update(k, 10) for k in range(11, 20)]  # the step-10 command stays the newest
    assert [v.tripped for v in verdicts[:4]] == [False] * 4  # 0.1 .. 0.4 s old: late, still in force
    assert [v.tripped for v in verdicts[4:]] == [True] * 5  # 0.5 s old and more: zero rpm
    assert verdicts[4].stale_s == pytest.approx(0.5)


def test_clears_on_the_next_fresh_command_but_not_on_a_stale_one():
    w = EscWatchdog(0.5, DT)
    w.update(0, 0)
    assert w.update(5, 0).tripped
    assert w.update(30, 20).tripped  # a command 1 s old (sent before a hang) does not revive the thrusters
    v = w.update(31, 30)
    assert v.apply and not v.tripped and not w.tripped


def test_none_and_future_commands_are_not_fresh():
    w = EscWatchdog(0.5, DT)
    w.update(0, 0)
    assert w.update(1, None).hold  # lockstep without this step's command: the last one stays in force ...
    assert w.update(5, None).tripped  # ... for the timeout only
    w2 = EscWatchdog(0.5, DT)
    w2.update(0, 0)
    assert not w2.update(1, 99).apply  # a stray command stamped with a step not yet ticked


def test_start_up_is_not_a_fault():
    w = EscWatchdog(0.5, DT)
    assert all(w.update(k, None).hold for k in range(100))  # waiting for Njord's first command
    assert not w.tripped and w.last_fresh_step is None


def test_never_trips_with_a_fresh_command_every_step():
    w = EscWatchdog(0.5, DT)
    assert all(w.update(k, k).apply for k in range(10_000))
    w = EscWatchdog(0.5, DT)  # real time with a command arriving up to 4 steps late
    assert not any(w.update(k, k - (k % 5)).tripped for k in range(10_000))


def test_timeout_is_vehicle_time_whatever_the_step():
    w = EscWatchdog(0.3, 0.05)
    w.update(0, 0)
    assert not w.update(5, 0).tripped and w.update(6, 0).tripped  # 0.25 s holds, 0.30 s trips


# ---------------------------------------------------------------- in the service


class Ctx:
    """The runner's Context as a recorder: the events the service publishes."""

    vehicle = "minerva"
    log = logging.getLogger("test-verdandi")

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        self.events.append({"kind": kind, "message": message, "t_s": t_s, "step": step, **data})

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        return []


def verdandi(lockstep: bool, **faults: float | str) -> tuple[Verdandi, Ctx]:
    sc = Scenario.model_validate({**BASE, "faults": faults})
    ctx = Ctx()
    args = argparse.Namespace(realtime=None if lockstep else 3.0)
    v = Verdandi(sc, args, ctx)
    v.wall_clock = lambda: v.t / 3.0  # Verdandi keeping real time exactly
    return v, ctx


def run(v: Verdandi, inbox: Inbox, steps: int, lockstep: bool, send: Any) -> list[tuple[float, ...]]:
    """Step the service ``steps`` times; ``send(k)`` says whether Njord's command for step k arrives."""
    inputs = {i.name: i for i in v.all_inputs()}
    rpm = []
    for _ in range(steps):
        k = v.step_index
        v.sim.outputs()
        if send(k):
            inbox.put("thrusters", k, ThrusterCommand(step=k, t_s=v.t, rpm=FWD))
        x = StepInputs(k, Clock(step=k, t_s=v.t, dt_s=v.dt, lockstep=lockstep), inbox, inputs)
        assert v.advance(x) == ""
        rpm.append(v.rpm)
    return rpm


def alarms(ctx: Ctx) -> list[tuple[str, int]]:
    return [(e["kind"], e["step"]) for e in ctx.events if e["kind"] in ("alarm", "alarm_cleared")]


def test_healthy_lockstep_run_never_alarms():
    v, ctx = verdandi(lockstep=True)
    rpm = run(v, Inbox(), 600, True, lambda k: True)
    assert alarms(ctx) == [] and all(r == tuple(FWD) for r in rpm)


def test_real_time_stream_that_stops_trips_once_then_clears_once():
    v, ctx = verdandi(lockstep=False, command_loss="zero")
    inbox = Inbox()
    dead = range(20, 50)  # Njord silent for 3 s of vehicle time (killed, hung, or the router gone)
    rpm = run(v, inbox, 80, False, lambda k: k not in dead)
    assert alarms(ctx) == [("alarm", 24), ("alarm_cleared", 50)]  # last command at step 19: stale from 0.5 s
    assert all(r == tuple(FWD) for r in rpm[:24]) and all(r == (0.0,) * 5 for r in rpm[24:50])
    assert rpm[50] == tuple(FWD)
    raised = next(e for e in ctx.events if e["kind"] == "alarm")
    assert raised["code"] == "esc_watchdog" and raised["action"] == "thrusters at zero rpm"
    assert raised["detected_after_s"] == pytest.approx(0.5)
    # the thrust decays from there (first-order spin-up lag): at zero within a second of vehicle time
    for _ in range(10):
        v.sim.outputs()
        v.sim.advance((0.0,) * 5)
    assert max(abs(f) for f in v.sim.outputs().truth.thrust) < 1.0


def test_configured_timeout_and_no_alarm_before_the_first_command():
    v, ctx = verdandi(lockstep=False, esc_timeout_s=1.0, command_loss="zero")
    rpm = run(v, Inbox(), 60, False, lambda k: 30 <= k < 35)  # Njord starts late, then dies
    assert alarms(ctx) == [("alarm", 44)]  # none for steps 0-29; 1.0 s after the step-34 command
    assert all(r == (0.0,) * 5 for r in rpm[:30]) and rpm[43] == tuple(FWD) and rpm[44] == (0.0,) * 5


def cruise(v: Verdandi, speed: float = 0.3) -> None:
    """Put the vehicle at ``speed`` ahead with its rotors turning (as mid-transit)."""
    v.sim.state = v.sim.state._replace(u=speed)


def travel(v: Verdandi, rpm_log: list[tuple[float, ...]], steps: int) -> float:
    """Step the service with no command at all (Njord dead) and return the distance covered."""
    n0, e0 = v.sim.state.north, v.sim.state.east
    inputs = {i.name: i for i in v.all_inputs()}
    inbox = Inbox()
    for _ in range(steps):
        k = v.step_index
        v.sim.outputs()
        assert v.advance(StepInputs(k, Clock(step=k, t_s=v.t, dt_s=v.dt, lockstep=False), inbox, inputs)) == ""
        rpm_log.append(v.rpm)
    return math.hypot(v.sim.state.north - n0, v.sim.state.east - e0)


def test_brake_failsafe_stops_the_vehicle_within_a_metre_then_zero_rpm():
    """The default (``command_loss: brake``): once tripped, reverse thrust against the vehicle's velocity,
    a bounded share of the maximum, until it is at rest; then the rotors stop. From 0.3 m/s Minerva stops
    within a metre of where the commands stopped; coasting (``zero``) runs on for metres."""
    runs = {}
    for mode in ("brake", "zero"):
        v, ctx = verdandi(lockstep=False, command_loss=mode)
        run(v, Inbox(), 10, False, lambda k: True)  # a healthy stream first: the watchdog is armed
        cruise(v)
        rpm: list[tuple[float, ...]] = []
        runs[mode] = (travel(v, rpm, 300), rpm, v, ctx)  # 30 s with no command
    d_brake, rpm, v, ctx = runs["brake"]
    d_zero = runs["zero"][0]
    assert d_brake < 1.0 < 2.0 < d_zero
    assert any(r[3] < 0 and r[4] < 0 for r in rpm[:20])  # astern on the forward pair while it brakes
    assert rpm[-1] == (0.0,) * 5 and v.sim.state.speed() < 0.05  # then at rest with the rotors stopped
    raised = next(e for e in ctx.events if e["kind"] == "alarm")
    assert raised["action"] == "braking to rest, then zero rpm"


def test_brake_failsafe_hands_back_on_fresh_commands_and_brakes_again_next_time():
    v, _ = verdandi(lockstep=False)
    run(v, Inbox(), 10, False, lambda k: True)
    cruise(v)
    travel(v, [], 100)
    assert v.brake is not None and v.brake.done
    assert run(v, Inbox(), 3, False, lambda k: True)[-1] == tuple(FWD) and not v.brake.done  # Njord back
    cruise(v)
    rpm: list[tuple[float, ...]] = []
    travel(v, rpm, 10)
    assert any(r[3] < 0 for r in rpm)  # the next loss brakes again


def test_real_time_needs_the_wall_clock_to_agree():
    """Verdandi catching up after a stall of its own ticks back to back: the step stamps age although Njord
    had no time to answer. Only a stream silent for the timeout on both clocks trips the watchdog."""
    w = EscWatchdog(0.5, DT)
    w.update(0, 0, wall_s=0.0)
    assert not w.update(8, 0, wall_s=0.3).tripped  # eight steps in 0.3 s (scaled wall): a burst, no verdict yet
    assert w.update(9, 0, wall_s=0.5).tripped  # silent for 0.5 s on both clocks
    assert w.update(10, 10, wall_s=0.55).apply and not w.tripped
    assert not w.update(11, 10, wall_s=5.0).tripped  # a long wall gap alone (Verdandi stalled) is no fault either


def test_real_time_late_command_is_dated_by_its_stamp():
    """A command first seen a step late (it arrived after that step's advance) counts from its stamp on both
    clocks, so the trip still comes 0.5 s after it, not a step later."""
    w = EscWatchdog(0.5, DT)
    wall = lambda k: (k + 1) * DT + 0.003  # noqa: E731 - advance k runs at the end of step k's period, jittered
    assert w.update(10, 9, wall_s=wall(10)).apply  # step 9's command, seen at step 10
    assert not w.update(13, 9, wall_s=wall(13) - 0.006).tripped
    assert w.update(14, 9, wall_s=wall(14) - 0.006).tripped  # 0.5 s after its stamp, jitter or not
