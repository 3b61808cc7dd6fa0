"""The reactive layer's geometry: the obstacle-avoidance construction of thesis eqs. 5.1-5.3 (danger
radius, temporary waypoint), the escape from a danger region and the relocation of a waypoint inside one
(thesis 9.2's open problem), and the small helpers every behaviour uses. Pure functions over plain tuples:
the numbers are checked against hand-worked ones in the tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.geometry import Vec3
from common.mathutil import bearing, dist2, wrap_angle
from common.messages import NavEstimate
from services.frigg_autonomy.commands import Command

# ---------------------------------------------------------------- small helpers


def nav_position(nav: NavEstimate) -> Vec3:
    return (nav.north, nav.east, nav.depth)


def command_target(cmd: Command) -> Vec3:
    return (cmd.north, cmd.east, cmd.depth)


def all_finite(*values: float) -> bool:
    return all(map(math.isfinite, values))  # the generator's equal, without a Python frame per value


def heading_to(frm: Vec3, to: Vec3, current: float, freeze_m: float) -> float:
    """Bearing to the point, or the current heading when it is too close for its bearing to mean anything."""
    if dist2(frm[0], frm[1], to[0], to[1]) <= freeze_m:
        return current
    return bearing(frm[0], frm[1], to[0], to[1])


# ---------------------------------------------------------------- obstacle-avoidance geometry (eqs. 5.1-5.3)


def danger_radius(diameter: float, e: float) -> float:
    """Eq. 5.1: R = D/2 + e, the radius of the region the vehicle must stay out of."""
    if not all_finite(diameter, e) or diameter < 0 or e < 0:
        raise ValueError(f"danger_radius: diameter and e must be finite and >= 0, got D={diameter!r}, e={e!r}")
    return diameter / 2.0 + e


@dataclass(frozen=True)
class AvoidancePlan:
    """The temporary waypoint of thesis fig. 5.6 and the quantities it came from (kept for the record)."""

    north: float
    east: float
    depth: float
    heading: float  # psi_new
    beta: float  # bearing vehicle -> obstacle
    alpha: float  # eq. 5.3
    side: int  # -1: psi_new = beta - alpha (pass with the obstacle to starboard), +1: beta + alpha
    radius: float  # R, eq. 5.1
    distance: float  # S, horizontal
    length: float  # L, vehicle -> waypoint

    @property
    def point(self) -> Vec3:
        return (self.north, self.east, self.depth)


def avoidance_waypoint(
    vehicle: Vec3,
    obstacle: Vec3,
    diameter: float,
    course: float,
    e: float = 2.0,
    min_leg: float = 0.0,
    side: int | None = None,
    leg_factor: float = 1.0,
    aim_margin: float = 0.0,
) -> AvoidancePlan:
    """The temporary waypoint of thesis 5.3: R = D/2 + e (5.1), S the vehicle-obstacle distance (5.2),
    sin(alpha) = R/S (5.3), beta the bearing to the obstacle, psi the vehicle's course: psi < beta gives
    psi_new = beta - alpha, otherwise beta + alpha (angles compared after wrapping, so "smaller" means
    "the obstacle lies to starboard"). The thesis leaves L open; here L = leg_factor * sqrt(S^2 - R^2):
    the new heading is tangent to the danger circle, so the leg never enters it; with factor 1 the waypoint
    is the tangent point, with 2 (the reactive layer's default) its mirror image, as far from the obstacle as
    the vehicle was, so the leg passes the obstacle rather than ending on its edge. ``min_leg`` lengthens a
    leg that starts on the circle (L ~ 0) so successive legs walk round it. ``aim_margin`` aims the tangent at
    a circle that much wider than R (alpha = asin(min(1, (R + margin) / S))), room for the vehicle's
    tracking error on the leg; 0 is the thesis's construction. ``side`` forces the turn direction (kept
    across legs round one obstacle so they do not flip-flop).

    The construction is in the horizontal plane at the vehicle's depth (a heading change, thesis 5.3),
    so S is eq. 5.2 without the depth term; for an obstacle at the vehicle's depth, as in all the
    thesis's trials, they are the same."""
    if not all_finite(*vehicle, *obstacle, course, min_leg):
        raise ValueError("avoidance_waypoint: vehicle, obstacle, course and min_leg must be finite")
    if not math.isfinite(aim_margin) or aim_margin < 0.0:
        raise ValueError(f"avoidance_waypoint: aim_margin must be finite and >= 0, got {aim_margin!r}")
    if not math.isfinite(leg_factor) or leg_factor < 1.0:
        raise ValueError(
            f"avoidance_waypoint: leg_factor must be >= 1 (the tangent point or beyond), got {leg_factor!r}"
        )
    if side not in (None, -1, 1):
        raise ValueError(f"avoidance_waypoint: side must be -1, +1 or None, got {side!r}")
    r = danger_radius(diameter, e)
    s = dist2(vehicle[0], vehicle[1], obstacle[0], obstacle[1])
    if s <= r:
        raise ValueError(f"avoidance_waypoint: the vehicle is inside the danger region (S={s:.3f} m <= R={r:.3f} m)")
    beta = bearing(vehicle[0], vehicle[1], obstacle[0], obstacle[1])
    aim = r + aim_margin
    alpha = math.asin(min(1.0, aim / s))
    if side is None:
        side = -1 if wrap_angle(course - beta) < 0.0 else 1
    psi_new = wrap_angle(beta + side * alpha)
    length = max(leg_factor * math.sqrt(max(0.0, s * s - aim * aim)), min_leg)
    return AvoidancePlan(
        north=vehicle[0] + length * math.cos(psi_new),
        east=vehicle[1] + length * math.sin(psi_new),
        depth=vehicle[2],
        heading=psi_new,
        beta=beta,
        alpha=alpha,
        side=side,
        radius=r,
        distance=s,
        length=length,
    )


def bearing_away(centre: Vec3, frm: Vec3, fallback: float) -> float:
    """Horizontal direction from centre towards frm (fallback when they coincide horizontally)."""
    if dist2(centre[0], centre[1], frm[0], frm[1]) < 1e-6:
        return fallback
    return bearing(centre[0], centre[1], frm[0], frm[1])


def escape_point(vehicle: Vec3, obstacle: Vec3, radius: float, margin: float, fallback: float) -> Vec3:
    """Straight out of the danger region: radially away from the obstacle to ``radius + margin`` at the
    vehicle's depth (``fallback`` is the direction when the vehicle is right above or below it)."""
    d = bearing_away(obstacle, vehicle, fallback)
    k = radius + margin
    return (obstacle[0] + k * math.cos(d), obstacle[1] + k * math.sin(d), vehicle[2])


def relocate_waypoint(target: Vec3, obstacle: Vec3, radius: float, margin: float, vehicle: Vec3) -> Vec3:
    """Thesis 9.2's open problem: a waypoint inside the danger region can never be reached. This is the
    nearest point outside it (``radius + margin`` from the obstacle, radially through the waypoint, at
    its depth), the supervision's alternative to skipping it."""
    d = bearing_away(obstacle, target, bearing(obstacle[0], obstacle[1], vehicle[0], vehicle[1]))
    k = radius + margin
    return (obstacle[0] + k * math.cos(d), obstacle[1] + k * math.sin(d), target[2])
