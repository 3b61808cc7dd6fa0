"""The Njord service class without zenoh (issue 13): its step driven by Verdandi's simulator in-process, the
inputs in a real Inbox as the runner fills it. Alarm events (raised once, cleared once, with the common
alarm data), the state on the status topic, the scenario's setpoint timeout, and the runner's hooks."""

from __future__ import annotations

import argparse
import logging
import math
from typing import Any

from common.lockstep import Inbox
from common.messages import Clock, NjordStatus, Setpoint, ThrusterCommand
from common.scenario import FaultSpec, FreezeSensor, Scenario, load_scenario
from common.service import Outbox, StepInputs
from services.njord_control.__main__ import Njord
from services.verdandi_sim.sim import Simulator
from tests.conftest import TRANSIT_DEMO

SC = load_scenario(TRANSIT_DEMO)
S0 = SC.vehicle.start


class Ctx:
    """What the runner gives a service: a log and the events topic (recorded here)."""

    vehicle = "minerva"

    def __init__(self) -> None:
        self.log = logging.getLogger("test-njord")
        self.events: list[dict[str, Any]] = []

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        self.events.append({"kind": kind, "message": message, "t_s": t_s, "step": step, **data})

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        return []

    def alarms(self) -> list[tuple[str, str]]:
        return [(e["kind"], _key(e)) for e in self.events if e["kind"] in ("alarm", "alarm_cleared")]


def _key(e: dict[str, Any]) -> str:
    return f"{e['code']}/{e['subject']}" if e.get("subject") else e["code"]


class Loop:
    """Verdandi's simulator and one Njord, step for step as in lockstep."""

    def __init__(self, sc: Scenario) -> None:
        self.sim = Simulator(sc, _vehicle(sc))
        self.ctx = Ctx()
        self.njord = Njord(sc, argparse.Namespace(turn_first="vehicle"), self.ctx)
        self.inbox = Inbox()
        self.inputs = {i.name: i for i in Njord.all_inputs()}
        self.status: list[NjordStatus] = []
        self.truth: list[Any] = []
        self.k = 0

    def step(self, setpoint: Setpoint | None) -> None:
        o = self.sim.outputs()
        k, t = self.k, o.sensors.t_s
        self.inbox.put("sensors", k, o.sensors)
        if setpoint is not None and k > 0:
            self.inbox.put("setpoint", k - 1, setpoint.model_copy(update={"step": k - 1, "t_s": round(t - 0.1, 9)}))
        sent: list[Any] = []
        clock = Clock(step=k, t_s=t, dt_s=self.sim.dt, lockstep=True)
        self.njord.step(StepInputs(k, clock, self.inbox, self.inputs), Outbox(sent.append))
        cmd = next(m for m in sent if isinstance(m, ThrusterCommand))
        self.status.append(next(m for m in sent if isinstance(m, NjordStatus)))
        self.truth.append(o.truth)
        self.sim.advance(tuple(cmd.rpm))
        self.k += 1


def _vehicle(sc: Scenario) -> Any:
    from common.vehicle import load_vehicle

    return load_vehicle(sc.vehicle.model)


def _hold() -> Setpoint:
    """Frigg's setpoint: 20 m north and 2 m down at 0.3 m/s (still under way when it stops at 20 s)."""
    return Setpoint(step=0, t_s=0.0, action="Descent", north=S0.north + 20, east=S0.east, depth=S0.depth + 2,
                    heading=0.0, surge=0.3, heave=0.2)  # fmt: skip


