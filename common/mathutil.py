"""Small geometry helpers used by every service; kept here once so all agree on conventions.

Conventions (Fossen): NED world frame (north, east, down), body frame x forward, y starboard,
z down; heading psi is measured from north towards east, in radians.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi) so heading errors always take the shortest turn."""
    return (a + math.pi) % TWO_PI - math.pi


def ned_to_body(dn: float, de: float, psi: float) -> tuple[float, float]:
    """Rotate a horizontal NED vector into the body frame (R(psi)^T v)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * dn + s * de, -s * dn + c * de


def body_to_ned(x: float, y: float, psi: float) -> tuple[float, float]:
    """Rotate a horizontal body-frame vector into NED (R(psi) v)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * x - s * y, s * x + c * y


def bearing(n0: float, e0: float, n1: float, e1: float) -> float:
    """Heading from point 0 to point 1, in [-pi, pi)."""
    return wrap_angle(math.atan2(e1 - e0, n1 - n0))


def dist2(n0: float, e0: float, n1: float, e1: float) -> float:
    """Horizontal distance."""
    return math.hypot(n1 - n0, e1 - e0)


def point_segment_distance(pn: float, pe: float, an: float, ae: float, bn: float, be: float) -> float:
    """Horizontal distance from point p to segment ab (a degenerate segment is its point)."""
    dn, de = bn - an, be - ae
    len2 = dn * dn + de * de
    t = 0.0 if len2 == 0.0 else max(0.0, min(1.0, ((pn - an) * dn + (pe - ae) * de) / len2))
    return math.hypot(pn - (an + t * dn), pe - (ae + t * de))


def point_segment_distance3(
    p: tuple[float, float, float], a: tuple[float, float, float], b: tuple[float, float, float]
) -> float:
    """3-D distance from point p to segment ab (a degenerate segment is its point)."""
    ab = [b[i] - a[i] for i in range(3)]
    len2 = sum(c * c for c in ab)
    t = 0.0 if len2 == 0.0 else max(0.0, min(1.0, sum((p[i] - a[i]) * ab[i] for i in range(3)) / len2))
    return math.dist(p, [a[i] + t * ab[i] for i in range(3)])


def cross_track_distance(
    a: tuple[float, float, float], b: tuple[float, float, float], s: tuple[float, float, float]
) -> float:
    """Distance of s from the line a->b by the thesis's triangle, eqs. 5.4-5.6 (law of cosines at a);
    a zero-length leg measures the distance from a."""
    ab, as_, bs = math.dist(a, b), math.dist(a, s), math.dist(b, s)
    if ab < 1e-9 or as_ < 1e-9:
        return as_
    cos_a = max(-1.0, min(1.0, (ab * ab + as_ * as_ - bs * bs) / (2.0 * as_ * ab)))
    return as_ * math.sqrt(1.0 - cos_a * cos_a)
