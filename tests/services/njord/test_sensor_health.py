"""Njord's sensor freeze and jump detection (issue 13): the pure rule, the observer dropping the sensor, and
the closed loop with Verdandi's simulator in-process (its sensors, its noise, its fault events)."""

from __future__ import annotations

import itertools
import math
import random

import pytest

from common.alarms import AlarmEdge, AlarmLatch, Fault
from common.messages import Measurement, Sensors
from common.scenario import FreezeSensor, SensorJump, SensorNoise, load_scenario
from common.vehicle import load_vehicle
from services.njord_control.__main__ import _active_alarms
from services.njord_control.control import Controller
from services.njord_control.observer import EkfObserver, ObserverNoise
from services.njord_control.sensor_health import (
    CLEAR_S,
    FREEZE_S,
    JUMP_SAMPLES,
    RESYNC_S,
    SENSORS,
    SensorFault,
    SensorHealth,
    configured_std,
)
from tests.conftest import TRANSIT_DEMO
from tests.njord_harness import Sample, fresh, run, scenario_with, setpoint_at

V = load_vehicle("minerva")
SC = load_scenario(TRANSIT_DEMO)
S0 = SC.vehicle.start
DT = SC.sim.step_s


# ------------------------------------------------------------------ the rule, pure


def _feed(h: SensorHealth, sensor: str, values: list[float], dt: float = 0.1) -> list[SensorFault | None]:
    """Feed fresh samples (all within the gate); the sensor's fault after each one."""
    out = []
    for j, v in enumerate(values):
        t = round(j * dt, 9)
        h.sample(sensor, t, (v,))
        h.judge(sensor, t, gated=False)
        out.append(h.tracks[sensor].fault)
    return out


def test_a_noisy_sensor_repeating_itself_is_frozen_after_half_a_second_and_back_after_two_healthy_seconds():
    rng = random.Random(3)
    noisy = [10.0 + rng.gauss(0.0, 0.02) for _ in range(20)]
    frozen = [noisy[-1]] * 10  # the driver hangs on the last sample: 10 fresh copies of it
    after = [10.0 + rng.gauss(0.0, 0.02) for _ in range(30)]
    h = SensorHealth()
    faults = _feed(h, "depth", noisy + frozen + after)
    first = next(j for j, f in enumerate(faults) if f is not None)
    # the run starts at sample 19 (the one copied): 0.5 s later is sample 24, the fifth copy
    assert first == 19 + round(FREEZE_S / 0.1)
    f = faults[first]
    assert f is not None and (f.code, f.key) == (Fault.SENSOR_FROZEN, "sensor_frozen/depth")
    assert f.detected_after_s == pytest.approx(FREEZE_S - 0.1)  # from the first copy, at sample 20
    back = next(j for j, f in enumerate(faults) if j > first and f is None)
    assert all(f is faults[first] for f in faults[first:back])  # one fault, held (one alarm)
    assert back == 30 + round(CLEAR_S / 0.1)  # healthy again after CLEAR_S of good samples
    assert not any(faults[back:])


def test_repeats_are_legitimate_without_noise_at_the_floor_and_between_a_slow_sensors_updates():
    quiet = SensorHealth(std=configured_std(SensorNoise(depth_m=0.0)))
    assert not any(_feed(quiet, "depth", [10.0] * 100))  # zero noise configured: a constant depth is fine
    h = SensorHealth()
    assert not any(_feed(h, "depth", [0.0] * 100))  # surfaced: the depth sensor reads its clamp, 0 m
    tiny = SensorHealth(std={**configured_std(SensorNoise()), "usbl": 1e-12})
    assert not tiny.can_freeze("usbl", (7036892.0, 570128.0))  # noise below the double's resolution there
    # through the observer: a 1 Hz USBL repeats its last sample with the old time stamp for nine steps
    ob = EkfObserver(V, V.net_buoyancy_n, ObserverNoise())
    rng = random.Random(5)
    usbl: tuple[Measurement, Measurement] | None = None
    for k in range(300):
        t = round(k * 0.1, 9)
        g = rng.gauss
        vals = dict(depth=10.0 + g(0, 0.02), heading=g(0, 0.003), yaw_rate=g(0, 0.001), surge=g(0, 0.005),
                    sway=g(0, 0.005), altitude=30.0 + g(0, 0.05))  # fmt: skip
        if k % 10 == 0 or usbl is None:
            usbl = tuple(Measurement(value=rng.gauss(0, 0.05), t_s=t) for _ in range(2))  # type: ignore[assignment]
        ms = {f: Measurement(value=v, t_s=t) for f, v in vals.items()}
        ob.update(Sensors(step=k, t_s=t, north=usbl[0], east=usbl[1], **ms), 0.1)
    assert ob.health.faults == [] and ob.total_rejected == 0


