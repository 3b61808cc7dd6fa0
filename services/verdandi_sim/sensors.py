"""Raw measurements from the true state: white noise per sensor from one seeded stream, and the DVL's
bottom-lock limit (no altitude or velocity above it). Pure apart from the RNG it is given."""

from __future__ import annotations

import math
import random

from common.mathutil import wrap_angle
from common.messages import Measurement, Sensors
from common.scenario import SensorSpec
from services.verdandi_sim.dynamics import State


def measure(s: State, step: int, t: float, seabed_depth: float, spec: SensorSpec, rng: random.Random) -> Sensors:
    nz = spec.noise
    g = rng.gauss
    altitude = seabed_depth - s.depth
    lock = altitude <= spec.dvl_max_altitude_m

    def m(value: float, valid: bool = True) -> Measurement:
        return Measurement(value=value, t_s=t, valid=valid)

    # Draw every noise sample every step, valid or not, so one sensor's state never shifts another's
    # random sequence (keeps runs comparable when only a limit changes).
    n_d, n_a, n_h, n_r = g(0, nz.depth_m), g(0, nz.altitude_m), g(0, nz.heading_deg), g(0, nz.yaw_rate_deg_s)
    n_n, n_e, n_u, n_v = g(0, nz.position_m), g(0, nz.position_m), g(0, nz.velocity_mps), g(0, nz.velocity_mps)
    return Sensors(
        step=step,
        t_s=t,
        depth=m(max(0.0, s.depth + n_d)),
        altitude=m(altitude + n_a if lock else math.nan, lock),
        heading=m(wrap_angle(s.psi + math.radians(n_h))),
        yaw_rate=m(s.r + math.radians(n_r)),
        north=m(s.north + n_n),
        east=m(s.east + n_e),
        surge=m(s.u + n_u if lock else math.nan, lock),
        sway=m(s.v + n_v if lock else math.nan, lock),
    )
