"""The simulator as plain data and functions: the world of a scenario, the vehicle state, the clock
and the sensor stream. The service adapter only moves its inputs and outputs over zenoh."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from common.messages import GroundTruth, Sensors
from common.scenario import Scenario
from common.vehicle import VehicleParams
from services.verdandi_sim.dynamics import (
    Contact,
    Environment,
    State,
    plant_params,
    resolve_contacts,
    step,
    thrusts,
)
from services.verdandi_sim.sensors import measure


@dataclass
class Simulator:
    scenario: Scenario
    vehicle: VehicleParams
    step_index: int = 0
    contacts_active: set[tuple[str, int | None]] = field(default_factory=set)

    def __post_init__(self) -> None:
        sc = self.scenario
        self.params = plant_params(self.vehicle, sc.vehicle.net_buoyancy_n)
        st = sc.vehicle.start
        self.state = State(st.north, st.east, st.depth, math.radians(st.heading), rpm=(0.0,) * self.params.n_thrusters)
        self.env = Environment(seabed_depth=sc.world.seabed_depth)
        self.obstacles = [(o.id, o.north, o.east, o.depth, o.diameter) for o in sc.world.obstacles]
        self.dt = sc.sim.step_s
        self.substeps = round(sc.sim.step_s * sc.sim.physics_hz)
        self.rng = random.Random(f"verdandi-sensors-{sc.seed}")

    @property
    def t(self) -> float:
        return round(self.step_index * self.dt, 9)

    def outputs(self) -> tuple[Sensors, GroundTruth]:
        s, k, t = self.state, self.step_index, self.t
        sensors = measure(s, k, t, self.env.seabed_depth, self.scenario.sensors, self.rng)
        truth = GroundTruth(
            step=k,
            t_s=t,
            north=s.north,
            east=s.east,
            depth=s.depth,
            heading=s.psi,
            u=s.u,
            v=s.v,
            w=s.w,
            r=s.r,
            speed=s.speed(),
            altitude=self.env.seabed_depth - s.depth,
            thrust=list(thrusts(s.rpm, self.params)),
            in_contact=bool(self.contacts_active),
        )
        return sensors, truth

    def advance(self, rpm_cmd: tuple[float, ...]) -> list[Contact]:
        """Integrate one control step under ``rpm_cmd``; return contacts that began during it."""
        h = self.dt / self.substeps
        new: list[Contact] = []
        touching: set[tuple[str, int | None]] = set()
        s = self.state
        for _ in range(self.substeps):
            s = step(s, rpm_cmd, self.env, self.params, h)
            s, contacts = resolve_contacts(s, self.env.seabed_depth, self.obstacles, self.params.hull_radius_m)
            for c in contacts:
                tag = (c.what, c.obstacle_id)
                if tag not in self.contacts_active and tag not in touching:
                    new.append(c)
                touching.add(tag)
        self.state = s
        self.contacts_active = touching
        self.step_index += 1
        return new
