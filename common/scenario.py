"""Scenario files: YAML validated by pydantic. Positions are UTM north / east and depth in metres, as in
the thesis tables; headings are degrees from north. Unknown keys are errors, so a typo never silently
falls back to a default.

Loading is bounded: a file above MAX_SCENARIO_BYTES is refused before it is read, list lengths are
checked (MAX_OBSTACLES, MAX_EVENTS, ...) before validation, the YAML is parsed by libyaml when PyYAML has
it, and every cross-field check is linear, so a wrong or hostile file fails fast instead of exhausting
time or memory (docs/scenarios.md, "Loading limits")."""

from __future__ import annotations

import inspect
import json
import os
import re
from collections.abc import Callable, Iterator
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)

from common.expect import Expectations
from common.expect import problems as expect_problems
from common.geometry import DiscIndex

#: Largest scenario file (or text), bytes. An honest large scenario (100,000 obstacles in flow style)
#: is about 7 MB; the size is checked before the file is read, so a huge file costs nothing.
MAX_SCENARIO_BYTES = 16 * 1024 * 1024
#: Most obstacles in each of world.obstacles and world.known_obstacles.
MAX_OBSTACLES = 100_000
#: Most scripted events.
MAX_EVENTS = 10_000
#: Most local operations in mission.operations.
MAX_OPERATIONS = 1_000
#: Most mapping waypoints, over all operations together.
MAX_WAYPOINTS = 100_000
#: Most YAML nodes (every scalar, list, mapping and alias, keys included). PyYAML builds a Python object
#: of several hundred bytes for each, so a file of ``[1,1,1,...]`` within the size limit would otherwise
#: be 8 million nodes (3 GB, minutes); 100,000 obstacles are 1.1 million.
MAX_YAML_NODES = 3_000_000
#: Deepest nesting of lists and mappings; a scenario needs about 8. The pure-Python parser slows down
#: quadratically with depth, and its composer recurses once per level.
MAX_YAML_DEPTH = 100
#: Most problems listed in one ScenarioError (the rest are counted), so the message stays readable.
MAX_REPORTED_PROBLEMS = 50


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Point(_Strict):
    north: float
    east: float
    depth: float = Field(ge=0.0, description="metres below the surface")


class Pose(Point):
    heading: float = Field(0.0, description="degrees from north, towards east")


class BatterySpec(_Strict):
    initial_soc: float = Field(1.0, ge=0.0, le=1.0, description="state of charge at the start, 0..1")
    low_threshold: float = Field(0.2, ge=0.0, le=1.0, description="state of charge at or below which it is low")
    capacity_wh: float | None = Field(None, gt=0.0, description="override the vehicle file's capacity, Wh")


class VehicleSpec(_Strict):
    model: str = Field("minerva", description="vehicle file name in common/vehicles, or a path to one")
    start: Pose
    net_buoyancy_n: float | None = Field(None, description="override the vehicle file's net buoyancy")
    battery: BatterySpec = Field(default_factory=BatterySpec)


#: The thesis's four planning methods (the planner's presets, docs/planner.md).
PlanningMethod = Literal["bfs", "hps", "ffs", "hffs"]


#: Frigg's replanning strategies (thesis section 3.2).
SupervisionMode = Literal["run_lookahead", "run_lazy_lookahead", "run_concurrent_lookahead"]
Vec3 = tuple[float, float, float]


class MappingSpec(_Strict):
    waypoints: list[Vec3] = Field(
        min_length=1, max_length=MAX_WAYPOINTS, description="fixed setpoints [north, east, depth], in order"
    )


class MappingOperation(_Strict):
    """Mapping: follow fixed setpoints (thesis 5.2.2, table 7.7)."""

    mapping: MappingSpec


class SamplingSpec(_Strict):
    center: Vec3 = Field(description="[north, east, depth] of the sampling region's centre")
    radius: float = Field(gt=0.0, description="the region's horizontal radius, m")


class SamplingOperation(_Strict):
    """Sampling: reach a region along an A* path (thesis 5.2.2)."""

    sampling: SamplingSpec


def _operation_kind(v: Any) -> str | None:
    """The operation's kind is its only key, so an error names the fields of that kind alone."""
    if isinstance(v, dict):
        return next((k for k in ("mapping", "sampling") if k in v), None)
    return "mapping" if isinstance(v, MappingOperation) else "sampling" if isinstance(v, SamplingOperation) else None


OperationSpec = Annotated[
    Annotated[MappingOperation, Tag("mapping")] | Annotated[SamplingOperation, Tag("sampling")],
    Discriminator(
        _operation_kind,
        custom_error_type="operation_kind",
        custom_error_message="an operation is {mapping: {waypoints: [[n, e, d], ...]}} or "
        "{sampling: {center: [n, e, d], radius: r}}",
    ),
]


class MissionSpec(_Strict):
    operation_site: Point
    end: Point
    global_method: PlanningMethod = Field("hps", description="planning method of global navigation (thesis: hps)")
    local_method: PlanningMethod = Field("ffs", description="planning method of the local operation (thesis: ffs)")
    supervision: SupervisionMode = Field(
        "run_lookahead", description="replanning strategy; the thesis recommends run_lookahead for ROVs"
    )
    target: Point | None = Field(None, description="the target estimate the mission starts with; default the site")
    operations: list[OperationSpec] = Field(
        default_factory=list, max_length=MAX_OPERATIONS, description="local operations, in request order"
    )
    charge_until_soc: float = Field(0.9, gt=0.0, le=1.0, description="Charging ends at this state of charge")


