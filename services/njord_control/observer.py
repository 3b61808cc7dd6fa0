"""Navigation observer: an extended Kalman filter over the four controlled DOF plus a slowly varying
bias, from Verdandi's raw, noisy, multi-rate sensors.

State x = [north, east, depth, psi, u, v, w, r, c_n, c_e, b_z, b_psi]: pose, body velocities, the
horizontal water current (NED, m/s, it enters through the damping of the velocity relative to the
water) and force biases in heave (buoyancy mismatch, N) and yaw (N m). The prediction uses the
thrust Njord commanded, so the filter dead-reckons on its model and the DVL through USBL gaps.
Samples that are NaN, out of range or far outside the innovation gate are rejected and counted per
sensor; a sensor repeating its last sample (same ``t_s``) is not used twice. A sensor that freezes (fresh
samples repeating the same values) or jumps (fresh samples outside the gate, several in a row) is dropped
from the fusion until it is healthy again (sensor_health.py); its faults are the observer's quality alarms.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.alarms import Fault
from common.mathutil import wrap_angle
from common.messages import Measurement, Sensors
from common.scenario import SensorNoise
from common.vehicle import VehicleParams
from services.njord_control.sensor_health import SensorHealth, configured_std

N_STATE = 12
IN, IE, ID, IPSI, IU, IV, IW, IR, ICN, ICE, IBZ, IBPSI = range(N_STATE)

#: Sensors field -> (sensor name, state index, plausible range).
FIELDS: dict[str, tuple[str, int, float, float]] = {
    "north": ("usbl", IN, -1e8, 1e8),
    "east": ("usbl", IE, -1e8, 1e8),
    "depth": ("depth", ID, -5.0, 12000.0),
    "heading": ("compass", IPSI, -10.0, 10.0),
    "yaw_rate": ("gyro", IR, -5.0, 5.0),
    "surge": ("dvl", IU, -10.0, 10.0),
    "sway": ("dvl", IV, -10.0, 10.0),
}
SENSORS = ("usbl", "depth", "compass", "gyro", "dvl", "altitude")
#: A gap between sensor messages is predicted for this many steps at most (5 s at 10 Hz: past that, the
#: model alone is worth little and the fixes, through the gate widened by the prediction, take over).
MAX_PREDICT_STEPS = 50
#: Steps of inputs kept to undo a frozen sensor's copies once the freeze is found (its first copy is at most
#: FREEZE_S plus one sample period old then: 3 s covers a 1 Hz USBL at 10 Hz steps).
HISTORY_STEPS = 30
#: Inputs the quality figure counts (altitude is not needed to control).
CORE = ("north", "east", "depth", "heading", "yaw_rate", "surge", "sway")
#: Every Sensors field the observer reads, the sensor of each, and each sensor's fields in that order.
ALL_FIELDS = (*FIELDS, "altitude")
SENSOR_OF = {f: FIELDS[f][0] if f in FIELDS else "altitude" for f in ALL_FIELDS}
SENSOR_FIELDS: dict[str, tuple[str, ...]] = {
    sensor: tuple(f for f in ALL_FIELDS if SENSOR_OF[f] == sensor) for sensor in dict.fromkeys(SENSOR_OF.values())
}
assert all(1 <= len(fs) <= 2 for fs in SENSOR_FIELDS.values())  # _track's unrolled any() and all()
#: The entries of the transition matrix F = I + A dt that the model sets (the rest stay the identity's).
_F_ENTRIES = (
    (IN, IPSI), (IN, IU), (IN, IV), (IE, IPSI), (IE, IU), (IE, IV), (ID, IW), (IPSI, IR),
    (IU, IU), (IU, IPSI), (IU, ICN), (IU, ICE), (IV, IV), (IV, IPSI), (IV, ICN), (IV, ICE),
    (IW, IW), (IW, IBZ), (IR, IR), (IR, IBPSI),
)  # fmt: skip
_F_FLAT = np.array([i * N_STATE + j for i, j in _F_ENTRIES])
_DIAG = np.diag_indices(N_STATE)


@dataclass
class NavState:
    """The estimate Njord publishes (NavEstimate) and controls on."""

    north: float
    east: float
    depth: float
    psi: float
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    r: float = 0.0
    current_n: float = 0.0
    current_e: float = 0.0
    altitude: float | None = None
    quality: float = 1.0
    rejected: int = 0
    pos_std_m: float = 0.0


@dataclass(frozen=True)
class ObserverNoise:
    """Measurement standard deviations (from the scenario's sensor settings) and process noise."""

    position_m: float = 0.05
    usbl_per_m: float = 0.002
    depth_m: float = 0.02
    heading_rad: float = math.radians(0.2)
    yaw_rate_rad_s: float = math.radians(0.05)
    velocity_mps: float = 0.005
    # process noise spectral densities (variance per second)
    q_pos: float = 1e-5
    q_psi: float = 1e-6
    q_vel: float = 4e-4
    q_yaw_rate: float = 1e-4
    q_current: float = 1e-5
    q_bias_z: float = 1.0
    q_bias_psi: float = 0.1
    #: the scenario's own noise per sensor, before the floors above (the freeze rule needs the truth: a
    #: sensor configured without noise may repeat itself); () = the filter's values (and 5 cm of altitude)
    configured: tuple[tuple[str, float], ...] = ()

    @classmethod
    def from_sensor_noise(cls, nz: SensorNoise) -> ObserverNoise:
        """Trust each sensor as much as it is configured to deserve (a zero std gets a small floor)."""
        return cls(
            position_m=max(nz.position_m, 0.01),
            usbl_per_m=nz.usbl_per_m,
            depth_m=max(nz.depth_m, 0.005),
            heading_rad=math.radians(max(nz.heading_deg, 0.05)),
            yaw_rate_rad_s=math.radians(max(nz.yaw_rate_deg_s, 0.01)),
            velocity_mps=max(nz.velocity_mps, 0.001),
            configured=tuple(configured_std(nz).items()),
        )

    def sensor_std(self) -> dict[str, float]:
        """Each sensor's noise as configured (the freeze rule's premise)."""
        if self.configured:
            return dict(self.configured)
        return {"usbl": self.position_m, "depth": self.depth_m, "compass": self.heading_rad,
                "gyro": self.yaw_rate_rad_s, "dvl": self.velocity_mps, "altitude": 0.05}  # fmt: skip


@dataclass(frozen=True)
class _Step:
    """One step as the filter saw it: the estimate before it, and its inputs."""

    t: float | None
    x: np.ndarray
    p: np.ndarray
    sens: Sensors
    fresh: dict[str, bool]
    good: dict[str, bool]
    tau: tuple[float, float, float, float]
    dt: float


def _good(m: Measurement, lo: float, hi: float) -> bool:
    return math.isfinite(m.value) and lo <= m.value <= hi


@dataclass
class EkfObserver:
    """Extended Kalman filter; call :meth:`update` once per control step with the force commanded
    over the previous step."""

    vehicle: VehicleParams
    net_buoyancy_n: float
    noise: ObserverNoise = field(default_factory=ObserverNoise)
    vessel: tuple[float, float] | None = None  # surface vessel (USBL) north, east; None: noise floor only
    gate_sigma: float = 6.0  # an innovation beyond this many standard deviations is rejected (runs: health)
    max_age_s: float = 3.0  # a sample older than this counts as missing in the quality figure
    x: np.ndarray | None = None
    t: float | None = None  # the time the estimate is for (the last sensors' ``t_s``)
    p: np.ndarray | None = None
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENSORS, 0))
    last_t: dict[str, float] = field(default_factory=dict)
    altitude: float | None = None
    health: SensorHealth | None = None  # None: from the noise
    #: the last steps' inputs and the estimate before each, to fold them in again without a sensor found bad
    history: deque[_Step] = field(default_factory=lambda: deque(maxlen=HISTORY_STEPS))

    def __post_init__(self) -> None:
        self.m4 = np.array(self.vehicle.mass4(), dtype=float)
        dl, dq = self.vehicle.damping4()
        self.dl, self.dq = np.array(dl, dtype=float), np.array(dq, dtype=float)
        nz = self.noise
        pose = (nz.q_pos, nz.q_pos, nz.q_pos, nz.q_psi)
        vel = (nz.q_vel, nz.q_vel, nz.q_vel, nz.q_yaw_rate)
        self.q = np.array([*pose, *vel, nz.q_current, nz.q_current, nz.q_bias_z, nz.q_bias_psi])
        # the per-step model on Python floats (numpy scalar arithmetic is ~10x slower, the same IEEE bits)
        self._m = [float(c) for c in self.m4]
        self._dl = [float(c) for c in self.dl]
        self._dq = [float(c) for c in self.dq]
        self._f = np.eye(N_STATE)  # F = I + A dt: only the _F_ENTRIES change, set each prediction
        self._qdt: dict[float, np.ndarray] = {}  # q * dt per step length
        if self.health is None:
            self.health = SensorHealth(std=nz.sensor_std())

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())

    # ------------------------------------------------------------------ model

    def _usbl_std(self, x: np.ndarray) -> float:
        nz = self.noise
        if self.vessel is None:
            return nz.position_m
        n, e, d = float(x[IN]), float(x[IE]), float(x[ID])  # float ** 2 is libm's pow, as numpy's scalar
        rng = math.sqrt((n - self.vessel[0]) ** 2 + (e - self.vessel[1]) ** 2 + d**2)
        return math.sqrt(nz.position_m**2 + (nz.usbl_per_m * rng) ** 2)

    def _start(self, s: Sensors) -> np.ndarray:
        x = np.zeros(N_STATE)
        x[IN], x[IE], x[ID], x[IPSI] = s.north.value, s.east.value, s.depth.value, s.heading.value
        for f, i in (("surge", IU), ("sway", IV), ("yaw_rate", IR)):
            m = getattr(s, f)
            if m.valid and _good(m, FIELDS[f][2], FIELDS[f][3]):
                x[i] = m.value
        nz = self.noise
        sd = self._usbl_std(x)
        pose = (sd**2, sd**2, nz.depth_m**2, nz.heading_rad**2)
        self.p = np.diag([*pose, 0.05**2, 0.05**2, 0.05**2, 0.02**2, 0.2**2, 0.2**2, 20.0**2, 5.0**2])
        return x

    def _predict(self, tau: tuple[float, float, float, float], dt: float) -> None:
        """One Euler step of the model and F P F^T + Q dt. Scalar work on Python floats, the transition
        matrix kept between steps with only its model entries rewritten (each ``identity + a * dt``, as
        ``np.eye + A * dt`` gives them); the matrix products stay numpy's."""
        x, p = self.x, self.p
        assert x is not None and p is not None
        xn, xe, xd, psi, u, v, w, r, cn, ce, bz, bpsi = x.tolist()
        c, s = math.cos(psi), math.sin(psi)
        ur = u - (c * cn + s * ce)
        vr = v - (-s * cn + c * ce)
        m, dl, dq = self._m, self._dl, self._dq
        du = (tau[0] - (dl[0] + dq[0] * abs(ur)) * ur) / m[0]
        dv = (tau[1] - (dl[1] + dq[1] * abs(vr)) * vr) / m[1]
        dw = (tau[2] - (dl[2] + dq[2] * abs(w)) * w - self.net_buoyancy_n + bz) / m[2]
        dr = (tau[3] - (dl[3] + dq[3] * abs(r)) * r + bpsi) / m[3]
        # Jacobian of the continuous model, in the order of _F_ENTRIES
        gu = -(dl[0] + 2.0 * dq[0] * abs(ur)) / m[0]  # d(du)/d(ur)
        gv = -(dl[1] + 2.0 * dq[1] * abs(vr)) / m[1]
        a = (
            -s * u - c * v, c, -s,
            c * u - s * v, s, c,
            1.0, 1.0,
            gu, gu * (s * cn - c * ce), gu * -c, gu * -s,
            gv, gv * (c * cn + s * ce), gv * s, gv * -c,
            -(dl[2] + 2.0 * dq[2] * abs(w)) / m[2], 1.0 / m[2],
            -(dl[3] + 2.0 * dq[3] * abs(r)) / m[3], 1.0 / m[3],
        )  # fmt: skip
        f = self._f
        f.put(_F_FLAT, [(1.0 if i == j else 0.0) + aij * dt for (i, j), aij in zip(_F_ENTRIES, a, strict=True)])
        x[:ICN] = (
            xn + (c * u - s * v) * dt,
            xe + (s * u + c * v) * dt,
            xd + w * dt,
            wrap_angle(psi + r * dt),
            u + du * dt,
            v + dv * dt,
            w + dw * dt,
            r + dr * dt,
        )
        p[:] = f @ p @ f.T
        qdt = self._qdt.get(dt)
        if qdt is None:
            qdt = self._qdt[dt] = self.q * dt
        if p.flags.c_contiguous:  # always, as built; a strided view of the diagonal beats fancy indexing
            p.reshape(-1)[:: N_STATE + 1] += qdt
        else:
            p[_DIAG] += qdt

    def _predict_to(self, t_s: float, tau: tuple[float, float, float, float], dt: float) -> None:
        """Predict over the time since the last sensors, in steps of at most ``dt``. In lockstep that is one
        step of exactly ``dt``; in real time a late or missed message must not make the dead-reckoning run
        behind (or, seen twice, ahead of) the vehicle, or the next fixes would look like jumps."""
        elapsed = dt if self.t is None else t_s - self.t
        self.t = t_s if self.t is None else max(self.t, t_s)
        if abs(elapsed - dt) < 1e-6:
            self._predict(tau, dt)
            return
        if elapsed <= 0.0:
            return  # the same sensors again (or older): nothing has moved
        n = math.ceil(elapsed / dt - 1e-6)
        for _ in range(min(n, MAX_PREDICT_STEPS)):
            self._predict(tau, elapsed / n)

    def _correct(self, i: int, innovation: float, std: float, resync: bool = False) -> None:
        """Scalar update of state ``i``; ``resync``: the estimate is off, not the sensor (widen it first)."""
        x, p = self.x, self.p
        assert x is not None and p is not None
        if resync:
            p[i, i] += innovation * innovation
        s = float(p[i, i]) + std * std
        k = p[:, i] / s
        x += k * innovation
        p -= k[:, None] * p[i]  # np.outer(k, p[i]), without its ravel and checks
        x[IPSI] = wrap_angle(float(x[IPSI]))

    def _innovation(self, sens: Sensors, f: str) -> float:
        assert self.x is not None
        i = FIELDS[f][1]
        y = getattr(sens, f).value - float(self.x[i])
        return wrap_angle(y) if i == IPSI else y

    # ------------------------------------------------------------------ step

    def update(
        self, sens: Sensors, dt: float, tau: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    ) -> NavState | None:
        """Fold one step's sensors into the estimate; None until position, depth and heading arrived."""
        health = self.health
        assert health is not None
        fresh: dict[str, bool] = {}
        good: dict[str, bool] = {}
        bad_sensors = set()
        last_t = self.last_t
        for f, lo, hi in _RANGES:
            m = getattr(sens, f)
            t_m = m.t_s
            fresh[f] = is_fresh = t_m > last_t.get(f, -math.inf)
            if is_fresh:
                last_t[f] = t_m
            val = m.value
            good[f] = ok = m.valid and math.isfinite(val) and lo <= val <= hi  # _good, inlined
            # a flag the sensor raised itself (no bottom lock) is not a rejection; garbage is
            if is_fresh and m.valid and not ok:
                bad_sensors.add(SENSOR_OF[f])
        sampled = self._track(sens, fresh, good)
        if self.x is None:
            if not all(good[f] for f in ("north", "east", "depth", "heading")):
                for b in bad_sensors:
                    self.rejected[b] += 1
                return None
            self.x = self._start(sens)
            self.t = sens.t_s
            for sensor in sampled:
                health.judge(sensor, sens.t_s, gated=False)
        else:
            before = _Step(self.t, self.x.copy(), self.p.copy(), sens, fresh, good, tau, dt)  # type: ignore[union-attr]
            was = {f.key for f in health.faults}
            self._predict_to(sens.t_s, tau, dt)
            gated, off = self._fuse(sens, fresh, good, set(health.dropped_sensors))
            bad_sensors |= gated
            stds = None  # as of after the fusion: computed at the first re-sync (rare), before it corrects
            for sensor in sampled:
                if health.judge(sensor, sens.t_s, sensor in gated, sensor not in off):
                    if stds is None:
                        stds = self._stds()
                    for f in FIELDS:  # out of the gate for so long that the estimate must be what is off
                        if _sensor_of(f) == sensor and fresh[f] and good[f]:
                            self._correct(FIELDS[f][1], self._innovation(sens, f), stds[f], resync=True)
            self.history.append(before)
            for fault in health.faults:
                if fault.key not in was and fault.code is Fault.SENSOR_FROZEN:
                    self._refuse(sens.t_s - fault.detected_after_s, set(health.dropped_sensors))
        for b in bad_sensors:
            self.rejected[b] += 1
        dropped = set(health.dropped_sensors)
        if "altitude" in dropped:
            self.altitude = None
        elif fresh["altitude"] or not good["altitude"]:
            self.altitude = sens.altitude.value if good["altitude"] else None
        usable = {f: ok and SENSOR_OF[f] not in dropped for f, ok in good.items()}
        return self.nav(sens.t_s, usable)

    def _fuse(
        self, sens: Sensors, fresh: dict[str, bool], good: dict[str, bool], dropped: set[str]
    ) -> tuple[set[str], set[str]]:
        """Correct the predicted estimate with the step's fresh, usable fields, except those of ``dropped``
        sensors and those outside the gate; the sensors that failed the gate, and those off the tighter
        gate a dropped sensor must pass to come back."""
        assert self.health is not None
        x, p = self.x, self.p  # _correct updates both in place
        assert x is not None and p is not None
        stds = self._stds()
        gated: set[str] = set()
        off: set[str] = set()
        clear, gate = self.health.clear_sigma, self.gate_sigma
        for f, (sensor, i, _, _) in FIELDS.items():
            if not (fresh[f] and good[f]):
                continue
            y = getattr(sens, f).value - float(x[i])  # _innovation, and the gate test, inlined
            if i == IPSI:
                y = wrap_angle(y)
            std = stds[f]
            z = abs(y) / math.sqrt(float(p[i, i]) + std * std)
            if z > clear:
                off.add(sensor)
            if z > gate:
                gated.add(sensor)
            elif sensor not in dropped:
                self._correct(i, y, std)
        return gated, off

    def _refuse(self, since_t: float, dropped: set[str]) -> None:
        """A freeze is found only after its copies were fused for a while (``FREEZE_S``): they dragged the
        estimate (a descent's depth rate and the heave bias towards zero, and with them the dead-reckoning
        that follows). Go back to before the first copy and fold the steps since in again without the
        dropped sensors (the other sensors' samples, as they were; no bookkeeping is redone)."""
        steps = list(self.history)
        start = next((j for j, st in enumerate(steps) if st.sens.t_s >= since_t - 1e-9), None)
        if start is None:
            return
        first = steps[start]
        self.t, self.x, self.p = first.t, first.x.copy(), first.p.copy()
        for st in steps[start:]:
            self._predict_to(st.sens.t_s, st.tau, st.dt)
            self._fuse(st.sens, st.fresh, st.good, dropped)

    def _stds(self) -> dict[str, float]:
        assert self.x is not None
        nz = self.noise
        usbl = self._usbl_std(self.x)
        return {
            "north": usbl,
            "east": usbl,
            "depth": nz.depth_m,
            "heading": nz.heading_rad,
            "yaw_rate": nz.yaw_rate_rad_s,
            "surge": nz.velocity_mps,
            "sway": nz.velocity_mps,
        }

    def _track(self, sens: Sensors, fresh: dict[str, bool], good: dict[str, bool]) -> list[str]:
        """Hand every sensor's fresh sample to the health monitor (its values when all its fields are usable,
        else a break in its repeats); the sensors that had a usable fresh sample."""
        health = self.health
        assert health is not None
        sampled = []
        for sensor, fs in SENSOR_FIELDS.items():  # one or two fields: no generators for any() and all()
            if not (fresh[fs[0]] or (len(fs) > 1 and fresh[fs[1]])):
                continue
            if good[fs[0]] and (len(fs) == 1 or good[fs[1]]):
                v0 = float(getattr(sens, fs[0]).value)
                values = (v0,) if len(fs) == 1 else (v0, float(getattr(sens, fs[1]).value))
                health.sample(sensor, sens.t_s, values)
                sampled.append(sensor)
            else:
                health.interrupt(sensor)
        return sampled

    def nav(self, t: float, good: dict[str, bool]) -> NavState:
        x, p = self.x, self.p
        assert x is not None and p is not None
        last_t, max_age = self.last_t, self.max_age_s
        n_fresh = 0  # sum() of the bools, without a generator
        for c in CORE:
            if good[c] and t - last_t.get(c, -math.inf) <= max_age:
                n_fresh += 1
        fresh = n_fresh / len(CORE)
        xl = x.tolist()
        return NavState(
            north=xl[IN],
            east=xl[IE],
            depth=xl[ID],
            psi=xl[IPSI],
            u=xl[IU],
            v=xl[IV],
            w=xl[IW],
            r=xl[IR],
            current_n=xl[ICN],
            current_e=xl[ICE],
            altitude=self.altitude,
            quality=fresh,
            rejected=self.total_rejected,
            pos_std_m=math.sqrt(max(0.0, float(p[IN, IN]) + float(p[IE, IE]))),
        )


def _sensor_of(f: str) -> str:
    return SENSOR_OF[f]


#: (field, plausible range) of every field read, in ALL_FIELDS order.
_RANGES = (*((f, lo, hi) for f, (_, _, lo, hi) in FIELDS.items()), ("altitude", 0.0, 12000.0))


#: Observers by name (a scenario-free factory: vehicle, net buoyancy, noise, vessel).
OBSERVERS: dict[str, Callable[..., EkfObserver]] = {"ekf": EkfObserver}


def make_observer(
    name: str, vehicle: VehicleParams, net_buoyancy_n: float, noise: ObserverNoise, vessel: tuple[float, float] | None
) -> EkfObserver:
    try:
        factory = OBSERVERS[name]
    except KeyError:
        raise ValueError(f"unknown observer {name!r}; known: {', '.join(sorted(OBSERVERS))}") from None
    return factory(vehicle, net_buoyancy_n, noise, vessel)
