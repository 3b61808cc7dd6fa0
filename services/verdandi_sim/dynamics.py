"""Vehicle dynamics: Fossen's 6-DOF model of a marine craft, relative to the water current,

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau + tau_ext
    eta_dot = J(eta) nu,        nu_r = nu - nu_c,   nu_c = R(eta)^T v_c  (current, NED, no rotation)

with M_RB the rigid body about the body origin (centre of gravity at r_g), M_A diagonal added mass,
C_RB and C_A their Coriolis-centripetal terms, linear plus quadratic diagonal damping, and the
restoring forces of weight and buoyancy (centre of buoyancy r_b). With the current constant in NED,
nu_c turns with the body (nu_c_dot = -omega x nu_c), so M_A nu_r_dot = M_A (nu_dot + omega x nu_c):
that term is kept, which is what makes a current carry an unpowered vehicle exactly at its speed.

Thrusters: rpm command -> saturation -> exact first-order spin-up lag -> thrust
T = k(sign n) K_T(J)/K_T(0) |n| n with the advance ratio J = V_a / (n D) along the thruster's axis
(see the vehicle file for why the bollard k and the K_T shape are taken as they are). A failed
thruster produces no thrust. Thrust is held over a physics step (from the mid-step shaft speed).

Plain Python floats on purpose, and a closure per vehicle holding its constants: for a 12-state model
this is several times faster than numpy, which is what lets the physics run at hundreds of times real
time at 100 Hz.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from common.geometry import DiscIndex
from common.mathutil import TWO_PI
from common.vehicle import VehicleParams

GRAVITY = 9.81
#: |J| beyond this is clamped: the K_T polynomials are fitted for moderate advance ratios only.
J_MAX = 1.0
#: The K_T shape factor is kept within these bounds (no negative thrust from a polynomial's tail).
SHAPE_MIN, SHAPE_MAX = 0.0, 2.0

Deriv = Callable[..., tuple[float, ...]]


@dataclass(frozen=True)
class PlantParams:
    mass_kg: float
    inertia: tuple[float, float, float]
    added_mass: tuple[float, ...]  # 6, diagonal
    d_lin: tuple[float, ...]  # 6
    d_quad: tuple[float, ...]  # 6
    cog: tuple[float, float, float]
    cob: tuple[float, float, float]
    net_buoyancy_n: float
    config: tuple[tuple[float, ...], ...]  # 6 rows (surge, sway, heave, roll, pitch, yaw) x n thrusters
    k_forward: tuple[float, ...]
    k_reverse: tuple[float, ...]
    kt_forward: tuple[float, ...]  # K_T(J) / K_T(0) polynomial coefficients, a0 = 1
    kt_reverse: tuple[float, ...]
    diameter: tuple[float, ...]
    max_rpm: tuple[float, ...]
    thruster_tc_s: float
    hull_radius_m: float
    max_power_w: tuple[float, ...] = ()
    channels: tuple[tuple[int, ...], ...] = ()
    _cache: dict[str, object] = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_thrusters(self) -> int:
        return len(self.k_forward)

    @property
    def mass4(self) -> tuple[float, float, float, float]:
        """Total mass in surge, sway, heave and yaw (for hand-worked checks)."""
        a = self.added_mass
        m = self.mass_kg
        return (m + a[0], m + a[1], m + a[2], self.inertia[2] + a[5])

    @cached_property
    def deriv(self) -> Deriv:
        return _make_deriv(self)

    @cached_property
    def thruster_table(self) -> tuple[tuple[float, ...], ...]:
        """Per thruster: max rpm, k forward, k reverse, diameter, and its axis (for the advance ratio)."""
        c = self.config
        return tuple(
            (self.max_rpm[i], self.k_forward[i], self.k_reverse[i], self.diameter[i], c[0][i], c[1][i], c[2][i])
            for i in range(self.n_thrusters)
        )

    @cached_property
    def kt_reversed(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The K_T shape polynomials forward and reverse, highest power first (Horner's order)."""
        return tuple(reversed(self.kt_forward)), tuple(reversed(self.kt_reverse))

    @cached_property
    def thrusters_fn(self) -> ThrustFn | None:
        """:func:`_make_thrusters` for this vehicle (None: its constants are not all finite)."""
        return _make_thrusters(self)

    @cached_property
    def config_sparse(self) -> tuple[tuple[int, int, float], ...]:
        """The configuration matrix's non-zero entries (row, thruster, coefficient)."""
        return tuple((r, i, x) for r, row in enumerate(self.config) for i, x in enumerate(row) if x != 0.0)