class Obstacle(_Strict):
    id: int
    north: float
    east: float
    depth: float
    diameter: float = Field(gt=0.0)


class GaussMarkov(_Strict):
    """The slowly varying part of the current: first-order Gauss-Markov per horizontal axis."""

    sigma_mps: float = Field(0.0, ge=0.0, description="stationary standard deviation, m/s")
    time_constant_s: float = Field(300.0, gt=0.0, description="correlation time, s")


class CurrentVector(_Strict):
    north: float = 0.0
    east: float = 0.0
    down: float = 0.0


class CurrentSpec(CurrentVector):
    gauss_markov: GaussMarkov = Field(default_factory=GaussMarkov)


class HorizontalPoint(_Strict):
    north: float
    east: float


class SeabedSlope(_Strict):
    """Depth gradient of a plane seabed: metres deeper per metre north / east of ``origin``."""

    north: float = Field(0.0, ge=-1.0, le=1.0)
    east: float = Field(0.0, ge=-1.0, le=1.0)
    origin: HorizontalPoint | None = Field(None, description="where seabed_depth holds; default vehicle.start")


class Dock(Point):
    heading: float = Field(0.0, description="degrees from north")
    radius_m: float = Field(1.0, gt=0.0, description="the vehicle charges when its centre is this close")


class WorldSpec(_Strict):
    seabed_depth: float = Field(gt=0.0, description="depth of the seabed, m (at seabed_slope.origin)")
    seabed_slope: SeabedSlope = Field(default_factory=lambda: SeabedSlope())
    obstacles: list[Obstacle] = Field(
        default_factory=list, max_length=MAX_OBSTACLES, description="unknown to the planner"
    )
    known_obstacles: list[Obstacle] = Field(
        default_factory=list, max_length=MAX_OBSTACLES, description="given to the path planner"
    )
    current: CurrentSpec = Field(default_factory=lambda: CurrentSpec())
    target: Point | None = Field(None, description="true position of the structure of interest")
    vessel: HorizontalPoint | None = Field(None, description="surface vessel (USBL, tether); default above start")
    dock: Dock | None = None

    @field_validator("obstacles", "known_obstacles")
    @classmethod
    def _unique_ids(cls, v: list[Obstacle]) -> list[Obstacle]:
        # one pass with a set: ids.count per id was quadratic (16,000 obstacles took 7.6 s)
        seen: set[int] = set()
        repeated: set[int] = set()
        for o in v:
            (repeated if o.id in seen else seen).add(o.id)
        dup = sorted(repeated)
        if dup:
            raise ValueError(f"obstacle ids must be unique; repeated: {dup}")
        return v


class Limits(_Strict):
    sim_time_s: float = Field(1200.0, gt=0.0)


class CommandLoss(StrEnum):
    """What the vehicle does once its ESC watchdog trips: brake to rest first, or stop the rotors at once."""

    BRAKE = "brake"
    ZERO = "zero"


class FaultSpec(_Strict):
    """Fault detection and reaction times (issue 13). Vehicle-time timeouts are in sim seconds (the
    same in lockstep and real time); the lockstep grace and heartbeat in wall seconds."""

    esc_timeout_s: float = Field(0.5, gt=0.0, description="Verdandi's ESC watchdog: zero rpm after this long "
                                 "without a fresh thruster command (vehicle time)")  # fmt: skip
    command_loss: CommandLoss = Field(CommandLoss.BRAKE, description="once the ESC watchdog trips: `brake` (the "
                                      "vehicle's own failsafe brakes it to rest against its DVL velocity, then "
                                      "zero rpm) or `zero` (zero rpm at once: it coasts)")  # fmt: skip
    setpoint_timeout_s: float = Field(1.0, gt=0.0, description="Njord keeps station after this long without a setpoint")
    feed_timeout_s: float = Field(1.0, gt=0.0, description="Frigg keeps station after this long without the "
                                  "obstacle feed (vehicle time)")  # fmt: skip
    sensor_timeout_s: float = Field(1.0, gt=0.0, description="wall seconds without Verdandi's clock/sensors "
                                    "before Njord and Frigg report sensors lost")  # fmt: skip
    peer_grace_s: float = Field(10.0, ge=0.0, description="lockstep: wall seconds Verdandi waits for a lost peer "
                                "to come back (re-sending the tick) before it ends the run")  # fmt: skip
    restart_retries: int = Field(3, ge=0, description="`rov run` restarts a crashed service this many times")
    feed_loss_speed: float | None = Field(None, gt=0.0, description="instead of keeping station when the feed "
                                          "is lost, go on at this speed (m/s)")  # fmt: skip


class SimSpec(_Strict):
    step_s: float = Field(0.1, gt=0.0, le=1.0, description="lockstep period: sensors, control, autonomy")
    physics_hz: float = Field(100.0, gt=0.0, description="internal RK4 rate")

    @model_validator(mode="after")
    def _integer_substeps(self) -> SimSpec:
        n = self.step_s * self.physics_hz
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError("step_s * physics_hz must be a whole number of physics steps per step")
        return self


