"""Thrust allocation: generalized force (surge, sway, heave, yaw) -> thrust per thruster -> rpm.

Weighted pseudo-inverse f = W^-1 T^T (T W^-1 T^T)^-1 tau (Fossen), then the inverse of the vehicle
file's thruster model T = k K_T(J)/K_T(0) |n| n, including the thrust loss with advance ratio J that a
bollard-only inverse ignores (about 29 % at 0.3 m/s on Minerva's forward pair). When the demand exceeds
what the thrusters give, heave and yaw are served first and surge/sway are scaled down together, so a
big transit demand never costs depth or heading.

In common because two sides allocate: Njord its control force, and the vehicle's own failsafe (Verdandi's
brake when the command stream stops) the force that brings the vehicle to rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from common.vehicle import VehicleParams

#: |J| beyond this is clamped (as the plant does: the K_T fits hold for moderate advance ratios only).
J_MAX = 1.0
#: The inverse model never assumes less than this share of bollard thrust (a near-zero K_T would
#: otherwise ask for infinite rpm; the saturation then decides).
SHAPE_FLOOR = 0.2
SHAPE_CEIL = 2.0


def _poly(c: tuple[float, ...], x: float) -> float:
    y = 0.0
    for a in reversed(c):
        y = y * x + a
    return y


@dataclass(frozen=True)
class Allocation:
    """One allocation's result: rpm per thruster, the force they are expected to give, and saturation."""

    rpm: list[float]
    tau: tuple[float, float, float, float]
    saturated: bool
    thruster_saturated: list[bool]
    scale_heave_yaw: float = 1.0
    scale_surge_sway: float = 1.0


