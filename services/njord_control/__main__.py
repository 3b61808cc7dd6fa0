"""Njord service: each step turns Verdandi's sensors and Frigg's setpoint in force into a navigation
estimate, thruster rpm and a status; modes switch through a zenoh query. The domain logic is
control.py (observer, guidance, PID, allocation); this declares what the service consumes, produces
and serves, and common.service_runner runs it.

Faults (issue 13): a dead or hung Frigg is a setpoint older than ``faults.setpoint_timeout_s``: Njord keeps
station with one alarm. A frozen or jumping sensor is dropped by the observer with one alarm per sensor
(``sensor_frozen/<sensor>``, ``sensor_jump/<sensor>``). Every alarm is an event when raised and when
cleared, never per step; while it lasts it is on the status topic (``alarm_code``, ``alarm``). A restarted
Verdandi (a new run) re-initialises the controller from fresh data."""

from __future__ import annotations

import argparse
import sys
import threading

from common.alarms import AlarmChange, AlarmEdge, AlarmLatch, Fault, alarm_data
from common.messages import (
    FRIGG,
    NJORD,
    NJORD_MODE_KEY,
    Ack,
    ManualCommand,
    Message,
    NavEstimate,
    NjordModeReply,
    NjordStatus,
    Sensors,
    Setpoint,
    ThrusterCommand,
)
from common.service import Context, Input, Outbox, Output, Query, Service, StepInputs
from common.service_runner import run
from common.vehicle import load_vehicle
from services.njord_control.control import Controller, ControlOutput, NjordAlarm, parse_mode_request
from services.njord_control.observer import NavState, ObserverNoise
from services.njord_control.sensor_health import SensorFault

#: What Njord does about each of its alarms (the event's ``action``).
ACTIONS = {
    NjordAlarm.NO_NAV_FIX: "thrusters at zero rpm",
    NjordAlarm.SETPOINT_TIMEOUT: "station keeping",
    NjordAlarm.NON_FINITE_FORCE: "thrusters to neutral",
    NjordAlarm.CONTROL_FAILED: "thrusters at zero rpm",
}