class SensorNoise(_Strict):
    """White-noise standard deviations of the raw measurements."""

    depth_m: float = Field(0.02, ge=0.0)
    altitude_m: float = Field(0.05, ge=0.0)
    heading_deg: float = Field(0.2, ge=0.0)
    yaw_rate_deg_s: float = Field(0.05, ge=0.0)
    position_m: float = Field(0.05, ge=0.0)
    velocity_mps: float = Field(0.005, ge=0.0)

    usbl_per_m: float = Field(0.002, ge=0.0, description="USBL noise growth per metre of slant range")


class SensorRates(_Strict):
    """Sample rates, Hz; a rate above the lockstep rate gives one sample per step."""

    depth: float = Field(10.0, gt=0.0)
    dvl: float = Field(5.0, gt=0.0)
    altitude: float = Field(5.0, gt=0.0)
    compass: float = Field(10.0, gt=0.0)
    gyro: float = Field(10.0, gt=0.0)
    usbl: float = Field(1.0, gt=0.0)


class SensorBias(_Strict):
    """Constant offsets added to every sample."""

    depth_m: float = 0.0
    altitude_m: float = 0.0
    heading_deg: float = 0.0
    yaw_rate_deg_s: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    surge_mps: float = 0.0
    sway_mps: float = 0.0


class SensorDropout(_Strict):
    """Probability that a scheduled sample is lost."""

    depth: float = Field(0.0, ge=0.0, lt=1.0)
    dvl: float = Field(0.0, ge=0.0, lt=1.0)
    altitude: float = Field(0.0, ge=0.0, lt=1.0)
    compass: float = Field(0.0, ge=0.0, lt=1.0)
    gyro: float = Field(0.0, ge=0.0, lt=1.0)
    usbl: float = Field(0.0, ge=0.0, lt=1.0)


class DetectorSpec(_Strict):
    """A range-gated detector of the target: in range and in its field of view, it reports the target's
    position with noise std = noise_m + noise_per_m * range."""

    range_m: float = Field(gt=0.0)
    min_range_m: float = Field(0.0, ge=0.0)
    fov_deg: float = Field(gt=0.0, le=360.0, description="horizontal field of view, centred on the heading")
    rate_hz: float = Field(gt=0.0)
    noise_m: float = Field(ge=0.0)
    noise_per_m: float = Field(0.0, ge=0.0)
    dropout: float = Field(0.0, ge=0.0, lt=1.0)


def _sonar() -> DetectorSpec:
    return DetectorSpec(range_m=30.0, min_range_m=1.0, fov_deg=120.0, rate_hz=1.0, noise_m=0.3, noise_per_m=0.03)


def _camera() -> DetectorSpec:
    return DetectorSpec(range_m=4.0, min_range_m=0.3, fov_deg=70.0, rate_hz=2.0, noise_m=0.05, noise_per_m=0.01)


class SensorSpec(_Strict):
    noise: SensorNoise = Field(default_factory=SensorNoise)
    dvl_max_altitude_m: float = Field(40.0, gt=0.0, description="DVL bottom lock only below this altitude")
    rate_hz: SensorRates = Field(default_factory=SensorRates)
    bias: SensorBias = Field(default_factory=SensorBias)
    dropout: SensorDropout = Field(default_factory=SensorDropout)
    sonar: DetectorSpec = Field(default_factory=_sonar)
    camera: DetectorSpec = Field(default_factory=_camera)


class TetherSpec(_Strict):
    """Tension = base + drag of the current on the paid-out length + stiffness beyond the length."""

    length_m: float = Field(150.0, gt=0.0, description="paid-out tether length, m")
    base_tension_n: float = Field(100.0, ge=0.0, description="tension of a slack tether in still water, N")
    drag_n_per_m: float = Field(12.0, ge=0.0, description="current drag per metre of tether per (m/s)^2, N")
    stiffness_n_per_m: float = Field(2000.0, ge=0.0, description="tension per metre beyond the length, N/m")
    alarm_threshold_n: float = Field(800.0, gt=0.0, description="the cable-tension alarm level, N")
    snag_tension_n: float = Field(1200.0, ge=0.0, description="tension added by a snag, N")
    noise_n: float = Field(5.0, ge=0.0, description="measurement noise std, N")


class FeedPoseSpec(_Strict):
    """The VSLAM motion estimate (rov/<vehicle>/vslam/pose): the true pose plus a drift that grows with
    time: a steady part in a seeded random horizontal direction and a random walk."""

    drift_mps: float = Field(0.002, ge=0.0, description="steady horizontal drift speed, m/s")
    random_walk_m_per_sqrt_s: float = Field(0.005, ge=0.0, description="horizontal random walk, m/sqrt(s)")
    depth_noise_m: float = Field(0.02, ge=0.0, description="white noise on depth, m")
    heading_drift_deg_per_s: float = Field(0.0, ge=0.0, description="steady heading drift, deg/s")
    obstacles_in_vslam_frame: bool = Field(
        True, description="reported obstacle positions carry the pose's horizontal drift (VSLAM maps in its frame)"
    )


