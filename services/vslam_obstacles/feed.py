"""The synthetic VSLAM obstacle feed: the closest obstacle within range, as the paper's eq. (4), with the
realism options of scenario ``obstacle_feed`` (all off by default): noise on position and size, a
detection probability, false detections on the seabed (the paper's lab result) and a drifting VSLAM pose.

Obstacles added by ``new_obstacle`` events: the feed applies the scenario's schedule itself, with the same
trigger rule (:mod:`common.events`) and inputs as Verdandi (sim time and the true position of step k), so in
lockstep it knows each obstacle from exactly the step Verdandi does; run-time injections, which only Verdandi
sees, come in through :meth:`ObstacleFeed.add_obstacle` from Verdandi's announcements (ObstacleAnnouncement).
Pure: each option draws from its own seeded stream, so a fixed seed gives the same reports every run.
"""

from __future__ import annotations

import math
import random
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from common.events import EventQueue
from common.geometry import DiscIndex
from common.messages import GroundTruth, ObstacleReport, VslamPose
from common.scenario import NewObstacle, Obstacle, ObstacleFeedSpec, Scenario


def surface_distance(truth: GroundTruth, o: Obstacle) -> float:
    """Distance from the vehicle's centre to the obstacle's (spherical) surface; negative inside."""
    return math.dist((truth.north, truth.east, truth.depth), (o.north, o.east, o.depth)) - o.diameter / 2.0


def closest_obstacle(truth: GroundTruth, obstacles: list[Obstacle], range_m: float) -> ObstacleReport:
    """Exact eq. (4): the nearest obstacle whose surface is within ``range_m``, or detected=False."""
    best = _closest(truth, obstacles, range_m)
    if best is None:
        return ObstacleReport(step=truth.step, t_s=truth.t_s, detected=False)
    d, o = best
    return _report(truth, o.north, o.east, o.depth, o.diameter, d, o.id)


def _closest(
    truth: GroundTruth, obstacles: list[Obstacle], range_m: float, index: DiscIndex | None = None
) -> tuple[float, Obstacle] | None:
    """The nearest obstacle within range, the first in list order on a tie. ``index`` (of ``obstacles``)
    narrows the loop to those horizontally within range + radius, a superset of any within range, kept in
    list order: the same answer as the scan."""
    best: tuple[float, Obstacle] | None = None
    cand = obstacles if index is None else [obstacles[i] for i in index.near(truth.north, truth.east, range_m)]
    for o in cand:
        d = surface_distance(truth, o)
        if d <= range_m and (best is None or d < best[0]):
            best = (d, o)
    return best


def _report(
    truth: GroundTruth, n: float, e: float, d: float, dia: float, dist: float, oid: int | None, spurious: bool = False
) -> ObstacleReport:
    return ObstacleReport(
        step=truth.step,
        t_s=truth.t_s,
        detected=True,
        north=n,
        east=e,
        depth=d,
        diameter=dia,
        distance_m=dist,
        obstacle_id=oid,
        spurious=spurious,
    )


@dataclass
class PoseDrift:
    """Drift of the VSLAM estimate: a steady horizontal part in a seeded direction plus a random walk."""

    drift_mps: float
    walk: float
    heading_rate: float
    rng: random.Random
    direction: float = 0.0
    walk_n: float = 0.0
    walk_e: float = 0.0
    last_t: float | None = None

    def __post_init__(self) -> None:
        self.direction = self.rng.uniform(-math.pi, math.pi)

    def advance(self, t: float) -> tuple[float, float, float]:
        """Horizontal (north, east) error and heading error (rad) at time ``t``."""
        dt = 0.0 if self.last_t is None else max(0.0, t - self.last_t)
        self.last_t = t
        if dt > 0.0 and self.walk > 0.0:
            s = self.walk * math.sqrt(dt)
            self.walk_n += self.rng.gauss(0.0, s)
            self.walk_e += self.rng.gauss(0.0, s)
        steady = self.drift_mps * t
        return (
            steady * math.cos(self.direction) + self.walk_n,
            steady * math.sin(self.direction) + self.walk_e,
            self.heading_rate * t,
        )


