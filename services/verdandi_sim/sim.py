"""The simulator as plain data and functions: the world of a scenario, the vehicle state, the clock,
the sensor streams, the tether and battery, and the events that change them. The service adapter only
moves its inputs and outputs over zenoh.

Each lockstep step k goes: fire the events due at t_k (so the outputs of step k already show them),
produce the outputs of step k, then ``advance`` integrates to k+1 under the thruster command.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from common.events import TIME_TOLERANCE_S, EventQueue, ObstacleAnnouncement, Pending, flatten
from common.geometry import DiscIndex
from common.messages import BatteryState, GroundTruth, Scalar, Sensors, TargetDetection, TetherTension
from common.scenario import (
    CableSnag,
    CurrentChange,
    EventSpec,
    FreezeSensor,
    LowBattery,
    NewObstacle,
    Scenario,
    SensorDropoutEvent,
    SensorJump,
    SensorNanEvent,
    ThrusterFailure,
)
from common.vehicle import VehicleParams
from services.verdandi_sim.dynamics import (
    Contact,
    Environment,
    State,
    expand_command,
    plant_params,
    resolve_contacts,
    step,
    thruster_power,
)
from services.verdandi_sim.events import is_sim_event
from services.verdandi_sim.sensors import Detector, SensorSuite
from services.verdandi_sim.world import Battery, Current, Tether

#: A vehicle this slow within the dock's radius sits on it and charges.
DOCKED_SPEED_MPS = 0.1
#: The contact test reads its candidates from a box round the vehicle, found with this much to spare (m).
BOX_MARGIN_M = 1.0
#: ... for points within this of the origin (m): there a coordinate's rounding is far below the margin.
COORD_LIMIT_M = 1e9


@dataclass(frozen=True)
class NearBox:
    """The obstacles the contact test can meet anywhere within ``half`` of (north, east) in north and east,
    so that while the vehicle stays in the box the test reads them here instead of asking the index each
    physics step (and is skipped when there are none). Found at the centre with the hull radius plus
    ``BOX_MARGIN_M``: an obstacle within reach of a point of the box is within reach plus half the margin
    of the centre, and the other half is left for the rounding of the exact test's differences, which the
    coordinate bound keeps far below it. Like DiscIndex.near it answers with ascending indices of a
    superset of the obstacles the exact test keeps, so resolve_contacts answers as with the index; a
    query outside the box (after a push) goes to the index."""

    index: DiscIndex
    north: float
    east: float
    half: float
    radius: float
    candidates: list[int]

    @classmethod
    def around(
        cls, index: DiscIndex, obstacles: list[tuple[int, float, float, float, float]], north: float, east: float,
        radius: float,
    ) -> NearBox:  # fmt: skip
        """The box round (north, east); ``obstacles`` is the list ``index`` was built from."""
        if index.size == 0:
            return cls(index, north, east, math.inf, radius, [])
        keep = []
        for i in index.near(north, east, radius + BOX_MARGIN_M):  # a superset, by cells: test each
            _, on, oe, _, diameter = obstacles[i]
            reach = diameter / 2.0 + radius + BOX_MARGIN_M
            if not (abs(north - on) >= reach or abs(east - oe) >= reach):
                keep.append(i)
        return cls(index, north, east, BOX_MARGIN_M / 2.0, radius, keep)

    def holds(self, north: float, east: float) -> bool:
        return abs(north - self.north) < self.half and abs(east - self.east) < self.half

    def near(self, north: float, east: float, reach: float) -> list[int]:
        """DiscIndex.near, from the box when it holds the point (the list is shared: read it, do not change it)."""
        if reach == self.radius and self.holds(north, east):
            return self.candidates
        return self.index.near(north, east, reach)


@dataclass
class Outputs:
    """Everything Verdandi publishes for one step."""

    sensors: Sensors
    truth: GroundTruth
    tether: TetherTension
    battery: BatteryState
    detections: list[TargetDetection]


@dataclass
class Applied:
    """An event as it took effect (or ended), for the log and the run summary."""

    kind: str  # "event_applied", "event_ended", "event_triggered" (for the mission layer), "battery_empty"
    t_s: float
    step: int
    message: str
    data: dict[str, Scalar]


@dataclass
class Simulator:
    scenario: Scenario
    vehicle: VehicleParams
    step_index: int = 0
    contacts_active: set[tuple[str, int | None]] = field(default_factory=set)
    #: Contacts looked up in a spatial index of the obstacles (same answers as the full scan, which
    #: ``False`` keeps for comparison: bench/scaling.py).
    spatial_index: bool = True

    def __post_init__(self) -> None:
        sc = self.scenario
        self.params = plant_params(self.vehicle, sc.vehicle.net_buoyancy_n)
        st = sc.vehicle.start
        self.state = State(st.north, st.east, st.depth, math.radians(st.heading), rpm=(0.0,) * self.params.n_thrusters)
        self.obstacles = [(o.id, o.north, o.east, o.depth, o.diameter) for o in sc.world.obstacles]
        self._indexed: tuple[list[tuple[int, float, float, float, float]], DiscIndex] | None = None
        self._box: NearBox | None = None
        self.slope = (sc.world.seabed_slope.north, sc.world.seabed_slope.east)
        self.dt = sc.sim.step_s
        self.substeps = round(sc.sim.step_s * sc.sim.physics_hz)
        self.vessel = sc.vessel_at()
        self.sensors = SensorSuite(sc.sensors, sc.seed, self.vessel)
        self.sonar = Detector.make("sonar", sc.sensors.sonar, sc.seed)
        self.camera = Detector.make("camera", sc.sensors.camera, sc.seed)
        self.current = Current.from_spec(sc.world.current, sc.seed)
        self.tether = Tether(sc.tether, self.vessel, random.Random(f"verdandi-tether-{sc.seed}"))
        b, vb = sc.vehicle.battery, self.vehicle.battery
        self.battery = Battery(
            b.capacity_wh or vb.capacity_wh, b.initial_soc, b.low_threshold, vb.hotel_load_w, vb.charge_power_w
        )
        self.failed: dict[int, float] = {}  # 0-based thruster -> until (inf: for good)
        self.ends: list[tuple[float, str, str, dict[str, Scalar]]] = []  # (until, event, message, data)
        self.queue = EventQueue.from_scenario(sc.events)
        self.log: list[Applied] = []
        self._empty_logged = False

    @property
    def t(self) -> float:
        return round(self.step_index * self.dt, 9)

    def obstacle_index(self) -> DiscIndex | None:
        """The index of the current obstacle list (rebuilt when the list is replaced: new_obstacle events)."""
        if not self.spatial_index:
            return None
        idx = self._indexed
        if idx is None or idx[0] is not self.obstacles or idx[1].size != len(self.obstacles):
            self._indexed = (self.obstacles, DiscIndex([(o[1], o[2], o[4] / 2.0) for o in self.obstacles]))
        return self._indexed[1]  # type: ignore[index]

    def _near_box(self, index: DiscIndex | None, north: float, east: float, radius: float) -> NearBox | None:
        """The box round the vehicle the contact test reads its candidates from (kept across steps while the
        vehicle stays in it and the index is the same); None without an index or at a non-finite or
        absurd position."""
        box = self._box
        if box is not None and box.index is index and box.holds(north, east):
            return box
        self._box = None
        if index is None or not (abs(north) < COORD_LIMIT_M and abs(east) < COORD_LIMIT_M):
            return None
        self._box = NearBox.around(index, self.obstacles, north, east, radius)
        return self._box

    def seabed_here(self, s: State | None = None) -> float:
        s = s or self.state
        return self.scenario.seabed_at(s.north, s.east)

    def environment(self) -> Environment:
        s = self.state
        cn, ce, cd = self.current.value()
        fn, fe, fd = self.tether.stretch_force(s.north, s.east, s.depth)
        failed = frozenset(self.failed) if self.failed else frozenset()
        return Environment(cn, ce, cd, self.seabed_here(), fn, fe, fd, failed)

    # ------------------------------------------------------------------ events

    def inject(self, spec: EventSpec) -> None:
        """Queue a run-time event (thread-safe); it fires at the next step boundary its trigger allows."""
        self.queue.inject(spec)

    def take_log(self) -> list[Applied]:
        out, self.log = self.log, []
        return out

    def _note(self, kind: str, message: str, data: dict[str, Scalar]) -> None:
        self.log.append(Applied(kind, self.t, self.step_index, message, data))

    def fire_due_events(self) -> None:
        """End expired faults, then apply the events whose trigger holds now."""
        t = self.t
        left = []
        for until, name, msg, data in self.ends:
            if t + TIME_TOLERANCE_S >= until:
                if name == "thruster_failure":
                    self.failed.pop(int(data["thruster"]) - 1, None)  # type: ignore[arg-type]
                self._note("event_ended", msg, {"event": name, **data})
            else:
                left.append((until, name, msg, data))
        self.ends = left
        s = self.state
        for ev in self.queue.due(t, (s.north, s.east, s.depth)):
            self.apply(ev)

    def apply(self, ev: Pending) -> None:
        """Make one event take effect now and log it."""
        spec, t = ev.spec, self.t
        data: dict[str, Scalar] = {"origin": ev.source, "index": ev.index, **flatten(spec)}
        if not is_sim_event(spec):
            self._note("event_triggered", f"{spec.event} (for the mission layer)", data)
            return
        msg = spec.event
        if isinstance(spec, CableSnag):
            extra = spec.tension_n if spec.tension_n is not None else self.scenario.tether.snag_tension_n
            self.tether.snag(t + spec.duration_s, extra)
            msg = f"cable snag: +{extra:.0f} N for {spec.duration_s:g} s"
            self.ends.append((t + spec.duration_s, spec.event, "cable snag cleared", {}))
        elif isinstance(spec, LowBattery):
            b = self.battery
            b.soc = spec.soc if spec.soc is not None else max(0.0, b.low_threshold - 0.01)
            msg = f"battery set to {b.soc:.0%}"
            data["soc_now"] = b.soc
        elif isinstance(spec, SensorDropoutEvent | SensorNanEvent):
            kind = "dropout" if isinstance(spec, SensorDropoutEvent) else "nan"
            self.sensors.fault(spec.sensor, kind, t + spec.duration_s)
            msg = f"{spec.sensor} {'drops out' if kind == 'dropout' else 'sends NaN'} for {spec.duration_s:g} s"
            self.ends.append((t + spec.duration_s, spec.event, f"{spec.sensor} back", {"sensor": spec.sensor}))
        elif isinstance(spec, FreezeSensor):
            self.sensors.fault(spec.sensor, "freeze", t + spec.duration_s)
            msg = f"{spec.sensor} frozen for {spec.duration_s:g} s"
            self.ends.append((t + spec.duration_s, spec.event, f"{spec.sensor} back", {"sensor": spec.sensor}))
        elif isinstance(spec, SensorJump):
            self.sensors.fault(spec.sensor, "jump", t + spec.duration_s, spec.offset)
            msg = f"{spec.sensor} offset by {spec.offset:+g} for {spec.duration_s:g} s"
            self.ends.append((t + spec.duration_s, spec.event, f"{spec.sensor} back", {"sensor": spec.sensor}))
        elif isinstance(spec, ThrusterFailure):
            i = spec.thruster - 1
            if i >= self.params.n_thrusters:
                self._note("event_rejected", f"thruster {spec.thruster} does not exist", data)
                return
            until = t + spec.duration_s if spec.duration_s is not None else math.inf
            self.failed[i] = until
            name = self.vehicle.thrusters.names[i]
            msg = f"thruster {spec.thruster} ({name}) failed" + (
                f" for {spec.duration_s:g} s" if spec.duration_s is not None else ""
            )
            if math.isfinite(until):
                self.ends.append((until, spec.event, f"thruster {spec.thruster} back", {"thruster": spec.thruster}))
        elif isinstance(spec, CurrentChange):
            c = spec.current
            self.current.set_constant(c.north, c.east, c.down)
            msg = f"current now N {c.north:g} E {c.east:g} D {c.down:g} m/s"
        elif isinstance(spec, NewObstacle):
            o = spec.obstacle
            data = ObstacleAnnouncement(o, ev.source, ev.index).to_event_data()  # what the feed and monitor read
            self.obstacles = [x for x in self.obstacles if x[0] != o.id] + [
                (o.id, o.north, o.east, o.depth, o.diameter)
            ]
            msg = f"new obstacle {o.id} (diameter {o.diameter:g} m)"
        self._note("event_applied", msg, data)

    # ------------------------------------------------------------------ outputs

    def outputs(self) -> Outputs:
        """Fire the events due now, then measure: step k's messages."""
        self.fire_due_events()
        s, k, t = self.state, self.step_index, self.t
        seabed = self.seabed_here()
        sensors = self.sensors.measure(s, k, t, seabed)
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
            altitude=seabed - s.depth,
            thrust=list(s.thrust or (0.0,) * self.params.n_thrusters),
            in_contact=bool(self.contacts_active),
            roll=s.phi,
            pitch=s.theta,
            p=s.p,
            q=s.q,
        )
        cn, ce, _ = self.current.value()
        thr = self.scenario.tether
        tension = self.tether.measure(t, s.north, s.east, s.depth, math.hypot(cn, ce))
        tether = TetherTension(
            step=k,
            t_s=t,
            tension_n=tension,
            alarm=tension > thr.alarm_threshold_n,
            alarm_threshold_n=thr.alarm_threshold_n,
        )
        b = self.battery
        battery = BatteryState(
            step=k, t_s=t, soc=b.soc, low=b.low, low_threshold=b.low_threshold, charging=b.charging, power_w=b.power_w
        )
        detections: list[TargetDetection] = []
        tg = self.scenario.world.target
        if tg is not None:
            for det in (self.sonar, self.camera):
                d = det.detect(s, k, t, (tg.north, tg.east, tg.depth))
                if d is not None:
                    detections.append(d)
        return Outputs(sensors, truth, tether, battery, detections)

    # ------------------------------------------------------------------ integration

    def command(self, rpm: tuple[float, ...] | list[float]) -> tuple[float, ...] | None:
        """A thruster command as one rpm per thruster (it may come per channel); None if malformed."""
        return expand_command(tuple(rpm), self.params)

    def docked(self) -> bool:
        d = self.scenario.world.dock
        s = self.state
        if d is None:
            return False
        near = math.dist((s.north, s.east, s.depth), (d.north, d.east, d.depth)) <= d.radius_m
        return near and s.speed() <= DOCKED_SPEED_MPS

    def advance(self, rpm_cmd: tuple[float, ...]) -> list[Contact]:
        """Integrate one control step under ``rpm_cmd`` (one rpm per thruster); return the contacts that
        began during it."""
        if self.battery.empty:
            rpm_cmd = (0.0,) * self.params.n_thrusters
            if not self._empty_logged:
                self._empty_logged = True
                self._note("battery_empty", "battery empty: thrusters unpowered", {})
        env = self.environment()
        h = self.dt / self.substeps
        new: list[Contact] = []
        touching: set[tuple[str, int | None]] = set()
        s = self.state
        scenario, obstacles, radius, slope = self.scenario, self.obstacles, self.params.hull_radius_m, self.slope
        flat = slope == (0.0, 0.0)
        index = self.obstacle_index()
        box = self._near_box(index, s.north, s.east, radius)
        gn, ge = slope
        clearance = radius * math.sqrt(1.0 + gn * gn + ge * ge)  # as resolve_contacts computes it
        params, active = self.params, self.contacts_active
        for _ in range(self.substeps):
            s = step(s, rpm_cmd, env, params, h)
            seabed = env.seabed_depth if flat else scenario.seabed_at(s.north, s.east)
            if box is not None and box.holds(s.north, s.east):
                if not box.candidates and s.depth + clearance <= seabed:
                    continue  # resolve_contacts would return (s, []): no obstacle within reach, above the seabed
                s, contacts = resolve_contacts(s, seabed, obstacles, radius, slope, box)  # type: ignore[arg-type]
            else:
                s, contacts = resolve_contacts(s, seabed, obstacles, radius, slope, index)
            for c in contacts:
                tag = (c.what, c.obstacle_id)
                if tag not in active and tag not in touching:
                    new.append(c)
                touching.add(tag)
        self.state = s
        self.contacts_active = touching
        self.current.advance(self.dt)
        self.battery.advance(thruster_power(s.rpm, self.params), self.docked(), self.dt)
        self.step_index += 1
        return new