class ObstacleFeedSpec(_Strict):
    """The feed of paper II-E; every realism option is off by default (exact ground truth)."""

    range_m: float = Field(5.0, gt=0.0, description="report the closest obstacle whose surface is this near")
    position_noise_m: float = Field(0.0, ge=0.0, description="std of each coordinate of a reported centre, m")
    size_noise_m: float = Field(0.0, ge=0.0, description="std of a reported diameter, m (kept positive)")
    detection_probability: float = Field(
        1.0, gt=0.0, le=1.0, description="chance per step of seeing an obstacle in range"
    )
    false_detection_rate_hz: float = Field(
        0.0, ge=0.0, description="false detections on the seabed per second, while the seabed is within range"
    )
    false_detection_diameter_m: float = Field(0.5, gt=0.0, description="diameter reported for a false detection, m")
    pose: FeedPoseSpec | None = Field(None, description="publish a drifting VSLAM pose estimate; off when absent")


SensorName = Literal["depth", "dvl", "altitude", "compass", "gyro", "usbl"]
SENSOR_NAMES: tuple[str, ...] = ("depth", "dvl", "altitude", "compass", "gyro", "usbl")


class Near(_Strict):
    near: tuple[float, float, float] = Field(description="north, east, depth")
    within_m: float = Field(gt=0.0)


class _EventBase(_Strict):
    """Trigger: ``at_s`` (sim time) or ``when`` (the vehicle within ``within_m`` of ``near``), not both;
    an event injected at run time with neither applies at the next step."""

    at_s: float | None = Field(None, ge=0.0)
    when: Near | None = None

    @model_validator(mode="after")
    def _one_trigger(self) -> _EventBase:
        if self.at_s is not None and self.when is not None:
            raise ValueError("give at_s or when, not both")
        return self


class CableSnag(_EventBase):
    event: Literal["cable_snag"]
    duration_s: float = Field(gt=0.0)
    tension_n: float | None = Field(None, ge=0.0, description="added tension; default tether.snag_tension_n")


class LowBattery(_EventBase):
    event: Literal["low_battery"]
    soc: float | None = Field(None, ge=0.0, le=1.0, description="new state of charge; default just below low")


class SensorDropoutEvent(_EventBase):
    event: Literal["sensor_dropout"]
    sensor: SensorName
    duration_s: float = Field(gt=0.0)


class SensorNanEvent(_EventBase):
    event: Literal["sensor_nan"]
    sensor: SensorName
    duration_s: float = Field(gt=0.0)


class ThrusterFailure(_EventBase):
    event: Literal["thruster_failure"]
    thruster: int = Field(ge=1, description="1-based thruster number, as in the vehicle file's names")
    duration_s: float | None = Field(None, gt=0.0, description="default: for the rest of the run")


class CurrentChange(_EventBase):
    event: Literal["current_change"]
    current: CurrentVector


class NewObstacle(_EventBase):
    event: Literal["new_obstacle"]
    obstacle: Obstacle


class GoalChange(_EventBase):
    event: Literal["goal_change"]
    end: Point


class DeleteOperation(_EventBase):
    event: Literal["delete_operation"]
    index: int = Field(ge=0)


class FreezeSensor(_EventBase):
    """The sensor repeats its last value (a hung driver): Njord's observer must notice and drop it."""

    event: Literal["freeze_sensor"]
    sensor: SensorName
    duration_s: float = Field(gt=0.0)


class SensorJump(_EventBase):
    """The sensor's readings are offset by ``offset`` (metres, or radians for compass and gyro) for
    ``duration_s``: a glitch or a multipath jump the observer must reject."""

    event: Literal["sensor_jump"]
    sensor: SensorName
    offset: float
    duration_s: float = Field(gt=0.0)


#: The services a process fault can hit (`rov run` owns the processes).
ServiceName = Literal["verdandi", "njord", "frigg", "vslam"]


class _ProcessEvent(_EventBase):
    """A fault `rov run` applies to a process or the router, at the first tick at or after ``at_s``: it
    sees the clock, not the vehicle's position, so ``when`` is not available, and ``at_s`` is required."""

    @model_validator(mode="after")
    def _at_s_only(self) -> _ProcessEvent:
        if self.when is not None or self.at_s is None:
            raise ValueError(f"{getattr(self, 'event', 'a process event')} needs at_s (sim seconds), not when")
        return self


class KillService(_ProcessEvent):
    """SIGKILL one service's process; `rov run` restarts it ``restart_after_s`` (wall seconds) later, or,
    without it, by its restart policy (on-failure, bounded retries)."""

    event: Literal["kill_service"]
    service: ServiceName
    restart_after_s: float | None = Field(None, ge=0.0)


class HangService(_ProcessEvent):
    """SIGSTOP one service for ``duration_s`` wall seconds, then SIGCONT (a hung process keeps its
    liveliness token: only heartbeats reveal it)."""

    event: Literal["hang_service"]
    service: ServiceName
    duration_s: float = Field(gt=0.0)


class RouterRestart(_ProcessEvent):
    """Stop `rov run`'s embedded router for ``down_s`` wall seconds, then start it again on the same
    endpoint."""

    event: Literal["router_restart"]
    down_s: float = Field(gt=0.0)


