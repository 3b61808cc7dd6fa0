"""The point and obstacle types the autonomy shares, so every layer speaks of a position and an obstacle the
same way (one alias, one value type) instead of each module declaring its own. Pure Python: no zenoh."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

#: A position (north, east, depth) in UTM metres and metres of depth.
Vec3 = tuple[float, float, float]
#: A horizontal position (north, east) in UTM metres.
Vec2 = tuple[float, float]


@dataclass(frozen=True)
class Obstacle:
    """A spherical obstacle as the planners see it: from the scenario (with its ``id``) or reported by the
    VSLAM feed (eq. (4) of the paper: north, east, depth, diameter). Two obstacles are equal when their
    geometry is: the id is for the record only (autonomy must not depend on it), so it is left out of ==."""

    north: float
    east: float
    depth: float
    diameter: float
    id: int | None = field(default=None, compare=False)

    @property
    def radius(self) -> float:
        return self.diameter / 2.0

    @property
    def point(self) -> Vec3:
        return (self.north, self.east, self.depth)

    def clearance(self, p: Vec3) -> float:
        """Distance from ``p`` to the obstacle's surface (negative inside it)."""
        return math.dist(p, self.point) - self.radius

    def horizontal_clearance(self, north: float, east: float) -> float:
        """Distance in the horizontal plane from (north, east) to the obstacle's outline (negative inside)."""
        return math.hypot(north - self.north, east - self.east) - self.radius

    def grown(self, extra_m: float) -> Obstacle:
        """The same obstacle with ``extra_m`` added to its radius (a wider berth for a planner)."""
        return replace(self, diameter=self.diameter + 2.0 * extra_m)

    def same_as(self, other: Obstacle, tol: float) -> bool:
        """Within ``tol`` in position and diameter: the feed reports the nearest obstacle every step, and the
        same one seen again must not count as a new one."""
        return math.dist(self.point, other.point) <= tol and abs(self.diameter - other.diameter) <= tol


class DiscIndex:
    """A uniform-grid hash over horizontal discs (obstacle outlines), so "which obstacles can be within
    ``reach`` of this point" reads a few cells instead of every obstacle: per-step queries then cost the
    same among 4 or 4,000 obstacles.

    The index only narrows: :meth:`near` returns a superset of the discs within reach (a box test, with a
    little slack), as indices in ascending order, and the caller applies its own exact test to them in that
    order. A caller that scanned the whole list therefore gets exactly the answer of the scan, ties and
    order included, because the discs the index leaves out are ones the exact test would have rejected.

    Discs are grouped by size so a few large ones do not force a coarse grid on many small ones: a disc of
    radius r lies on the level whose cell side is the larger of ``cell_m`` and the smallest power of two
    above r, in the cell of its centre. A point query reads the cells whose centres could be within reach
    on each level (a handful of cells per level; levels are few, one per factor of two in size above
    ``cell_m``). Discs with a non-finite centre or radius are in every answer (the exact test decides)."""

    #: Relative and absolute slack of the box test: the index must never drop a disc the exact test,
    #: computed with different rounding, would keep.
    _REL_SLACK = 1e-9
    _ABS_SLACK = 1e-6

    def __init__(self, discs: Sequence[tuple[float, float, float]], cell_m: float = 8.0) -> None:
        """``discs``: (north, east, radius) per item, in the caller's order (the indices it gets back)."""
        if not (math.isfinite(cell_m) and cell_m > 0.0):
            raise ValueError(f"cell_m must be a finite number > 0, got {cell_m}")
        self.cell_m = cell_m
        self.size = len(discs)
        # side -> [largest radius, {cell: [indices]}]
        self._levels: dict[float, tuple[list[float], dict[tuple[int, int], list[int]]]] = {}
        self._always: list[int] = []
        for i, (n, e, r) in enumerate(discs):
            if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(r)):
                self._always.append(i)
                continue
            r = abs(r)
            side = max(cell_m, math.ldexp(1.0, math.frexp(r)[1])) if r > 0.0 else cell_m
            rmax, cells = self._levels.setdefault(side, ([0.0], {}))
            rmax[0] = max(rmax[0], r)
            cells.setdefault(self._cell(n, e, side), []).append(i)
        self._order = sorted(self._levels)

    @staticmethod
    def _cell(north: float, east: float, side: float) -> tuple[int, int]:
        # clamped so absurd coordinates (1e300 m) share an edge cell instead of overflowing; neighbours stay
        # neighbours, so nothing is lost
        lim = 2.0**62
        return math.floor(max(-lim, min(lim, north / side))), math.floor(max(-lim, min(lim, east / side)))

    @classmethod
    def of_obstacles(cls, obstacles: Sequence[object], cell_m: float = 8.0) -> DiscIndex:
        """The index of anything with numeric north, east and diameter (geometry, scenario or feed obstacles)."""
        return cls([(o.north, o.east, o.diameter / 2.0) for o in obstacles], cell_m)  # type: ignore[attr-defined]

    def near(self, north: float, east: float, reach: float) -> list[int]:
        """Ascending indices of a superset of the discs whose outline comes within ``reach`` of (north, east)
        in the horizontal plane (|dn| and |de| both within radius + reach). A non-finite query gets every
        index: the caller's exact test then answers as its scan would."""
        if not (math.isfinite(north) and math.isfinite(east) and math.isfinite(reach)):
            return list(range(self.size))
        out = list(self._always)
        reach = abs(reach)
        for side in self._order:
            (rmax,), cells = self._levels[side]
            span = (rmax + reach) * (1.0 + self._REL_SLACK) + self._ABS_SLACK
            i0, j0 = self._cell(north - span, east - span, side)
            i1, j1 = self._cell(north + span, east + span, side)
            if (i1 - i0 + 1) * (j1 - j0 + 1) > len(cells):
                for (ci, cj), ids in cells.items():
                    if i0 <= ci <= i1 and j0 <= cj <= j1:
                        out += ids
                continue
            for ci in range(i0, i1 + 1):
                for cj in range(j0, j1 + 1):
                    ids = cells.get((ci, cj))
                    if ids:
                        out += ids
        out.sort()
        return out


