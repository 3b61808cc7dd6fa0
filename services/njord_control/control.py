"""Njord's control chain as pure code: observer -> mode logic -> guidance -> nonlinear PID -> thrust
allocation. No zenoh here: the service adapter feeds :meth:`Controller.step` each step's sensors, the
setpoint in force and the joystick command, and passes mode requests to :meth:`Controller.request_mode`.

Modes (thesis 6.1.2): station keeping (hold the pose at the moment of switching), manual (joystick
rates), waypoint tracking (a list of waypoints, stop and go) and autonomy (Frigg's setpoints, thesis
table 5.1). In autonomy, a setpoint older than ``setpoint_timeout_s`` of sim time (the scenario's
``faults.setpoint_timeout_s``) makes Njord keep station and raise an alarm until setpoints return: that is
what a dead or hung Frigg looks like from here. The observer's sensor faults (frozen, jumped: dropped from
the fusion) come out beside the control alarm, one alarm each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from common.allocation import make_allocator
from common.codec import DecodeError, decode_json
from common.mathutil import bearing, body_to_ned, ned_to_body
from common.messages import ManualCommand, NjordMode, NjordModeReply, NjordModeRequest, Sensors, Setpoint
from common.vehicle import VehicleParams
from services.njord_control.guidance import HOLD_SPEED, Reference, ReferenceModel, Target
from services.njord_control.observer import NavState, ObserverNoise, make_observer
from services.njord_control.pid import NonlinearPID
from services.njord_control.sensor_health import SensorFault

#: Autonomy without a setpoint for longer than this (sim time) falls back to station keeping; the
#: default of the scenario's ``faults.setpoint_timeout_s``, which the service passes in.
SETPOINT_TIMEOUT_S = 1.0
#: A joystick command older than this (sim time) counts as released: rates go to zero.
MANUAL_TIMEOUT_S = 1.0
#: Waypoint mode: a waypoint is reached when the vehicle is this close and the reference is on it.
WAYPOINT_ACCEPT_M = 1.0
#: Waypoint mode default speed (deliberative, thesis 8.4) and the fastest any mode may ask for.
WAYPOINT_SPEED = 0.3
MAX_SPEED = 1.0
#: Legs shorter than this keep the heading they had (the bearing of a short leg is noise).
SHORT_LEG_M = 2.0


class NjordAlarm(StrEnum):
    """Njord's alarm codes: stable identities for the alarm edges (common.alarms); the message beside
    the code may carry changing numbers."""

    NONE = ""
    NO_NAV_FIX = "no_nav_fix"
    SETPOINT_TIMEOUT = "setpoint_timeout"
    NON_FINITE_FORCE = "non_finite_force"
    CONTROL_FAILED = "control_failed"


@dataclass
class ControlOutput:
    """One step's result, everything the adapter publishes."""

    nav: NavState | None
    rpm: list[float]
    saturated: bool
    thruster_saturated: list[bool]
    mode: NjordMode
    alarm: str
    ref: Reference | None = None
    tau: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    waypoint_index: int | None = None
    alarm_code: NjordAlarm = NjordAlarm.NONE
    #: the observer's active sensor faults (each an alarm of its own; the sensor is out of the fusion)
    sensor_faults: list[SensorFault] = field(default_factory=list)
    #: for the setpoint timeout: how old the setpoint in force is (s), None when the alarm is not raised
    setpoint_age_s: float | None = None


@dataclass
class Waypoints:
    points: list[tuple[float, float, float]]
    speed: float
    index: int = 0
    leg_start: tuple[float, float] | None = None
    heading: float | None = None

    @property
    def done(self) -> bool:
        return self.index >= len(self.points)