EventSpec = Annotated[
    CableSnag
    | LowBattery
    | SensorDropoutEvent
    | SensorNanEvent
    | ThrusterFailure
    | CurrentChange
    | NewObstacle
    | GoalChange
    | DeleteOperation
    | FreezeSensor
    | SensorJump
    | KillService
    | HangService
    | RouterRestart,
    Field(discriminator="event"),
]
#: The events Verdandi applies itself; the others are for the mission layer.
SIM_EVENTS = frozenset(
    {"cable_snag", "low_battery", "sensor_dropout", "sensor_nan", "thruster_failure", "current_change", "new_obstacle",
     "freeze_sensor", "sensor_jump"}
)  # fmt: skip
#: The events `rov run` applies to processes and the router (scripted faults, issue 13); they trigger on
#: ``at_s`` only (sim time, as the runner sees it on the clock topic).
PROCESS_EVENTS = frozenset({"kill_service", "hang_service", "router_restart"})
_EVENT = TypeAdapter(EventSpec)


def parse_event(data: Any) -> EventSpec:
    """Validate one event (a runtime injection); ScenarioError names each bad field."""
    if not isinstance(data, dict):
        raise ScenarioError(f"an event must be a mapping with an 'event' field, got {type(data).__name__}")
    try:
        return _EVENT.validate_python(data)
    except ValidationError as exc:
        raise ScenarioError(
            "; ".join(f"{'.'.join(map(str, e['loc'])) or 'event'}: {e['msg']}" for e in exc.errors())
        ) from None


class Scenario(_Strict):
    name: str = Field(min_length=1)
    seed: int = 0
    vehicle: VehicleSpec
    mission: MissionSpec
    world: WorldSpec
    events: list[EventSpec] = Field(default_factory=list, max_length=MAX_EVENTS)
    limits: Limits = Field(default_factory=Limits)
    faults: FaultSpec = Field(default_factory=FaultSpec)
    sim: SimSpec = Field(default_factory=SimSpec)
    sensors: SensorSpec = Field(default_factory=SensorSpec)
    tether: TetherSpec = Field(default_factory=TetherSpec)
    obstacle_feed: ObstacleFeedSpec = Field(default_factory=ObstacleFeedSpec)
    expect: Expectations | None = Field(None, description="what must hold at the end of a run (common/expect.py)")

    def seabed_at(self, north: float, east: float) -> float:
        """Seabed depth under (north, east): a plane through seabed_depth at the slope's origin."""
        w = self.world
        sl = w.seabed_slope
        if sl.north == 0.0 and sl.east == 0.0:
            return w.seabed_depth
        o = sl.origin or self.vehicle.start
        return w.seabed_depth + sl.north * (north - o.north) + sl.east * (east - o.east)

    def vessel_at(self) -> tuple[float, float]:
        """The surface vessel's north, east: given, or straight above the start."""
        v = self.world.vessel or self.vehicle.start
        return v.north, v.east


class _SphereIndex:
    """Which obstacles contain a point, looked up in a :class:`common.geometry.DiscIndex` so checking P points
    against K obstacles is about P + K, not P * K (100,000 waypoints against 100,000 known obstacles would be
    10^10 distance checks)."""

    def __init__(self, obstacles: list[Obstacle]) -> None:
        self._obstacles = obstacles
        self._index = DiscIndex.of_obstacles(obstacles)

    def containing(self, north: float, east: float, depth: float) -> Iterator[Obstacle]:
        """The obstacles whose sphere holds the point (surface included), in their list order."""
        for i in self._index.near(north, east, 0.0):
            o = self._obstacles[i]
            gap = ((north - o.north) ** 2 + (east - o.east) ** 2 + (depth - o.depth) ** 2) ** 0.5
            if gap <= o.diameter / 2:
                yield o


