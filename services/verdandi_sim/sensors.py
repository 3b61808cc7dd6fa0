"""Raw measurements from the true state, as a real sensor suite produces them: each sensor samples at
its own rate, adds its bias and white noise from its own seeded random stream, and loses a sample
with its dropout probability. Between samples the last one is repeated with its own time stamp
(``t_s``), so a consumer can tell a fresh sample from a stale one. Injected faults: a dropout (no
samples for a while), NaN values (the sensor claims a valid sample that is garbage), a freeze (new
samples, newly stamped, that repeat bit for bit the values the sensor had when it froze: a hung driver,
which a time stamp check cannot catch) and a jump (every sample offset by a constant: a glitch or a
multipath jump).

One random stream per sensor, and every sample draws the same numbers whether or not it is lost: a
change to one sensor's settings never shifts another's noise, so runs stay comparable. Pure apart
from the generators it owns.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from common.mathutil import wrap_angle
from common.messages import Measurement, Sensors, TargetDetection
from common.scenario import SENSOR_NAMES, DetectorSpec, SensorSpec
from services.verdandi_sim.dynamics import State

NAN = math.nan
#: Which Sensors fields each sensor fills.
FIELDS: dict[str, tuple[str, ...]] = {
    "depth": ("depth",),
    "dvl": ("surge", "sway"),
    "altitude": ("altitude",),
    "compass": ("heading",),
    "gyro": ("yaw_rate",),
    "usbl": ("north", "east"),
}


@dataclass
class Channel:
    """One sensor's sampling schedule, random stream, faults and last output."""

    name: str
    period_s: float
    dropout: float
    rng: random.Random
    next_t: float = 0.0
    last: dict[str, Measurement] = field(default_factory=dict)
    dropout_until: float = -1.0
    nan_until: float = -1.0
    frozen_until: float = -1.0
    frozen: dict[str, tuple[float, bool]] | None = None  # field -> (value, valid) held while frozen
    jump_until: float = -1.0
    jump: float = 0.0
    samples: int = 0
    lost: int = 0

    def due(self, t: float) -> bool:
        if t + 1e-9 < self.next_t:
            return False
        self.next_t += self.period_s
        if self.next_t <= t + 1e-9:  # fell behind (a rate above the step rate): one sample per step
            self.next_t = t + self.period_s
        return True


def _never(t: float) -> Measurement:
    return Measurement(value=NAN, t_s=t, valid=False)


