"""The tuned fast paths of Verdandi's physics against their straightforward forms, bit for bit: random and
edge inputs (zero and saturated rpm, failed thrusters, current, tether force, NaN and inf, the surface),
and the contact test skipped clear of obstacles against the full scan."""

from __future__ import annotations

import dataclasses
import math
import random
import struct
from collections import Counter

import pytest

from common.mathutil import wrap_angle
from common.scenario import Scenario, load_scenario
from common.vehicle import load_vehicle
from services.verdandi_sim.dynamics import (
    J_MAX,
    SHAPE_MAX,
    SHAPE_MIN,
    Environment,
    PlantParams,
    State,
    plant_params,
    step,
)
from services.verdandi_sim.sim import Simulator
from tests.conftest import TRANSIT_DEMO

VEHICLES = [plant_params(load_vehicle(name)) for name in ("minerva", "bluerov2_heavy")]
#: with no rpm limit (a constant that is not finite): step runs its loop, not the unrolled thruster function
UNBOUNDED = dataclasses.replace(VEHICLES[0], max_rpm=(math.inf,) * VEHICLES[0].n_thrusters, _cache={})
#: ... and with K_T shapes that are not cubic (Horner's loop, not its unrolled form)
LINEAR = dataclasses.replace(UNBOUNDED, kt_forward=(1.0, -0.5), kt_reverse=(1.0, 0.25), _cache={})
assert UNBOUNDED.thrusters_fn is None and LINEAR.thrusters_fn is None and VEHICLES[0].thrusters_fn is not None


def bits(x: object) -> object:
    """Floats as their bit patterns (so NaN == NaN and -0.0 != 0.0), recursively through tuples."""
    if isinstance(x, float):
        return struct.pack("<d", x)
    if isinstance(x, tuple | list):
        return tuple(bits(y) for y in x)
    return x


def reference_step(state: State, rpm_cmd: tuple[float, ...], env: Environment, p: PlantParams, dt: float) -> State:
    """dynamics.step as it was before it was tuned for speed (verbatim): the reference it must equal."""
    nthr = len(p.k_forward)
    rpm0 = state.rpm or (0.0,) * nthr
    a = p._cache.get(dt)
    if a is None:
        a = p._cache[dt] = math.exp(-dt / p.thruster_tc_s)  # type: ignore[assignment]
    failed = env.failed
    phi, th, psi = state.phi, state.theta, state.psi
    cn, ce, cd = env.current_n, env.current_e, env.current_d
    u, v, w = state.u, state.v, state.w
    if cn or ce or cd:  # the current in the body frame, for the advance ratios
        cph, sph, cth, sth = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
        cps, sps = math.cos(psi), math.sin(psi)
        u -= cps * cth * cn + sps * cth * ce - sth * cd
        v -= (cps * sth * sph - sps * cph) * cn + (cps * cph + sps * sth * sph) * ce + cth * sph * cd
        w -= (sps * sph + cps * cph * sth) * cn + (sps * sth * cph - cps * sph) * ce + cth * cph * cd
    ktf, ktr = p.kt_forward, p.kt_reverse
    rpm1 = []
    f = []
    for i, (lim, kf, kr, dia, ax, ay, az) in enumerate(p.thruster_table):
        c = rpm_cmd[i]
        c = lim if c > lim else (-lim if c < -lim else c)
        if failed and i in failed:
            c = 0.0
        r0 = rpm0[i]
        r1 = c + (r0 - c) * a
        rpm1.append(r1)
        n = (r0 + r1) / 120.0  # mid-step, rev/s
        if n == 0.0 or (failed and i in failed):
            f.append(0.0)
            continue
        j = (ax * u + ay * v + az * w) / (n * dia)
        j = J_MAX if j > J_MAX else (-J_MAX if j < -J_MAX else j)
        if n > 0.0:
            k, poly = kf, ktf
        else:
            k, poly = kr, ktr
        sh = 0.0
        for coef in reversed(poly):
            sh = sh * j + coef
        sh = SHAPE_MIN if sh < SHAPE_MIN else (SHAPE_MAX if sh > SHAPE_MAX else sh)
        f.append(k * sh * n * n if n > 0.0 else -k * sh * n * n)
    tau = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for row, i, coef in p.config_sparse:
        tau[row] += coef * f[i]
    # external force (NED) into the body frame, added to the thrust
    fn_, fe_, fd_ = env.force_n, env.force_e, env.force_d
    if fn_ or fe_ or fd_:
        cph, sph, cth, sth, cps, sps = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th), math.cos(psi), \
            math.sin(psi)  # fmt: skip
        tau[0] += cps * cth * fn_ + sps * cth * fe_ - sth * fd_
        tau[1] += (cps * sth * sph - sps * cph) * fn_ + (cps * cph + sps * sth * sph) * fe_ + cth * sph * fd_
        tau[2] += (sps * sph + cps * cph * sth) * fn_ + (sps * sth * cph - cps * sph) * fe_ + cth * cph * fd_
    tx, ty, tz, tk, tm, tn = tau

    fx = p.deriv
    s = state
    f0, t0, s0, u0, v0, w0, p0, q0, r0 = s.phi, s.theta, s.psi, s.u, s.v, s.w, s.p, s.q, s.r
    h = 0.5 * dt
    k1 = fx(f0, t0, s0, u0, v0, w0, p0, q0, r0, tx, ty, tz, tk, tm, tn, cn, ce, cd)
    k2 = fx(
        f0 + h * k1[3], t0 + h * k1[4], s0 + h * k1[5], u0 + h * k1[6], v0 + h * k1[7], w0 + h * k1[8],
        p0 + h * k1[9], q0 + h * k1[10], r0 + h * k1[11], tx, ty, tz, tk, tm, tn, cn, ce, cd,
    )  # fmt: skip
    k3 = fx(
        f0 + h * k2[3], t0 + h * k2[4], s0 + h * k2[5], u0 + h * k2[6], v0 + h * k2[7], w0 + h * k2[8],
        p0 + h * k2[9], q0 + h * k2[10], r0 + h * k2[11], tx, ty, tz, tk, tm, tn, cn, ce, cd,
    )  # fmt: skip
    k4 = fx(
        f0 + dt * k3[3], t0 + dt * k3[4], s0 + dt * k3[5], u0 + dt * k3[6], v0 + dt * k3[7], w0 + dt * k3[8],
        p0 + dt * k3[9], q0 + dt * k3[10], r0 + dt * k3[11], tx, ty, tz, tk, tm, tn, cn, ce, cd,
    )  # fmt: skip
    d6 = dt / 6.0
    n = s.north + d6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
    e = s.east + d6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
    d = s.depth + d6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
    ph = f0 + d6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
    th2 = t0 + d6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
    ps = s0 + d6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
    u2 = u0 + d6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
    v2 = v0 + d6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7])
    w2 = w0 + d6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8])
    p2 = p0 + d6 * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9])
    q2 = q0 + d6 * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10])
    r2 = r0 + d6 * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11])
    if d < 0.0:  # the sea surface: a buoyant vehicle floats there
        d = 0.0
        if w2 < 0.0:
            w2 = 0.0
    return State(n, e, d, wrap_angle(ps), u2, v2, w2, r2, tuple(rpm1), ph, th2, p2, q2, tuple(f))


