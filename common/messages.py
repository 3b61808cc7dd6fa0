"""Message models, one per topic, each with its key expression beside it.

Key expressions follow ``rov/<vehicle>/<service>/<topic>``. A model's ``KEY`` is a template with
``{vehicle}`` and, for topics every service publishes (acks, events), ``{service}``; build concrete
keys with :func:`key`. Every lockstep message carries the simulation ``step`` it belongs to, so a
receiver can pair inputs by step instead of by arrival order (which zenoh does not promise across
publishers).
"""

from __future__ import annotations

import functools
import math
from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

# ---------------------------------------------------------------- shared names and keys

#: Service names as they appear in key expressions.
VERDANDI = "verdandi"
NJORD = "njord"
FRIGG = "frigg"
VSLAM = "vslam"
SERVICES = (VERDANDI, NJORD, FRIGG, VSLAM)
#: The services Verdandi waits for in lockstep.
LOCKSTEP_PEERS = (NJORD, FRIGG, VSLAM)

DEFAULT_VEHICLE = "minerva"
#: The operator's role (the operator station, a joystick driver): not a service, but the publisher of the
#: commands a person gives (ManualCommand), with an identity token like a service's.
OPERATOR = "operator"

#: A value of an Event's ``data``: small scalar details only.
Scalar = float | int | str | bool | None


