"""Guidance: a third-order reference model per DOF (Fossen), so step setpoints become smooth position,
velocity and acceleration references,

    j_d = w^3 (r - x_d) - (2 z + 1) w^2 v_d - (2 z + 1) w a_d,

with the horizontal speed limited to the setpoint's speed (a vector limit, so a diagonal move is not
faster), the vertical speed and the yaw rate limited too, and acceleration bounded. The heading
reference is kept unwrapped and its target is always the nearest equivalent of the setpoint's
heading, so it takes the short way round and never jumps at +-pi. Optionally (thesis 8.3) a new
waypoint first turns the reference to the setpoint's heading, then moves off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.mathutil import wrap_angle
from common.vehicle import ControlParams

#: Speed limit used to correct an error on an axis the setpoint gives no speed for (m/s).
HOLD_SPEED = 0.1
#: Closer than this to the setpoint, turn-first does not hold the vehicle back (m).
TURN_FIRST_MIN_DIST_M = 1.0
#: A setpoint position that moved more than this is a new waypoint (re-arms turn-first), m.
NEW_WAYPOINT_M = 0.5


@dataclass
class Target:
    """What guidance steers to: pose and the speed limits that apply (thesis table 5.1)."""

    north: float
    east: float
    depth: float
    heading: float
    speed: float = HOLD_SPEED  # horizontal, m/s
    heave: float = HOLD_SPEED  # vertical, m/s


@dataclass
class Reference:
    """Desired pose (NED, heading wrapped), velocity and acceleration (NED and yaw)."""

    north: float
    east: float
    depth: float
    psi: float
    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    r: float = 0.0
    an: float = 0.0
    ae: float = 0.0
    ad: float = 0.0
    ar: float = 0.0


@dataclass
class ReferenceModel:
    """The four filters' states; ``psi`` is unwrapped internally."""

    params: ControlParams
    x: list[float] = field(default_factory=lambda: [0.0] * 4)
    v: list[float] = field(default_factory=lambda: [0.0] * 4)
    a: list[float] = field(default_factory=lambda: [0.0] * 4)
    aligning: bool = False
    h_target: tuple[float, float] | None = None
    last_sp: tuple[float, float] | None = None
    #: the params' per-step constants, computed once (each the same expression the step would evaluate)
    _k: _Constants | None = field(default=None, init=False, repr=False, compare=False)

    def _constants(self) -> _Constants:
        k = self._k
        if k is None or k.params is not self.params:
            k = self._k = _Constants.of(self.params)
        return k

    @classmethod
    def at(cls, params: ControlParams, north: float, east: float, depth: float, psi: float) -> ReferenceModel:
        return cls(params, [north, east, depth, psi])

    def reset(self, north: float, east: float, depth: float, psi: float) -> None:
        """Restart at rest at a pose (mode switches: the reference must not carry old motion)."""
        self.x = [north, east, depth, psi]
        self.v = [0.0] * 4
        self.a = [0.0] * 4
        self.aligning, self.h_target, self.last_sp = False, None, None

    @property
    def ref(self) -> Reference:
        x, v, a = self.x, self.v, self.a
        return Reference(x[0], x[1], x[2], wrap_angle(x[3]), v[0], v[1], v[2], v[3], a[0], a[1], a[2], a[3])

    def _turn_first(self, tg: Target) -> tuple[float, float]:
        """The horizontal target in force: the new one, or the old one while the heading turns."""
        new = (tg.north, tg.east)
        if self.h_target is None:
            self.h_target = (self.x[0], self.x[1])
        if not self.params.turn_first:
            self.h_target = new
            return new
        tol = self._constants().turn_tol
        if self.last_sp is None or math.dist(self.last_sp, new) > NEW_WAYPOINT_M:
            far = math.dist((self.x[0], self.x[1]), new) > TURN_FIRST_MIN_DIST_M
            self.aligning = far and abs(wrap_angle(tg.heading - self.x[3])) > tol
            self.last_sp = new
        if self.aligning and abs(wrap_angle(tg.heading - self.x[3])) <= tol:
            self.aligning = False
        if not self.aligning:
            self.h_target = new
        return self.h_target

    def step(self, tg: Target, dt: float) -> Reference:
        """Advance the references one step towards ``tg``."""
        k = self._constants()
        hn, he = self._turn_first(tg)
        goal = (hn, he, tg.depth, self.x[3] + wrap_angle(tg.heading - self.x[3]))
        vmax = (max(tg.speed, 1e-3), max(tg.heave, 1e-3), k.max_rate)
        amax = k.amax
        x, v, a = self.x, self.v, self.a
        for i, (w3, c2, c1) in enumerate(k.jerk):  # w**3, (2 z + 1) w w, (2 z + 1) w
            jerk = w3 * (goal[i] - x[i]) - c2 * v[i] - c1 * a[i]
            a[i] += jerk * dt
        _limit_vec(a, (0, 1), amax[0])
        _limit_vec(a, (2,), amax[1])
        _limit_vec(a, (3,), amax[2])
        for i in range(4):
            v[i] += a[i] * dt
        for idx, lim in (((0, 1), vmax[0]), ((2,), vmax[1]), ((3,), vmax[2])):
            if _limit_vec(v, idx, lim):
                for i in idx:  # saturated: no acceleration building up against the limit
                    if a[i] * v[i] > 0.0:
                        a[i] = 0.0
        for i in range(4):
            x[i] += v[i] * dt
        return self.ref

    def step_velocity(self, vn: float, ve: float, vd: float, r: float, dt: float) -> Reference:
        """Manual mode: move the references at the commanded rates (acceleration-limited)."""
        p = self.params
        want = (vn, ve, vd, r)
        amax = (p.max_accel_mps2, p.max_accel_mps2, p.max_accel_mps2, math.radians(p.max_yaw_rate_deg_s) / 4.0)
        for i in range(4):
            dv = max(-amax[i] * dt, min(amax[i] * dt, want[i] - self.v[i]))
            self.a[i] = dv / dt
            self.v[i] += dv
            self.x[i] += self.v[i] * dt
        self.h_target, self.last_sp, self.aligning = None, None, False
        return self.ref


@dataclass(frozen=True)
class _Constants:
    """What :meth:`ReferenceModel.step` needs of its params each step, evaluated once."""

    params: ControlParams
    jerk: tuple[tuple[float, float, float], ...]  # per DOF: w**3, (2 z + 1) w w, (2 z + 1) w
    max_rate: float
    amax: tuple[float, float, float]
    turn_tol: float

    @classmethod
    def of(cls, p: ControlParams) -> _Constants:
        jerk = tuple(
            (w**3, (2 * z + 1) * w * w, (2 * z + 1) * w)
            for w, z in zip(p.reference_omega[:4], p.reference_zeta[:4], strict=True)
        )
        rate = math.radians(p.max_yaw_rate_deg_s)
        amax = (p.max_accel_mps2, p.max_accel_mps2, math.radians(p.max_yaw_rate_deg_s) / 4.0)
        return cls(p, jerk, rate, amax, math.radians(p.turn_first_tol_deg))


def _limit_vec(vec: list[float], idx: tuple[int, ...], lim: float) -> bool:
    """Scale the components ``idx`` of ``vec`` so their norm is at most ``lim``; True if it was over."""
    ss = 0  # as sum(): int 0 plus the squares in order (one or two of them, so no compensation either)
    for i in idx:
        ss += vec[i] * vec[i]
    norm = math.sqrt(ss)
    if norm <= lim:
        return False
    for i in idx:
        vec[i] *= lim / norm
    return True