def semantic_problems(sc: Scenario) -> list[tuple[tuple[str | int, ...], str]]:
    """Checks across fields, each with the location it concerns: positions in the water and clear of
    the obstacles, obstacles in the water, a vehicle file that loads."""
    from common.vehicle import VehicleError, load_vehicle

    out: list[tuple[tuple[str | int, ...], str]] = []
    n_thrusters = None
    try:
        n_thrusters = load_vehicle(sc.vehicle.model).thrusters.count
    except VehicleError as exc:
        out.append((("vehicle", "model"), str(exc)))
    points: list[tuple[tuple[str | int, ...], Point]] = [
        (("vehicle", "start"), sc.vehicle.start),
        (("mission", "operation_site"), sc.mission.operation_site),
        (("mission", "end"), sc.mission.end),
    ]
    for loc, p in points:
        sb = sc.seabed_at(p.north, p.east)
        if p.depth >= sb:
            out.append(((*loc, "depth"), f"depth {p.depth} is at or below the seabed ({round(sb, 3)} m)"))
        for o in sc.world.obstacles:
            gap = ((p.north - o.north) ** 2 + (p.east - o.east) ** 2 + (p.depth - o.depth) ** 2) ** 0.5
            if gap <= o.diameter / 2:
                out.append((loc, f"lies inside obstacle {o.id}"))
    for loc, p in ((("world", "target"), sc.world.target), (("world", "dock"), sc.world.dock)):
        if p is not None and p.depth > (sb := sc.seabed_at(p.north, p.east)):
            out.append(((*loc, "depth"), f"depth {p.depth} is below the seabed ({round(sb, 3)} m)"))
    obstacles: list[tuple[tuple[str | int, ...], Obstacle]] = [
        (("world", "obstacles", i), o) for i, o in enumerate(sc.world.obstacles)
    ]
    obstacles += [
        (("events", i, "obstacle"), e.obstacle) for i, e in enumerate(sc.events) if isinstance(e, NewObstacle)
    ]
    seen: dict[int, tuple[str | int, ...]] = {}
    for loc, o in obstacles:
        sb = sc.seabed_at(o.north, o.east)
        if not 0.0 <= o.depth <= sb:
            out.append(
                ((*loc, "depth"), f"obstacle {o.id} at depth {o.depth} is not in the water (0..{round(sb, 3)} m)")
            )
        if o.id in seen and loc[0] == "events":
            out.append(((*loc, "id"), f"obstacle id {o.id} is already used at {'.'.join(map(str, seen[o.id]))}"))
        seen.setdefault(o.id, loc)
    for i, e in enumerate(sc.events):
        if e.at_s is None and e.when is None:
            out.append((("events", i), "give at_s (seconds) or when: {near: [n, e, d], within_m: r}"))
        if isinstance(e, ThrusterFailure) and n_thrusters is not None and e.thruster > n_thrusters:
            out.append(
                (("events", i, "thruster"), f"thruster {e.thruster} does not exist (the vehicle has {n_thrusters})")
            )
    out += _mission_problems(sc)
    if sc.expect is not None:
        out += [(("expect", *loc), msg) for loc, msg in expect_problems(sc.expect, set(seen))]
    return out


def _mission_problems(sc: Scenario) -> list[tuple[tuple[str | int, ...], str]]:
    """Frigg's fields: operation points in the water and clear of the known obstacles, a dock when the
    battery can run low during operations, event indices that exist, a charge level above the low one."""
    out: list[tuple[tuple[str | int, ...], str]] = []
    m, w = sc.mission, sc.world
    pts: list[tuple[tuple[str | int, ...], tuple[float, float, float]]] = []
    if m.target is not None:
        pts.append((("mission", "target"), (m.target.north, m.target.east, m.target.depth)))
    for i, op in enumerate(m.operations):
        if isinstance(op, MappingOperation):
            pts += [
                (("mission", "operations", i, "mapping", "waypoints", j), p) for j, p in enumerate(op.mapping.waypoints)
            ]
        else:
            pts.append((("mission", "operations", i, "sampling", "center"), op.sampling.center))
    known = _SphereIndex(w.known_obstacles)
    for loc, (n, e, d) in pts:
        sb = sc.seabed_at(n, e)
        if not 0.0 <= d < sb:
            out.append((loc, f"depth {d} is not in the water (0 to below the seabed at {round(sb, 3)} m)"))
        out += [(loc, f"lies inside known obstacle {o.id}") for o in known.containing(n, e, d)]
    hidden_ids = {h.id for h in w.obstacles}  # a set: any(...) over world.obstacles per known one was quadratic
    for i, o in enumerate(w.known_obstacles):
        if o.id in hidden_ids:
            out.append((("world", "known_obstacles", i, "id"), f"obstacle id {o.id} is also used in world.obstacles"))
    if m.charge_until_soc <= sc.vehicle.battery.low_threshold:
        out.append(
            (
                ("mission", "charge_until_soc"),
                f"must be above vehicle.battery.low_threshold ({sc.vehicle.battery.low_threshold})",
            )
        )
    low_can_happen = sc.vehicle.battery.initial_soc <= sc.vehicle.battery.low_threshold or any(
        isinstance(e, LowBattery) for e in sc.events
    )
    if m.operations and low_can_happen and w.dock is None:
        out.append((("world", "dock"), "the battery runs low during the operations and Charging needs a dock"))
    for i, e in enumerate(sc.events):
        if isinstance(e, DeleteOperation) and e.index >= len(m.operations):
            out.append(
                (
                    ("events", i, "index"),
                    f"operation {e.index} does not exist (mission.operations has {len(m.operations)})",
                )
            )
    return out


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file, the field and what is wrong."""


_MERGE_TAG = "tag:yaml.org,2002:merge"


class _DuplicateKeyError(yaml.constructor.ConstructorError):
    """A key given twice in one mapping. YAML says keys are unique, and PyYAML would keep the last one
    silently, so a second ``limits:`` would quietly override the first."""


def _short(value: Any, n: int = 40) -> str:
    """repr of a key or scalar, cut so that a 10 MB scalar does not end up in an error message."""
    r = repr(value)
    return r if len(r) <= n else r[: n - 3] + "..."


class _StrictMappings:
    """Loader mixin: duplicate keys are errors naming both lines, at any depth.

    The check runs in flatten_mapping, which SafeConstructor calls once for every mapping before it
    builds it, while node.value still holds only the keys written in that mapping (merged ``<<`` keys are
    added by the flattening itself and may be overridden, as YAML intends). Keys are constructed through
    construct_object, whose cache makes the later construction of the same key free."""

    def flatten_mapping(self, node: yaml.MappingNode) -> None:
        if not getattr(node, "_rov_keys_checked", False):
            node._rov_keys_checked = True
            first: dict[Any, yaml.Node] = {}
            for key_node, _ in node.value:
                key = "<<" if key_node.tag == _MERGE_TAG else self.construct_object(key_node)
                try:
                    earlier = first.setdefault(key, key_node)
                except TypeError:  # unhashable: construct_mapping reports it
                    continue
                if earlier is not key_node:
                    raise _DuplicateKeyError(
                        None,
                        None,
                        f"duplicate key {_short(key)} (first at line {earlier.start_mark.line + 1})",
                        key_node.start_mark,
                    )
        super().flatten_mapping(node)


def _located(construct: Callable[[Any, yaml.Node], Any]) -> Callable[[Any, yaml.Node], Any]:
    """A scalar constructor whose conversion errors (a 5000-digit integer, month 13, ``!!bool maybe``)
    become YAML errors at the scalar's line, instead of a ValueError / KeyError traceback."""

    def construct_located(loader: Any, node: yaml.Node) -> Any:
        try:
            return construct(loader, node)
        except yaml.YAMLError:
            raise
        except Exception as exc:
            why = f": {exc}" if isinstance(exc, ValueError) else ""
            raise yaml.constructor.ConstructorError(
                None, None, f"{_short(node.value)} is not a valid {node.tag.rsplit(':', 1)[-1]}{why}", node.start_mark
            ) from None

    return construct_located


