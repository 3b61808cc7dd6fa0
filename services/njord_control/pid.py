"""Fossen's nonlinear PID in surge, sway, heave and yaw, with reference feed-forward and anti-windup.

    tau = M a_d + D(nu_d - nu_c) (nu_d - nu_c) + g  - R(psi)^T (Kp e + Ki z) - Kd (nu - nu_d)

e = eta - eta_d with the heading error wrapped to [-pi, pi) (the shortest turn, no jump at +-pi);
z the integral of e in NED, clamped to a share of each DOF's authority and frozen on the axes where
the allocation saturated (conditional integration). nu_c is the observer's current estimate, so the
damping feed-forward works on the velocity through the water.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.mathutil import wrap_angle
from common.vehicle import VehicleParams
from services.njord_control.guidance import Reference
from services.njord_control.observer import NavState


@dataclass(frozen=True)
class PIDGains:
    kp: tuple[float, float, float, float]
    ki: tuple[float, float, float, float]
    kd: tuple[float, float, float, float]


def pid_gains(v: VehicleParams) -> PIDGains:
    """Pole placement: Kp = M w^2, Kd = 2 z w M, Ki = Kp w * ki_ratio (Fossen's choice is 1/10)."""
    c = v.control
    m = v.mass4()
    w = c.pid_omega
    kp = tuple(m[i] * w[i] ** 2 for i in range(4))
    kd = tuple(2.0 * c.pid_zeta * w[i] * m[i] for i in range(4))
    ki = tuple(kp[i] * w[i] * c.ki_ratio for i in range(4))
    return PIDGains(kp, ki, kd)  # type: ignore[arg-type]


@dataclass
class NonlinearPID:
    vehicle: VehicleParams
    net_buoyancy_n: float
    max_force: tuple[float, float, float, float]  # per DOF, for the integral's clamp
    integral: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])  # NED n, e, d and yaw

    def __post_init__(self) -> None:
        self.gains = pid_gains(self.vehicle)
        self.m4 = self.vehicle.mass4()
        self.d_lin, self.d_quad = self.vehicle.damping4()
        share = self.vehicle.control.integral_authority
        g = self.gains
        # horizontal integral limits in NED: the smaller of surge and sway authority (any heading)
        fh = min(self.max_force[0], self.max_force[1])
        self.i_limit = [
            share * fh / max(g.ki[0], 1e-9),
            share * fh / max(g.ki[1], 1e-9),
            share * self.max_force[2] / max(g.ki[2], 1e-9),
            share * self.max_force[3] / max(g.ki[3], 1e-9),
        ]

    def reset_integral(self) -> None:
        self.integral = [0.0, 0.0, 0.0, 0.0]

    def errors(self, nav: NavState, ref: Reference) -> tuple[float, float, float, float]:
        """Pose error in NED with the heading error wrapped."""
        return nav.north - ref.north, nav.east - ref.east, nav.depth - ref.depth, wrap_angle(nav.psi - ref.psi)

    def force(self, nav: NavState, ref: Reference) -> tuple[float, float, float, float]:
        """The control law; the five rotations into the body frame share one cos and sin (each is
        common.mathutil.ned_to_body's expression)."""
        g, m = self.gains, self.m4
        en, ee, ed, epsi = self.errors(nav, ref)
        c, s = math.cos(nav.psi), math.sin(nav.psi)
        ex, ey = c * en + s * ee, -s * en + c * ee
        zn, ze = self.integral[0], self.integral[1]
        zx, zy = c * zn + s * ze, -s * zn + c * ze
        ur, vr = c * ref.vn + s * ref.ve, -s * ref.vn + c * ref.ve
        axr, ayr = c * ref.an + s * ref.ae, -s * ref.an + c * ref.ae
        cn, ce = nav.current_n, nav.current_e
        cu, cv = c * cn + s * ce, -s * cn + c * ce
        rel = (ur - cu, vr - cv, ref.vd, ref.r)
        dl, dq = self.d_lin, self.d_quad
        acc = (axr, ayr, ref.ad, ref.ar)
        ff = [(dl[i] * rel[i] + dq[i] * abs(rel[i]) * rel[i]) + m[i] * acc[i] for i in range(4)]
        ff[2] += self.net_buoyancy_n  # push down against the known net buoyancy
        zi = self.integral
        return (
            -g.kp[0] * ex - g.ki[0] * zx - g.kd[0] * (nav.u - ur) + ff[0],
            -g.kp[1] * ey - g.ki[1] * zy - g.kd[1] * (nav.v - vr) + ff[1],
            -g.kp[2] * ed - g.ki[2] * zi[2] - g.kd[2] * (nav.w - ref.vd) + ff[2],
            -g.kp[3] * epsi - g.ki[3] * zi[3] - g.kd[3] * (nav.r - ref.r) + ff[3],
        )

    def integrate(self, nav: NavState, ref: Reference, dt: float, horizontal_ok: bool, vertical_yaw_ok: bool) -> None:
        """Conditional integration: an axis group whose thrust saturated does not wind up."""
        en, ee, ed, epsi = self.errors(nav, ref)
        zi, lim = self.integral, self.i_limit
        if horizontal_ok:
            zi[0] = max(-lim[0], min(lim[0], zi[0] + en * dt))
            zi[1] = max(-lim[1], min(lim[1], zi[1] + ee * dt))
        if vertical_yaw_ok:
            zi[2] = max(-lim[2], min(lim[2], zi[2] + ed * dt))
            zi[3] = max(-lim[3], min(lim[3], zi[3] + epsi * dt))