@dataclass
class SensorSuite:
    """The vehicle's navigation sensors, as configured by a scenario's ``sensors`` section."""

    spec: SensorSpec
    seed: int
    vessel: tuple[float, float] = (0.0, 0.0)
    channels: dict[str, Channel] = field(init=False)

    def __post_init__(self) -> None:
        rates = self.spec.rate_hz
        drop = self.spec.dropout
        self.channels = {
            name: Channel(
                name, 1.0 / getattr(rates, name), getattr(drop, name), random.Random(f"verdandi-{name}-{self.seed}")
            )
            for name in SENSOR_NAMES
        }

    def fault(self, sensor: str, kind: str, until: float, offset: float = 0.0) -> None:
        """Start an injected fault, active until sim time ``until``: ``kind`` is "dropout", "nan", "freeze"
        (hold the values the sensor reports now; a second freeze while frozen only extends it) or "jump"
        (add ``offset`` to each field; a second jump replaces the offset)."""
        ch = self.channels[sensor]
        if kind == "dropout":
            ch.dropout_until = max(ch.dropout_until, until)
        elif kind == "nan":
            ch.nan_until = max(ch.nan_until, until)
        elif kind == "freeze":
            if ch.frozen is None:
                ch.frozen = {f: (m.value, m.valid) for f, m in ch.last.items()} or None  # none yet: the next one
            ch.frozen_until = max(ch.frozen_until, until)
        elif kind == "jump":
            ch.jump, ch.jump_until = offset, max(ch.jump_until, until)
        else:
            raise ValueError(f"unknown sensor fault {kind!r}")

    def _jumped(self, name: str, values: list[float], offset: float) -> list[float]:
        """``values`` offset by ``offset``: metres, m/s for the DVL's velocities, radians for compass and gyro
        (the compass wrapped to [-pi, pi))."""
        if name == "compass":
            return [wrap_angle(x + offset) for x in values]
        return [x + offset for x in values]

    def usbl_std(self, s: State) -> float:
        """USBL noise per axis: a floor plus a part growing with the slant range from the vessel."""
        nz = self.spec.noise
        dn, de = s.north - self.vessel[0], s.east - self.vessel[1]
        rng = math.sqrt(dn * dn + de * de + s.depth * s.depth)
        return math.sqrt(nz.position_m**2 + (nz.usbl_per_m * rng) ** 2)

    def _values(self, name: str, s: State, seabed_depth: float, rng: random.Random) -> tuple[list[float], bool]:
        """True value plus bias plus noise for each field of sensor ``name``; and its own valid flag."""
        nz, b, g = self.spec.noise, self.spec.bias, rng.gauss
        if name == "depth":
            return [max(0.0, s.depth + b.depth_m + g(0.0, nz.depth_m))], True
        if name == "compass":
            return [wrap_angle(s.psi + math.radians(b.heading_deg + g(0.0, nz.heading_deg)))], True
        if name == "gyro":
            return [s.r + math.radians(b.yaw_rate_deg_s + g(0.0, nz.yaw_rate_deg_s))], True
        if name == "usbl":
            sd = self.usbl_std(s)
            return [s.north + b.north_m + g(0.0, sd), s.east + b.east_m + g(0.0, sd)], True
        altitude = seabed_depth - s.depth
        lock = altitude <= self.spec.dvl_max_altitude_m
        if name == "altitude":
            x = altitude + b.altitude_m + g(0.0, nz.altitude_m)
            return ([x] if lock else [NAN]), lock
        nu, nv = g(0.0, nz.velocity_mps), g(0.0, nz.velocity_mps)  # dvl
        return ([s.u + b.surge_mps + nu, s.v + b.sway_mps + nv] if lock else [NAN, NAN]), lock

    def measure(self, s: State, step: int, t: float, seabed_depth: float) -> Sensors:
        """The Sensors message of step ``step`` at time ``t``; ``seabed_depth`` is under the vehicle."""
        out: dict[str, Measurement] = {}
        for name, ch in self.channels.items():
            fields = FIELDS[name]
            if ch.due(t):
                ch.samples += 1
                u = ch.rng.random()
                values, valid = self._values(name, s, seabed_depth, ch.rng)
                if u < ch.dropout or t < ch.dropout_until:
                    ch.lost += 1
                else:
                    if t < ch.nan_until:
                        values, valid = [NAN] * len(values), True
                    if t < ch.jump_until:
                        values = self._jumped(name, values, ch.jump)
                    held = ch.frozen if t < ch.frozen_until else None
                    if t < ch.frozen_until and held is None:  # frozen before its first sample: hold this one
                        held = ch.frozen = {f: (x, valid) for f, x in zip(fields, values, strict=True)}
                    if held is not None:
                        ch.last = {f: Measurement(value=held[f][0], t_s=t, valid=held[f][1]) for f in fields}
                    else:
                        ch.last = {f: Measurement(value=x, t_s=t, valid=valid)
                                   for f, x in zip(fields, values, strict=True)}  # fmt: skip
            if ch.frozen is not None and t >= ch.frozen_until:
                ch.frozen = None
            for f in fields:
                out[f] = ch.last.get(f) or _never(t)
        return Sensors(step=step, t_s=t, **out)


@dataclass
class Detector:
    """A sonar or a camera looking for the target: range-gated, within a horizontal field of view
    centred on the heading, at its own rate, noisy and sometimes missing."""

    sensor: str
    spec: DetectorSpec
    rng: random.Random
    next_t: float = 0.0

    @classmethod
    def make(cls, sensor: str, spec: DetectorSpec, seed: int) -> Detector:
        return cls(sensor, spec, random.Random(f"verdandi-{sensor}-{seed}"))

    def detect(self, s: State, step: int, t: float, target: tuple[float, float, float]) -> TargetDetection | None:
        if t + 1e-9 < self.next_t:
            return None
        self.next_t = max(self.next_t + 1.0 / self.spec.rate_hz, t + 1e-9)
        sp = self.spec
        dn, de, dd = target[0] - s.north, target[1] - s.east, target[2] - s.depth
        rng = math.sqrt(dn * dn + de * de + dd * dd)
        bearing = wrap_angle(math.atan2(de, dn) - s.psi) if dn or de else 0.0
        u = self.rng.random()
        std = sp.noise_m + sp.noise_per_m * rng
        noise = (self.rng.gauss(0.0, std), self.rng.gauss(0.0, std), self.rng.gauss(0.0, std))
        if not sp.min_range_m <= rng <= sp.range_m or abs(bearing) > math.radians(sp.fov_deg) / 2.0:
            return None
        if u < sp.dropout:
            return None
        n, e, d = target[0] + noise[0], target[1] + noise[1], target[2] + noise[2]
        mn, me, md = n - s.north, e - s.east, d - s.depth
        return TargetDetection(
            step=step,
            t_s=t,
            sensor=self.sensor,  # type: ignore[arg-type]
            north=n,
            east=e,
            depth=d,
            std_m=std,
            range_m=math.sqrt(mn * mn + me * me + md * md),
            bearing=wrap_angle(math.atan2(me, mn) - s.psi),
        )