@dataclass
class Controller:
    """One Njord: feed it each step's sensors and the setpoint in force; get navigation and rpm."""

    vehicle: VehicleParams
    net_buoyancy_n: float
    dt: float
    noise: ObserverNoise = field(default_factory=ObserverNoise)
    vessel: tuple[float, float] | None = None
    observer_name: str = "ekf"
    allocator_name: str = "weighted_pinv"
    turn_first: bool | None = None  # None: the vehicle file's control.turn_first
    mode: NjordMode = "autonomy"
    setpoint_timeout_s: float = SETPOINT_TIMEOUT_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        params = self.vehicle.control
        if self.turn_first is not None:
            params = params.model_copy(update={"turn_first": self.turn_first})
        if not (math.isfinite(self.setpoint_timeout_s) and self.setpoint_timeout_s > 0):
            raise ValueError(f"setpoint_timeout_s must be a positive time in seconds, got {self.setpoint_timeout_s!r}")
        self.params = params
        self.alloc = make_allocator(self.vehicle, self.allocator_name)
        self.initial_mode: NjordMode = self.mode
        self.reset()

    def reset(self) -> None:
        """Start over as at launch, for a new run (Verdandi restarted): a fresh estimator that converges on
        the new sensors, no setpoint, hold or waypoints from the old run, the initial mode."""
        self.mode = self.initial_mode
        self.observer = make_observer(self.observer_name, self.vehicle, self.net_buoyancy_n, self.noise, self.vessel)
        mf = self.alloc.max_force()
        self.pid = NonlinearPID(
            self.vehicle, self.net_buoyancy_n, (float(mf[0]), float(mf[1]), float(mf[2]), float(mf[3]))
        )
        self.model: ReferenceModel | None = None
        self.hold: Target | None = None
        self.waypoints: Waypoints | None = None
        self.pending: NjordModeRequest | None = None
        self.alarm = ""
        self.last_tau: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.start_t: float | None = None
        self.manual: tuple[ManualCommand, float] | None = None  # command and the sim time it arrived

    # ------------------------------------------------------------------ mode requests

    def request_mode(self, req: NjordModeRequest) -> NjordModeReply:
        """Validate a mode switch and queue it for the next step (so runs stay deterministic)."""
        if req.mode == "waypoint" and not req.waypoints:
            return NjordModeReply(ok=False, mode=self.mode, message="waypoint mode needs a non-empty 'waypoints' list")
        if req.speed is not None and req.speed > MAX_SPEED:
            return NjordModeReply(ok=False, mode=self.mode, message=f"speed {req.speed} m/s exceeds {MAX_SPEED} m/s")
        self.pending = req
        note = " ('waypoints' ignored)" if req.waypoints and req.mode != "waypoint" else ""
        return NjordModeReply(ok=True, mode=req.mode, message=f"switching to {req.mode} at the next step{note}")

    def set_manual(self, cmd: ManualCommand, t_s: float) -> None:
        self.manual = (cmd, t_s)

    def _apply_pending(self, nav: NavState) -> None:
        req, self.pending = self.pending, None
        if req is None:
            return
        self.mode = req.mode
        self.hold = None
        self.waypoints = None
        if req.mode == "station_keeping":
            self.hold = _hold_at(nav)
        elif req.mode == "waypoint":
            pts = [(float(w[0]), float(w[1]), float(w[2])) for w in req.waypoints or []]
            self.waypoints = Waypoints(
                pts, min(req.speed or WAYPOINT_SPEED, MAX_SPEED), leg_start=(nav.north, nav.east)
            )

    # ------------------------------------------------------------------ targets per mode

    def _autonomy_target(
        self, nav: NavState, sp: Setpoint | None, t: float
    ) -> tuple[Target, NjordMode, NjordAlarm, str]:
        age = t - sp.t_s if sp is not None else t - (self.start_t if self.start_t is not None else t)
        if sp is not None and sp.t_s > t + self.setpoint_timeout_s:  # far in the future: an earlier run's
            sp, age = None, t - (self.start_t if self.start_t is not None else t)
        expired = age >= self.setpoint_timeout_s - 1e-9  # at the timeout, not a step later
        if sp is None or expired:
            if self.hold is None:
                self.hold = _hold_at(nav)
            if sp is None and not expired:
                return self.hold, "autonomy", NjordAlarm.NONE, ""  # the first setpoint is on its way
            msg = f"no setpoint for {age:.1f} s: station keeping"
            return self.hold, "station_keeping", NjordAlarm.SETPOINT_TIMEOUT, msg
        self.hold = None
        speed = min(max(sp.surge, sp.sway) or HOLD_SPEED, MAX_SPEED)
        heave = min(sp.heave or HOLD_SPEED, MAX_SPEED)
        return Target(sp.north, sp.east, sp.depth, sp.heading, speed, heave), "autonomy", NjordAlarm.NONE, ""

    def _waypoint_target(self, nav: NavState, ref: Reference) -> Target:
        wp = self.waypoints
        assert wp is not None
        if not wp.done:
            n, e, d = wp.points[wp.index]
            near = math.dist((nav.north, nav.east, nav.depth), (n, e, d)) <= WAYPOINT_ACCEPT_M
            if near and math.dist((ref.north, ref.east, ref.depth), (n, e, d)) <= 0.1:
                wp.index += 1
                wp.leg_start = (n, e)
                wp.heading = None
        n, e, d = wp.points[min(wp.index, len(wp.points) - 1)]
        if wp.heading is None:
            s = wp.leg_start or (nav.north, nav.east)
            long_leg = math.dist(s, (n, e)) >= SHORT_LEG_M
            wp.heading = bearing(s[0], s[1], n, e) if long_leg else ref.psi
        return Target(n, e, d, wp.heading, wp.speed, min(wp.speed, HOLD_SPEED * 2))

    # ------------------------------------------------------------------ the step

    def step(self, sensors: Sensors, setpoint: Setpoint | None) -> ControlOutput:
        """One control step: estimate, pick the target for the mode, guide, control, allocate."""
        dt, t = self.dt, sensors.t_s
        if self.start_t is None:
            self.start_t = t
        nav = self.observer.update(sensors, dt, self.last_tau)
        faults = self.observer.health.faults if self.observer.health is not None else []
        if nav is None:
            self.last_tau = (0.0, 0.0, 0.0, 0.0)
            n = self.alloc.n
            msg, no_fix = "no navigation fix yet", NjordAlarm.NO_NAV_FIX
            return ControlOutput(None, [0.0] * n, False, [False] * n, self.mode, msg, alarm_code=no_fix,
                                 sensor_faults=faults)  # fmt: skip
        self._apply_pending(nav)
        if self.model is None:
            self.model = ReferenceModel.at(self.params, nav.north, nav.east, nav.depth, nav.psi)
        model = self.model
        shown: NjordMode = self.mode
        alarm, code = "", NjordAlarm.NONE
        wp_index = None
        if self.mode == "manual":
            cmd = self.manual[0] if self.manual and t - self.manual[1] <= MANUAL_TIMEOUT_S else ManualCommand()
            rate = math.radians(self.params.max_yaw_rate_deg_s)
            su = max(-MAX_SPEED, min(MAX_SPEED, cmd.surge))
            sv = max(-MAX_SPEED, min(MAX_SPEED, cmd.sway))
            vn, ve = body_to_ned(su, sv, model.ref.psi)
            vd = max(-MAX_SPEED, min(MAX_SPEED, cmd.heave))
            ref = model.step_velocity(vn, ve, vd, max(-rate, min(rate, cmd.yaw_rate)), dt)
        else:
            if self.mode == "station_keeping":
                if self.hold is None:
                    self.hold = _hold_at(nav)
                target = self.hold
            elif self.mode == "waypoint":
                target = self._waypoint_target(nav, model.ref)
                wp_index = self.waypoints.index if self.waypoints else None
            else:
                target, shown, code, alarm = self._autonomy_target(nav, setpoint, t)
            ref = model.step(target, dt)
        tau = self.pid.force(nav, ref)
        fin = math.isfinite  # never reached with a sane estimate; never crash on it
        if not (fin(tau[0]) and fin(tau[1]) and fin(tau[2]) and fin(tau[3])):
            self.pid.reset_integral()
            tau = (0.0, 0.0, self.net_buoyancy_n, 0.0)
            if not alarm:
                alarm, code = "non-finite control force: thrusters to neutral", NjordAlarm.NON_FINITE_FORCE
        cu, cv = ned_to_body(nav.current_n, nav.current_e, nav.psi)
        out = self.alloc.allocate(tau, (nav.u - cu, nav.v - cv, nav.w))
        self.pid.integrate(nav, ref, dt, out.scale_surge_sway >= 1.0 - 1e-9, out.scale_heave_yaw >= 1.0 - 1e-9)
        self.last_tau = out.tau
        self.alarm = alarm
        age = None
        if code is NjordAlarm.SETPOINT_TIMEOUT:
            age = t - setpoint.t_s if setpoint is not None else t - self.start_t
        return ControlOutput(nav, out.rpm, out.saturated, out.thruster_saturated, shown, alarm, ref, tau, wp_index,
                             alarm_code=code, sensor_faults=faults, setpoint_age_s=age)  # fmt: skip


def _hold_at(nav: NavState) -> Target:
    return Target(nav.north, nav.east, nav.depth, nav.psi, HOLD_SPEED, HOLD_SPEED)


def parse_mode_request(payload: bytes | None) -> tuple[NjordModeRequest | None, str]:
    """A mode query's payload (JSON) -> (request, error); (None, "") for an empty payload (a status
    query). Never raises: a bad query gets a reply that says what is wrong."""
    if not payload or not payload.strip():
        return None, ""
    try:
        return decode_json(payload, NjordModeRequest, "mode request"), ""
    except DecodeError as exc:
        where = f"{exc.field}: " if exc.field else ""
        return None, f"bad mode request: {where}{exc.reason}"