def plant_params(v: VehicleParams, net_buoyancy_n: float | None = None) -> PlantParams:
    t = v.thrusters

    def shape(poly: list[float]) -> tuple[float, ...]:
        return tuple(c / poly[0] for c in poly)

    return PlantParams(
        mass_kg=v.mass_kg,
        inertia=tuple(v.inertia),  # type: ignore[arg-type]
        added_mass=tuple(v.added_mass),
        d_lin=tuple(v.linear_damping),
        d_quad=tuple(v.quadratic_damping),
        cog=tuple(v.cog_m),  # type: ignore[arg-type]
        cob=tuple(v.cob_m),  # type: ignore[arg-type]
        net_buoyancy_n=v.net_buoyancy_n if net_buoyancy_n is None else net_buoyancy_n,
        config=tuple(tuple(r) for r in t.configuration),
        k_forward=tuple(t.k_forward),
        k_reverse=tuple(t.k_reverse),
        kt_forward=shape(t.kt_forward),
        kt_reverse=shape(t.kt_reverse),
        diameter=tuple(t.diameter_m),
        max_rpm=tuple(t.max_rpm),
        thruster_tc_s=t.time_constant_s,
        hull_radius_m=v.hull_radius_m,
        max_power_w=tuple(t.max_power_w or ()),
        channels=tuple(tuple(c) for c in t.channels or ()),
    )


class State(NamedTuple):
    """Pose in NED (depth positive down; psi heading, phi roll, theta pitch), body velocities, each
    thruster's shaft speed (rpm) and the thrust it produced over the last step (N). A NamedTuple:
    cheap to build, which matters at tens of thousands of steps a second."""

    north: float
    east: float
    depth: float
    psi: float
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    r: float = 0.0
    rpm: tuple[float, ...] = ()
    phi: float = 0.0
    theta: float = 0.0
    p: float = 0.0
    q: float = 0.0
    thrust: tuple[float, ...] = ()

    def speed(self) -> float:
        """Speed over ground, m/s."""
        return math.sqrt(self.u * self.u + self.v * self.v + self.w * self.w)


@dataclass(frozen=True)
class Environment:
    """What the step runs under: the water current (NED, m/s), the seabed's depth, an external force
    on the vehicle (NED, N; the tether) and which thrusters have failed (0-based)."""

    current_n: float = 0.0
    current_e: float = 0.0
    current_d: float = 0.0
    seabed_depth: float = 1e9
    force_n: float = 0.0
    force_e: float = 0.0
    force_d: float = 0.0
    failed: frozenset[int] = frozenset()


def _poly(c: tuple[float, ...], x: float) -> float:
    y = 0.0
    for a in reversed(c):
        y = y * x + a
    return y


def thrust_of(
    rpm: float,
    k_fwd: float,
    k_rev: float,
    va: float = 0.0,
    diameter: float = 1.0,
    kt_fwd: tuple[float, ...] = (1.0,),
    kt_rev: tuple[float, ...] = (1.0,),
) -> float:
    """Thrust of one thruster at shaft speed ``rpm`` with the water coming in at ``va`` along its axis."""
    n = rpm / 60.0
    if n == 0.0:
        return 0.0
    j = va / (n * diameter)
    j = J_MAX if j > J_MAX else (-J_MAX if j < -J_MAX else j)
    if n > 0.0:
        k, sh = k_fwd, _poly(kt_fwd, j)
    else:
        k, sh = k_rev, _poly(kt_rev, j)
    sh = SHAPE_MIN if sh < SHAPE_MIN else (SHAPE_MAX if sh > SHAPE_MAX else sh)
    return k * sh * abs(n) * n


def thrusts(rpm: tuple[float, ...], p: PlantParams) -> tuple[float, ...]:
    """Bollard (J = 0) thrust per thruster."""
    return tuple(thrust_of(x, p.k_forward[i], p.k_reverse[i]) for i, x in enumerate(rpm))


