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