class Message(BaseModel):
    """Base: strict field set, finite numbers unless a model says otherwise."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    KEY: ClassVar[str]
    #: who publishes it, when not the service its key names (the plausibility check compares the sample's
    #: session with this role's identity tokens)
    PUBLISHER: ClassVar[str | None] = None


class VehicleState(Message):
    """The state of one step as truth (GroundTruth) and estimate (NavEstimate) both give it, in the same
    fields and order: position (north, east, depth, m), heading (rad) and body velocities (u, v, w, r)."""

    step: int = Field(ge=0)
    t_s: float
    north: float
    east: float
    depth: float
    heading: float
    u: float
    v: float
    w: float
    r: float


def key(model: type[Message], vehicle: str = DEFAULT_VEHICLE, service: str | None = None) -> str:
    """The concrete key expression of ``model`` for ``vehicle`` (and ``service`` for shared topics)."""
    if "{service}" in model.KEY and service is None:
        raise ValueError(f"{model.__name__} is published by every service: give service=")
    return model.KEY.format(vehicle=vehicle, service=service or "")


# ---------------------------------------------------------------- carried data (lockstep)

#: the most messages one ack or tick carries (a step publishes a handful)
MAX_CARRIED = 64
#: the largest carried message (a plan's path is the biggest a service publishes: a few kB)
MAX_PART_BYTES = 1 << 20
#: topics (last key chunk) that carry others, so never carried themselves
CARRIERS = ("ack", "clock")


class Part(BaseModel):
    """One message an ack or tick carries: its topic's concrete key and its encoded payload (issue 17).

    In lockstep a service's step outputs travel inside its ack (Verdandi's inside its tick) instead of one
    sample per topic: one put and one routed sample per service per step instead of four or five. Every
    receiver hands each part to the same decode and validation path as a sample on that topic (the
    runner's Node), and the recorder files it under its topic, so the log, the publish counts and every
    check stay per topic. A carrier may hold only its own publisher's topics (:func:`carried_topic_error`)."""

    model_config = ConfigDict(extra="forbid")
    topic: str = Field(min_length=1, max_length=256)
    data: bytes = Field(max_length=MAX_PART_BYTES)


@functools.lru_cache(maxsize=1024)
def carried_topic_error(carrier_topic: str, part_topic: str) -> str:
    """Why ``part_topic`` may not ride in a sample on ``carrier_topic`` ("" if it may): a part must be a topic
    of the same vehicle and service as its carrier (so the access rules on the carrier's key cover it, and
    a service cannot speak on another's topic through its ack), and no carrier rides in another. Cached: every
    part of every carrier is checked, and a run has a few dozen pairs (the bound keeps a stranger's many from
    growing it)."""
    head, _, _ = carrier_topic.rpartition("/")
    p_head, _, p_last = part_topic.rpartition("/")
    if p_head != head or not p_last or part_topic.count("/") != 3:
        return f"carries {part_topic!r}, which is not a topic of {head or carrier_topic!r}"
    if p_last in CARRIERS:
        return f"carries {part_topic!r}, a carrier itself"
    return ""


def carrier_key(topic: str) -> str:
    """The key whose samples carry ``topic``'s data in lockstep: Verdandi's tick for its topics, the
    publishing service's ack for the others'."""
    head, _, _ = topic.rpartition("/")
    return f"{head}/clock" if head.rpartition("/")[2] == VERDANDI else f"{head}/ack"


# ---------------------------------------------------------------- Verdandi (simulator)


class Measurement(BaseModel):
    """One sensor reading. A NaN value is allowed on the wire: a faulty sensor sends one, and the
    observer must reject it; ``valid`` is the sensor's own status flag (e.g. DVL bottom lock)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=True)
    value: float
    t_s: float
    valid: bool = True


class Sensors(Message):
    """The eight raw measurements the thesis lists as the controller's inputs (section 6.1.1)."""

    KEY: ClassVar[str] = "rov/{vehicle}/verdandi/sensors"
    step: int = Field(ge=0)
    t_s: float
    depth: Measurement
    altitude: Measurement
    heading: Measurement
    yaw_rate: Measurement
    north: Measurement
    east: Measurement
    surge: Measurement
    sway: Measurement


class GroundTruth(VehicleState):
    """True vehicle state, for the obstacle feed, the recorder and the summary only."""

    KEY: ClassVar[str] = "rov/{vehicle}/verdandi/truth"
    speed: float = Field(ge=0.0, description="speed over ground, 3-D, m/s")
    altitude: float
    thrust: list[float] = Field(description="produced thrust per thruster, N")
    in_contact: bool = False
    roll: float = Field(0.0, description="rad (passive DOF of the 6-DOF model)")
    pitch: float = Field(0.0, description="rad")
    p: float = Field(0.0, description="roll rate, rad/s")
    q: float = Field(0.0, description="pitch rate, rad/s")


class Clock(Message):
    """The lockstep tick: Verdandi publishes it after the step's sensors and truth. ``final`` marks the
    last tick of a run, with the reason the simulation stopped."""

    KEY: ClassVar[str] = "rov/{vehicle}/verdandi/clock"
    step: int = Field(ge=0)
    t_s: float
    dt_s: float = Field(gt=0.0)
    lockstep: bool
    final: bool = False
    reason: str = ""
    decode_errors: int = Field(0, ge=0, description="payloads Verdandi rejected so far")
    published: list[str] = Field(
        default_factory=list, description="Verdandi topics (last key chunk) published for this step, before the tick"
    )
    carried: list[Part] = Field(
        default_factory=list, max_length=MAX_CARRIED, description="lockstep: this step's data, carried by the tick"
    )


class TetherTension(Message):
    """The tether tension sensor, every step: what the cable-tension behaviour watches. ``alarm`` is
    the winch's own alarm flag (tension over the scenario's threshold)."""

    KEY: ClassVar[str] = "rov/{vehicle}/verdandi/tether"
    step: int = Field(ge=0)
    t_s: float
    tension_n: float = Field(ge=0.0)
    alarm: bool
    alarm_threshold_n: float = Field(gt=0.0)


class BatteryState(Message):
    """State of charge, every step; ``low`` at or below the scenario's threshold."""

    KEY: ClassVar[str] = "rov/{vehicle}/verdandi/battery"
    step: int = Field(ge=0)
    t_s: float
    soc: float = Field(ge=0.0, le=1.0)
    low: bool
    low_threshold: float = Field(ge=0.0, le=1.0)
    charging: bool = False
    power_w: float = Field(description="net power drawn, W (negative while charging)")


class TargetDetection(Message):
    """A sonar or camera detection of the structure of interest: a noisy estimate of its position,
    published only in the steps where the detector produced one."""

    KEY: ClassVar[str] = "rov/{vehicle}/verdandi/detection"
    step: int = Field(ge=0)
    t_s: float
    sensor: Literal["sonar", "camera"]
    north: float
    east: float
    depth: float
    std_m: float = Field(ge=0.0, description="standard deviation of each coordinate, m")
    range_m: float = Field(ge=0.0, description="measured slant range, m")
    bearing: float = Field(description="measured bearing relative to the heading, rad")


#: Queryable for run-time fault injection: the payload is one event as JSON, in the scenario's
#: ``events:`` form (without ``at_s`` or ``when`` it applies at the next step); the reply is an
#: InjectReply as JSON.
INJECT_KEY = "rov/{vehicle}/verdandi/inject"


class InjectReply(Message):
    """Verdandi's answer to an injection query."""

    KEY: ClassVar[str] = INJECT_KEY
    accepted: bool
    event: str = ""
    error: str = ""
    queued_at_step: int | None = None


#: Queryable of the lockstep clock's state: a peer whose ack is out and that hears no tick asks whether
#: Verdandi is still waiting for another peer (common.lockstep.ClockWatch); no payload, the reply is a
#: LockstepWait as JSON.
LOCKSTEP_KEY = "rov/{vehicle}/verdandi/lockstep"


class LockstepWait(Message):
    """What Verdandi's lockstep loop is doing: the step in flight and the inputs it still waits for (empty:
    it has them all and is stepping)."""

    KEY: ClassVar[str] = LOCKSTEP_KEY
    step: int = Field(ge=0)
    waiting_for: list[str] = Field(default_factory=list, max_length=64)


# ---------------------------------------------------------------- Njord (control)


class ThrusterCommand(Message):
    """Commanded shaft speed per thruster (five channels on Minerva: lateral, two vertical, starboard
    and port forward; the real vehicle shares one channel between the vertical pair)."""

    KEY: ClassVar[str] = "rov/{vehicle}/njord/thrusters"
    step: int = Field(ge=0)
    t_s: float
    rpm: list[float]
    saturated: bool = False
    mode: str = "autonomy"


class NavEstimate(VehicleState):
    """The controller's navigation estimate (what Frigg sees; never ground truth)."""

    KEY: ClassVar[str] = "rov/{vehicle}/njord/nav"
    altitude: float | None = None
    quality: float = Field(ge=0.0, le=1.0, description="1 = every input fresh and valid")
    rejected: int = Field(0, ge=0, description="sensor samples rejected so far (NaN, invalid, out of range)")


NjordMode = Literal["station_keeping", "manual", "waypoint", "autonomy"]


class NjordStatus(Message):
    """Njord's state every step: the control mode, any alarm (e.g. no setpoint in autonomy), whether
    and where the thrust allocation saturated, and the observer's health."""

    KEY: ClassVar[str] = "rov/{vehicle}/njord/status"
    step: int = Field(ge=0)
    t_s: float
    mode: NjordMode
    alarm: str = Field("", description='"" when none')
    alarm_code: str = Field("", description='the alarm\'s stable code (its events: raised, cleared); "" when none')
    alarm_codes: list[str] = Field(default_factory=list, description="every active alarm's latch key, the first "
                                   "(the control alarm, when there is one) as alarm_code")  # fmt: skip
    dropped_sensors: list[str] = Field(default_factory=list, description="sensors the observer has dropped from "
                                       "the fusion (frozen or jumping): actions that need them stop")  # fmt: skip
    saturated: bool = False
    thruster_saturated: list[bool] = Field(default_factory=list, description="per thruster: at its thrust limit")
    rejected: dict[str, int] = Field(default_factory=dict, description="observer's rejected samples per sensor")
    quality: float = Field(ge=0.0, le=1.0)
    pos_std_m: float = Field(0.0, ge=0.0, description="observer's horizontal position standard deviation")
    waypoint_index: int | None = Field(None, description="waypoint mode: index of the waypoint being tracked")


class ManualCommand(Message):
    """Joystick command for manual mode: body-frame speeds (m/s) and yaw rate (rad/s)."""

    KEY: ClassVar[str] = "rov/{vehicle}/njord/manual"
    PUBLISHER: ClassVar[str | None] = OPERATOR  # for Njord, from the operator
    surge: float = 0.0
    sway: float = 0.0
    heave: float = 0.0
    yaw_rate: float = 0.0


#: Queryable for Njord's control mode: payload a NjordModeRequest as JSON, reply a NjordModeReply as
#: JSON. An empty payload asks for the mode in force without changing it.
NJORD_MODE_KEY = "rov/{vehicle}/njord/mode"


class NjordModeRequest(BaseModel):
    """Switch Njord's mode; ``waypoints`` ([[north, east, depth], ...]) and ``speed`` for waypoint mode."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    mode: NjordMode
    waypoints: list[list[float]] | None = None
    speed: float | None = Field(None, gt=0.0, le=2.0, description="waypoint mode speed, m/s (default 0.3)")

    @field_validator("waypoints")
    @classmethod
    def _triples(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is not None:
            for i, wp in enumerate(v):
                if len(wp) != 3:
                    raise ValueError(f"waypoints[{i}] must be [north, east, depth], got {len(wp)} numbers")
                if wp[2] < 0:
                    raise ValueError(f"waypoints[{i}]: depth must be >= 0")
        return v


class NjordModeReply(Message):
    """Njord's answer to a mode query."""

    KEY: ClassVar[str] = NJORD_MODE_KEY
    ok: bool
    mode: NjordMode
    message: str = ""


# ---------------------------------------------------------------- Frigg (autonomy)


Layer = Literal["deliberative", "reactive", "none"]


class Setpoint(Message):
    """Thesis table 5.1 (action, north, east, depth, heading, surge and sway velocity), plus the heave
    speed limit of vertical moves and which layer and behaviour issued it, so the record shows who
    drove the vehicle at every moment."""

    KEY: ClassVar[str] = "rov/{vehicle}/frigg/setpoint"
    step: int = Field(ge=0)
    t_s: float
    action: str
    north: float
    east: float
    depth: float
    heading: float
    surge: float = Field(ge=0.0, description="desired surge speed (body), m/s")
    sway: float = Field(0.0, ge=0.0, description="desired sway speed (body), m/s")
    heave: float = Field(0.0, ge=0.0, description="desired heave speed, m/s")
    layer: Layer = "deliberative"
    behaviour: str = ""


MissionState = Literal["waiting", "running", "completed", "failed", "manual_control"]
EndState = Literal["completed", "manual_control", "failed", "timed_out"]


class MissionStatus(Message):
    """Frigg's view of the mission, every step."""

    KEY: ClassVar[str] = "rov/{vehicle}/frigg/status"
    step: int = Field(ge=0)
    t_s: float
    state: MissionState
    action: str
    layer: Layer
    plan: list[str]
    plan_index: int
    north: float
    east: float
    depth: float
    end_state: EndState | None = None
    reason: str = ""
    behaviour: str = Field("", description="behaviour that owns the setpoint in force, if any")
    replans: int = Field(0, ge=0, description="global replans so far (the initial plan not counted)")


#: Queryable for operator goal changes during the mission: payload one JSON object, {"end": {north, east,
#: depth}}, {"delete_operation": i} or {"change_operation": {"index": i, "operation": {...}}}; the reply is a
#: FriggGoalReply as JSON. Accepted requests apply at the next step.
FRIGG_GOAL_KEY = "rov/{vehicle}/frigg/goal"


class FriggGoalReply(Message):
    """Frigg's answer to a goal query."""

    KEY: ClassVar[str] = FRIGG_GOAL_KEY
    accepted: bool
    request: str = ""
    message: str = ""


# ---------------------------------------------------------------- obstacle feed


class ObstacleReport(Message):
    """The paper's eq. (4): the closest obstacle within range as (north, east, depth, diameter).
    ``detected`` false means nothing in range this step. ``obstacle_id`` is the scenario id: a synthetic
    feed knows it and it keeps the record readable; autonomy must not depend on it."""

    KEY: ClassVar[str] = "rov/{vehicle}/vslam/obstacle"
    step: int = Field(ge=0)
    t_s: float
    detected: bool
    north: float = 0.0
    east: float = 0.0
    depth: float = 0.0
    diameter: float = Field(0.0, ge=0.0)
    distance_m: float | None = None
    obstacle_id: int | None = None
    spurious: bool = Field(False, description="a false detection (the feed's seabed clutter option), for the record")


class VslamPose(Message):
    """The VSLAM motion estimate (the feed's ``pose`` option): the true pose plus a drift that grows with
    time, as a visual odometry's does. ``drift_m`` is the horizontal error, for the record."""

    KEY: ClassVar[str] = "rov/{vehicle}/vslam/pose"
    step: int = Field(ge=0)
    t_s: float
    north: float
    east: float
    depth: float
    heading: float = Field(description="rad")
    drift_m: float = Field(ge=0.0)


# ---------------------------------------------------------------- every service


class Ack(Message):
    """A service's answer for one lockstep step: its outputs for ``step`` are published. Zenoh does not
    order a service's samples on different keys at the receiver, so the ack lists what it covers and a
    receiver waits for those too."""

    KEY: ClassVar[str] = "rov/{vehicle}/{service}/ack"
    service: str
    step: int = Field(ge=0)
    published: list[str] = Field(
        default_factory=list, description="topics (last key chunk) published for this step, before the ack"
    )
    decode_errors: int = Field(0, ge=0)
    carried: list[Part] = Field(
        default_factory=list, max_length=MAX_CARRIED, description="lockstep: this step's outputs, carried by the ack"
    )


#: Event kind of a service's last word: its publish counts per key expression (Node.report_published).
PUBLISHED_EVENT = "published"


class Event(Message):
    """Something worth a line in the mission record: an action started or ended, a fault, a bad
    payload. ``data`` holds small scalar details."""

    KEY: ClassVar[str] = "rov/{vehicle}/{service}/events"
    source: str
    kind: str
    t_s: float
    step: int | None = None
    message: str = ""
    data: dict[str, Scalar] = Field(default_factory=dict)

    @field_validator("data")
    @classmethod
    def _finite(cls, v: dict[str, Scalar]) -> dict[str, Scalar]:
        for k, x in v.items():
            if isinstance(x, float) and not math.isfinite(x):
                raise ValueError(f"data[{k!r}] is not finite")
        return v


# ---------------------------------------------------------------- registry


#: Every topic model, for registries (the recorder, schema export, tests), by service as above.
MODELS: tuple[type[Message], ...] = (
    # Verdandi
    Sensors,
    GroundTruth,
    Clock,
    TetherTension,
    BatteryState,
    TargetDetection,
    InjectReply,
    LockstepWait,
    # Njord
    ThrusterCommand,
    NavEstimate,
    NjordStatus,
    ManualCommand,
    NjordModeReply,
    # Frigg
    Setpoint,
    MissionStatus,
    FriggGoalReply,
    # obstacle feed
    ObstacleReport,
    VslamPose,
    # every service
    Ack,
    Event,
)


@functools.lru_cache(maxsize=4096)
def model_for_key(key_expr: str) -> type[Message] | None:
    """Which model a concrete key carries: matched on the last chunk (and service for fixed keys). Cached:
    the recorder asks for every sample, and a run has a few dozen keys (the bound keeps a stranger's many
    keys from growing it)."""
    parts = key_expr.split("/")
    if len(parts) != 4 or parts[0] != "rov":
        return None
    _, _, service, topic = parts
    for m in MODELS:
        t_parts = m.KEY.split("/")
        if t_parts[3] == topic and t_parts[2] in ("{service}", service):
            return m
    return None