def test_a_run_outside_the_gate_is_a_jump_unless_the_sensor_is_repeating_and_a_long_one_resyncs():
    h = SensorHealth()
    rng = random.Random(2)
    for j in range(JUMP_SAMPLES):
        t = j * 1.0
        h.sample("usbl", t, (rng.gauss(0, 1), rng.gauss(0, 1)))
        assert h.judge("usbl", t, gated=True) is False
        assert h.dropped("usbl") == (j == JUMP_SAMPLES - 1)  # one or two outliers are only rejected
    f = h.faults[0]
    assert (f.code, f.sensor, f.key, f.detected_after_s) == (Fault.SENSOR_JUMP, "usbl", "sensor_jump/usbl", 2.0)
    resyncs = []
    for j in range(JUMP_SAMPLES, 75):
        h.sample("usbl", j * 1.0, (rng.gauss(0, 1), rng.gauss(0, 1)))
        resyncs.append(h.judge("usbl", j * 1.0, gated=True))
    # still out of the gate RESYNC_S after it was dropped: re-synchronise on it, once per RESYNC_S
    assert [JUMP_SAMPLES + i for i, r in enumerate(resyncs) if r] == [2 + RESYNC_S, 2 + 2 * RESYNC_S]
    # a noisy sensor repeating itself out of the gate is frozen, not jumping: one fault, one alarm
    h2 = SensorHealth()
    for j in range(8):
        h2.sample("depth", j * 0.1, (12.5,) if j else (12.4,))
        h2.judge("depth", j * 0.1, gated=j > 0)
    assert [f.code for f in h2.faults] == [Fault.SENSOR_FROZEN]


# ------------------------------------------------------------------ closed loop


def _edges(trace: list[Sample]) -> list[tuple[float, str, str]]:
    """The alarm edges the service would publish over the run (its latch over the step's active alarms)."""
    latch, out = AlarmLatch(), []
    for s in trace:
        out += [(s.truth.t_s, ch.edge.value, ch.code) for ch in latch.update(_active_alarms(s.out))]
    return out


def _transit(sc, seconds, **kw):
    sp = setpoint_at(S0.north + 20, S0.east, S0.depth + 3, 0.0, speed=0.3)
    return run(sc, V, seconds, fresh(sp, DT), **kw)


def _nav_error(s: Sample) -> tuple[float, float]:
    t, x = s.truth, s.out.nav
    assert x is not None
    return math.hypot(t.north - x.north, t.east - x.east), abs(t.depth - x.depth)


def test_no_false_alarm_over_a_long_healthy_noisy_run():
    sc = scenario_with(SC, current=(0.1, -0.05), seed=11)
    trace, ctl = _transit(sc, 240)
    assert _edges(trace) == []
    assert ctl.observer.total_rejected == 0 and ctl.observer.health.dropped_sensors == []


def _centimetres(s: Sensors) -> Sensors:
    """A depth sensor with 1 cm resolution: without noise it reads the same while the depth is held."""
    return s.model_copy(update={"depth": Measurement(value=round(s.depth.value, 2), t_s=s.depth.t_s)})


@pytest.mark.parametrize(("depth_noise", "fires"), [(0.0, False), (0.02, True)])
def test_a_zero_noise_constant_depth_hold_does_not_fire(depth_noise, fires):
    """Without noise configured, a constant reading is legitimate; the same readings from a sensor that is
    configured to be noisy are a freeze (the check, so the quiet case cannot pass for want of repeats)."""
    quiet = SensorNoise(depth_m=0, altitude_m=0, heading_deg=0, yaw_rate_deg_s=0, position_m=0, velocity_mps=0,
                        usbl_per_m=0)  # fmt: skip
    sc = SC.model_copy(update={"sensors": SC.sensors.model_copy(update={"noise": quiet})})
    sp = setpoint_at(S0.north, S0.east, S0.depth, 0.0, speed=0.0, action="StationKeeping")
    nz = ObserverNoise.from_sensor_noise(quiet.model_copy(update={"depth_m": depth_noise}))
    ctl = Controller(V, V.net_buoyancy_n, DT, noise=nz, vessel=sc.vessel_at())
    trace, ctl = run(sc, V, 90, fresh(sp, DT), ctl=ctl, sensor_filter=_centimetres)
    repeats = sum(a.sensors.depth.value == b.sensors.depth.value for a, b in itertools.pairwise(trace))
    assert repeats > len(trace) / 2  # the premise: it does repeat itself while holding depth
    assert [c for _, _, c in _edges(trace)][:1] == (["sensor_frozen/depth"] if fires else [])
    if not fires:
        assert ctl.observer.health.dropped_sensors == []
        assert max(abs(s.truth.depth - S0.depth) for s in trace) < 0.05


