"""Vehicle dynamics: Fossen's model in the four controlled DOF (surge, sway, heave, yaw).

    M nu_dot + C(nu_r) nu_r + D(nu_r) nu_r + g = tau,   eta_dot = J(psi) nu

with M = M_RB + M_A (diagonal), the Coriolis-centripetal terms of a diagonal mass matrix, linear plus
quadratic damping, and net buoyancy as the only restoring force (roll and pitch are passively stable
on Minerva). Velocities in damping and Coriolis are relative to the water current. Thruster shaft
speed follows the command through a first-order lag, then bollard thrust k |n| n.

Plain Python floats on purpose: for an 8-state model this is several times faster than numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.mathutil import ned_to_body, wrap_angle
from common.vehicle import VehicleParams


@dataclass(frozen=True)
class PlantParams:
    mass: tuple[float, float, float, float]
    d_lin: tuple[float, float, float, float]
    d_quad: tuple[float, float, float, float]
    net_buoyancy_n: float
    config4: tuple[tuple[float, ...], ...]  # rows surge, sway, heave, yaw; columns thrusters
    k_forward: tuple[float, ...]
    k_reverse: tuple[float, ...]
    max_rpm: tuple[float, ...]
    thruster_tc_s: float
    hull_radius_m: float

    @property
    def n_thrusters(self) -> int:
        return len(self.k_forward)


def plant_params(v: VehicleParams, net_buoyancy_n: float | None = None) -> PlantParams:
    dl, dq = v.damping4()
    t = v.thrusters
    return PlantParams(
        mass=v.mass4(),
        d_lin=dl,  # type: ignore[arg-type]
        d_quad=dq,  # type: ignore[arg-type]
        net_buoyancy_n=v.net_buoyancy_n if net_buoyancy_n is None else net_buoyancy_n,
        config4=tuple(tuple(r) for r in t.config4()),
        k_forward=tuple(t.k_forward),
        k_reverse=tuple(t.k_reverse),
        max_rpm=tuple(t.max_rpm),
        thruster_tc_s=t.time_constant_s,
        hull_radius_m=v.hull_radius_m,
    )


@dataclass(frozen=True)
class State:
    """Pose in NED (depth positive down), body velocities, and each thruster's shaft speed (rpm)."""

    north: float
    east: float
    depth: float
    psi: float
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    r: float = 0.0
    rpm: tuple[float, ...] = ()

    def speed(self) -> float:
        return math.sqrt(self.u * self.u + self.v * self.v + self.w * self.w)


@dataclass(frozen=True)
class Environment:
    """Water current in NED (m/s) and the flat seabed's depth."""

    current_n: float = 0.0
    current_e: float = 0.0
    current_d: float = 0.0
    seabed_depth: float = 1e9


def thrust_of(rpm: float, k_fwd: float, k_rev: float) -> float:
    n = rpm / 60.0
    return (k_fwd if n >= 0.0 else k_rev) * abs(n) * n


def thrusts(rpm: tuple[float, ...], p: PlantParams) -> tuple[float, ...]:
    return tuple(thrust_of(x, p.k_forward[i], p.k_reverse[i]) for i, x in enumerate(rpm))


def generalized_force(f: tuple[float, ...], p: PlantParams) -> tuple[float, float, float, float]:
    """tau = T f in surge, sway, heave, yaw."""
    return tuple(sum(row[i] * f[i] for i in range(len(f))) for row in p.config4)  # type: ignore[return-value]


