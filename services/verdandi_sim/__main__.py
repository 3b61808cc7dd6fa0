"""Verdandi service: owns the clock, integrates the vehicle, publishes sensors, ground truth and ticks.

Lockstep (default): after publishing step k it waits until Njord, Frigg and the obstacle feed have
acknowledged step k, then integrates to k+1 under Njord's step-k thruster command. Real time
(``--realtime F``): ticks at F times wall-clock rate and never waits; a late command leaves the last
one in force, but only for ``faults.esc_timeout_s`` of vehicle time: then the ESC watchdog (esc.py) trips
and the vehicle's own failsafe (failsafe.py, ``faults.command_loss``) brakes it to rest and stops the
rotors, as a vehicle does when its command stream stops. The physics is sim.py; this
declares what the service consumes, produces and serves, and common.service_runner runs it (the variant
that owns the clock).
"""

from __future__ import annotations

import argparse
import sys
import time

from common.alarms import AlarmEdge, AlarmLatch, Fault, alarm_data, alarm_key
from common.codec import DecodeError, parse_json
from common.events import TIME_TOLERANCE_S
from common.mathutil import ned_to_body
from common.messages import (
    FRIGG,
    INJECT_KEY,
    LOCKSTEP_PEERS,
    NJORD,
    VERDANDI,
    Ack,
    BatteryState,
    GroundTruth,
    InjectReply,
    MissionStatus,
    Sensors,
    TargetDetection,
    TetherTension,
    ThrusterCommand,
)
from common.scenario import PROCESS_EVENTS, CommandLoss, Scenario, ScenarioError, parse_event
from common.service import ClockOwner, Context, Input, Outbox, Output, Query, StepInputs
from common.service_runner import parser as service_parser
from common.service_runner import run
from common.session import SCENARIO_KEY
from common.vehicle import load_vehicle
from services.verdandi_sim.esc import EscWatchdog
from services.verdandi_sim.failsafe import BrakeFailsafe
from services.verdandi_sim.sim import Simulator


def parse_injection(payload: bytes | None) -> tuple[object | None, InjectReply]:
    """An injection query's payload (one event as JSON) -> (event, reply); never raises."""
    if not payload:
        return None, InjectReply(accepted=False, error="empty query: send one event as JSON, e.g. "
                                 '{"event": "cable_snag", "duration_s": 30}')  # fmt: skip
    try:
        data = parse_json(payload, "inject")
    except DecodeError as exc:
        return None, InjectReply(accepted=False, error=f"payload is not JSON: {exc.reason}")
    try:
        spec = parse_event(data)
    except ScenarioError as exc:
        return None, InjectReply(accepted=False, error=str(exc))
    if spec.event in PROCESS_EVENTS:
        return None, InjectReply(accepted=False, error=f"{spec.event} is a process fault: `rov run` applies it from "
                                 "the scenario's events; Verdandi cannot inject it")  # fmt: skip
    return spec, InjectReply(accepted=True, event=spec.event)