@dataclass
class WeightedPinvAllocator:
    """Weighted pseudo-inverse with the K_T(J) thrust model inverted and prioritised saturation."""

    t4: np.ndarray  # 4 x n: surge, sway, heave, yaw rows
    k_fwd: np.ndarray
    k_rev: np.ndarray
    max_rpm: np.ndarray
    diameter: np.ndarray
    axis: np.ndarray  # n x 3: each thruster's axis in the body frame (for the advance ratio)
    kt_fwd: tuple[float, ...] = (1.0,)
    kt_rev: tuple[float, ...] = (1.0,)
    weights: np.ndarray | None = None
    iterations: int = 4
    p: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        n = self.t4.shape[1]
        w_inv = np.diag(1.0 / (self.weights if self.weights is not None else np.ones(n)))
        self.p = w_inv @ self.t4.T @ np.linalg.inv(self.t4 @ w_inv @ self.t4.T)
        # per-thruster constants as Python floats for the scalar loops below (run every control step): numpy
        # scalar arithmetic costs ~10x a float's, and both are IEEE doubles, so the results are the same bits
        self._kf = [float(x) for x in self.k_fwd]
        self._kr = [float(x) for x in self.k_rev]
        self._nmax = [float(x) / 60.0 for x in self.max_rpm]
        self._rpm_max = [float(x) for x in self.max_rpm]
        self._dia = [float(x) for x in self.diameter]
        self._shape_fwd = _shape_fn(self.kt_fwd)
        self._shape_rev = _shape_fn(self.kt_rev)

    @classmethod
    def for_vehicle(cls, v: VehicleParams) -> WeightedPinvAllocator:
        t = v.thrusters
        cfg = np.array(t.configuration, dtype=float)
        w = v.control.allocation_weights
        return cls(
            t4=np.array(t.config4(), dtype=float),
            k_fwd=np.array(t.k_forward, dtype=float),
            k_rev=np.array(t.k_reverse, dtype=float),
            max_rpm=np.array(t.max_rpm, dtype=float),
            diameter=np.array(t.diameter_m, dtype=float),
            axis=cfg[0:3, :].T.copy(),
            kt_fwd=tuple(c / t.kt_forward[0] for c in t.kt_forward),
            kt_rev=tuple(c / t.kt_reverse[0] for c in t.kt_reverse),
            weights=np.array(w, dtype=float) if w is not None else None,
        )

    @property
    def n(self) -> int:
        return int(self.t4.shape[1])

    def max_force(self) -> np.ndarray:
        """Largest generalized force per DOF with every thruster pushing the helpful way at bollard."""
        fmax = np.minimum(self.k_fwd, self.k_rev) * (self.max_rpm / 60.0) ** 2
        return np.abs(self.t4) @ fmax

    def _shape(self, forward: bool, j: float) -> float:
        j = max(-J_MAX, min(J_MAX, j))
        return max(SHAPE_FLOOR, min(SHAPE_CEIL, _poly(self.kt_fwd if forward else self.kt_rev, j)))

    def thrust_limits(self, va: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Most reverse and most forward thrust per thruster at full rpm, water coming in at ``va``."""
        n = self.n
        lo, hi = [0.0] * n, [0.0] * n
        shape, kf, kr, dia = self._shape, self._kf, self._kr, self._dia
        for i, v in enumerate(va.tolist()):
            nmax = self._nmax[i]
            hi[i] = kf[i] * shape(True, v / (nmax * dia[i])) * nmax * nmax
            lo[i] = -kr[i] * shape(False, v / (-nmax * dia[i])) * nmax * nmax
        return np.array(lo), np.array(hi)

    def rpm_for(self, f: float, i: int, va: float) -> float:
        """Shaft speed that gives thrust ``f`` on thruster ``i`` with inflow ``va`` (fixed-point on J)."""
        if f == 0.0:
            return 0.0
        forward = f > 0.0
        k = self._kf[i] if forward else self._kr[i]
        d = self._dia[i]
        sgn = 1.0 if forward else -1.0
        n = sgn * math.sqrt(abs(f) / k)
        for _ in range(self.iterations):
            sh = self._shape(forward, va / (n * d))
            n = sgn * math.sqrt(abs(f) / (k * sh))
        return 60.0 * n

    def allocate(
        self, tau: tuple[float, float, float, float] | list[float], nu_r: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> Allocation:
        """``tau`` in surge, sway, heave, yaw; ``nu_r`` the body velocity through the water (u, v, w).

        Every control step runs this, so the per-thruster work is scalar Python on floats: :meth:`thrust_limits`
        and :meth:`rpm_for` inlined, :meth:`_shape` one closure per direction (the same operations in the same
        order, so the same bits; tests/common/test_allocation_fast.py holds them to it). The matrix products
        stay numpy's (their summation order is BLAS's)."""
        tl = _finite4(tau)
        va = self.axis @ np.asarray(nu_r, dtype=float)
        val = va.tolist()
        n = len(val)
        f_p = (self.p @ np.array([0.0, 0.0, tl[2], tl[3]])).tolist()
        f_s = (self.p @ np.array([tl[0], tl[1], 0.0, 0.0])).tolist()
        kf, kr, dia, nmaxs, top = self._kf, self._kr, self._dia, self._nmax, self._rpm_max
        shf, shr = self._shape_fwd, self._shape_rev
        lol = [0.0] * n
        hil = [0.0] * n
        for i in range(n):  # thrust_limits
            v, nmax, d = val[i], nmaxs[i], dia[i]
            hil[i] = kf[i] * shf(v / (nmax * d)) * nmax * nmax
            lol[i] = -kr[i] * shr(v / (-nmax * d)) * nmax * nmax
        s_p = _largest_scale_l([0.0] * n, f_p, lol, hil)
        base = [s_p * x for x in f_p]
        s_s = _largest_scale_l(base, f_s, lol, hil)
        fl = [0.0] * n
        for i in range(n):  # np.clip(base + s_s * f_s, lo, hi) as numpy does it: max (NaN kept), then min
            x = base[i] + s_s * f_s[i]
            lo, hi = lol[i], hil[i]
            x = x if x > lo or x != x else lo
            fl[i] = x if x < hi or x != x else hi
        iterations = self.iterations
        rpm = [0.0] * n
        for i in range(n):  # rpm_for, clamped to the rated rpm
            f = fl[i]
            if f == 0.0:
                r = 0.0
            else:
                forward = f > 0.0
                k = kf[i] if forward else kr[i]
                shape = shf if forward else shr
                d, v = dia[i], val[i]
                sgn = 1.0 if forward else -1.0
                fa = abs(f)
                ns = sgn * math.sqrt(fa / k)
                for _ in range(iterations):
                    ns = sgn * math.sqrt(fa / (k * shape(v / (ns * d))))
                r = 60.0 * ns
            tp = top[i]
            r = r if r < tp else tp  # max(-top, min(top, r))
            rpm[i] = r if r > -tp else -tp
        saturated = bool(s_p < 1.0 - 1e-9 or s_s < 1.0 - 1e-9)
        at_limit = [
            bool(saturated and (fl[i] >= hil[i] * (1 - 1e-6) or fl[i] <= lol[i] * (1 - 1e-6))) for i in range(n)
        ]
        got = (self.t4 @ np.array(fl)).tolist()
        return Allocation(rpm, (got[0], got[1], got[2], got[3]), saturated, at_limit, s_p, s_s)


def _shape_fn(c: tuple[float, ...]) -> Callable[[float], float]:
    """:meth:`WeightedPinvAllocator._shape` for one direction as one call (a partial, so the allocator still
    pickles): the clamps as conditionals (``min``/``max`` of two floats pick the same one) and _poly's Horner
    loop, unrolled for the cubic fits (the same operations from ``0.0 * j`` on)."""
    rev = tuple(reversed(c))
    if len(rev) == 4:
        return partial(_shape_cubic, *rev)
    return partial(_shape_any, rev)


def _shape_cubic(a3: float, a2: float, a1: float, a0: float, j: float) -> float:
    j = j if j < J_MAX else J_MAX
    j = j if j > -J_MAX else -J_MAX
    y = (((0.0 * j + a3) * j + a2) * j + a1) * j + a0
    y = y if y < SHAPE_CEIL else SHAPE_CEIL
    return y if y > SHAPE_FLOOR else SHAPE_FLOOR


def _shape_any(rev: tuple[float, ...], j: float) -> float:
    j = j if j < J_MAX else J_MAX
    j = j if j > -J_MAX else -J_MAX
    y = 0.0
    for a in rev:
        y = y * j + a
    y = y if y < SHAPE_CEIL else SHAPE_CEIL
    return y if y > SHAPE_FLOOR else SHAPE_FLOOR


def _finite4(tau: tuple[float, float, float, float] | list[float]) -> list[float]:
    """``tau`` as 4 finite floats, else ValueError. Four Python floats (every control step's case) are checked
    without numpy; anything else goes through numpy's conversion, as before."""
    if type(tau) in (tuple, list) and len(tau) == 4:
        t0, t1, t2, t3 = tau
        if type(t0) is float and type(t1) is float and type(t2) is float and type(t3) is float:
            fin = math.isfinite
            if fin(t0) and fin(t1) and fin(t2) and fin(t3):
                return [t0, t1, t2, t3]
    t = np.asarray(tau, dtype=float)
    if t.shape != (4,) or not np.all(np.isfinite(t)):
        raise ValueError(f"tau must be 4 finite numbers (surge, sway, heave, yaw), got {tau!r}")
    return t.tolist()


def _largest_scale(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Largest s in [0, 1] with lo <= a + s b <= hi for every element (a itself within the bounds)."""
    return _largest_scale_l(a.tolist(), b.tolist(), lo.tolist(), hi.tolist())


def _largest_scale_l(a: list[float], b: list[float], lo: list[float], hi: list[float]) -> float:
    """:func:`_largest_scale` on lists of floats (the allocation's own form)."""
    s = 1.0
    for ai, bi, low, high in zip(a, b, lo, hi, strict=True):
        if bi > 1e-12:
            s = min(s, (high - ai) / bi)
        elif bi < -1e-12:
            s = min(s, (low - ai) / bi)
    return max(0.0, s)


#: Allocation methods by name: a vehicle or a test picks one; add a QP here when one is needed.
ALLOCATORS: dict[str, Callable[[VehicleParams], WeightedPinvAllocator]] = {
    "weighted_pinv": WeightedPinvAllocator.for_vehicle,
}


def make_allocator(v: VehicleParams, name: str = "weighted_pinv") -> WeightedPinvAllocator:
    try:
        return ALLOCATORS[name](v)
    except KeyError:
        raise ValueError(f"unknown allocator {name!r}; known: {', '.join(sorted(ALLOCATORS))}") from None