def _freeze_depth(at_s: float, until_s: float):
    held: dict[str, float] = {}

    def f(s: Sensors) -> Sensors:
        if at_s <= s.t_s < until_s:
            v = held.setdefault("depth", s.depth.value)  # the value it had when it froze, newly stamped
            return s.model_copy(update={"depth": Measurement(value=v, t_s=s.t_s)})
        return s

    return f


def test_a_frozen_depth_sensor_is_found_within_a_second_dropped_and_alarmed_once():
    trace, _ = _transit(SC, 50, sensor_filter=_freeze_depth(12.0, 27.0))  # descending 3 m while it is frozen
    edges = _edges(trace)
    assert [(e, c) for _, e, c in edges] == [(AlarmEdge.RAISED, "sensor_frozen/depth"),
                                             (AlarmEdge.CLEARED, "sensor_frozen/depth")]  # fmt: skip
    raised, cleared = edges[0][0], edges[1][0]
    assert 12.0 < raised <= 13.0 and 27.0 < cleared <= 27.0 + CLEAR_S + 0.5
    during = [s for s in trace if raised <= s.truth.t_s < 27.0]
    assert all(s.out.sensor_faults[0].detected_after_s <= 1.0 for s in during)
    assert max(_nav_error(s)[1] for s in during) < 0.3  # 15 s dead-reckoned while descending (0.2 m seen)
    assert abs(during[-1].sensors.depth.value - during[-1].truth.depth) > 0.5  # the sensor really was off
    assert max(abs(s.truth.depth - s.out.ref.depth) for s in trace[100:]) < 0.3  # and the depth loop held


def test_an_usbl_jump_is_rejected_dropped_and_alarmed_once():
    def jump(s: Sensors) -> Sensors:
        if 30.0 <= s.t_s < 50.0 and s.north.t_s >= 30.0:
            return s.model_copy(update={"north": Measurement(value=s.north.value + 5.0, t_s=s.north.t_s)})
        return s

    trace, _ = _transit(SC, 70, sensor_filter=jump)
    edges = _edges(trace)
    assert [(e, c) for _, e, c in edges] == [(AlarmEdge.RAISED, "sensor_jump/usbl"),
                                             (AlarmEdge.CLEARED, "sensor_jump/usbl")]  # fmt: skip
    assert 30.0 < edges[0][0] <= 30.0 + JUMP_SAMPLES  # three 1 Hz fixes
    assert max(_nav_error(s)[0] for s in trace[250:]) < 0.3  # 5 m off, and the estimate never followed


@pytest.mark.parametrize(
    ("event", "code"),
    [
        (FreezeSensor(event="freeze_sensor", sensor="depth", at_s=30.0, duration_s=10.0), "sensor_frozen/depth"),
        (SensorJump(event="sensor_jump", sensor="compass", offset=0.3, at_s=30.0, duration_s=10.0),
         "sensor_jump/compass"),
        (FreezeSensor(event="freeze_sensor", sensor="dvl", at_s=30.0, duration_s=10.0), "sensor_frozen/dvl"),
    ],
)  # fmt: skip
def test_verdandis_fault_events_are_detected_by_the_observer(event, code):
    """The same through Verdandi's own fault events (its freeze holds the values bit for bit, newly stamped)."""
    trace, _ = _transit(SC.model_copy(update={"events": [event]}), 50)
    edges = _edges(trace)
    assert [(e, c) for _, e, c in edges] == [(AlarmEdge.RAISED, code), (AlarmEdge.CLEARED, code)]
    assert 30.0 < edges[0][0] <= 31.0 and 40.0 < edges[1][0] <= 40.0 + CLEAR_S + 0.5
    pos, depth = zip(*(_nav_error(s) for s in trace[50:]), strict=True)
    assert max(pos) < 0.3 and max(depth) < 0.1


def test_every_sensor_has_a_configured_noise():
    assert set(configured_std(SensorNoise())) == set(SENSORS)