class Verdandi(ClockOwner):
    NAME = VERDANDI
    DESCRIPTION = "the simulator: owns the clock; dynamics, thrusters, sensors, detections, tether, battery, faults"
    INPUTS = (
        *(Input(f"ack/{s}", Ack, service=s, wait=True) for s in LOCKSTEP_PEERS),
        Input("thrusters", ThrusterCommand, announced_by=f"ack/{NJORD}"),
        Input("status", MissionStatus, announced_by=f"ack/{FRIGG}"),
    )
    OUTPUTS = (
        Output(Sensors),
        Output(GroundTruth),
        Output(TetherTension),
        Output(BatteryState),
        Output(TargetDetection),
    )
    QUERIES = (
        Query(INJECT_KEY, InjectReply, "answer_inject", "refuse_inject", "one scenario event as JSON"),
        Query(SCENARIO_KEY, Scenario, "answer_scenario", "refuse_scenario", "nothing"),
    )

    def __init__(self, scenario: Scenario, args: argparse.Namespace, ctx: Context) -> None:
        super().__init__(scenario, args, ctx)
        self.sim = Simulator(scenario, load_vehicle(scenario.vehicle.model))  # the scenario validated that it loads
        self.rpm = (0.0,) * self.sim.params.n_thrusters
        self.esc = EscWatchdog(scenario.faults.esc_timeout_s, self.sim.dt)
        brakes = scenario.faults.command_loss is CommandLoss.BRAKE
        self.brake = BrakeFailsafe.for_vehicle(self.sim.vehicle) if brakes else None
        self.alarms = AlarmLatch()
        self.wall_clock = time.monotonic  # the ESC watchdog's second opinion in real time (tests replace it)

    @property
    def step_index(self) -> int:
        return self.sim.step_index

    @property
    def t(self) -> float:
        return self.sim.t

    @property
    def dt(self) -> float:
        return self.sim.dt

    # ------------------------------------------------------------------ queries
    def answer_inject(self, payload: bytes | None) -> InjectReply:
        """Run-time fault injection: validate, queue for the next step boundary, answer at once."""
        spec, reply = parse_injection(payload)
        if spec is not None:
            self.sim.inject(spec)  # type: ignore[arg-type]
            reply.queued_at_step = self.sim.step_index
            self.ctx.log.info("injection queued at step %d: %s", self.sim.step_index, reply.event)
        else:
            self.ctx.log.warning("injection rejected: %s", reply.error)
        return reply

    def refuse_inject(self, message: str) -> InjectReply:
        return InjectReply(accepted=False, error=message)

    def answer_scenario(self, _payload: bytes | None) -> Scenario:
        """The scenario, so services on other hosts need no copy of the file."""
        return self.scenario

    def refuse_scenario(self, message: str) -> InjectReply:
        return InjectReply(accepted=False, error=message)

    # ------------------------------------------------------------------ the loop's two halves
    def started(self) -> None:
        lockstep = self.args.realtime is None
        mode = "lockstep" if lockstep else f"real time x{self.args.realtime}"
        self.ctx.log.info("all services up; %s, %d physics steps per %.3f s step", mode, self.sim.substeps, self.dt)
        self.ctx.event("started", self.scenario.name, lockstep=lockstep)

    def publish_step(self, out: Outbox) -> None:
        o = self.sim.outputs()
        self._flush_log()
        for msg in (o.sensors, o.truth, o.tether, o.battery, *o.detections):
            out.publish(msg)

    def advance(self, x: StepInputs) -> str:
        cmd, status = x.get("thrusters"), x.get("status")
        wall = None if x.clock.lockstep else self.wall_clock() * self.args.realtime  # vehicle-time scale
        self._drive(x.k, x.clock.t_s, cmd, wall)
        if status is not None and status.end_state is not None:
            return f"mission {status.end_state}: {status.reason}".rstrip(": ")
        limit = self.scenario.limits.sim_time_s
        if x.clock.t_s + TIME_TOLERANCE_S >= limit:
            return f"time limit {limit:.0f} s"
        contacts = self.sim.advance(self.rpm)
        self._flush_log()
        for c in contacts:
            what = f"obstacle {c.obstacle_id}" if c.what == "obstacle" else "seabed"
            self.ctx.log.warning("collision with %s at t=%.1f s", what, self.sim.t)
            self.ctx.event("collision", f"hit {what}", t_s=self.sim.t, step=self.sim.step_index, what=c.what,
                           obstacle_id=c.obstacle_id, north=c.north, east=c.east, depth=c.depth)  # fmt: skip
        return ""

    def _drive(self, k: int, t: float, cmd: ThrusterCommand | None, wall_s: float | None = None) -> None:
        """Set the rpm the ESCs run at this step: the newest command if it is fresh and well formed; the one
        in force while the stream is only late; zero rpm once it has been silent for the ESC timeout (the
        watchdog, with one alarm when it trips and one when fresh commands return)."""
        expanded = None
        if cmd is not None:
            expanded = self.sim.command(cmd.rpm)
            if expanded is None:
                self.ctx.log.warning("thruster command with %d channels ignored (vehicle has %d thrusters, %d "
                                     "channels)", len(cmd.rpm), len(self.rpm),
                                     len(self.sim.params.channels) or len(self.rpm))  # fmt: skip
        verdict = self.esc.update(k, cmd.step if cmd is not None and expanded is not None else None, wall_s)
        if verdict.apply and expanded is not None:
            self.rpm = expanded
            if self.brake is not None:
                self.brake.reset()
        elif verdict.tripped:
            self.rpm = self._failsafe_rpm(t)
        if not verdict.tripped and not self.alarms.active:
            return  # no alarm raised, none to clear: the latch's answer would be no change (skip the message)
        action = "thrusters at zero rpm" if self.brake is None else "braking to rest, then zero rpm"
        code = alarm_key(Fault.ESC_WATCHDOG) if verdict.tripped else ""
        message = f"no fresh thruster command for {self.esc.timeout_s:g} s: {action}"
        for ch in self.alarms.set(code, message):
            raised = ch.edge is AlarmEdge.RAISED
            if raised:
                text, data = ch.message, alarm_data(ch, action=action, detected_after_s=verdict.stale_s)
            else:
                text, data = "thruster commands back: ESC watchdog cleared", alarm_data(ch)
            self.ctx.event(ch.edge.value, text, t_s=t, step=k, **data)
            (self.ctx.log.warning if raised else self.ctx.log.info)("t=%.1f s %s", t, text)

    def _failsafe_rpm(self, t: float) -> tuple[float, ...]:
        """Once the watchdog has tripped: the brake's rpm from the vehicle's own velocity while it brakes,
        zero rpm before and after (or always, with ``command_loss: zero``)."""
        zero = (0.0,) * self.sim.params.n_thrusters
        if self.brake is None:
            return zero
        s = self.sim.state
        cn, ce, cd = self.sim.current.value()
        cu, cv = ned_to_body(cn, ce, s.psi)
        rpm = self.brake.rpm(t, (s.u, s.v, s.w, s.r), (s.u - cu, s.v - cv, s.w - cd))
        return zero if rpm is None else rpm

    def _flush_log(self) -> None:
        for a in self.sim.take_log():
            self.ctx.log.info("t=%.1f s %s: %s", a.t_s, a.kind, a.message)
            self.ctx.event(a.kind, a.message, t_s=a.t_s, step=a.step, **a.data)


def parser() -> argparse.ArgumentParser:
    return service_parser(Verdandi, "python -m services.verdandi_sim")


if __name__ == "__main__":
    sys.exit(run(Verdandi))