def track_clearance(track: Sequence[Sequence[float]], spheres: Sequence[tuple[float, float, float, float, float]],
                    segment: int = 256) -> float:  # fmt: skip
    """Closest approach of a track of (t, north, east, depth) rows, sorted by time, to the surface of any
    sphere (north, east, depth, radius, since), each counted from the rows at or after its ``since`` (an obstacle
    that appears mid-run); ``inf`` when nothing counts. Exactly the brute force's figure (every row against
    every sphere, in numpy): the track is cut into segments with bounding boxes, a sphere's distance to a box
    bounds its distance to every row inside, and rows are only measured where that bound could still beat the
    best so far, so 4,000 obstacles cost about what 4 do (issue 17). Non-finite input takes the brute force."""
    import numpy as np  # here, not at the top: the planner's command line imports this module and not numpy

    tr = np.asarray(track, dtype=float).reshape(-1, 4)
    sp = np.asarray(spheres, dtype=float).reshape(-1, 5)
    if not len(tr) or not len(sp):
        return math.inf
    if not (np.isfinite(tr).all() and np.isfinite(sp).all()):
        return _track_clearance_scan(tr, sp)  # NaN: whatever the scan says, exactly
    starts = list(range(0, len(tr), segment))
    lo = np.minimum.reduceat(tr[:, 1:], starts, axis=0)
    hi = np.maximum.reduceat(tr[:, 1:], starts, axis=0)
    t_end = tr[[min(s + segment, len(tr)) - 1 for s in starts], 0]
    c = sp[:, None, :3]
    gap = np.maximum(np.maximum(lo[None, :, :] - c, c - hi[None, :, :]), 0.0)
    bound = np.sqrt((gap**2).sum(axis=2)) - sp[:, 3:4]
    bound[t_end[None, :] + 1e-9 < sp[:, 4:5]] = math.inf  # the sphere appears after the segment's last row
    # rounding: a box bound may exceed a row's own figure by a few ulps; a bound that close still gets measured
    slack = 1e-9 * (1.0 + float(np.abs(tr[:, 1:]).max()) + float(np.abs(sp[:, :4]).max()))
    best = math.inf
    flat = bound.ravel()
    for idx in np.argsort(flat, kind="stable"):
        if not flat[idx] - slack < best:
            break
        i, j = divmod(int(idx), len(starts))
        rows = tr[starts[j] : starts[j] + segment]
        rows = rows[rows[:, 0] + 1e-9 >= sp[i, 4]]
        if len(rows):
            d = np.sqrt(((rows[:, 1:] - sp[i, :3]) ** 2).sum(axis=1)) - sp[i, 3]
            best = min(best, float(d.min()))
    return best


def _track_clearance_scan(tr: Any, sp: Any) -> float:
    """The brute force :func:`track_clearance` equals: every sphere against all its rows."""
    import numpy as np

    best = math.inf
    for n, e, d, r, since in sp:
        rows = tr[tr[:, 0] + 1e-9 >= since]
        if len(rows):
            dist = np.sqrt(((rows[:, 1:] - (n, e, d)) ** 2).sum(axis=1)) - r
            best = min(best, float(dist.min()))
    return best
