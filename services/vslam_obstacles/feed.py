"""The synthetic VSLAM obstacle feed: the closest obstacle within range, as the paper's eq. (4)."""

from __future__ import annotations

import math

from common.messages import GroundTruth, ObstacleReport
from common.scenario import Obstacle


def surface_distance(truth: GroundTruth, o: Obstacle) -> float:
    """Distance from the vehicle's centre to the obstacle's (spherical) surface; negative inside."""
    return math.dist((truth.north, truth.east, truth.depth), (o.north, o.east, o.depth)) - o.diameter / 2.0


def closest_obstacle(truth: GroundTruth, obstacles: list[Obstacle], range_m: float) -> ObstacleReport:
    best: tuple[float, Obstacle] | None = None
    for o in obstacles:
        d = surface_distance(truth, o)
        if d <= range_m and (best is None or d < best[0]):
            best = (d, o)
    if best is None:
        return ObstacleReport(step=truth.step, t_s=truth.t_s, detected=False)
    d, o = best
    return ObstacleReport(
        step=truth.step,
        t_s=truth.t_s,
        detected=True,
        north=o.north,
        east=o.east,
        depth=o.depth,
        diameter=o.diameter,
        distance_m=d,
        obstacle_id=o.id,
    )