def outcome(fn: object, *args: object) -> object:
    """The result's bits, or the exception type it raised (inf into cos raises: both must raise alike)."""
    try:
        return bits(fn(*args))  # type: ignore[operator]
    except (ValueError, OverflowError, ZeroDivisionError) as exc:
        return type(exc)


def random_case(rng: random.Random, p: PlantParams) -> tuple[State, tuple[float, ...], Environment, float]:
    n = p.n_thrusters
    pick = rng.random

    def val(scale: float) -> float:
        r = pick()
        if r < 0.05:
            return 0.0
        if r < 0.07:
            return -0.0
        return rng.uniform(-scale, scale)

    rpm0 = () if pick() < 0.1 else tuple(val(2000.0) for _ in range(n))
    s = State(val(1e7), val(1e6), abs(val(30.0)) if pick() < 0.8 else val(0.05), val(4.0), val(2.0), val(1.0),
              val(1.0), val(1.0), rpm0, val(0.5), val(0.5), val(0.5), val(0.5))  # fmt: skip
    cmd = tuple(val(3000.0) for _ in range(n))
    failed = frozenset(i for i in range(n + 1) if pick() < 0.15)
    cur = (val(0.5), val(0.5), val(0.1)) if pick() < 0.6 else (0.0, 0.0, 0.0)
    force = (val(3000.0), val(3000.0), val(3000.0)) if pick() < 0.4 else (0.0, 0.0, 0.0)
    env = Environment(*cur, 1e9, *force, failed)
    return s, cmd, env, rng.choice((0.01, 0.005, 0.02, 0.1))


@pytest.mark.parametrize("p", [*VEHICLES, UNBOUNDED, LINEAR], ids=("minerva", "bluerov2_heavy", "unbounded", "linear"))
def test_step_equals_the_reference_bit_for_bit_on_random_inputs(p: PlantParams) -> None:
    rng = random.Random(17)
    for _ in range(3000):
        s, cmd, env, dt = random_case(rng, p)
        assert outcome(step, s, cmd, env, p, dt) == outcome(reference_step, s, cmd, env, p, dt)


