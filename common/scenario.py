"""Scenario files: YAML validated by pydantic. Positions are UTM north / east and depth in metres, as in
the thesis tables; headings are degrees from north. Unknown keys are errors, so a typo never silently
falls back to a default."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Point(_Strict):
    north: float
    east: float
    depth: float = Field(ge=0.0, description="metres below the surface")


class Pose(Point):
    heading: float = Field(0.0, description="degrees from north, towards east")


class VehicleSpec(_Strict):
    model: str = Field("minerva", description="vehicle file name in common/vehicles, or a path to one")
    start: Pose
    net_buoyancy_n: float | None = Field(None, description="override the vehicle file's net buoyancy")


class MissionSpec(_Strict):
    operation_site: Point
    end: Point
    operations: list[dict[str, Any]] = Field(default_factory=list)

    @field_validator("operations")
    @classmethod
    def _no_operations_yet(cls, v: list[dict[str, Any]]) -> list[dict[str, Any]]:
        if v:
            raise ValueError("local operations (mapping / sampling / charging) are not implemented yet; use []")
        return v


class Obstacle(_Strict):
    id: int
    north: float
    east: float
    depth: float
    diameter: float = Field(gt=0.0)


class WorldSpec(_Strict):
    seabed_depth: float = Field(gt=0.0, description="depth of a flat seabed, m")
    obstacles: list[Obstacle] = Field(default_factory=list, description="unknown to the planner")

    @field_validator("obstacles")
    @classmethod
    def _unique_ids(cls, v: list[Obstacle]) -> list[Obstacle]:
        ids = [o.id for o in v]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"obstacle ids must be unique; repeated: {dup}")
        return v


class Limits(_Strict):
    sim_time_s: float = Field(1200.0, gt=0.0)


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


class SensorSpec(_Strict):
    noise: SensorNoise = Field(default_factory=SensorNoise)
    dvl_max_altitude_m: float = Field(40.0, gt=0.0, description="DVL bottom lock only below this altitude")


class ObstacleFeedSpec(_Strict):
    range_m: float = Field(5.0, gt=0.0, description="report the closest obstacle whose surface is this near")


class Scenario(_Strict):
    name: str = Field(min_length=1)
    seed: int = 0
    vehicle: VehicleSpec
    mission: MissionSpec
    world: WorldSpec
    events: list[dict[str, Any]] = Field(default_factory=list)
    limits: Limits = Field(default_factory=Limits)
    sim: SimSpec = Field(default_factory=SimSpec)
    sensors: SensorSpec = Field(default_factory=SensorSpec)
    obstacle_feed: ObstacleFeedSpec = Field(default_factory=ObstacleFeedSpec)

    @field_validator("events")
    @classmethod
    def _no_events_yet(cls, v: list[dict[str, Any]]) -> list[dict[str, Any]]:
        if v:
            raise ValueError("scenario events are not implemented yet; use []")
        return v


def semantic_problems(sc: Scenario) -> list[tuple[tuple[str | int, ...], str]]:
    """Checks across fields, each with the location it concerns: positions in the water and clear of
    the obstacles, obstacles in the water, a vehicle file that loads."""
    from common.vehicle import VehicleError, load_vehicle

    out: list[tuple[tuple[str | int, ...], str]] = []
    sb = sc.world.seabed_depth
    try:
        load_vehicle(sc.vehicle.model)
    except VehicleError as exc:
        out.append((("vehicle", "model"), str(exc)))
    points = (
        (("vehicle", "start"), sc.vehicle.start),
        (("mission", "operation_site"), sc.mission.operation_site),
        (("mission", "end"), sc.mission.end),
    )
    for loc, p in points:
        if p.depth >= sb:
            out.append(((*loc, "depth"), f"depth {p.depth} is at or below the seabed ({sb} m)"))
        for o in sc.world.obstacles:
            gap = ((p.north - o.north) ** 2 + (p.east - o.east) ** 2 + (p.depth - o.depth) ** 2) ** 0.5
            if gap <= o.diameter / 2:
                out.append((loc, f"lies inside obstacle {o.id}"))
    for i, o in enumerate(sc.world.obstacles):
        if not 0.0 <= o.depth <= sb:
            out.append(
                (
                    ("world", "obstacles", i, "depth"),
                    f"obstacle {o.id} at depth {o.depth} is not in the water (0..{sb} m)",
                )
            )
    return out


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file, the field and what is wrong."""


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


def parse_scenario(text: str, source: str = "<scenario>") -> Scenario:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}" if mark else ""
        raise ScenarioError(f"{source}{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping of fields, got {type(data).__name__}")
    try:
        sc = Scenario.model_validate(data)
        problems = semantic_problems(sc)
    except ValidationError as exc:
        problems = [(tuple(e["loc"]), e["msg"]) for e in exc.errors()]
    if not problems:
        return sc
    root = yaml.compose(text)
    lines = []
    for loc, msg in problems:
        field = ".".join(map(str, loc)) or "(top level)"
        ln = _line_of(root, loc)
        lines.append(f"{source}{f':{ln}' if ln else ''}: {field}: {msg}")
    raise ScenarioError("\n".join(lines))


def load_scenario(path: str | Path, seed: int | None = None) -> Scenario:
    """Read and validate a scenario file; ``seed`` overrides the file's seed."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read scenario: {exc.strerror}") from None
    sc = parse_scenario(text, str(p))
    return sc.model_copy(update={"seed": seed}) if seed is not None else sc


def scenario_schema() -> str:
    """The scenario's JSON schema, for `rov schema scenario` and editors."""
    return json.dumps(Scenario.model_json_schema(), indent=2)
