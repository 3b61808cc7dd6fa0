"""The vehicle's own failsafe when its command stream stops (issue 13): brake to rest, then zero rpm.

An ESC that only stops its motor leaves the vehicle coasting on its momentum: Minerva, 753 kg in surge
with the added mass and little damping at low speed, runs on about 3.6 m from 0.3 m/s with the rotors
stopped. The vehicle's computer, which has its own DVL and gyro, can do better without any topside help,
as an autopilot's failsafe does: once the ESC watchdog trips, command a force against the body
velocity (surge, sway, heave, yaw), a bounded share of what the thrusters give, allocated with the same
allocator Njord uses, until the vehicle is at rest or a time limit passes; then zero rpm. It stops the
vehicle, it does not hold a position (that needs the controller): in a current it drifts off again
slowly with the rotors still. Pure: the caller passes the body velocities.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from common.allocation import WeightedPinvAllocator, make_allocator
from common.vehicle import VehicleParams

#: At rest below these (m/s over ground in each body axis; rad/s in yaw).
REST_SPEED_MPS = 0.02
REST_RATE_RAD_S = 0.01


@dataclass
class BrakeFailsafe:
    """A force against the body velocity, ``tau_i = -m_i nu_i / time_constant_s`` (the velocity decays
    with that time constant while the force stays within ``share`` of the thrusters' bollard maximum),
    for at most ``max_s`` seconds after it started."""

    mass4: tuple[float, float, float, float]
    alloc: WeightedPinvAllocator
    time_constant_s: float = 0.8
    share: float = 0.6
    max_s: float = 20.0
    started_s: float | None = None
    done: bool = False
    limit: tuple[float, ...] = field(init=False)

    def __post_init__(self) -> None:
        self.limit = tuple(float(f) * self.share for f in self.alloc.max_force())

    @classmethod
    def for_vehicle(cls, v: VehicleParams) -> BrakeFailsafe:
        return cls(v.mass4(), make_allocator(v))

    def reset(self) -> None:
        """Fresh commands are back: the next trip brakes again."""
        self.started_s, self.done = None, False

    def rpm(
        self, t_s: float, nu: tuple[float, float, float, float], nu_r: tuple[float, float, float]
    ) -> tuple[float, ...] | None:
        """The rpm to run at ``t_s``: ``nu`` is (u, v, w, r) over ground, ``nu_r`` (u, v, w) through the water
        (for the thrust model). None once the vehicle is at rest or the brake has run ``max_s``: zero rpm from
        then on, until :meth:`reset`."""
        if self.done:
            return None
        if self.started_s is None:
            self.started_s = t_s
        lin_rest = all(abs(x) < REST_SPEED_MPS for x in nu[:3])
        if (lin_rest and abs(nu[3]) < REST_RATE_RAD_S) or t_s - self.started_s >= self.max_s:
            self.done = True
            return None
        tau = [
            max(-lim, min(lim, -m * x / self.time_constant_s))
            for m, x, lim in zip(self.mass4, nu, self.limit, strict=True)
        ]
        return tuple(self.alloc.allocate(tau, nu_r).rpm)
