"""Sensor health: which of Verdandi's sensors the observer may still fuse. Pure; the observer feeds it every
fresh sample and the outcome of its innovation test, and skips the sensors it reports as dropped.

Two faults, each an alarm (``common.alarms.Fault``) about one sensor (the subject):

* **Frozen** (a hung driver: newly stamped samples that repeat the old values bit for bit). A noisy
  sensor cannot repeat itself: two Gaussian draws give the same double with a probability of about
  ``ulp(value) / std`` (1e-14 for a depth sensor with 2 cm of noise), so ``FREEZE_REPEATS`` repeats in a
  row over at least ``FREEZE_S`` of vehicle time is a freeze. Only *fresh* samples count: Verdandi repeats
  a slow sensor's last sample between its updates with the old time stamp, and that is no repeat. The rule
  is off for a sensor whose configured noise (``scenario.sensors.noise``) is too small to make repeats
  implausible (zero noise: a constant reading is legitimate, e.g. a depth hold), and for a reading at the
  sensor's floor (a surfaced vehicle's depth sensor reads exactly 0 m, clamped). Without noise a frozen
  sensor is still caught once the vehicle moves away from the frozen value: as a jump.
* **Jump** (an offset, a multipath glitch): ``JUMP_SAMPLES`` fresh samples in a row outside the observer's
  innovation gate. One gated sample is an outlier (rejected and counted, as before); a run of them means
  the sensor disagrees with everything else the filter knows. The observer then stops fusing it and
  dead-reckons on the model and the other sensors. Gated samples of a noisy sensor that is repeating count
  towards the freeze, not the jump: one fault, one alarm.

A dropped sensor is still watched: it comes back (the alarm clears) after ``CLEAR_SAMPLES`` fresh samples
over at least ``CLEAR_S`` that neither repeat nor leave the tighter ``CLEAR_SIGMA`` gate (the estimate's
spread grows while it dead-reckons, so the wide gate alone would soon let an offset sensor back in). If it
is still not back ``RESYNC_S`` after it was dropped, and not repeating, the estimate, dead-reckoned that
long, is the likelier culprit: the observer re-synchronises on the sensor (its old re-sync rule, now much
slower to trigger) and the sensor comes back once it agrees with the result.

Detection times (``detected_after_s``) run from the first sample that showed the fault (the first repeat,
the first gated sample), so they can be up to one sample period shorter than from the fault itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.alarms import Fault, alarm_key
from common.scenario import SensorNoise

#: A frozen sensor: this many repeats of the same values in a row (fresh samples) ...
FREEZE_REPEATS = 2
#: ... spanning at least this much vehicle time (depth at 10 Hz: 0.5 s; USBL at 1 Hz: 2 s).
FREEZE_S = 0.5
#: A jump: this many fresh samples in a row outside the innovation gate.
JUMP_SAMPLES = 3
#: A dropped sensor is healthy again after this many good fresh samples in a row ...
CLEAR_SAMPLES = 3
#: ... spanning at least this much vehicle time ...
CLEAR_S = 2.0
#: ... each within this many standard deviations of the estimate (the rejection gate is the observer's).
CLEAR_SIGMA = 3.0
#: A sensor dropped this long and still not back (nor repeating): re-synchronise the estimate on it.
RESYNC_S = 30.0
#: Repeats are implausible only when the noise is this many ulps of the value or more (P(repeat) ~ 1e-6).
NOISE_ULPS = 1e6
#: Readings a sensor clamps to, which it may legitimately repeat.
FLOORS: dict[str, float] = {"depth": 0.0}
#: The sensors the monitor knows (Verdandi's names, the alarm subjects).
SENSORS = ("usbl", "depth", "compass", "gyro", "dvl", "altitude")


def configured_std(nz: SensorNoise) -> dict[str, float]:
    """Each sensor's configured white-noise standard deviation (the freeze rule's premise), in the units of
    its readings. The USBL's range-dependent part is left out: the floor alone decides (conservative)."""
    return {
        "usbl": nz.position_m,
        "depth": nz.depth_m,
        "compass": math.radians(nz.heading_deg),
        "gyro": math.radians(nz.yaw_rate_deg_s),
        "dvl": nz.velocity_mps,
        "altitude": nz.altitude_m,
    }


@dataclass(frozen=True)
class SensorFault:
    """An active fault: the alarm's latch key, its message, and how long after the first sign it was found."""

    key: str
    sensor: str
    code: Fault
    message: str
    detected_after_s: float


@dataclass
class _Track:
    """One sensor's recent history."""

    values: tuple[float, ...] | None = None
    repeats: int = 0  # fresh samples in a row equal to ``values``
    first_repeat_t: float = 0.0
    run_start_t: float = 0.0  # the sample the repeats copy
    gated: int = 0  # fresh samples in a row outside the gate
    first_gated_t: float = 0.0
    good: int = 0  # fresh samples in a row neither repeating nor off the estimate
    good_since: float = 0.0
    fault: SensorFault | None = None
    fault_t: float = 0.0  # when it was found (or the estimate last re-synchronised on the sensor)