def test_a_frozen_sensor_and_a_silent_frigg_are_each_one_alarm_with_the_state_on_the_status_topic():
    freeze = FreezeSensor(event="freeze_sensor", sensor="depth", at_s=5.0, duration_s=8.0)
    sc = SC.model_copy(update={"events": [freeze], "faults": FaultSpec(setpoint_timeout_s=2.0)})
    loop = Loop(sc)
    assert loop.njord.ctl.setpoint_timeout_s == 2.0  # from the scenario, not the module's default
    for k in range(300):  # Frigg's setpoints until 20 s, then nothing
        loop.step(_hold() if k < 200 else None)
    assert loop.ctx.alarms() == [
        ("alarm", "sensor_frozen/depth"),
        ("alarm_cleared", "sensor_frozen/depth"),
        ("alarm", "setpoint_timeout"),
    ], loop.ctx.events
    raised, cleared, timeout = (e for e in loop.ctx.events if e["kind"].startswith("alarm"))
    assert raised["code"] == "sensor_frozen" and raised["subject"] == "depth"
    assert raised["action"] == "sensor dropped" and 0.0 < raised["detected_after_s"] <= 1.0
    assert 5.0 < raised["t_s"] <= 6.0 and 13.0 < cleared["t_s"] <= 16.0
    assert cleared["action"] == "sensor back in the fusion"
    # the last setpoint (step 198, used at step 199) is stamped 19.8 s: station keeping exactly 2 s later, once
    assert timeout["t_s"] == 21.8 and timeout["detected_after_s"] == 2.0 and timeout["action"] == "station keeping"
    codes = {round(s.t_s, 1): s.alarm_code for s in loop.status}
    assert codes[5.0] == "" and codes[6.0] == "sensor_frozen/depth" and codes[12.9] == "sensor_frozen/depth"
    assert codes[16.0] == "" and codes[21.7] == "" and codes[21.8] == "setpoint_timeout" and codes[29.9] != ""
    assert all(s.mode == "station_keeping" for s in loop.status if s.t_s >= 21.8)
    at_hold = loop.truth[218]
    assert at_hold.speed > 0.2  # it was under way ...
    drift = [math.dist((t.north, t.east, t.depth), (at_hold.north, at_hold.east, at_hold.depth)) for t in loop.truth]
    assert max(drift[218:]) < 0.5  # ... overshoots the hold by 0.43 m (seen) ...
    assert max(t.speed for t in loop.truth[260:]) < 0.05  # ... and has stopped 4 s after the alarm


def test_a_restarted_verdandi_reinitialises_the_controller_and_other_returns_do_not():
    loop = Loop(SC)
    for _ in range(30):
        loop.step(_hold())
    njord = loop.njord
    assert njord.ctl.observer.x is not None and njord.setpoint is not None
    njord.on_clock_back(False)  # ticks back after a gap: same run, same estimate
    assert njord.ctl.observer.x is not None and njord.setpoint is not None
    njord.on_peer("frigg", False)  # the setpoint timeout is the whole reaction
    assert njord.peers == {"frigg": False} and njord.ctl.mode == "autonomy"
    njord.on_clock_lost()
    old = njord.ctl.observer
    njord.on_clock_back(True)  # a new run: converge on fresh data, forget the old setpoint
    assert njord.ctl.observer is not old and njord.ctl.observer.x is None and njord.setpoint is None
    assert njord.ctl.hold is None and njord.ctl.model is None and njord.ctl.start_t is None
    # the new run starts elsewhere: the estimate converges there, and nothing of the old run is held
    sc = SC.model_copy(update={"vehicle": SC.vehicle.model_copy(update={"start": S0.model_copy(
        update={"north": S0.north + 40.0, "depth": 20.0})})})  # fmt: skip
    loop.sim, loop.k = Simulator(sc, _vehicle(sc)), 0
    loop.inbox = Inbox()
    for _ in range(30):
        loop.step(None)
    nav = njord.ctl.observer.nav(loop.truth[-1].t_s, dict.fromkeys(("north", "east", "depth", "heading",
                                                                    "yaw_rate", "surge", "sway"), True))  # fmt: skip
    assert abs(nav.north - (S0.north + 40.0)) < 0.3 and abs(nav.depth - 20.0) < 0.1
    assert njord.ctl.hold is not None and abs(njord.ctl.hold.north - (S0.north + 40.0)) < 0.3


def test_the_thruster_command_is_the_first_thing_a_step_puts():
    """In real time a step's command is what Verdandi waits for: nothing is encoded and put before it."""
    loop = Loop(SC)
    for k in range(3):
        o = loop.sim.outputs()
        loop.inbox.put("sensors", k, o.sensors)
        sent: list[Any] = []
        clock = Clock(step=k, t_s=o.sensors.t_s, dt_s=loop.sim.dt, lockstep=True)
        out = Outbox(sent.append)
        loop.njord.step(StepInputs(k, clock, loop.inbox, loop.inputs), out)
        assert isinstance(sent[0], ThrusterCommand) and out.published[0] == "thrusters"
        assert {type(m).__name__ for m in sent[1:]} >= {"NjordStatus"}
        loop.sim.advance(tuple(sent[0].rpm))