def generalized_force(f: tuple[float, ...], p: PlantParams) -> tuple[float, ...]:
    """tau = T f in all six DOF."""
    return tuple(sum(row[i] * f[i] for i in range(len(f))) for row in p.config)


def _mass_inverse(P: PlantParams) -> np.ndarray:
    m = P.mass_kg
    ix, iy, iz = P.inertia
    xg, yg, zg = P.cog
    mrb = np.array(
        [
            [m, 0, 0, 0, m * zg, -m * yg],
            [0, m, 0, -m * zg, 0, m * xg],
            [0, 0, m, m * yg, -m * xg, 0],
            [0, -m * zg, m * yg, ix, 0, 0],
            [m * zg, 0, -m * xg, 0, iy, 0],
            [-m * yg, m * xg, 0, 0, 0, iz],
        ],
        dtype=float,
    )
    mi = np.linalg.inv(mrb + np.diag(P.added_mass))
    mi[np.abs(mi) < 1e-15] = 0.0
    return mi


def _make_deriv(P: PlantParams, general: bool = False) -> Deriv:
    """The right-hand side for one vehicle, its constants bound in a closure:
    f(phi, theta, psi, u, v, w, p, q, r, tau (6), current NED (3)) -> (eta_dot, nu_dot).
    Position does not enter the dynamics, so it is not an argument. With the centres of gravity and
    buoyancy on the z axis (both shipped vehicles) a specialised closure drops the terms that are
    zero; ``general`` forces the full one (the tests check that both agree)."""
    m = P.mass_kg
    ix, iy, iz = P.inertia
    xg, yg, zg = P.cog
    xb, yb, zb = P.cob
    a1, a2, a3, a4, a5, a6 = P.added_mass
    l1, l2, l3, l4, l5, l6 = P.d_lin
    q1, q2, q3, q4, q5, q6 = P.d_quad
    weight = m * GRAVITY
    buoy = weight + P.net_buoyancy_n
    wmb = weight - buoy
    gx, gy, gz = xg * weight - xb * buoy, yg * weight - yb * buoy, zg * weight - zb * buoy
    mi = _mass_inverse(P)
    rows = tuple(tuple((j, float(mi[i, j])) for j in range(6) if mi[i, j] != 0.0) for i in range(6))
    cos, sin = math.cos, math.sin
    on_z = xg == yg == xb == yb == 0.0 and not general

    def f_general(
        phi: float, th: float, psi: float, u: float, v: float, w: float, p: float, q: float, r: float,
        tx: float, ty: float, tz: float, tk: float, tm: float, tn: float, cn: float, ce: float, cd: float,
    ) -> tuple[float, ...]:  # fmt: skip
        cph, sph, cth, sth, cps, sps = cos(phi), sin(phi), cos(th), sin(th), cos(psi), sin(psi)
        r11 = cps * cth
        r12 = cps * sth * sph - sps * cph
        r13 = sps * sph + cps * cph * sth
        r21 = sps * cth
        r22 = cps * cph + sps * sth * sph
        r23 = sps * sth * cph - cps * sph
        r31, r32, r33 = -sth, cth * sph, cth * cph
        # current in the body frame, velocity relative to the water
        uc = r11 * cn + r21 * ce + r31 * cd
        vc = r12 * cn + r22 * ce + r32 * cd
        wc = r13 * cn + r23 * ce + r33 * cd
        ur, vr, wr = u - uc, v - vc, w - wc
        # rigid-body Coriolis: m [w x v + w x (w x r_g)] and w x (I w) + m r_g x (w x v)
        wvx, wvy, wvz = q * w - r * v, r * u - p * w, p * v - q * u
        wgx, wgy, wgz = q * zg - r * yg, r * xg - p * zg, p * yg - q * xg
        crx = m * (wvx + q * wgz - r * wgy)
        cry = m * (wvy + r * wgx - p * wgz)
        crz = m * (wvz + p * wgy - q * wgx)
        crk = (iz - iy) * q * r + m * (yg * wvz - zg * wvy)
        crm = (ix - iz) * r * p + m * (zg * wvx - xg * wvz)
        crn = (iy - ix) * p * q + m * (xg * wvy - yg * wvx)
        # added-mass Coriolis of the relative motion: [w x a1 ; v_r x a1 + w x a2]
        b1, b2, b3 = a1 * ur, a2 * vr, a3 * wr
        b4, b5, b6 = a4 * p, a5 * q, a6 * r
        cax = q * b3 - r * b2
        cay = r * b1 - p * b3
        caz = p * b2 - q * b1
        cak = vr * b3 - wr * b2 + q * b6 - r * b5
        cam = wr * b1 - ur * b3 + r * b4 - p * b6
        can = ur * b2 - vr * b1 + p * b5 - q * b4
        # the current turning with the body: M_A (w x nu_c)
        kx, ky, kz = a1 * (q * wc - r * vc), a2 * (r * uc - p * wc), a3 * (p * vc - q * uc)
        # restoring forces g(eta)
        cc, cs = cth * cph, cth * sph
        h = (
            tx - crx - cax - kx - (l1 + q1 * abs(ur)) * ur - wmb * sth,
            ty - cry - cay - ky - (l2 + q2 * abs(vr)) * vr + wmb * cs,
            tz - crz - caz - kz - (l3 + q3 * abs(wr)) * wr + wmb * cc,
            tk - crk - cak - (l4 + q4 * abs(p)) * p + gy * cc - gz * cs,
            tm - crm - cam - (l5 + q5 * abs(q)) * q - gz * sth - gx * cc,
            tn - crn - can - (l6 + q6 * abs(r)) * r + gx * cs + gy * sth,
        )
        du, dv, dw, dp, dq, dr = (sum(c * h[j] for j, c in row) for row in rows)
        cth = cth if cth > 1e-6 else 1e-6  # keep the Euler-angle kinematics finite at +-90 deg pitch
        a = q * sph + r * cph
        return (
            r11 * u + r12 * v + r13 * w, r21 * u + r22 * v + r23 * w, r31 * u + r32 * v + r33 * w,
            p + a * sth / cth, q * cph - r * sph, a / cth,
            du, dv, dw, dp, dq, dr,
        )  # fmt: skip

    sparse = ((0, 0), (0, 4), (1, 1), (1, 3), (2, 2), (3, 1), (3, 3), (4, 0), (4, 4), (5, 5))
    if not on_z or any(mi[i, j] != 0.0 for i in range(6) for j in range(6) if (i, j) not in sparse):
        return f_general
    m00, m04, m11, m13, m22, m31, m33, m40, m44, m55 = (float(mi[i, j]) for i, j in sparse)
    mzg = m * zg
    izy, ixz, iyx = iz - iy, ix - iz, iy - ix

    def f_on_z(
        phi: float, th: float, psi: float, u: float, v: float, w: float, p: float, q: float, r: float,
        tx: float, ty: float, tz: float, tk: float, tm: float, tn: float, cn: float, ce: float, cd: float,
    ) -> tuple[float, ...]:  # fmt: skip
        # the same terms as f_general with x_g = y_g = x_b = y_b = 0 and M^-1's zeros dropped
        cph, sph, cth, sth, cps, sps = cos(phi), sin(phi), cos(th), sin(th), cos(psi), sin(psi)
        r11 = cps * cth
        r12 = cps * sth * sph - sps * cph
        r13 = sps * sph + cps * cph * sth
        r21 = sps * cth
        r22 = cps * cph + sps * sth * sph
        r23 = sps * sth * cph - cps * sph
        r32, r33 = cth * sph, cth * cph
        if cn or ce or cd:
            uc = r11 * cn + r21 * ce - sth * cd
            vc = r12 * cn + r22 * ce + r32 * cd
            wc = r13 * cn + r23 * ce + r33 * cd
            ur, vr, wr = u - uc, v - vc, w - wc
            kx, ky, kz = a1 * (q * wc - r * vc), a2 * (r * uc - p * wc), a3 * (p * vc - q * uc)
        else:
            ur, vr, wr = u, v, w
            kx = ky = kz = 0.0
        wvx, wvy, wvz = q * w - r * v, r * u - p * w, p * v - q * u
        b1, b2, b3 = a1 * ur, a2 * vr, a3 * wr
        b4, b5, b6 = a4 * p, a5 * q, a6 * r
        h1 = tx - m * (wvx + r * p * zg) - q * b3 + r * b2 - kx - (l1 + q1 * abs(ur)) * ur - wmb * sth
        h2 = ty - m * (wvy + r * q * zg) - r * b1 + p * b3 - ky - (l2 + q2 * abs(vr)) * vr + wmb * r32
        h3 = tz - m * (wvz - (p * p + q * q) * zg) - p * b2 + q * b1 - kz - (l3 + q3 * abs(wr)) * wr + wmb * r33
        h4 = tk - izy * q * r + mzg * wvy - vr * b3 + wr * b2 - q * b6 + r * b5 - (l4 + q4 * abs(p)) * p - gz * r32
        h5 = tm - ixz * r * p - mzg * wvx - wr * b1 + ur * b3 - r * b4 + p * b6 - (l5 + q5 * abs(q)) * q - gz * sth
        h6 = tn - iyx * p * q - ur * b2 + vr * b1 - p * b5 + q * b4 - (l6 + q6 * abs(r)) * r
        cth = cth if cth > 1e-6 else 1e-6
        a = q * sph + r * cph
        return (
            r11 * u + r12 * v + r13 * w, r21 * u + r22 * v + r23 * w, -sth * u + r32 * v + r33 * w,
            p + a * sth / cth, q * cph - r * sph, a / cth,
            m00 * h1 + m04 * h5, m11 * h2 + m13 * h4, m22 * h3, m31 * h2 + m33 * h4, m40 * h1 + m44 * h5, m55 * h6,
        )  # fmt: skip

    return f_on_z


