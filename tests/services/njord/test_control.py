"""Njord's pure pieces, open loop: angles, allocation, reference model, observer, modes, mode queries."""

import itertools
import math

import numpy as np
import pytest

from common.allocation import ALLOCATORS, WeightedPinvAllocator, make_allocator
from common.mathutil import bearing, body_to_ned, ned_to_body, wrap_angle
from common.messages import ManualCommand, Measurement, NjordModeRequest, Sensors, Setpoint
from common.vehicle import ControlParams, load_vehicle
from services.njord_control.control import Controller, parse_mode_request
from services.njord_control.guidance import ReferenceModel, Target
from services.njord_control.observer import OBSERVERS, EkfObserver, ObserverNoise
from services.njord_control.sensor_health import SENSORS
from services.verdandi_sim.dynamics import thrust_of

V = load_vehicle("minerva")


def test_wrap_angle():
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(math.radians(-170) - math.radians(170)) == pytest.approx(math.radians(20))
    assert bearing(0, 0, 0, 1) == pytest.approx(math.pi / 2)


def test_rotations_invert():
    x, y = ned_to_body(*body_to_ned(1.0, 2.0, 0.7), 0.7)
    assert (x, y) == pytest.approx((1.0, 2.0))


# ------------------------------------------------------------------ allocation


