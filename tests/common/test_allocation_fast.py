"""The allocation's scalar fast path (issue 17) gives the same bits as the numpy formulation it replaced,
kept here as the reference: on random demands and inflows, at zero, at saturation and at the J clamp."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest

from common.allocation import Allocation, WeightedPinvAllocator, _largest_scale, _shape_fn
from common.vehicle import load_vehicle


def reference_allocate(al: WeightedPinvAllocator, tau: list[float], nu_r: tuple[float, float, float]) -> Allocation:
    """The allocation as it was before the fast path: numpy arrays and the per-thruster methods."""
    t = np.asarray(tau, dtype=float)
    va = al.axis @ np.asarray(nu_r, dtype=float)
    lo, hi = al.thrust_limits(va)
    f_p = al.p @ np.array([0.0, 0.0, t[2], t[3]])
    f_s = al.p @ np.array([t[0], t[1], 0.0, 0.0])
    s_p = _largest_scale(np.zeros(al.n), f_p, lo, hi)
    base = s_p * f_p
    s_s = _largest_scale(base, f_s, lo, hi)
    f = np.clip(base + s_s * f_s, lo, hi)
    fl, val, lol, hil, top = f.tolist(), va.tolist(), lo.tolist(), hi.tolist(), al._rpm_max
    rpm = [max(-top[i], min(top[i], al.rpm_for(fl[i], i, val[i]))) for i in range(al.n)]
    saturated = bool(s_p < 1.0 - 1e-9 or s_s < 1.0 - 1e-9)
    at_limit = [bool(saturated and (fl[i] >= hil[i] * (1 - 1e-6) or fl[i] <= lol[i] * (1 - 1e-6))) for i in range(al.n)]
    got = al.t4 @ f
    return Allocation(rpm, (float(got[0]), float(got[1]), float(got[2]), float(got[3])), saturated, at_limit, s_p, s_s)


def bits(a: Allocation) -> tuple[object, ...]:
    def b(x: float) -> bytes:
        return struct.pack("<d", x)

    return (
        [b(x) for x in a.rpm],
        [b(x) for x in a.tau],
        a.saturated,
        a.thruster_saturated,
        b(a.scale_heave_yaw),
        b(a.scale_surge_sway),
    )


def cases(seed: int) -> list[tuple[list[float], tuple[float, float, float]]]:
    rng = random.Random(seed)
    out: list[tuple[list[float], tuple[float, float, float]]] = [
        ([0.0, 0.0, 0.0, 0.0], (0.0, 0.0, 0.0)),
        ([-0.0, 0.0, -0.0, 0.0], (-0.0, 0.0, 0.0)),
        ([1e4, -1e4, 1e4, -1e4], (0.0, 0.0, 0.0)),  # far beyond the thrusters: both scales
        ([0.0, 0.0, 1e5, 0.0], (3.0, -3.0, 3.0)),  # heave alone saturates; J clamped
        ([50.0, 0.0, 0.0, 0.0], (1.5, 0.0, 0.0)),
        ([1e-300, -1e-300, 0.0, 5e-324], (0.0, 0.0, 0.0)),  # tiny demands
    ]
    for _ in range(400):
        scale = 10 ** rng.uniform(-3, 3.5)
        tau = [rng.gauss(0, scale) for _ in range(4)]
        if rng.random() < 0.2:
            tau[rng.randrange(4)] = 0.0
        nu = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-1, 1))
        out.append((tau, nu))
    return out


@pytest.mark.parametrize("vehicle", ["minerva", "bluerov2_heavy"])
def test_fast_allocation_same_bits_as_reference(vehicle: str) -> None:
    al = WeightedPinvAllocator.for_vehicle(load_vehicle(vehicle))
    for tau, nu in cases(17):
        assert bits(al.allocate(tau, nu)) == bits(reference_allocate(al, tau, nu)), (tau, nu)


def test_fast_allocation_still_refuses_bad_demands() -> None:
    al = WeightedPinvAllocator.for_vehicle(load_vehicle("minerva"))
    for bad in ([math.nan, 0.0, 0.0, 0.0], [0.0, math.inf, 0.0, 0.0], [1.0, 2.0, 3.0]):
        with pytest.raises(ValueError):
            al.allocate(bad)


@pytest.mark.parametrize("coeffs", [(1.0, -1.32, -0.5, 0.48), (1.0,), (1.0, -0.4), (1.0, -11.2, 6.8, 6.0, -0.3)])
def test_shape_closure_same_as_shape(coeffs: tuple[float, ...]) -> None:
    """The unrolled cubic and the general loop, against _shape, also at the clamps and on NaN and inf."""
    al = WeightedPinvAllocator.for_vehicle(load_vehicle("minerva"))
    al.kt_fwd = al.kt_rev = coeffs
    fast = _shape_fn(coeffs)
    rng = random.Random(2)
    js = [0.0, -0.0, 1.0, -1.0, 1.0 + 1e-16, math.nan, math.inf, -math.inf, 5e-324, 1e300]
    js += [rng.uniform(-3, 3) for _ in range(2000)]
    for j in js:
        assert struct.pack("<d", fast(j)) == struct.pack("<d", al._shape(True, j)), j