@dataclass
class ObstacleFeed:
    """One report (and optionally one pose) per ground-truth sample."""

    spec: ObstacleFeedSpec
    obstacles: list[Obstacle]
    seabed_at: Callable[[float, float], float]
    seed: int = 0
    schedule: EventQueue = field(default_factory=EventQueue)
    _added: list[Obstacle] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    #: Look the obstacles in range up in a spatial index (same reports as the full scan, which ``False``
    #: keeps for comparison: bench/scaling.py).
    spatial_index: bool = True

    def __post_init__(self) -> None:
        self.obstacles = list(self.obstacles)
        self._detect = random.Random(f"vslam-detect-{self.seed}")
        self._noise = random.Random(f"vslam-noise-{self.seed}")
        self._clutter = random.Random(f"vslam-clutter-{self.seed}")
        p = self.spec.pose
        self.drift = (
            PoseDrift(
                p.drift_mps,
                p.random_walk_m_per_sqrt_s,
                math.radians(p.heading_drift_deg_per_s),
                random.Random(f"vslam-pose-{self.seed}"),
            )
            if p is not None
            else None
        )
        self._depth_noise = random.Random(f"vslam-pose-depth-{self.seed}")
        self._last_t: float | None = None
        self._indexed: tuple[list[Obstacle], DiscIndex] | None = None

    def obstacle_index(self) -> DiscIndex | None:
        """The index of the current obstacle list (rebuilt when the list is replaced by _place)."""
        if not self.spatial_index:
            return None
        idx = self._indexed
        if idx is None or idx[0] is not self.obstacles or idx[1].size != len(self.obstacles):
            self._indexed = (self.obstacles, DiscIndex.of_obstacles(self.obstacles))
        return self._indexed[1]  # type: ignore[index]

    @classmethod
    def from_scenario(cls, sc: Scenario) -> ObstacleFeed:
        news = [e for e in sc.events if isinstance(e, NewObstacle)]
        return cls(sc.obstacle_feed, sc.world.obstacles, sc.seabed_at, sc.seed, EventQueue.from_scenario(news))

    def add_obstacle(self, o: Obstacle) -> None:
        """An obstacle announced at run time (thread-safe; it counts from the next step)."""
        with self._lock:
            self._added.append(o)

    def _place(self, o: Obstacle) -> None:
        self.obstacles = [x for x in self.obstacles if x.id != o.id] + [o]

    def step(self, truth: GroundTruth) -> tuple[ObstacleReport, VslamPose | None]:
        with self._lock:
            added, self._added = self._added, []
        for o in added:
            self._place(o)
        for ev in self.schedule.due(truth.t_s, (truth.north, truth.east, truth.depth)):
            self._place(ev.spec.obstacle)  # type: ignore[union-attr]
        dt = 0.0 if self._last_t is None else max(0.0, truth.t_s - self._last_t)
        self._last_t = truth.t_s
        pose, off_n, off_e = self._pose(truth)
        return self._obstacle(truth, dt, off_n, off_e), pose

    def _pose(self, truth: GroundTruth) -> tuple[VslamPose | None, float, float]:
        if self.drift is None or self.spec.pose is None:
            return None, 0.0, 0.0
        dn, de, dpsi = self.drift.advance(truth.t_s)
        dz = self._depth_noise.gauss(0.0, self.spec.pose.depth_noise_m) if self.spec.pose.depth_noise_m else 0.0
        pose = VslamPose(
            step=truth.step,
            t_s=truth.t_s,
            north=truth.north + dn,
            east=truth.east + de,
            depth=truth.depth + dz,
            heading=truth.heading + dpsi,
            drift_m=math.hypot(dn, de),
        )
        if self.spec.pose.obstacles_in_vslam_frame:
            return pose, dn, de
        return pose, 0.0, 0.0

    def _obstacle(self, truth: GroundTruth, dt: float, off_n: float, off_e: float) -> ObstacleReport:
        sp = self.spec
        best = _closest(truth, self.obstacles, sp.range_m, self.obstacle_index())
        seen = best is not None and (
            sp.detection_probability >= 1.0 or self._detect.random() < sp.detection_probability
        )
        report: ObstacleReport | None = None
        if best is not None and seen:
            d, o = best
            n, e, z, dia = o.north, o.east, o.depth, o.diameter
            if sp.position_noise_m > 0.0:
                g = self._noise.gauss
                n, e, z = (
                    n + g(0.0, sp.position_noise_m),
                    e + g(0.0, sp.position_noise_m),
                    z + g(0.0, sp.position_noise_m),
                )
            if sp.size_noise_m > 0.0:
                dia = max(0.05, dia + self._noise.gauss(0.0, sp.size_noise_m))
            if sp.position_noise_m > 0.0 or sp.size_noise_m > 0.0:
                d = math.dist((truth.north, truth.east, truth.depth), (n, e, z)) - dia / 2.0
            report = _report(truth, n + off_n, e + off_e, z, dia, d, o.id)
        false = self._false_detection(truth, dt)
        if false is not None and (report is None or (false.distance_m or 0.0) < (report.distance_m or 0.0)):
            report = false.model_copy(update={"north": false.north + off_n, "east": false.east + off_e})
        return report or ObstacleReport(step=truth.step, t_s=truth.t_s, detected=False)

    def _false_detection(self, truth: GroundTruth, dt: float) -> ObstacleReport | None:
        """Seabed clutter: a Poisson process while the seabed is within range, at a point of the seabed
        (centre on it) whose surface distance is within range."""
        sp = self.spec
        if sp.false_detection_rate_hz <= 0.0 or dt <= 0.0:
            return None
        if self._clutter.random() >= 1.0 - math.exp(-sp.false_detection_rate_hz * dt):
            return None
        r_dia = sp.false_detection_diameter_m
        reach = sp.range_m + r_dia / 2.0
        altitude = self.seabed_at(truth.north, truth.east) - truth.depth
        if altitude > reach:
            return None
        radius = math.sqrt(max(0.0, reach**2 - altitude**2))
        rho, phi = radius * math.sqrt(self._clutter.random()), self._clutter.uniform(-math.pi, math.pi)
        n, e = truth.north + rho * math.cos(phi), truth.east + rho * math.sin(phi)
        z = self.seabed_at(n, e)
        d = math.dist((truth.north, truth.east, truth.depth), (n, e, z)) - r_dia / 2.0
        if d > sp.range_m:
            return None
        return _report(truth, n, e, z, r_dia, d, None, spurious=True)
