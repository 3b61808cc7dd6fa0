"""The world around the vehicle, as small pure models: the ocean current (constant plus a seeded
first-order Gauss-Markov part), the tether to the surface vessel, and the battery. Each is advanced
once per lockstep step by the simulator; none knows about zenoh."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from common.scenario import CurrentSpec, TetherSpec


@dataclass
class Current:
    """v_c = constant + b, with db/dt = -b / T + w per horizontal axis (w white noise), discretised
    exactly so the stationary standard deviation is sigma at any step size. b starts at 0, so a run
    begins with exactly the scenario's constant current."""

    north: float
    east: float
    down: float
    sigma: float
    tau_s: float
    rng: random.Random
    bn: float = 0.0
    be: float = 0.0

    @classmethod
    def from_spec(cls, spec: CurrentSpec, seed: int) -> Current:
        gm = spec.gauss_markov
        return cls(
            spec.north,
            spec.east,
            spec.down,
            gm.sigma_mps,
            gm.time_constant_s,
            random.Random(f"verdandi-current-{seed}"),
        )

    def advance(self, dt: float) -> None:
        if self.sigma == 0.0:
            return
        a = math.exp(-dt / self.tau_s)
        k = self.sigma * math.sqrt(1.0 - a * a)
        self.bn = a * self.bn + k * self.rng.gauss(0.0, 1.0)
        self.be = a * self.be + k * self.rng.gauss(0.0, 1.0)

    def set_constant(self, north: float, east: float, down: float) -> None:
        self.north, self.east, self.down = north, east, down

    def value(self) -> tuple[float, float, float]:
        return self.north + self.bn, self.east + self.be, self.down


@dataclass
class Tether:
    """Tension from geometry and current: a slack tether carries its base tension plus the current's
    drag on the paid-out length; beyond its length it stretches (stiffness) and pulls the vehicle
    towards the vessel; a snag adds its tension for its duration. The drag uses the current alone:
    most of the tether hangs still in the water column whatever the vehicle does."""

    spec: TetherSpec
    vessel: tuple[float, float]
    rng: random.Random
    snag_until: float = -1.0
    snag_extra_n: float = 0.0

    def snag(self, until: float, extra_n: float) -> None:
        self.snag_until = max(self.snag_until, until)
        self.snag_extra_n = extra_n

    def snagged(self, t: float) -> bool:
        return t < self.snag_until

    def distance(self, north: float, east: float, depth: float) -> float:
        dn, de = north - self.vessel[0], east - self.vessel[1]
        return math.sqrt(dn * dn + de * de + depth * depth)

    def stretch_force(self, north: float, east: float, depth: float) -> tuple[float, float, float]:
        """Restoring pull (NED, N) of a taut tether, towards the vessel."""
        dist = self.distance(north, east, depth)
        over = dist - self.spec.length_m
        if over <= 0.0 or dist < 1e-9:
            return 0.0, 0.0, 0.0
        k = -self.spec.stiffness_n_per_m * over / dist
        return k * (north - self.vessel[0]), k * (east - self.vessel[1]), k * depth

    def true_tension(self, t: float, north: float, east: float, depth: float, current_speed: float) -> float:
        sp = self.spec
        over = max(0.0, self.distance(north, east, depth) - sp.length_m)
        tension = sp.base_tension_n + sp.drag_n_per_m * sp.length_m * current_speed**2 + sp.stiffness_n_per_m * over
        if self.snagged(t):
            tension += self.snag_extra_n
        return tension

    def measure(self, t: float, north: float, east: float, depth: float, current_speed: float) -> float:
        noise = self.rng.gauss(0.0, self.spec.noise_n)
        return max(0.0, self.true_tension(t, north, east, depth, current_speed) + noise)


@dataclass
class Battery:
    """State of charge: hotel load plus thruster power drain it, the dock refills it."""

    capacity_wh: float
    soc: float
    low_threshold: float
    hotel_w: float
    charge_w: float
    charging: bool = False
    power_w: float = 0.0

    def advance(self, thruster_w: float, docked: bool, dt: float) -> None:
        self.charging = docked
        self.power_w = self.hotel_w + thruster_w - (self.charge_w if docked else 0.0)
        self.soc = min(1.0, max(0.0, self.soc - self.power_w * dt / 3600.0 / self.capacity_wh))

    @property
    def low(self) -> bool:
        return self.soc <= self.low_threshold

    @property
    def empty(self) -> bool:
        return self.soc <= 0.0