def _make_loader(base: type) -> type:
    """``base`` (CSafeLoader or SafeLoader) with duplicate-key checks and located scalar errors."""
    loader = type(f"_Scenario{base.__name__}", (_StrictMappings, base), {})
    for tag, construct in list(base.yaml_constructors.items()):
        if tag is not None and not inspect.isgeneratorfunction(construct):
            loader.add_constructor(tag, _located(construct))
    return loader


#: The pure-Python loader: the fallback when PyYAML was built without libyaml.
_PURE_LOADER = _make_loader(yaml.SafeLoader)
#: The loader in use: libyaml's parser when PyYAML has it. Only the parse is in C, not the building of
#: Python objects, so 16,000 obstacles load 4.5x faster and a 16 MiB file of comments 25x (26 s to 1 s).
_LOADER = _make_loader(yaml.CSafeLoader) if getattr(yaml, "__with_libyaml__", False) else _PURE_LOADER
#: the scenario's YAML loader (duplicate keys refused), for the other YAML files the tools read
YAML_LOADER = _LOADER


def yaml_error(source: object, exc: yaml.YAMLError) -> str:
    """``SOURCE:LINE: not valid YAML: problem``: one wording for every YAML file the tools read."""
    mark = getattr(exc, "problem_mark", None)
    where = f":{mark.line + 1}" if mark else ""
    return f"{source}{where}: not valid YAML: {getattr(exc, 'problem', None) or exc}"