class Njord(Service):
    NAME = NJORD
    DESCRIPTION = "observer, guidance, control and thrust allocation; modes over a query"
    INPUTS = (
        Input("sensors", Sensors, wait=True),
        Input(f"ack/{FRIGG}", Ack, offset=-1, service=FRIGG, wait=True),
        Input("setpoint", Setpoint, offset=-1, announced_by=f"ack/{FRIGG}"),
        Input("manual", ManualCommand, mail=True),
    )
    OUTPUTS = (Output(NavEstimate), Output(ThrusterCommand), Output(NjordStatus))
    QUERIES = (Query(NJORD_MODE_KEY, NjordModeReply, "answer_mode", "refuse_mode", "NjordModeRequest JSON"),)

    @classmethod
    def add_arguments(cls, p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--turn-first",
            choices=("on", "off", "vehicle"),
            default="vehicle",
            help="turn to the course before moving off to a new waypoint (thesis 8.3); default: the vehicle file's",
        )

    def __init__(self, scenario: object, args: argparse.Namespace, ctx: Context) -> None:
        super().__init__(scenario, args, ctx)
        sc = self.scenario
        vehicle = load_vehicle(sc.vehicle.model)  # the scenario validated that it loads
        buoyancy = vehicle.net_buoyancy_n if sc.vehicle.net_buoyancy_n is None else sc.vehicle.net_buoyancy_n
        self.ctl = Controller(
            vehicle,
            buoyancy,
            sc.sim.step_s,
            noise=ObserverNoise.from_sensor_noise(sc.sensors.noise),
            vessel=sc.vessel_at(),
            turn_first={"on": True, "off": False}.get(args.turn_first),
            setpoint_timeout_s=sc.faults.setpoint_timeout_s,
        )
        self.lock = threading.Lock()  # the controller is touched by the step and by the mode queryable
        self.manual: ManualCommand | None = None
        self.setpoint: Setpoint | None = None  # a setpoint stays in force until the next one
        self.mode_shown = ""
        self.alarms = AlarmLatch()
        self.peers: dict[str, bool] = {}  # the runner's view of the other services' presence

    # ------------------------------------------------------------------ runner hooks
    def on_clock_back(self, restarted: bool) -> None:
        """Ticks are back. After a Verdandi restart (a new run, steps from the start again) the old estimate,
        setpoint and hold belong to another vehicle state: start over and converge on the new sensors."""
        if not restarted:
            return
        with self.lock:
            self.ctl.reset()
            self.setpoint = None
            self.manual = None
        self.ctx.log.info("Verdandi restarted: observer and controller re-initialised from fresh data")

    def on_clock_lost(self) -> None:
        """No ticks: nothing to do until they return (the runner raises the alarm; without commands the ESC
        watchdog stops the thrusters)."""

    def on_peer(self, service: str, alive: bool) -> None:
        """A peer came or went. Frigg lost needs nothing more than the setpoint timeout (its setpoints stop
        and age; a hang is the same); the runner raises the peer alarm. Noted for the log and the record."""
        self.peers[service] = alive
        self.ctx.log.info("peer %s %s", service, "back" if alive else "lost")

    # ------------------------------------------------------------------ mail and queries
    def on_mail(self, name: str, msg: Message) -> None:
        if isinstance(msg, ManualCommand):
            self.manual = msg

    def answer_mode(self, payload: bytes | None) -> NjordModeReply:
        """Validate, queue for the next step, answer at once."""
        req, error = parse_mode_request(payload)
        with self.lock:
            if req is not None:
                reply = self.ctl.request_mode(req)
            else:
                reply = NjordModeReply(ok=not error, mode=self.ctl.mode, message=error or f"mode {self.ctl.mode}")
        (self.ctx.log.info if reply.ok else self.ctx.log.warning)("mode query: %s", reply.message)
        return reply

    def refuse_mode(self, message: str) -> NjordModeReply:
        with self.lock:
            return NjordModeReply(ok=False, mode=self.ctl.mode, message=message)

    # ------------------------------------------------------------------ the step
    def step(self, x: StepInputs, out: Outbox) -> None:
        sensors, sp = x.get("sensors"), x.get("setpoint")
        if sensors is None:
            self.ctx.log.warning("step %d: no sensor data", x.k)
            return
        t = x.clock.t_s
        with self.lock:
            if sp is not None:
                self.setpoint = sp
            if self.manual is not None:
                self.ctl.set_manual(self.manual, t)
                self.manual = None
            res = self._control(x.k, sensors)
            rejected = dict(self.ctl.observer.rejected)
        # the command first: in real time it is the one output a step waits for (Verdandi's sensors to
        # thrusters, bench/latency.py), and each put before it adds its encode and put to that path
        out.publish(ThrusterCommand(step=x.k, t_s=t, rpm=res.rpm, saturated=res.saturated, mode=res.mode))
        nav = res.nav
        if nav is not None:
            out.publish(_nav_message(x.k, t, nav))
        active = _active_alarms(res)
        out.publish(
            NjordStatus(
                step=x.k,
                t_s=t,
                mode=res.mode,
                alarm="; ".join(active.values()),
                alarm_code=next(iter(active), ""),
                alarm_codes=list(active),
                dropped_sensors=sorted({f.sensor for f in res.sensor_faults}),
                saturated=res.saturated,
                thruster_saturated=res.thruster_saturated,
                rejected=rejected,
                quality=nav.quality if nav is not None else 0.0,
                pos_std_m=nav.pos_std_m if nav is not None else 0.0,
                waypoint_index=res.waypoint_index,
            )
        )
        self._report(x.k, t, res, active)

    def _control(self, k: int, sensors: Sensors) -> ControlOutput:
        try:
            return self.ctl.step(sensors, self.setpoint)
        except Exception as exc:  # a bug must cost one step's command, not the service
            self.ctx.log.exception("step %d: control failed", k)
            n = self.ctl.alloc.n
            return ControlOutput(None, [0.0] * n, False, [False] * n, self.ctl.mode, f"control failed: {exc}",
                                 alarm_code=NjordAlarm.CONTROL_FAILED)  # fmt: skip

    def _report(self, k: int, t: float, res: ControlOutput, active: dict[str, str]) -> None:
        """Mode changes and alarm edges as events; the ongoing state is on the status topic."""
        if res.mode != self.mode_shown:
            self.ctx.event("mode", f"control mode {res.mode}", t_s=t, step=k, mode=res.mode)
            self.mode_shown = res.mode
        for ch in self.alarms.update(active):
            raised = ch.edge is AlarmEdge.RAISED
            text = ch.message if raised else f"cleared: {ch.message}"
            self.ctx.event(ch.edge.value, text, t_s=t, step=k, **_alarm_event_data(ch, res))
            (self.ctx.log.warning if raised else self.ctx.log.info)("t=%.1f s %s", t, text)


def _active_alarms(res: ControlOutput) -> dict[str, str]:
    """Latch key -> message of every alarm active this step: the control alarm first (it decides what the
    vehicle does), then one per faulty sensor."""
    out = {res.alarm_code.value: res.alarm} if res.alarm_code else {}
    out.update({f.key: f.message for f in res.sensor_faults})
    return out


def _alarm_event_data(ch: AlarmChange, res: ControlOutput) -> dict[str, object]:
    """The alarm event's data (common.alarms.alarm_data): the action and, when raised, the detection time."""
    raised = ch.edge is AlarmEdge.RAISED
    fault: SensorFault | None = next((f for f in res.sensor_faults if f.key == ch.code), None)
    if fault is not None:
        return alarm_data(ch, action="sensor dropped", detected_after_s=fault.detected_after_s if raised else None)
    if ch.code.partition("/")[0] in (Fault.SENSOR_FROZEN, Fault.SENSOR_JUMP):
        return alarm_data(ch, action="sensor back in the fusion")
    try:
        code = NjordAlarm(ch.code)
    except ValueError:
        return alarm_data(ch)
    if not raised:
        return alarm_data(ch, action="setpoints back: autonomy" if code is NjordAlarm.SETPOINT_TIMEOUT else "")
    after = res.setpoint_age_s if code is NjordAlarm.SETPOINT_TIMEOUT else None
    return alarm_data(ch, action=ACTIONS.get(code, ""), detected_after_s=after)


def _nav_message(k: int, t: float, nav: NavState) -> NavEstimate:
    return NavEstimate(step=k, t_s=t, north=nav.north, east=nav.east, depth=nav.depth, heading=nav.psi, u=nav.u,
                       v=nav.v, w=nav.w, r=nav.r, altitude=nav.altitude, quality=nav.quality,
                       rejected=nav.rejected)  # fmt: skip


if __name__ == "__main__":
    sys.exit(run(Njord))
