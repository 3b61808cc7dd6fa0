"""Njord's pure control chain, open and closed loop (Verdandi's dynamics called in-process)."""

import itertools
import math

import numpy as np
import pytest

from common.mathutil import bearing, body_to_ned, ned_to_body, wrap_angle
from common.messages import Measurement, Sensors, Setpoint
from common.scenario import load_scenario
from common.vehicle import load_vehicle
from services.njord_control.control import Allocator, Controller, GuidanceLimits, Observer, Reference, guide
from services.verdandi_sim.sim import Simulator
from tests.conftest import TRANSIT_DEMO

V = load_vehicle("minerva")
SC = load_scenario(TRANSIT_DEMO)


def test_wrap_angle():
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(math.radians(-170) - math.radians(170)) == pytest.approx(math.radians(20))
    assert bearing(0, 0, 0, 1) == pytest.approx(math.pi / 2)


def test_rotations_invert():
    x, y = ned_to_body(*body_to_ned(1.0, 2.0, 0.7), 0.7)
    assert (x, y) == pytest.approx((1.0, 2.0))


def test_allocation_reproduces_the_demanded_force():
    a = Allocator.for_vehicle(V)
    tau = (30.0, -10.0, 20.0, 5.0)
    rpm, sat = a.allocate(tau)
    assert not sat
    f = [(a.k_fwd[i] if r >= 0 else a.k_rev[i]) * (r / 60) * abs(r / 60) for i, r in enumerate(rpm)]
    assert a.t4 @ np.array(f) == pytest.approx(np.array(tau), abs=1e-9)


def test_allocation_saturates_and_keeps_direction():
    a = Allocator.for_vehicle(V)
    rpm, sat = a.allocate((5000.0, 0.0, 2000.0, 0.0))
    assert sat and max(abs(r) for r in rpm) <= 1500 + 1e-9
    f = [(a.k_fwd[i] if r >= 0 else a.k_rev[i]) * (r / 60) * abs(r / 60) for i, r in enumerate(rpm)]
    tau = a.t4 @ np.array(f)
    assert tau[2] / tau[0] == pytest.approx(2000 / 5000, rel=1e-6)


def _sensors(k, n=0.0, e=0.0, d=10.0, psi=0.0, bad: str | None = None) -> Sensors:
    vals = dict(depth=d, altitude=30.0, heading=psi, yaw_rate=0.0, north=n, east=e, surge=0.0, sway=0.0)
    ms = {f: Measurement(value=math.nan if f == bad else v, t_s=k * 0.1) for f, v in vals.items()}
    return Sensors(step=k, t_s=k * 0.1, **ms)


def test_observer_rejects_nan_and_dead_reckons():
    ob = Observer()
    ob.update(_sensors(0, n=5.0), 0.1)
    for k in range(1, 10):
        nav = ob.update(_sensors(k, n=math.nan if k > 4 else 5.0, bad="north" if k > 4 else None), 0.1)
    assert nav is not None and nav.north == pytest.approx(5.0) and ob.rejected == 5
    assert nav.quality < 1.0


def test_guidance_respects_speed_and_stops_on_target():
    ref = Reference(0, 0, 10, 0)
    sp = Setpoint(step=0, t_s=0, action="Transit", north=20, east=0, depth=10, heading=0, surge=0.3)
    top = 0.0
    for _ in range(2000):
        ref = guide(ref, sp, GuidanceLimits(), 0.1)
        top = max(top, math.hypot(ref.vn, ref.ve))
    assert top == pytest.approx(0.3) and ref.north == pytest.approx(20.0) and ref.vn == 0.0


def closed_loop(setpoint: Setpoint, seconds: float, start_heading_deg: float = 0.0):
    sc = SC.model_copy(
        update={
            "vehicle": SC.vehicle.model_copy(
                update={"start": SC.vehicle.start.model_copy(update={"heading": start_heading_deg})}
            )
        }
    )
    sim = Simulator(sc, V)
    ctl = Controller(V, V.net_buoyancy_n, sc.sim.step_s)
    trace = []
    for _ in range(round(seconds / sc.sim.step_s)):
        out = sim.outputs()
        sens, truth = out.sensors, out.truth
        _, rpm, _ = ctl.step(sens, setpoint)
        trace.append((truth, ctl.ref))
        sim.advance(tuple(rpm))
    return trace


def test_closed_loop_transit_20m_settles_without_overshoot():
    s0 = SC.vehicle.start
    sp = Setpoint(
        step=0, t_s=0, action="Transit", north=s0.north + 20, east=s0.east, depth=s0.depth, heading=0.0, surge=0.3
    )
    trace = closed_loop(sp, 150)
    final = trace[-1][0]
    assert math.hypot(final.north - sp.north, final.east - sp.east) < 1.0
    assert max(t.north for t, _ in trace) - sp.north < 0.5
    assert max(t.speed for t, _ in trace) < 0.35


def test_heading_across_pi_takes_the_short_way():
    s0 = SC.vehicle.start
    sp = Setpoint(
        step=0,
        t_s=0,
        action="StationKeeping",
        north=s0.north,
        east=s0.east,
        depth=s0.depth,
        heading=math.radians(-170),
        surge=0.0,
    )
    trace = closed_loop(sp, 60, start_heading_deg=170)
    headings = [math.degrees(t.heading) % 360 for t, _ in trace]
    assert all(165 <= h <= 195 for h in headings)  # never swings through 0 deg
    assert abs(wrap_angle(trace[-1][0].heading - sp.heading)) < math.radians(2)
    refs = [r.psi for _, r in trace]
    assert max(abs(wrap_angle(b - a)) for a, b in itertools.pairwise(refs)) < math.radians(1.0)