#: (rpm command, rpm at the start, lag factor, u, v, w relative to the water, failed) -> (rpm at the end,
#: thrust per thruster, tau in six DOF)
ThrustFn = Callable[..., tuple[tuple[float, ...], tuple[float, ...], float, float, float, float, float, float]]


def _make_thrusters(P: PlantParams) -> ThrustFn | None:
    """The thruster part of :func:`step` (saturation, lag, thrust at the advance ratio, tau = T f) for one
    vehicle, unrolled over its thrusters with its constants written in: the loop over the thruster table
    and the sparse configuration, without the loop. The operations and their order are the loop's
    (tests/services/verdandi/test_dynamics_fast.py checks it bit for bit). None if a constant is not
    finite (its repr would not be a literal): step then runs the loop."""
    ktf, ktr = P.kt_reversed
    consts = [*P.max_rpm, *P.k_forward, *P.k_reverse, *P.diameter, *ktf, *ktr, *(x for r in P.config for x in r)]
    if not all(math.isfinite(x) for x in consts):
        return None

    def horner(poly: tuple[float, ...]) -> str:
        expr = "0.0"
        for c in poly:
            expr = f"({expr}) * j + {c!r}"
        return expr

    src = ["def thrusters(rpm_cmd, rpm0, a, u, v, w, failed):"]
    add = src.append
    for i, (lim, kf, kr, dia, ax, ay, az) in enumerate(P.thruster_table):
        add(f"    c = rpm_cmd[{i}]")
        add(f"    c = {lim!r} if c > {lim!r} else ({-lim!r} if c < {-lim!r} else c)")
        add(f"    dead = failed and {i} in failed")
        add("    if dead:")
        add("        c = 0.0")
        add(f"    r = rpm0[{i}]")
        add(f"    r{i} = c + (r - c) * a")
        add(f"    n = (r + r{i}) / 120.0")
        add("    if n == 0.0 or dead:")
        add(f"        f{i} = 0.0")
        add("    else:")
        add(f"        j = ({ax!r} * u + {ay!r} * v + {az!r} * w) / (n * {dia!r})")
        add("        j = J_MAX if j > J_MAX else (-J_MAX if j < -J_MAX else j)")
        add("        if n > 0.0:")
        add(f"            sh = {horner(ktf)}")
        add("            sh = SHAPE_MIN if sh < SHAPE_MIN else (SHAPE_MAX if sh > SHAPE_MAX else sh)")
        add(f"            f{i} = {kf!r} * sh * n * n")
        add("        else:")
        add(f"            sh = {horner(ktr)}")
        add("            sh = SHAPE_MIN if sh < SHAPE_MIN else (SHAPE_MAX if sh > SHAPE_MAX else sh)")
        add(f"            f{i} = {-kr!r} * sh * n * n")
    for row in range(6):
        add(f"    t{row} = 0.0")
    for row, i, coef in P.config_sparse:
        add(f"    t{row} = t{row} + {coef!r} * f{i}")
    nthr = P.n_thrusters
    rpm1 = "".join(f"r{i}, " for i in range(nthr))
    f = "".join(f"f{i}, " for i in range(nthr))
    add(f"    return ({rpm1}), ({f}), t0, t1, t2, t3, t4, t5")
    namespace = {"J_MAX": J_MAX, "SHAPE_MIN": SHAPE_MIN, "SHAPE_MAX": SHAPE_MAX}
    exec(compile("\n".join(src), f"<thrusters of {nthr}>", "exec"), namespace)  # our own source, constants by repr
    return namespace["thrusters"]  # type: ignore[return-value]