@pytest.mark.parametrize("p", [*VEHICLES, UNBOUNDED, LINEAR], ids=("minerva", "bluerov2_heavy", "unbounded", "linear"))
def test_step_equals_the_reference_along_a_trajectory(p: PlantParams) -> None:
    """Chained steps (the state each produces is the next one's input), through the surface and back."""
    rng = random.Random(4)
    n = p.n_thrusters
    a = b = State(0.0, 0.0, 0.3, 0.0, rpm=(0.0,) * n)
    env = Environment(0.1, -0.05, 0.0, 1e9, 5.0, 0.0, -2.0, frozenset({1}))
    for k in range(2000):
        cmd = tuple(rng.uniform(-1600.0, 1600.0) for _ in range(n)) if k % 50 else (0.0,) * n
        a, b = step(a, cmd, env, p, 0.01), reference_step(b, cmd, env, p, 0.01)
        assert bits(a) == bits(b)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, J_MAX, SHAPE_MIN, SHAPE_MAX])
def test_step_equals_the_reference_on_extreme_values(bad: float) -> None:
    p = VEHICLES[0]
    n = p.n_thrusters
    base = State(1.0, 2.0, 3.0, 0.5, 0.1, 0.2, 0.3, 0.4, (100.0,) * n, 0.01, 0.02, 0.03, 0.04)
    for field in range(len(base)):
        if field in (8, 13):  # rpm and thrust tuples
            s = base._replace(rpm=(bad,) * n) if field == 8 else base
        else:
            s = base._replace(**{base._fields[field]: bad})
        for env in (Environment(), Environment(bad, 0.0, 0.0), Environment(force_d=bad, failed=frozenset({0}))):
            for cmd in ((bad,) * n, (0.0,) * n, (1500.0, -1500.0) * (n // 2) + (1.0,) * (n % 2)):
                assert outcome(step, s, cmd, env, p, 0.01) == outcome(reference_step, s, cmd, env, p, 0.01)


def crowded(seed: int, slope: tuple[float, float]) -> Scenario:
    """transit_demo with obstacles round the start and the seabed close under it."""
    rng = random.Random(seed)
    d = load_scenario(TRANSIT_DEMO).model_dump(mode="json")
    st = d["vehicle"]["start"]
    obs = []
    for i in range(12):  # a ring 2.5 to 6 m round the start: clear of the start, in reach of the random motion
        a, r = rng.uniform(0.0, 2.0 * math.pi), rng.uniform(2.5, 6.0)
        obs.append({"id": i, "north": st["north"] + r * math.cos(a), "east": st["east"] + r * math.sin(a),
                    "depth": st["depth"] + rng.uniform(-1.0, 1.0), "diameter": rng.uniform(0.2, 2.5)})  # fmt: skip
    d["world"].update(obstacles=obs, seabed_depth=st["depth"] + 1.5, seabed_slope={"north": slope[0], "east": slope[1]})
    return Scenario.model_validate(d)


def test_the_contact_tests_box_changes_nothing() -> None:
    """Simulator.advance reads the contact test's candidates from a box round the vehicle and skips the test
    in a box with none: the same states and contacts as the full scan (``spatial_index=False``), while
    random thrust pushes it into obstacles and the seabed (flat and sloping), and a new obstacle replaces
    the index."""
    hits: Counter[str] = Counter()
    boxed: Counter[bool] = Counter()
    for seed, slope in [(1, (0.0, 0.0)), (2, (0.05, -0.03)), (3, (0.0, 0.2))]:
        sc = crowded(seed, slope)
        v = load_vehicle(sc.vehicle.model)
        fast, full = Simulator(sc, v), Simulator(sc, v, spatial_index=False)
        rng = random.Random(seed)
        n = fast.params.n_thrusters
        for k in range(400):
            if k == 200:
                extra = (99, fast.state.north + 1.0, fast.state.east, fast.state.depth, 1.0)
                fast.obstacles = [*fast.obstacles, extra]
                full.obstacles = [*full.obstacles, extra]
            if k % 25 == 0:  # held for a while, so it gets somewhere
                cmd = tuple(rng.uniform(-1500.0, 1500.0) for _ in range(n))
            a, b = fast.advance(cmd), full.advance(cmd)
            assert a == b
            assert bits(tuple(fast.state)) == bits(tuple(full.state))
            assert fast.contacts_active == full.contacts_active
            hits.update(c.what for c in a)
            box = fast._box
            boxed[box is None or bool(box.candidates)] += 1
    # every path was taken: contacts with both, the test skipped (a box with no obstacle) and read from a box
    assert hits["obstacle"] > 0 and hits["seabed"] > 0 and boxed[False] > 0 and boxed[True] > 0