@dataclass
class SensorHealth:
    """Per-sensor freeze and jump detection. Call :meth:`sample` for each fresh, valid sample (before the
    innovation test), then :meth:`judge` with whether it passed the gate; fuse only sensors not
    :meth:`dropped`."""

    std: dict[str, float] = field(default_factory=lambda: configured_std(SensorNoise()))
    freeze_repeats: int = FREEZE_REPEATS
    freeze_s: float = FREEZE_S
    jump_samples: int = JUMP_SAMPLES
    clear_samples: int = CLEAR_SAMPLES
    clear_s: float = CLEAR_S
    clear_sigma: float = CLEAR_SIGMA
    resync_s: float = RESYNC_S
    tracks: dict[str, _Track] = field(default_factory=lambda: {s: _Track() for s in SENSORS})

    # ------------------------------------------------------------------ queries

    def dropped(self, sensor: str) -> bool:
        return self.tracks[sensor].fault is not None

    @property
    def faults(self) -> list[SensorFault]:
        """The active faults, in sensor order."""
        return [t.fault for t in self.tracks.values() if t.fault is not None]

    @property
    def dropped_sensors(self) -> list[str]:
        return [s for s, t in self.tracks.items() if t.fault is not None]

    def can_freeze(self, sensor: str, values: tuple[float, ...]) -> bool:
        """Whether repeats of ``values`` are implausible for this sensor (see the module's rule)."""
        std = self.std.get(sensor, 0.0)
        floor = FLOORS.get(sensor)
        if floor is not None and any(v <= floor for v in values):
            return False
        return all(std >= NOISE_ULPS * math.ulp(max(abs(v), 1.0)) for v in values)

    def repeating(self, sensor: str) -> bool:
        """The sensor's latest fresh samples repeat and repeats are implausible for it (a freeze candidate)."""
        t = self.tracks[sensor]
        return t.repeats > 0 and t.values is not None and self.can_freeze(sensor, t.values)

    # ------------------------------------------------------------------ updates

    def sample(self, sensor: str, t_s: float, values: tuple[float, ...]) -> None:
        """A fresh sample (finite, in range, the sensor's own flag valid): track exact repeats."""
        tr = self.tracks[sensor]
        if tr.values is not None and values == tr.values:
            if tr.repeats == 0:
                tr.first_repeat_t = t_s
            tr.repeats += 1
        else:
            tr.values, tr.repeats, tr.run_start_t = values, 0, t_s

    def interrupt(self, sensor: str) -> None:
        """A fresh sample that is not usable (NaN, out of range, flagged): the repeat run is broken."""
        tr = self.tracks[sensor]
        tr.values, tr.repeats = None, 0

    def judge(self, sensor: str, t_s: float, gated: bool, consistent: bool | None = None) -> bool:
        """After the innovation test of a fresh sample: ``gated``, it failed the observer's gate;
        ``consistent``, it is within ``clear_sigma`` of the estimate (default: not gated). Updates the
        verdict; True when the observer should re-synchronise its estimate on this sample (``RESYNC_S``)."""
        tr = self.tracks[sensor]
        consistent = not gated if consistent is None else consistent and not gated
        repeating = self.repeating(sensor)
        if gated:
            if tr.gated == 0:
                tr.first_gated_t = t_s
            tr.gated += 1
        else:
            tr.gated = 0
        if repeating or not consistent:
            tr.good = 0
        else:
            if tr.good == 0:
                tr.good_since = t_s
            tr.good += 1
        if repeating and tr.repeats >= self.freeze_repeats and t_s - tr.run_start_t >= self.freeze_s - 1e-9:
            if tr.fault is None or tr.fault.code is not Fault.SENSOR_FROZEN:
                n = tr.repeats + 1
                msg = f"{sensor} frozen: {n} identical samples in {t_s - tr.run_start_t:.1f} s; dropped from the fusion"
                tr.fault = SensorFault(alarm_key(Fault.SENSOR_FROZEN, sensor), sensor, Fault.SENSOR_FROZEN, msg,
                                       t_s - tr.first_repeat_t)  # fmt: skip
                tr.fault_t = t_s
            return False
        if tr.fault is None:
            if gated and not repeating and tr.gated >= self.jump_samples:
                msg = f"{sensor} jumped: {tr.gated} samples in a row outside the gate; dropped from the fusion"
                tr.fault = SensorFault(alarm_key(Fault.SENSOR_JUMP, sensor), sensor, Fault.SENSOR_JUMP, msg,
                                       t_s - tr.first_gated_t)  # fmt: skip
                tr.fault_t = t_s
            return False
        if tr.good >= self.clear_samples and t_s - tr.good_since >= self.clear_s - 1e-9:
            tr.fault = None
            return False
        if not repeating and not consistent and t_s - tr.fault_t >= self.resync_s - 1e-9:
            tr.fault_t = t_s  # once per RESYNC_S at most
            return True
        return False