def step(state: State, rpm_cmd: tuple[float, ...], env: Environment, p: PlantParams, dt: float) -> State:
    """Advance one physics step: saturation and the exact first-order thruster lag, thrust from the
    mid-step shaft speed at the step's advance ratios, then RK4 of the rigid-body model with thrust
    and environment held over the step. Pure: same inputs, same output.

    Written for speed (it runs ten times per control step), with every floating-point operation in the
    order of the straightforward form (tests/services/verdandi/test_dynamics_fast.py keeps that form and
    checks the two agree bit for bit): the state and the stage derivatives are unpacked into locals once
    instead of indexed, and the result is built with ``tuple.__new__`` (a NamedTuple's ``__new__`` is a
    Python call)."""
    north, east, depth, psi, u0, v0, w0, r0, rpm0, f0, t0, p0, q0, _ = state
    table = p.thruster_table
    if not rpm0:
        rpm0 = (0.0,) * len(table)
    a = p._cache.get(dt)
    if a is None:
        a = p._cache[dt] = math.exp(-dt / p.thruster_tc_s)  # type: ignore[assignment]
    failed = env.failed
    cn, ce, cd = env.current_n, env.current_e, env.current_d
    u, v, w = u0, v0, w0
    if cn or ce or cd:  # the current in the body frame, for the advance ratios
        cph, sph, cth, sth = math.cos(f0), math.sin(f0), math.cos(t0), math.sin(t0)
        cps, sps = math.cos(psi), math.sin(psi)
        u -= cps * cth * cn + sps * cth * ce - sth * cd
        v -= (cps * sth * sph - sps * cph) * cn + (cps * cph + sps * sth * sph) * ce + cth * sph * cd
        w -= (sps * sph + cps * cph * sth) * cn + (sps * sth * cph - cps * sph) * ce + cth * cph * cd
    fast = p.thrusters_fn
    if fast is not None:
        rpm1, f, tx, ty, tz, tk, tm, tn = fast(rpm_cmd, rpm0, a, u, v, w, failed)
    else:
        ktf, ktr = p.kt_reversed
        cubic = len(ktf) == len(ktr) == 4
        rpm1_: list[float] = []
        f_: list[float] = []
        keep, thrust = rpm1_.append, f_.append
        for i, (lim, kf, kr, dia, ax, ay, az) in enumerate(table):
            c = rpm_cmd[i]
            c = lim if c > lim else (-lim if c < -lim else c)
            dead = failed and i in failed
            if dead:
                c = 0.0
            r_0 = rpm0[i]
            r1 = c + (r_0 - c) * a
            keep(r1)
            n = (r_0 + r1) / 120.0  # mid-step, rev/s
            if n == 0.0 or dead:
                thrust(0.0)
                continue
            j = (ax * u + ay * v + az * w) / (n * dia)
            j = J_MAX if j > J_MAX else (-J_MAX if j < -J_MAX else j)
            if n > 0.0:
                k, poly = kf, ktf
            else:
                k, poly = kr, ktr
            if cubic:  # Horner's loop unrolled: the same operations
                k3, k2, k1, k0 = poly
                sh = (((0.0 * j + k3) * j + k2) * j + k1) * j + k0
            else:
                sh = 0.0
                for coef in poly:
                    sh = sh * j + coef
            sh = SHAPE_MIN if sh < SHAPE_MIN else (SHAPE_MAX if sh > SHAPE_MAX else sh)
            thrust(k * sh * n * n if n > 0.0 else -k * sh * n * n)
        tau = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        for row, i, coef in p.config_sparse:
            tau[row] += coef * f_[i]
        tx, ty, tz, tk, tm, tn = tau
        rpm1, f = tuple(rpm1_), tuple(f_)
    # external force (NED) into the body frame, added to the thrust
    fn_, fe_, fd_ = env.force_n, env.force_e, env.force_d
    if fn_ or fe_ or fd_:
        cph, sph, cth, sth, cps, sps = math.cos(f0), math.sin(f0), math.cos(t0), math.sin(t0), math.cos(psi), \
            math.sin(psi)  # fmt: skip
        tx += cps * cth * fn_ + sps * cth * fe_ - sth * fd_
        ty += (cps * sth * sph - sps * cph) * fn_ + (cps * cph + sps * sth * sph) * fe_ + cth * sph * fd_
        tz += (sps * sph + cps * cph * sth) * fn_ + (sps * sth * cph - cps * sph) * fe_ + cth * cph * fd_

    fx = p.deriv
    h = 0.5 * dt
    n1, e1, d1, a1, b1, c1, u1, v1, w1, p1, q1, r1 = fx(f0, t0, psi, u0, v0, w0, p0, q0, r0, tx, ty, tz, tk, tm, tn,
                                                        cn, ce, cd)  # fmt: skip
    n2, e2, d2, a2, b2, c2, u2, v2, w2, p2, q2, r2 = fx(
        f0 + h * a1, t0 + h * b1, psi + h * c1, u0 + h * u1, v0 + h * v1, w0 + h * w1,
        p0 + h * p1, q0 + h * q1, r0 + h * r1, tx, ty, tz, tk, tm, tn, cn, ce, cd,
    )  # fmt: skip
    n3, e3, d3, a3, b3, c3, u3, v3, w3, p3, q3, r3 = fx(
        f0 + h * a2, t0 + h * b2, psi + h * c2, u0 + h * u2, v0 + h * v2, w0 + h * w2,
        p0 + h * p2, q0 + h * q2, r0 + h * r2, tx, ty, tz, tk, tm, tn, cn, ce, cd,
    )  # fmt: skip
    n4, e4, d4, a4, b4, c4, u4, v4, w4, p4, q4, r4 = fx(
        f0 + dt * a3, t0 + dt * b3, psi + dt * c3, u0 + dt * u3, v0 + dt * v3, w0 + dt * w3,
        p0 + dt * p3, q0 + dt * q3, r0 + dt * r3, tx, ty, tz, tk, tm, tn, cn, ce, cd,
    )  # fmt: skip
    d6 = dt / 6.0
    d = depth + d6 * (d1 + 2.0 * (d2 + d3) + d4)
    w_ = w0 + d6 * (w1 + 2.0 * (w2 + w3) + w4)
    if d < 0.0:  # the sea surface: a buoyant vehicle floats there
        d = 0.0
        if w_ < 0.0:
            w_ = 0.0
    ps = psi + d6 * (c1 + 2.0 * (c2 + c3) + c4)
    return _new_state(State, (
        north + d6 * (n1 + 2.0 * (n2 + n3) + n4),
        east + d6 * (e1 + 2.0 * (e2 + e3) + e4),
        d,
        (ps + _PI) % _TWO_PI - _PI,  # wrap_angle, inlined
        u0 + d6 * (u1 + 2.0 * (u2 + u3) + u4),
        v0 + d6 * (v1 + 2.0 * (v2 + v3) + v4),
        w_,
        r0 + d6 * (r1 + 2.0 * (r2 + r3) + r4),
        rpm1,
        f0 + d6 * (a1 + 2.0 * (a2 + a3) + a4),
        t0 + d6 * (b1 + 2.0 * (b2 + b3) + b4),
        p0 + d6 * (p1 + 2.0 * (p2 + p3) + p4),
        q0 + d6 * (q1 + 2.0 * (q2 + q3) + q4),
        f,
    ))  # fmt: skip


