"""bench/latency.py's pure parts on made-up stamps: pairing by step, percentiles, jitter, missed and late steps.
No processes, no timing: the bench itself is where the figures are measured."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest

pytestmark = pytest.mark.bench

ROOT = Path(__file__).resolve().parents[2]
MS = 1_000_000


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_latency", ROOT / "bench" / "latency.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


lat = _load()


def test_percentile_is_nearest_rank() -> None:
    values = list(range(1, 101))  # 1..100
    assert lat.percentile(values, 50) == 50
    assert lat.percentile(values, 99) == 99
    assert lat.percentile(values, 100) == 100
    assert lat.percentile([7.0], 99) == 7.0
    assert math.isnan(lat.percentile([], 50))


def test_summarize_in_milliseconds() -> None:
    s = lat.summarize([1 * MS, 2 * MS, 3 * MS, 10 * MS])
    assert s == {"n": 4, "p50_ms": 2.0, "p99_ms": 10.0, "max_ms": 10.0}


def test_first_arrival_wins_for_a_resent_step() -> None:
    assert lat.first_arrivals([(3, 500), (3, 400), (4, 900), (3, 700)]) == {3: 400, 4: 900}


def test_pairing_by_step_not_by_arrival_order() -> None:
    sensors = {0: 0, 1: 50 * MS, 2: 100 * MS, 3: 150 * MS, 9: 450 * MS}
    # step 1's command arrives after step 2's sensors; step 2 has no command; step 3's command before its sensors
    commands = {0: 1 * MS, 1: 101 * MS, 3: 149 * MS, 9: 452 * MS}
    got, unmatched = lat.pair_by_step(sensors, commands, range(0, 4))
    assert got == [1 * MS, 51 * MS, -1 * MS]  # steps 0, 1, 3; the negative one is kept
    assert unmatched == [2]  # step 9 is outside the window


def test_jitter_of_a_perfect_clock_is_zero() -> None:
    period = 50 * MS
    ticks = {k: 7 * MS + k * period for k in range(100)}
    j = lat.step_jitter("verdandi", "clock", ticks, period, range(100), None)
    assert (j.outputs, j.p50_ms, j.p99_ms, j.max_ms, j.missed, j.late) == (100, 0.0, 0.0, 0.0, 0, 0)


def test_jitter_deviation_missed_and_late() -> None:
    period = 50 * MS
    ticks = {k: k * period for k in range(10)}
    acks = {k: k * period + 2 * MS for k in range(10) if k != 5}  # step 5 skipped
    acks[7] += 3 * MS  # 3 ms late: two inter-arrivals are off by 3 ms
    acks[8] = ticks[8] + period + 1 * MS  # more than a period after its tick: late
    j = lat.step_jitter("njord", "ack", acks, period, range(10), ticks)
    # inter-arrivals: 1-0..4-3 exact, 6-4 spans two steps (exact), 7-6 +3, 8-7 +46, 9-8 -49
    assert j.outputs == 9
    assert j.missed == 1
    assert j.late == 1
    assert j.max_ms == pytest.approx(49.0)
    assert j.p50_ms == 0.0


def test_clock_lateness_is_against_its_own_schedule() -> None:
    period = 50 * MS
    ticks = {k: 10 * MS + k * period for k in range(20)}
    ticks[12] += 60 * MS  # a stalled tick
    ticks[13] += 20 * MS  # behind, but within a period
    j = lat.step_jitter("verdandi", "clock", ticks, period, range(20), None)
    assert j.late == 1
    assert j.missed == 0


def test_window_limits_the_outputs_counted() -> None:
    period = 50 * MS
    ticks = {k: k * period for k in range(30)}
    j = lat.step_jitter("verdandi", "clock", ticks, period, range(10, 20), None)
    assert j.outputs == 10 and j.missed == 0


def test_whose_clock_the_zenoh_stamps_are_on() -> None:
    router = {"rov/m/verdandi/sensors": ["r1"], "rov/m/njord/thrusters": ["r1"]}
    publishers = {"rov/m/verdandi/sensors": ["v"], "rov/m/njord/thrusters": ["n"]}
    mixed = {"rov/m/verdandi/sensors": ["v", "r1"], "rov/m/njord/thrusters": ["n"]}
    assert lat.stamp_clock(router) == "router"
    assert lat.stamp_clock({}) == "router"
    assert lat.stamp_clock(publishers) == "publisher"
    assert lat.stamp_clock(mixed) == "mixed"