def _produced(a: WeightedPinvAllocator, rpm: list[float], nu_r=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The generalized force the plant's own thrust model gives for ``rpm`` (Verdandi's function)."""
    t = V.thrusters
    va = a.axis @ np.asarray(nu_r)
    kt_f = tuple(c / t.kt_forward[0] for c in t.kt_forward)
    kt_r = tuple(c / t.kt_reverse[0] for c in t.kt_reverse)
    f = [
        thrust_of(r, t.k_forward[i], t.k_reverse[i], float(va[i]), t.diameter_m[i], kt_f, kt_r)
        for i, r in enumerate(rpm)
    ]
    return a.t4 @ np.array(f)


def test_registries_name_their_algorithms():
    assert "weighted_pinv" in ALLOCATORS and "ekf" in OBSERVERS
    with pytest.raises(ValueError, match="unknown allocator 'qp'"):
        make_allocator(V, "qp")


def test_allocation_reproduces_the_demanded_force_at_rest():
    a = make_allocator(V)
    tau = (30.0, -10.0, 20.0, 5.0)
    out = a.allocate(tau)
    assert not out.saturated and not any(out.thruster_saturated)
    assert _produced(a, out.rpm) == pytest.approx(np.array(tau), abs=1e-6)
    assert out.rpm[1] == pytest.approx(out.rpm[2])  # the vertical pair shares one channel on Minerva


def test_allocation_compensates_the_thrust_loss_with_advance_ratio():
    a = make_allocator(V)
    tau = (35.0, 0.0, 5.0, 0.0)  # the drag at 0.3 m/s
    nu_r = (0.3, 0.0, 0.0)
    out = a.allocate(tau, nu_r)
    assert _produced(a, out.rpm, nu_r)[0] == pytest.approx(35.0, rel=0.02)
    bollard = a.allocate(tau)  # the same demand with the water at rest needs less rpm
    assert out.rpm[3] > bollard.rpm[3] * 1.08
    assert _produced(a, bollard.rpm, nu_r)[0] < 0.85 * 35.0  # what ignoring J would have cost


def test_allocation_weights_shift_the_effort():
    w = [1.0, 4.0, 1.0, 1.0, 1.0]  # the starboard vertical made expensive: the vertical pair is redundant
    heavy = V.model_copy(update={"control": V.control.model_copy(update={"allocation_weights": w})})
    even = make_allocator(V).allocate((0.0, 0.0, 60.0, 0.0))
    costly = make_allocator(heavy).allocate((0.0, 0.0, 60.0, 0.0))
    assert abs(costly.rpm[1]) < abs(even.rpm[1]) and abs(costly.rpm[2]) > abs(even.rpm[2])
    assert _produced(make_allocator(heavy), costly.rpm)[[0, 1, 2, 3]] == pytest.approx([0, 0, 60, 0], abs=1e-6)


def test_saturation_keeps_heave_and_yaw_and_scales_surge():
    a = make_allocator(V)
    out = a.allocate((5000.0, 0.0, 200.0, 30.0))
    assert out.saturated and any(out.thruster_saturated)
    assert max(abs(r) for r in out.rpm) <= 1500 + 1e-9
    got = _produced(a, out.rpm)
    assert got[2] == pytest.approx(200.0, rel=1e-3) and got[3] == pytest.approx(30.0, rel=1e-3)
    assert 0 < got[0] < 5000.0 and out.scale_heave_yaw == 1.0 and out.scale_surge_sway < 1.0


def test_allocation_rejects_bad_input():
    with pytest.raises(ValueError, match="4 finite numbers"):
        make_allocator(V).allocate((1.0, math.nan, 0.0, 0.0))


# ------------------------------------------------------------------ guidance


def _run_ref(model: ReferenceModel, tg: Target, seconds: float) -> list:
    return [model.step(tg, 0.1) for _ in range(round(seconds / 0.1))]


def test_reference_model_is_smooth_speed_limited_and_stops_without_overshoot():
    m = ReferenceModel.at(ControlParams(), 0.0, 0.0, 10.0, 0.0)
    refs = _run_ref(m, Target(20.0, 0.0, 10.0, 0.0, speed=0.3), 200)
    speeds = [math.hypot(r.vn, r.ve) for r in refs]
    assert max(speeds) == pytest.approx(0.3, abs=1e-9)
    assert max(r.north for r in refs) <= 20.0 + 1e-3 and refs[-1].north == pytest.approx(20.0, abs=1e-3)
    assert max(abs(b - a) for a, b in itertools.pairwise(speeds)) <= 0.05 * 0.1 + 1e-12  # accel limited
    assert speeds[0] < 0.01  # no step in velocity at the start


def test_reference_model_limits_the_reactive_speed_and_the_diagonal():
    m = ReferenceModel.at(ControlParams(), 0.0, 0.0, 10.0, 0.0)
    refs = _run_ref(m, Target(10.0, 10.0, 12.0, math.pi / 4, speed=0.1, heave=0.05), 300)
    assert max(math.hypot(r.vn, r.ve) for r in refs) == pytest.approx(0.1, abs=1e-9)
    assert max(abs(r.vd) for r in refs) <= 0.05 + 1e-9
    assert all(abs(r.north - r.east) < 1e-9 for r in refs)  # a straight line


def test_heading_reference_takes_the_short_way_and_never_jumps():
    m = ReferenceModel.at(ControlParams(), 0.0, 0.0, 10.0, math.radians(170))
    refs = _run_ref(m, Target(0.0, 0.0, 10.0, math.radians(-170)), 60)
    psis = [r.psi for r in refs]
    assert all(math.degrees(p) % 360 >= 170 - 1e-6 and math.degrees(p) % 360 <= 190 + 0.5 for p in psis)
    assert max(abs(wrap_angle(b - a)) for a, b in itertools.pairwise(psis)) < math.radians(1.0)
    assert abs(wrap_angle(psis[-1] - math.radians(-170))) < math.radians(0.1)


def test_turn_first_holds_position_until_the_heading_is_on_course():
    p = ControlParams(turn_first=True, turn_first_tol_deg=10.0)
    m = ReferenceModel.at(p, 0.0, 0.0, 10.0, 0.0)
    tg = Target(0.0, 20.0, 10.0, math.pi / 2, speed=0.3)
    refs = _run_ref(m, tg, 120)
    moving = next(i for i, r in enumerate(refs) if math.hypot(r.north, r.east) > 0.05)
    assert abs(wrap_angle(refs[moving].psi - math.pi / 2)) <= math.radians(12)
    assert refs[-1].east == pytest.approx(20.0, abs=0.05)
    plain = _run_ref(ReferenceModel.at(ControlParams(), 0.0, 0.0, 10.0, 0.0), tg, 5)
    assert plain[-1].east > 0.05  # without the option it moves off at once


# ------------------------------------------------------------------ observer


#: The synthetic sensors below are noiseless (exact constants): so configured, or they would read as frozen.
QUIET = ObserverNoise(configured=tuple((s, 0.0) for s in SENSORS))


def _sensors(k, n=0.0, e=0.0, d=10.0, psi=0.0, bad: str | None = None, dt=0.1) -> Sensors:
    vals = dict(depth=d, altitude=30.0, heading=psi, yaw_rate=0.0, north=n, east=e, surge=0.0, sway=0.0)
    ms = {f: Measurement(value=math.nan if f == bad else v, t_s=k * dt) for f, v in vals.items()}
    return Sensors(step=k, t_s=k * dt, **ms)


def test_observer_rejects_nan_and_out_of_range_per_sensor_and_dead_reckons():
    ob = EkfObserver(V, V.net_buoyancy_n, QUIET)
    nav = None
    for k in range(60):
        bad = "north" if 20 <= k < 30 else None
        s = _sensors(k, n=5.0, bad=bad)
        if k == 40:
            s = s.model_copy(update={"depth": Measurement(value=-50.0, t_s=4.0)})
        nav = ob.update(s, 0.1)
    assert nav is not None and nav.north == pytest.approx(5.0, abs=0.05)
    assert ob.rejected["usbl"] == 10 and ob.rejected["depth"] == 1 and ob.rejected["dvl"] == 0
    assert nav.rejected == 11


def test_observer_gates_an_outlier_and_counts_it():
    ob = EkfObserver(V, V.net_buoyancy_n, QUIET)
    for k in range(50):
        nav = ob.update(_sensors(k, d=10.0 if k != 30 else 25.0), 0.1)
    assert nav is not None and nav.depth == pytest.approx(10.0, abs=0.02)
    assert ob.rejected["depth"] == 1


def test_observer_waits_for_a_fix_and_a_flagged_sample_is_not_a_rejection():
    ob = EkfObserver(V, V.net_buoyancy_n, QUIET)
    assert ob.update(_sensors(0, bad="heading"), 0.1) is None
    s = _sensors(1).model_copy(update={"surge": Measurement(value=math.nan, t_s=0.1, valid=False)})
    assert ob.update(s, 0.1) is not None
    assert ob.rejected["compass"] == 1 and ob.rejected["dvl"] == 0


# ------------------------------------------------------------------ modes and queries


def _sp(k: int, n: float, e: float) -> Setpoint:
    return Setpoint(step=k, t_s=k * 0.1, action="Transit", north=n, east=e, depth=10.0, heading=0.0, surge=0.3)


def test_autonomy_watchdog_keeps_station_with_an_alarm_and_resumes():
    ctl = Controller(V, V.net_buoyancy_n, 0.1, noise=QUIET)
    outs = []
    for k in range(60):
        sp = _sp(k, 10.0, 0.0) if k < 10 or k >= 40 else None
        outs.append(ctl.step(_sensors(k), sp if sp is not None else _sp(9, 10.0, 0.0)))
    assert [o.mode for o in outs[:19]] == ["autonomy"] * 19 and outs[5].alarm == ""
    assert outs[25].mode == "station_keeping" and "no setpoint" in outs[25].alarm
    assert outs[45].mode == "autonomy" and outs[45].alarm == ""


def test_mode_switches_are_validated_queued_and_applied():
    ctl = Controller(V, V.net_buoyancy_n, 0.1, noise=QUIET)
    ctl.step(_sensors(0), None)
    bad = ctl.request_mode(NjordModeRequest(mode="waypoint"))
    assert not bad.ok and "waypoints" in bad.message and ctl.mode == "autonomy"
    ok = ctl.request_mode(NjordModeRequest(mode="waypoint", waypoints=[[20.0, 0.0, 10.0]], speed=0.2))
    assert ok.ok and ctl.mode == "autonomy"  # queued, not yet applied
    out = ctl.step(_sensors(1), None)
    assert out.mode == "waypoint" and out.waypoint_index == 0
    assert ctl.request_mode(NjordModeRequest(mode="manual")).ok
    outs = []
    for k in range(2, 130):
        if k < 70:  # the joystick held forward for 7 s, then released
            ctl.set_manual(ManualCommand(surge=0.2), k * 0.1)
        outs.append(ctl.step(_sensors(k), None))
    assert all(o.mode == "manual" for o in outs)
    assert outs[66].ref.vn == pytest.approx(0.2)  # rates follow the joystick (acceleration-limited) ...
    assert outs[-1].ref.vn == pytest.approx(0.0, abs=1e-9)  # ... and stop when it goes quiet for 1 s
    assert outs[-1].ref.north > 0.5


def test_station_keeping_holds_the_pose_at_the_switch():
    ctl = Controller(V, V.net_buoyancy_n, 0.1, noise=QUIET)
    ctl.step(_sensors(0, n=3.0, e=4.0), None)
    ctl.request_mode(NjordModeRequest(mode="station_keeping"))
    out = ctl.step(_sensors(1, n=3.0, e=4.0), _sp(0, 50.0, 50.0))
    assert out.mode == "station_keeping"
    assert ctl.hold is not None and (ctl.hold.north, ctl.hold.east) == pytest.approx((3.0, 4.0), abs=0.05)


@pytest.mark.parametrize(
    "payload, fragment",
    [
        (b'{"mode": "warp"}', "mode"),
        (b"not json", "not valid JSON"),
        (b'{"mode": "waypoint", "waypoints": [[1, 2]]}', "waypoints[0] must be"),
        (b'{"mode": "manual", "speed": -1}', "speed"),
    ],
)
def test_bad_mode_queries_get_a_clear_error(payload, fragment):
    req, err = parse_mode_request(payload)
    assert req is None and err.startswith("bad mode request") and fragment in err


def test_empty_mode_query_is_a_status_query():
    assert parse_mode_request(b"") == (None, "")
    req, err = parse_mode_request(b'{"mode": "manual"}')
    assert req is not None and req.mode == "manual" and err == ""