_new_state = tuple.__new__
_PI = math.pi
_TWO_PI = TWO_PI


def thruster_power(rpm: tuple[float, ...], p: PlantParams) -> float:
    """Electrical power of the thrusters, W: each at its max_power_w times (|rpm| / max_rpm)^3."""
    if not p.max_power_w:
        return 0.0
    return sum(p.max_power_w[i] * (abs(x) / p.max_rpm[i]) ** 3 for i, x in enumerate(rpm))


def expand_command(rpm: tuple[float, ...], p: PlantParams) -> tuple[float, ...] | None:
    """A command with one rpm per thruster, or per command channel (e.g. Minerva's four, the vertical
    pair sharing one), as one rpm per thruster; None if it has neither length."""
    n = len(p.k_forward)
    if len(rpm) == n:
        return tuple(rpm)
    if p.channels and len(rpm) == len(p.channels):
        out = [0.0] * n
        for value, chan in zip(rpm, p.channels, strict=True):
            for i in chan:
                out[i] = value
        return tuple(out)
    return None


@dataclass(frozen=True)
class Contact:
    what: str  # "seabed" or "obstacle"
    obstacle_id: int | None
    north: float
    east: float
    depth: float


def resolve_contacts(
    s: State,
    seabed_depth: float,
    obstacles: list[tuple[int, float, float, float, float]],
    hull_radius: float,
    slope: tuple[float, float] = (0.0, 0.0),
    index: DiscIndex | None = None,
) -> tuple[State, list[Contact]]:
    """Solid seabed and obstacles: a hull sphere that penetrates is put back on the surface it hit and
    stopped there. ``seabed_depth`` is the seabed under the vehicle, ``slope`` its gradient (depth per
    metre north, east). Returns the corrected state and the contacts of this step.

    ``index`` (a DiscIndex of ``obstacles``) narrows the obstacles tested to those near the vehicle, so a
    step costs the same in a world of 4 or 4,000; the answer is the full scan's: the same obstacles are
    tested in list order, and after a push the rest are looked up again around the corrected position."""
    n, e, d = s.north, s.east, s.depth
    gn, ge = slope
    clearance = hull_radius * math.sqrt(1.0 + gn * gn + ge * ge)  # vertical gap that touches a tilted plane
    if index is not None:

        def near(north: float, east: float) -> list[int]:
            return index.near(north, east, hull_radius)
    else:
        every = list(range(len(obstacles)))

        def near(north: float, east: float) -> list[int]:
            return every

    cand = near(n, e)
    if d + clearance <= seabed_depth and not cand:
        return s, []
    contacts: list[Contact] = []
    u, v, w, r = s.u, s.v, s.w, s.r
    stopped = False
    if d + clearance > seabed_depth:
        d = seabed_depth - clearance
        w = min(w, 0.0)
        contacts.append(Contact("seabed", None, n, e, seabed_depth))
    k = 0
    while k < len(cand):
        i = cand[k]
        k += 1
        oid, on, oe, od, diam = obstacles[i]
        dn, de, dd = n - on, e - oe, d - od
        reach = diam / 2.0 + hull_radius
        if abs(dn) >= reach or abs(de) >= reach or abs(dd) >= reach:
            continue
        dist = math.sqrt(dn * dn + de * de + dd * dd)
        if dist < reach:
            scale = reach / dist if dist > 1e-9 else 1.0
            n, e, d = on + dn * scale, oe + de * scale, od + dd * scale
            stopped = True
            contacts.append(Contact("obstacle", oid, n, e, d))
            # the obstacles after this one are tested from the corrected position (looked up again there)
            cand, k = [j for j in near(n, e) if j > i], 0
    if not contacts:
        return s, contacts
    if stopped:
        u = v = w = r = 0.0
        return s._replace(north=n, east=e, depth=d, u=u, v=v, w=w, r=r, p=0.0, q=0.0), contacts
    return s._replace(north=n, east=e, depth=d, w=w), contacts