def _deriv(
    x: tuple[float, ...], tau: tuple[float, float, float, float], p: PlantParams, cur_b: tuple[float, float, float]
) -> tuple[float, ...]:
    _n, _e, _d, psi, u, v, w, r = x
    m11, m22, m33, m66 = p.mass
    dl, dq = p.d_lin, p.d_quad
    ur, vr, wr = u - cur_b[0], v - cur_b[1], w - cur_b[2]
    c, s = math.cos(psi), math.sin(psi)
    du = (tau[0] + m22 * vr * r - (dl[0] + dq[0] * abs(ur)) * ur) / m11
    dv = (tau[1] - m11 * ur * r - (dl[1] + dq[1] * abs(vr)) * vr) / m22
    dw = (tau[2] - p.net_buoyancy_n - (dl[2] + dq[2] * abs(wr)) * wr) / m33
    dr = (tau[3] - (m22 - m11) * ur * vr - (dl[3] + dq[3] * abs(r)) * r) / m66
    return (u * c - v * s, u * s + v * c, w, r, du, dv, dw, dr)


def step(state: State, rpm_cmd: tuple[float, ...], env: Environment, p: PlantParams, dt: float) -> State:
    """Advance one physics step: exact first-order thruster lag, then RK4 of the rigid-body model with
    the thrust held over the step. Pure: same inputs, same output."""
    nthr = p.n_thrusters
    rpm0 = state.rpm or (0.0,) * nthr
    cmd = tuple(max(-p.max_rpm[i], min(p.max_rpm[i], rpm_cmd[i])) for i in range(nthr))
    a = math.exp(-dt / p.thruster_tc_s)
    rpm1 = tuple(cmd[i] + (rpm0[i] - cmd[i]) * a for i in range(nthr))
    mid = tuple(0.5 * (rpm0[i] + rpm1[i]) for i in range(nthr))
    tau = generalized_force(thrusts(mid, p), p)

    cb = ned_to_body(env.current_n, env.current_e, state.psi)
    cur_b = (cb[0], cb[1], env.current_d)
    x0 = (state.north, state.east, state.depth, state.psi, state.u, state.v, state.w, state.r)
    k1 = _deriv(x0, tau, p, cur_b)
    x1 = tuple(x0[i] + 0.5 * dt * k1[i] for i in range(8))
    k2 = _deriv(x1, tau, p, cur_b)
    x2 = tuple(x0[i] + 0.5 * dt * k2[i] for i in range(8))
    k3 = _deriv(x2, tau, p, cur_b)
    x3 = tuple(x0[i] + dt * k3[i] for i in range(8))
    k4 = _deriv(x3, tau, p, cur_b)
    xn = [x0[i] + dt / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(8)]
    n, e, d, psi, u, v, w, r = xn
    if d < 0.0:  # the sea surface: a buoyant vehicle floats there
        d, w = 0.0, max(w, 0.0)
    return State(n, e, d, wrap_angle(psi), u, v, w, r, rpm1)


@dataclass(frozen=True)
class Contact:
    what: str  # "seabed" or "obstacle"
    obstacle_id: int | None
    north: float
    east: float
    depth: float


def resolve_contacts(
    s: State, seabed_depth: float, obstacles: list[tuple[int, float, float, float, float]], hull_radius: float
) -> tuple[State, list[Contact]]:
    """Solid seabed and obstacles: a hull sphere that penetrates is put back on the surface it hit and
    stopped there. Returns the corrected state and the contacts of this step."""
    contacts: list[Contact] = []
    n, e, d = s.north, s.east, s.depth
    u, v, w, r = s.u, s.v, s.w, s.r
    if d + hull_radius > seabed_depth:
        d = seabed_depth - hull_radius
        w = min(w, 0.0)
        contacts.append(Contact("seabed", None, n, e, seabed_depth))
    for oid, on, oe, od, diam in obstacles:
        dn, de, dd = n - on, e - oe, d - od
        dist = math.sqrt(dn * dn + de * de + dd * dd)
        reach = diam / 2.0 + hull_radius
        if dist < reach:
            k = reach / dist if dist > 1e-9 else 1.0
            n, e, d = on + dn * k, oe + de * k, od + dd * k
            u = v = w = r = 0.0
            contacts.append(Contact("obstacle", oid, n, e, d))
    if not contacts:
        return s, contacts
    return State(n, e, d, s.psi, u, v, w, r, s.rpm), contacts