#: Characters YAML does not allow in a stream (YAML 1.1 "printable"), the same set PyYAML and libyaml
#: reject; found here first so that the error gives the line, not a character offset.
_NOT_YAML_TEXT = re.compile("[^\t\n\r\x20-\x7e\x85\xa0-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _too_big(source: str, size: str) -> ScenarioError:
    return ScenarioError(
        f"{source}: the scenario is {size}, more than the limit of {MAX_SCENARIO_BYTES:,} bytes (MAX_SCENARIO_BYTES)"
    )


def _check_text(text: str, source: str) -> None:
    """Characters YAML rejects (NUL and other control characters, lone surrogates) as a located error."""
    bad = _NOT_YAML_TEXT.search(text)
    if bad:
        pos = bad.start()
        line, col = text.count("\n", 0, pos) + 1, pos - text.rfind("\n", 0, pos)
        raise ScenarioError(
            f"{source}:{line}: character U+{ord(bad.group()):04X} at column {col} is not allowed in YAML "
            "(a binary file?)"
        )


_OPEN_EVENTS = frozenset({yaml.SequenceStartEvent, yaml.MappingStartEvent})
_CLOSE_EVENTS = frozenset({yaml.SequenceEndEvent, yaml.MappingEndEvent})
_LEAF_EVENTS = frozenset({yaml.ScalarEvent, yaml.AliasEvent})


def _check_nodes(text: str, source: str) -> None:
    """Count the nodes and the nesting on the parser's event stream, which is cheap (about a sixth of a
    full load with libyaml), and stop at MAX_YAML_NODES or MAX_YAML_DEPTH before any node is built.
    Syntax errors surface here as yaml.YAMLError."""
    n = depth = 0
    for event in yaml.parse(text, Loader=_LOADER):
        kind = type(event)
        if kind in _LEAF_EVENTS:
            n += 1
        elif kind in _OPEN_EVENTS:
            n += 1
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise ScenarioError(
                    f"{source}:{event.start_mark.line + 1}: lists and mappings nested more than {MAX_YAML_DEPTH}"
                    " deep (MAX_YAML_DEPTH)"
                )
        elif kind in _CLOSE_EVENTS:
            depth -= 1
        else:
            continue
        if n > MAX_YAML_NODES:
            raise ScenarioError(
                f"{source}:{event.start_mark.line + 1}: more than {MAX_YAML_NODES:,} YAML nodes (MAX_YAML_NODES);"
                " the limit was reached here"
            )


def _limit_problems(data: dict[str, Any]) -> list[tuple[tuple[str | int, ...], str]]:
    """List lengths above the limits, read from the raw YAML before validation (validating a million
    obstacles only to refuse them would be the slow part)."""
    out: list[tuple[tuple[str | int, ...], str]] = []

    def over(loc: tuple[str | int, ...], n: int, what: str, limit: int, name: str) -> bool:
        if n > limit:
            out.append((loc, f"{n:,} {what}, more than the limit of {limit:,} ({name})"))
        return n > limit

    world, mission, events = data.get("world"), data.get("mission"), data.get("events")
    for key in ("obstacles", "known_obstacles"):
        v = world.get(key) if isinstance(world, dict) else None
        if isinstance(v, list):
            over(("world", key), len(v), "obstacles", MAX_OBSTACLES, "MAX_OBSTACLES")
    if isinstance(events, list):
        over(("events",), len(events), "events", MAX_EVENTS, "MAX_EVENTS")
    ops = mission.get("operations") if isinstance(mission, dict) else None
    if isinstance(ops, list) and not over(
        ("mission", "operations"), len(ops), "operations", MAX_OPERATIONS, "MAX_OPERATIONS"
    ):
        n = 0
        for op in ops:
            m = op.get("mapping") if isinstance(op, dict) else None
            wp = m.get("waypoints") if isinstance(m, dict) else None
            n += len(wp) if isinstance(wp, list) else 0
        over(("mission", "operations"), n, "waypoints in all", MAX_WAYPOINTS, "MAX_WAYPOINTS")
    return out


def _line_of(node: yaml.Node | None, loc: tuple[Any, ...]) -> int | None:
    """1-based line of the YAML node at ``loc`` (or its nearest existing parent)."""
    line = None
    for part in loc:
        if node is None:
            break
        line = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            node = next((v for k, v in node.value if k.value == str(part)), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and part < len(node.value):
            node = node.value[part]
        else:
            node = None
    if node is not None:
        line = node.start_mark.line + 1
    return line


def _report(text: str, source: str, problems: list[tuple[tuple[str | int, ...], str]]) -> ScenarioError:
    """One line per problem with its file line, at most MAX_REPORTED_PROBLEMS of them. The text is composed
    again only here, on the error path, so a good file is parsed once."""
    root = yaml.compose(text, Loader=_LOADER)
    lines = []
    for loc, msg in problems[:MAX_REPORTED_PROBLEMS]:
        field = ".".join(map(str, loc)) or "(top level)"
        ln = _line_of(root, loc)
        lines.append(f"{source}{f':{ln}' if ln else ''}: {field}: {msg}")
    if len(problems) > MAX_REPORTED_PROBLEMS:
        lines.append(f"{source}: ... and {len(problems) - MAX_REPORTED_PROBLEMS:,} more problems")
    return ScenarioError("\n".join(lines))


def _parse(text: str, source: str) -> Scenario:
    """parse_scenario once the size is known to be within the limit."""
    _check_text(text, source)
    try:
        _check_nodes(text, source)
        data = yaml.load(text, Loader=_LOADER)  # a SafeLoader: plain data only
    except _DuplicateKeyError as exc:
        raise ScenarioError(f"{source}:{exc.problem_mark.line + 1}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(yaml_error(source, exc)) from None
    except RecursionError:  # a backstop: _check_nodes bounds the nesting the composers recurse on
        raise ScenarioError(f"{source}: not valid YAML: nested too deeply") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping of fields, got {type(data).__name__}")
    problems = _limit_problems(data)
    if problems:
        raise _report(text, source, problems)
    try:
        sc = Scenario.model_validate(data)
        problems = semantic_problems(sc)
    except ValidationError as exc:
        problems = [(tuple(e["loc"]), e["msg"]) for e in exc.errors()]
    if not problems:
        return sc
    raise _report(text, source, problems)


def parse_scenario(text: str, source: str = "<scenario>") -> Scenario:
    """Validate scenario text; ``source`` names it in every error, with line numbers."""
    if len(text) > MAX_SCENARIO_BYTES:  # each character is at least one byte: no need to encode to know
        raise _too_big(source, f"at least {len(text):,} bytes")
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_SCENARIO_BYTES:
        raise _too_big(source, f"{size:,} bytes")
    return _parse(text, source)


def load_scenario(path: str | Path, seed: int | None = None) -> Scenario:
    """Read and validate a scenario file; ``seed`` overrides the file's seed. The size is checked before
    the file is read, and the file must be UTF-8."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > MAX_SCENARIO_BYTES:
                raise _too_big(str(p), f"{size:,} bytes")
            raw = f.read(MAX_SCENARIO_BYTES + 1)  # bounded: a pipe or a growing file reports no true size
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read scenario: {exc.strerror or exc}") from None
    if len(raw) > MAX_SCENARIO_BYTES:
        raise _too_big(str(p), f"at least {len(raw):,} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(
            f"{p}:{line}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
            "a scenario is a UTF-8 YAML file"
        ) from None
    sc = _parse(text, str(p))
    return sc.model_copy(update={"seed": seed}) if seed is not None else sc


def scenario_schema() -> str:
    """The scenario's JSON schema, for `rov schema scenario` and editors."""
    return json.dumps(Scenario.model_json_schema(), indent=2)
