"""Njord's control chain as pure code: observer -> guidance -> nonlinear PID -> thrust allocation.

First slice (the foundation issue): a fixed-gain observer, a speed- and acceleration-limited reference
per DOF, Fossen's nonlinear PID in surge, sway, heave and yaw with damping feed-forward and
anti-windup, and an unweighted pseudo-inverse allocation to rpm with direction-preserving saturation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.mathutil import body_to_ned, ned_to_body, wrap_angle
from common.messages import Measurement, Sensors, Setpoint
from common.vehicle import VehicleParams

# Speed limit used to correct a small error when the setpoint asks for no motion on an axis (m/s).
HOLD_SPEED = 0.1


# ------------------------------------------------------------------ observer


@dataclass
class NavState:
    north: float
    east: float
    depth: float
    psi: float
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    r: float = 0.0
    altitude: float | None = None
    quality: float = 1.0
    rejected: int = 0


def _ok(m: Measurement, lo: float = -math.inf, hi: float = math.inf) -> bool:
    return m.valid and math.isfinite(m.value) and lo <= m.value <= hi


@dataclass
class Observer:
    """Fixed-gain predictor-corrector: predict with the velocity sensors, correct with position, depth
    and heading; heave velocity is estimated from depth (no sensor measures it). Sensors sample at
    their own rates and repeat their last sample in between, so only a sample newer than the last one
    used (by its ``t_s``) corrects the estimate: between USBL fixes (about 1 Hz) it dead-reckons on the
    DVL. Invalid, NaN or out-of-range samples are counted and skipped, and the estimate dead-reckons
    through them."""

    gain_pos: float = 0.3
    gain_depth: float = 0.4
    gain_heave: float = 0.08
    gain_heading: float = 0.5
    max_age_s: float = 3.0  # a sample older than this counts as missing in the quality figure
    nav: NavState | None = None
    rejected: int = 0
    last_t: dict[str, float] = field(default_factory=dict)
    last_depth_t: float | None = None

    def update(self, s: Sensors, dt: float) -> NavState | None:
        names = ("north", "east", "depth", "heading", "yaw_rate", "surge", "sway", "altitude")
        fresh = {n: getattr(s, n).t_s > self.last_t.get(n, -math.inf) for n in names}
        for n in names:
            if fresh[n]:
                self.last_t[n] = getattr(s, n).t_s
        checks = {
            "north": _ok(s.north),
            "east": _ok(s.east),
            "depth": _ok(s.depth, -5.0, 12000.0),
            "heading": _ok(s.heading, -10.0, 10.0),
            "yaw_rate": _ok(s.yaw_rate, -5.0, 5.0),
            "surge": _ok(s.surge, -10.0, 10.0),
            "sway": _ok(s.sway, -10.0, 10.0),
            "altitude": _ok(s.altitude, 0.0, 12000.0),
        }
        # A flag the sensor raised itself (no bottom lock) is not a rejection; garbage is. Each sample
        # is judged once, when it is new.
        self.rejected += sum(1 for n, good in checks.items() if fresh[n] and not good and getattr(s, n).valid)
        use = {n: checks[n] and fresh[n] for n in names}
        x = self.nav
        if x is None:
            if not (checks["north"] and checks["east"] and checks["depth"] and checks["heading"]):
                return None
            x = self.nav = NavState(s.north.value, s.east.value, s.depth.value, s.heading.value)
            self.last_depth_t = s.depth.t_s
        if use["surge"]:
            x.u = s.surge.value
        if use["sway"]:
            x.v = s.sway.value
        if use["yaw_rate"]:
            x.r = s.yaw_rate.value
        dn, de = body_to_ned(x.u, x.v, x.psi)
        x.north += dn * dt
        x.east += de * dt
        x.depth += x.w * dt
        x.psi = wrap_angle(x.psi + x.r * dt)
        if use["north"]:
            x.north += self.gain_pos * (s.north.value - x.north)
        if use["east"]:
            x.east += self.gain_pos * (s.east.value - x.east)
        if use["depth"]:
            res = s.depth.value - x.depth
            since = s.depth.t_s - self.last_depth_t if self.last_depth_t is not None else dt
            self.last_depth_t = s.depth.t_s
            x.depth += self.gain_depth * res
            x.w += self.gain_heave * res / max(dt, since)
        if use["heading"]:
            x.psi = wrap_angle(x.psi + self.gain_heading * wrap_angle(s.heading.value - x.psi))
        if fresh["altitude"] or not checks["altitude"]:
            x.altitude = s.altitude.value if checks["altitude"] else None
        core = ("north", "east", "depth", "heading", "yaw_rate", "surge", "sway")
        x.quality = sum(checks[c] and s.t_s - getattr(s, c).t_s <= self.max_age_s for c in core) / len(core)
        x.rejected = self.rejected
        return x


# ------------------------------------------------------------------ guidance


@dataclass
class Reference:
    """Desired pose and velocity (NED) moving towards the setpoint with bounded speed and acceleration,
    slowing so as to stop on it: step setpoints become smooth motion."""

    north: float
    east: float
    depth: float
    psi: float
    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    r: float = 0.0


@dataclass(frozen=True)
class GuidanceLimits:
    accel: float = 0.03  # m/s^2
    yaw_rate: float = math.radians(8.0)
    yaw_accel: float = math.radians(2.0)


def _approach(dist: float, speed: float, vmax: float, amax: float, dt: float) -> float:
    """Next speed along a line: accelerate to vmax, brake so as to stop at dist (never negative)."""
    target = min(vmax, math.sqrt(2.0 * amax * max(dist, 0.0)))
    return min(target, speed + amax * dt) if speed < target else target


def guide(ref: Reference, sp: Setpoint, lim: GuidanceLimits, dt: float) -> Reference:
    vh = max(sp.surge, sp.sway) or HOLD_SPEED
    vz = sp.heave or HOLD_SPEED
    # horizontal, along the straight line to the setpoint
    dn, de = sp.north - ref.north, sp.east - ref.east
    dist = math.hypot(dn, de)
    speed = _approach(dist, math.hypot(ref.vn, ref.ve), vh, lim.accel, dt)
    if dist < 1e-6 or speed * dt >= dist:
        n, e, vn, ve = sp.north, sp.east, 0.0, 0.0
    else:
        vn, ve = speed * dn / dist, speed * de / dist
        n, e = ref.north + vn * dt, ref.east + ve * dt
    # vertical
    dd = sp.depth - ref.depth
    sz = _approach(abs(dd), abs(ref.vd), vz, lim.accel, dt)
    if abs(dd) < 1e-6 or sz * dt >= abs(dd):
        d, vd = sp.depth, 0.0
    else:
        vd = math.copysign(sz, dd)
        d = ref.depth + vd * dt
    # heading, the shortest way round
    dpsi = wrap_angle(sp.heading - ref.psi)
    sr = _approach(abs(dpsi), abs(ref.r), lim.yaw_rate, lim.yaw_accel, dt)
    if abs(dpsi) < 1e-6 or sr * dt >= abs(dpsi):
        psi, r = sp.heading, 0.0
    else:
        r = math.copysign(sr, dpsi)
        psi = wrap_angle(ref.psi + r * dt)
    return Reference(n, e, d, psi, vn, ve, vd, r)


# ------------------------------------------------------------------ allocation


@dataclass
class Allocator:
    """tau (surge, sway, heave, yaw) -> rpm per thruster: f = T^+ tau, n = sign(f) sqrt(|f| / k),
    then scale the whole thrust vector down if any thruster would exceed its maximum."""

    t4: np.ndarray
    k_fwd: np.ndarray
    k_rev: np.ndarray
    max_rpm: np.ndarray
    t_pinv: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.t_pinv = np.linalg.pinv(self.t4)

    @classmethod
    def for_vehicle(cls, v: VehicleParams) -> Allocator:
        t = v.thrusters
        return cls(np.array(t.config4()), np.array(t.k_forward), np.array(t.k_reverse), np.array(t.max_rpm))

    def max_force(self) -> np.ndarray:
        """Largest generalized force per DOF with every thruster pushing the helpful way (for limits)."""
        fmax = np.minimum(self.k_fwd, self.k_rev) * (self.max_rpm / 60.0) ** 2
        return np.abs(self.t4) @ fmax

    def allocate(self, tau: tuple[float, float, float, float]) -> tuple[list[float], bool]:
        f = self.t_pinv @ np.asarray(tau, dtype=float)
        k = np.where(f >= 0.0, self.k_fwd, self.k_rev)
        n = np.sign(f) * np.sqrt(np.abs(f) / k)
        rpm = 60.0 * n
        ratio = float(np.max(np.abs(rpm) / self.max_rpm))
        saturated = ratio > 1.0
        if saturated:
            rpm = rpm / math.sqrt(ratio) / math.sqrt(ratio)  # thrust ~ rpm^2: scale thrust by 1/ratio^2
            rpm = np.clip(rpm, -self.max_rpm, self.max_rpm)
        return [float(x) for x in rpm], saturated


# ------------------------------------------------------------------ controller


@dataclass
class PIDGains:
    kp: tuple[float, float, float, float]
    ki: tuple[float, float, float, float]
    kd: tuple[float, float, float, float]


def pid_gains(v: VehicleParams, omega: tuple[float, ...] = (0.35, 0.35, 0.4, 0.5), zeta: float = 1.0) -> PIDGains:
    """Fossen's pole placement: Kp = M w^2, Kd = 2 z w M, Ki = Kp w / 10."""
    m = v.mass4()
    kp = tuple(m[i] * omega[i] ** 2 for i in range(4))
    kd = tuple(2.0 * zeta * omega[i] * m[i] for i in range(4))
    ki = tuple(kp[i] * omega[i] / 10.0 for i in range(4))
    return PIDGains(kp, ki, kd)  # type: ignore[arg-type]


