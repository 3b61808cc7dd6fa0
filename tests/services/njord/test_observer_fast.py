"""The observer's fast model step and correction (issue 17) give the same bits as the straightforward numpy
formulation they replaced, kept here as the reference: random states, forces and step lengths, and edges
(zero state, heading at +-pi, zero and tiny velocities, huge covariances)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from common.mathutil import wrap_angle
from common.vehicle import load_vehicle
from services.njord_control.guidance import ReferenceModel, Target, _limit_vec
from services.njord_control.observer import (
    IBPSI,
    IBZ,
    ICE,
    ICN,
    ID,
    IE,
    IN,
    IPSI,
    IR,
    IU,
    IV,
    IW,
    N_STATE,
    EkfObserver,
    ObserverNoise,
)


def reference_predict(ob: EkfObserver, x: np.ndarray, p: np.ndarray, tau: tuple[float, ...], dt: float) -> None:
    """EkfObserver._predict as it was: numpy scalars, a fresh Jacobian and np.eye every step."""
    c, s = math.cos(x[IPSI]), math.sin(x[IPSI])
    u, v, w, r, cn, ce = x[IU], x[IV], x[IW], x[IR], x[ICN], x[ICE]
    ur = u - (c * cn + s * ce)
    vr = v - (-s * cn + c * ce)
    m, dl, dq = ob.m4, ob.dl, ob.dq
    du = (tau[0] - (dl[0] + dq[0] * abs(ur)) * ur) / m[0]
    dv = (tau[1] - (dl[1] + dq[1] * abs(vr)) * vr) / m[1]
    dw = (tau[2] - (dl[2] + dq[2] * abs(w)) * w - ob.net_buoyancy_n + x[IBZ]) / m[2]
    dr = (tau[3] - (dl[3] + dq[3] * abs(r)) * r + x[IBPSI]) / m[3]
    a = np.zeros((N_STATE, N_STATE))
    a[IN, IPSI], a[IN, IU], a[IN, IV] = -s * u - c * v, c, -s
    a[IE, IPSI], a[IE, IU], a[IE, IV] = c * u - s * v, s, c
    a[ID, IW] = 1.0
    a[IPSI, IR] = 1.0
    gu = -(dl[0] + 2.0 * dq[0] * abs(ur)) / m[0]
    gv = -(dl[1] + 2.0 * dq[1] * abs(vr)) / m[1]
    a[IU, IU] = gu
    a[IU, IPSI] = gu * (s * cn - c * ce)
    a[IU, ICN], a[IU, ICE] = gu * -c, gu * -s
    a[IV, IV] = gv
    a[IV, IPSI] = gv * (c * cn + s * ce)
    a[IV, ICN], a[IV, ICE] = gv * s, gv * -c
    a[IW, IW] = -(dl[2] + 2.0 * dq[2] * abs(w)) / m[2]
    a[IW, IBZ] = 1.0 / m[2]
    a[IR, IR] = -(dl[3] + 2.0 * dq[3] * abs(r)) / m[3]
    a[IR, IBPSI] = 1.0 / m[3]
    f = np.eye(N_STATE) + a * dt
    x[IN] += (c * u - s * v) * dt
    x[IE] += (s * u + c * v) * dt
    x[ID] += w * dt
    x[IPSI] = wrap_angle(x[IPSI] + r * dt)
    x[IU] += du * dt
    x[IV] += dv * dt
    x[IW] += dw * dt
    x[IR] += dr * dt
    p[:] = f @ p @ f.T
    p[np.diag_indices(N_STATE)] += ob.q * dt


def reference_correct(x: np.ndarray, p: np.ndarray, i: int, innovation: float, std: float, resync: bool) -> None:
    """EkfObserver._correct as it was."""
    if resync:
        p[i, i] += innovation * innovation
    s = p[i, i] + std * std
    k = p[:, i] / s
    x += k * innovation
    p -= np.outer(k, p[i, :])
    x[IPSI] = wrap_angle(x[IPSI])


def states(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(150):
        x = rng.normal(0, 1, N_STATE) * np.array([1e3, 1e3, 50, 3, 1, 1, 0.5, 0.3, 0.2, 0.2, 20, 5])
        x[IN] += 7036892.0
        x[IE] += 570128.0
        a = rng.normal(0, 1, (N_STATE, N_STATE)) * 10 ** rng.uniform(-4, 1)
        out.append((x, a @ a.T + np.eye(N_STATE) * 1e-6))
    x0 = np.zeros(N_STATE)
    out.append((x0, np.eye(N_STATE)))
    xp = x0.copy()
    xp[IPSI] = math.pi - 1e-12
    xp[IR] = 0.5
    out.append((xp, np.eye(N_STATE) * 1e6))
    xm = x0.copy()
    xm[IPSI] = -math.pi
    xm[IU], xm[IV], xm[IW] = 5e-324, -0.0, 1e-300
    out.append((xm, np.eye(N_STATE) * 1e-12))
    return out


@pytest.mark.parametrize("vehicle", ["minerva", "bluerov2_heavy"])
def test_fast_predict_same_bits_as_reference(vehicle: str) -> None:
    ob = EkfObserver(load_vehicle(vehicle), 2.0, ObserverNoise(), (7036892.0, 570128.0))
    rng = random.Random(3)
    for x, p in states(5):
        for dt in (0.1, 0.05, 0.1 / 3.0, rng.uniform(0.001, 0.2)):
            tau = tuple(rng.gauss(0, 100) for _ in range(4)) if rng.random() < 0.8 else (0.0, 0.0, 0.0, 0.0)
            rx, rp = x.copy(), p.copy()
            reference_predict(ob, rx, rp, tau, dt)
            ob.x, ob.p = x.copy(), p.copy()
            ob._predict(tau, dt)
            assert ob.x.tobytes() == rx.tobytes()
            assert ob.p.tobytes() == rp.tobytes()


def test_fast_correct_same_bits_as_reference() -> None:
    ob = EkfObserver(load_vehicle("minerva"), 2.0, ObserverNoise())
    rng = random.Random(4)
    for x, p in states(6):
        for i in (IN, IE, ID, IPSI, IU, IV, IR):
            y, std, resync = rng.gauss(0, 2), 10 ** rng.uniform(-4, 0), rng.random() < 0.2
            rx, rp = x.copy(), p.copy()
            reference_correct(rx, rp, i, y, std, resync)
            ob.x, ob.p = x.copy(), p.copy()
            ob._correct(i, y, std, resync)
            assert ob.x.tobytes() == rx.tobytes()
            assert ob.p.tobytes() == rp.tobytes()


def reference_limit_vec(vec: list[float], idx: tuple[int, ...], lim: float) -> bool:
    norm = math.sqrt(sum(vec[i] * vec[i] for i in idx))
    if norm <= lim:
        return False
    for i in idx:
        vec[i] *= lim / norm
    return True


def test_limit_vec_same_as_sum() -> None:
    rng = random.Random(8)
    for _ in range(2000):
        vec = [rng.gauss(0, 10 ** rng.uniform(-6, 3)) for _ in range(4)]
        for idx in ((0, 1), (2,), (3,)):
            lim = 10 ** rng.uniform(-6, 3)
            a, b = vec.copy(), vec.copy()
            assert _limit_vec(a, idx, lim) == reference_limit_vec(b, idx, lim)
            assert a == b


def test_reference_model_constants_follow_the_params() -> None:
    """The cached constants belong to the params object: another params object gets its own."""
    params = load_vehicle("minerva").control
    m = ReferenceModel.at(params, 0.0, 0.0, 5.0, 0.0)
    m.step(Target(10.0, 0.0, 5.0, 0.0, 0.3), 0.1)
    faster = params.model_copy(update={"reference_omega": [2 * w for w in params.reference_omega]})
    m.params = faster
    fresh = ReferenceModel.at(faster, *m.x)
    fresh.v, fresh.a = list(m.v), list(m.a)
    fresh.aligning, fresh.h_target, fresh.last_sp = m.aligning, m.h_target, m.last_sp
    tg = Target(10.0, 0.0, 5.0, 0.0, 0.3)
    assert m.step(tg, 0.1) == fresh.step(tg, 0.1)