@dataclass
class Controller:
    """One Njord: feed it each step's sensors and the setpoint in force; get navigation and rpm."""

    vehicle: VehicleParams
    net_buoyancy_n: float
    dt: float
    limits: GuidanceLimits = field(default_factory=GuidanceLimits)
    observer: Observer = field(default_factory=Observer)
    ref: Reference | None = None
    hold: Setpoint | None = None
    integral: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])  # NED n, e, d and yaw

    def __post_init__(self) -> None:
        self.gains = pid_gains(self.vehicle)
        self.alloc = Allocator.for_vehicle(self.vehicle)
        self.d_lin, self.d_quad = self.vehicle.damping4()
        # anti-windup: the integral may supply at most 30 % of each DOF's authority
        self.i_limit = [0.3 * float(x) / max(self.gains.ki[i], 1e-9) for i, x in enumerate(self.alloc.max_force())]

    def _hold_setpoint(self, nav: NavState, step: int, t: float) -> Setpoint:
        return Setpoint(
            step=step,
            t_s=t,
            action="StationKeeping",
            north=nav.north,
            east=nav.east,
            depth=nav.depth,
            heading=nav.psi,
            surge=0.0,
            layer="none",
            behaviour="njord_hold",
        )

    def step(self, sensors: Sensors, setpoint: Setpoint | None) -> tuple[NavState | None, list[float], bool]:
        dt = self.dt
        nav = self.observer.update(sensors, dt)
        if nav is None:
            return None, [0.0] * self.alloc.t4.shape[1], False
        if setpoint is None:  # nothing from the mission layer: hold the pose we first had
            if self.hold is None:
                self.hold = self._hold_setpoint(nav, sensors.step, sensors.t_s)
            setpoint = self.hold
        if self.ref is None:
            self.ref = Reference(nav.north, nav.east, nav.depth, nav.psi)
        ref = self.ref = guide(self.ref, setpoint, self.limits, dt)

        g = self.gains
        en, ee, ed = nav.north - ref.north, nav.east - ref.east, nav.depth - ref.depth
        epsi = wrap_angle(nav.psi - ref.psi)
        ex, ey = ned_to_body(en, ee, nav.psi)
        zi = self.integral
        zx, zy = ned_to_body(zi[0], zi[1], nav.psi)
        ur, vr = ned_to_body(ref.vn, ref.ve, nav.psi)
        wr, rr = ref.vd, ref.r
        refv = (ur, vr, wr, rr)
        ff = [self.d_lin[i] * refv[i] + self.d_quad[i] * abs(refv[i]) * refv[i] for i in range(4)]
        ff[2] += self.net_buoyancy_n  # push down against the known net buoyancy
        tau = (
            -g.kp[0] * ex - g.ki[0] * zx - g.kd[0] * (nav.u - ur) + ff[0],
            -g.kp[1] * ey - g.ki[1] * zy - g.kd[1] * (nav.v - vr) + ff[1],
            -g.kp[2] * ed - g.ki[2] * zi[2] - g.kd[2] * (nav.w - wr) + ff[2],
            -g.kp[3] * epsi - g.ki[3] * zi[3] - g.kd[3] * (nav.r - rr) + ff[3],
        )
        rpm, saturated = self.alloc.allocate(tau)
        if not saturated:  # conditional integration: no wind-up while the thrusters are at their limit
            lim = self.i_limit
            zi[0] = max(-lim[0], min(lim[0], zi[0] + en * dt))
            zi[1] = max(-lim[1], min(lim[1], zi[1] + ee * dt))
            zi[2] = max(-lim[2], min(lim[2], zi[2] + ed * dt))
            zi[3] = max(-lim[3], min(lim[3], zi[3] + epsi * dt))
        return nav, rpm, saturated
