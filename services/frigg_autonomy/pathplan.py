"""A* path planner for the actions that need a path (Sampling, Charging's homing), after the OCEANS'20
paper section II-C: an 8-connected grid searched with a Euclidean heuristic (eq. 1), the obstacles within
the depth band of the working depth, a safety margin around each, a 5-point moving average (eq. 2),
collinear waypoints removed and a maximum spacing between waypoints.

Pure Python + numpy (no zenoh). Conventions:

- Points are ``(north, east)`` in UTM metres (``common.geometry.Vec2``); obstacles are
  ``common.geometry.Obstacle`` (anything with numeric north/east/depth/diameter is read the same way, e.g. a
  scenario obstacle or a feed report: they are data, so bad values are a reported failure). The search runs
  in a local frame whose origin is the start, so cell centres are small exact multiples of the resolution
  (no float trouble at north 7e6).
- ``PathResult.waypoints`` excludes the start (the vehicle is there) and ends exactly at the goal. Check a
  path's safety with ``clearance([start, *result.waypoints], depth, obstacles)``.
- An obstacle counts when ``|obstacle.depth - depth| <= depth_band_m + diameter/2``: obstacles are spheres
  (the VSLAM feed reports a spherical diameter), so one centred just outside the band still reaches into it.
- Every segment of a returned path keeps ``margin_m`` from the surface of every relevant obstacle. Exception:
  a start already inside an obstacle's margin (the vehicle drifted close); the path then never gets closer
  to that obstacle than the start is, so the vehicle can leave instead of being told there is no path.
- No path (goal inside an obstacle or its margin, cut off, expansion or grid-size limit, invalid data) is
  ``ok=False`` with a reason naming it, never an exception: the supervision decides what to do. Only an
  invalid ``PathParams`` raises (ValueError), since that is configuration, not data.
"""

from __future__ import annotations

import heapq
import itertools
import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from common.geometry import Obstacle, Vec2
from common.mathutil import point_segment_distance

_SQRT2 = math.sqrt(2.0)
_EPS = 1e-9


@dataclass(frozen=True)
class PathParams:
    """Planner settings. Defaults follow the paper where it gives a number; where it does not, the choice is
    explained here.

    - ``resolution_m`` 0.5: the thesis obstacles are 1-2 m across, so a 0.5 m cell resolves them and the
      gaps between them (table 7.9's obstacles 02 and 03 are 9.2 m apart) at a few thousand cells per plan.
    - ``margin_m`` 1.0: the paper adds "a safety distance" without a number. With the reactive layer's
      e = 2 m the paper's sampling centre (1.5 m from obstacle 03's surface, paper table I) would be
      unreachable; 1 m keeps it reachable and still leaves the vehicle a hull-length-scale gap.
    - ``depth_band_m`` 2.0: the paper's "above and below two meters of the desired depth".
    - ``smooth_window`` 5: eq. (2).
    - ``max_spacing_m`` 5.0: the paper sets a maximum waypoint distance without a number; 5 m equals the
      obstacle detection range, so no leg is longer than what the VSLAM feed can see ahead.
    - ``pad_m`` 10.0: the grid is the start/goal bounding box padded by this, room to detour around
      thesis-sized obstacles plus margin; a detour needing more is reported as no path.
    - ``max_expansions`` 200 000 and ``max_cells`` 4 000 000 bound time and memory (well under a second /
      ~60 MB); reaching either is a reported failure, not an exception.
    - ``collinear_tol_m`` 0.1: a waypoint is dropped when it lies within this of the line through its
      neighbours (exactly collinear grid points always are); small against the margin and navigation error.
    """

    resolution_m: float = 0.5
    margin_m: float = 1.0
    depth_band_m: float = 2.0
    smooth_window: int = 5
    max_spacing_m: float = 5.0
    pad_m: float = 10.0
    max_expansions: int = 200_000
    max_cells: int = 4_000_000
    collinear_tol_m: float = 0.1

    def __post_init__(self) -> None:
        def finite(name: str, lo: float, strict: bool) -> None:
            v = getattr(self, name)
            bad = not math.isfinite(v) or (v <= lo if strict else v < lo)
            if bad:
                raise ValueError(f"PathParams.{name} must be a finite number {'>' if strict else '>='} {lo}, got {v}")

        finite("resolution_m", 0.0, True)
        finite("margin_m", 0.0, False)
        finite("depth_band_m", 0.0, False)
        finite("max_spacing_m", 0.0, True)
        finite("pad_m", 0.0, False)
        finite("collinear_tol_m", 0.0, False)
        if self.smooth_window < 1 or self.smooth_window % 2 == 0:
            raise ValueError(f"PathParams.smooth_window must be an odd integer >= 1, got {self.smooth_window}")
        if self.max_expansions < 1:
            raise ValueError(f"PathParams.max_expansions must be >= 1, got {self.max_expansions}")
        if self.max_cells < 9:
            raise ValueError(f"PathParams.max_cells must be >= 9, got {self.max_cells}")


@dataclass(frozen=True)
class PathResult:
    """A planned path or the reason there is none. ``waypoints`` are (north, east) UTM, start excluded, goal
    included as the last one; empty when ``ok`` is false. ``length_m`` is measured from the start.
    ``expanded`` counts closed grid cells. On success ``reason`` says how the path was post-processed."""

    ok: bool
    waypoints: list[Vec2]
    reason: str
    expanded: int
    length_m: float


class _NoPath(ValueError):
    """Internal: carries the failure reason out of the grid set-up (a ValueError where it escapes)."""


# ----------------------------------------------------------------------------- obstacles


@dataclass(frozen=True)
class Discs:
    """The relevant obstacles in the local frame: centre, surface radius and the distance from the centre a
    path must keep (surface radius + margin, or less for an obstacle the start is already too close to)."""

    n: np.ndarray
    e: np.ndarray
    radius: np.ndarray
    required: np.ndarray
    source: list[int]  # index into the caller's obstacle sequence, for reasons


def _read_obstacles(obstacles: Sequence[Obstacle]) -> np.ndarray:
    """(k, 4) array of north, east, depth, diameter; _NoPath naming the first bad obstacle."""
    rows = []
    for i, ob in enumerate(obstacles):
        try:
            row = [float(ob.north), float(ob.east), float(ob.depth), float(ob.diameter)]
        except (AttributeError, TypeError, ValueError) as exc:
            raise _NoPath(f"invalid input: obstacle {i} is not north/east/depth/diameter numbers ({exc})") from None
        for name, v in zip(("north", "east", "depth", "diameter"), row, strict=True):
            if not math.isfinite(v):
                raise _NoPath(f"invalid input: obstacle {i} {name} is {v}")
        if row[3] < 0.0:
            raise _NoPath(f"invalid input: obstacle {i} diameter is negative ({row[3]})")
        rows.append(row)
    return np.array(rows, dtype=float).reshape(-1, 4)


def _relevant(table: np.ndarray, depth: float, depth_band_m: float) -> np.ndarray:
    """Indices of the obstacles whose sphere reaches within the depth band of the working depth."""
    return np.nonzero(np.abs(table[:, 2] - depth) <= depth_band_m + table[:, 3] / 2.0 + _EPS)[0]


def _near_grid(
    table: np.ndarray, idx: np.ndarray, sn: float, se: float, extra: float, box: tuple[float, float, float, float]
) -> np.ndarray:
    """The obstacles of ``idx`` whose outline grown by ``extra`` (margin + half an edge) reaches the local
    box (north lo, hi, east lo, hi) that holds every grid cell, the start, the goal and so every point of a
    path: the others can fail no test of the plan, so dropping them changes nothing but the time (a plan
    among 1,000 known obstacles looks at the few near it). The order, and so every reason, is kept."""
    if idx.size == 0:
        return idx
    n, e = table[idx, 0] - sn, table[idx, 1] - se
    reach = table[idx, 3] / 2.0 + extra + 1e-6
    lo_n, hi_n, lo_e, hi_e = box
    keep = (n + reach >= lo_n) & (n - reach <= hi_n) & (e + reach >= lo_e) & (e - reach <= hi_e)
    return idx[keep]


def _segments_min_dist(a: np.ndarray, b: np.ndarray, cn: np.ndarray, ce: np.ndarray) -> np.ndarray:
    """(m, k) distances from each of k centres to each of m segments a[i]-b[i] (arrays of shape (m, 2))."""
    d = b - a
    len2 = (d * d).sum(axis=1)[:, None]
    pn = cn[None, :] - a[:, 0:1]
    pe = ce[None, :] - a[:, 1:2]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(len2 > 0.0, (pn * d[:, 0:1] + pe * d[:, 1:2]) / len2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.hypot(pn - t * d[:, 0:1], pe - t * d[:, 1:2])


def clearance(
    waypoints: Sequence[Vec2], depth: float, obstacles: Sequence[Obstacle], depth_band_m: float = 2.0
) -> float:
    """Smallest horizontal distance from any path segment to any relevant obstacle's surface (inf if none).

    Negative when the path enters an obstacle. A single waypoint counts as a point. Relevance is the
    planner's: ``|depth - obstacle.depth| <= depth_band_m + diameter/2``."""
    if not waypoints or not obstacles:
        return math.inf
    table = _read_obstacles(obstacles)
    idx = _relevant(table, depth, depth_band_m)
    if idx.size == 0:
        return math.inf
    n0, e0 = float(waypoints[0][0]), float(waypoints[0][1])
    pts = np.array([(float(p[0]) - n0, float(p[1]) - e0) for p in waypoints], dtype=float)
    a = pts[:-1] if len(pts) > 1 else pts
    b = pts[1:] if len(pts) > 1 else pts
    d = _segments_min_dist(a, b, table[idx, 0] - n0, table[idx, 1] - e0) - table[idx, 3][None, :] / 2.0
    return float(d.min())


# ----------------------------------------------------------------------------- grid


@dataclass
class Grid:
    """An occupancy grid in the local frame, one cell border of blocked cells so neighbours need no bounds
    test. Cell (r, c) has its centre at ((r - 1 + i0) * res, (c - 1 + j0) * res); the start is a centre.

    ``state`` per cell: 0 blocked (border, or centre closer than ``required`` to an obstacle), 2 surely free
    (at least required + half a diagonal from every obstacle, so any edge between two such cells is clear),
    1 in between: edges touching it are checked exactly against the obstacles listed in ``near``."""

    res: float
    i0: int
    j0: int
    rows: int
    cols: int
    state: bytearray
    near: dict[int, list[int]]
    discs: Discs
    start: int
    on: list[float] = field(default_factory=list)
    oe: list[float] = field(default_factory=list)
    oreq: list[float] = field(default_factory=list)

    def centre(self, idx: int) -> Vec2:
        r, c = divmod(idx, self.cols)
        return (r - 1 + self.i0) * self.res, (c - 1 + self.j0) * self.res

    def edge_clear(self, a: int, b: int) -> bool:
        """Exact test of the straight edge between two cell centres against the nearby obstacles."""
        ks = set(self.near.get(a, ())) | set(self.near.get(b, ()))
        if not ks:
            return True
        an, ae = self.centre(a)
        bn, be = self.centre(b)
        return all(point_segment_distance(self.on[k], self.oe[k], an, ae, bn, be) >= self.oreq[k] for k in ks)

    def segment_clear(self, an: float, ae: float, bn: float, be: float) -> bool:
        """Exact test of any local segment against every relevant obstacle."""
        return all(
            point_segment_distance(self.on[k], self.oe[k], an, ae, bn, be) >= self.oreq[k] for k in range(len(self.on))
        )


def build_grid(
    start: Vec2, goal: Vec2, depth: float, obstacles: Sequence[Obstacle], params: PathParams
) -> tuple[Grid, Vec2, list[str]]:
    """The grid for one plan, the goal in the local frame and notes (e.g. the start's escape); raises
    _NoPath with the reason when the input or the goal already rules a path out."""
    try:
        values = [float(start[0]), float(start[1]), float(goal[0]), float(goal[1]), float(depth)]
    except (TypeError, ValueError, IndexError) as exc:
        raise _NoPath(f"invalid input: start, goal and depth must be numbers ({exc})") from None
    for name, v in zip(("start north", "start east", "goal north", "goal east", "depth"), values, strict=True):
        if not math.isfinite(v):
            raise _NoPath(f"invalid input: {name} is {v}")
    table = _read_obstacles(obstacles)
    sn, se = float(start[0]), float(start[1])
    gn, ge = float(goal[0]) - sn, float(goal[1]) - se
    res, margin = params.resolution_m, params.margin_m
    idx = _relevant(table, float(depth), params.depth_band_m)
    pad = params.pad_m
    i0 = math.floor((min(0.0, gn) - pad) / res)
    i1 = math.ceil((max(0.0, gn) + pad) / res)
    j0 = math.floor((min(0.0, ge) - pad) / res)
    j1 = math.ceil((max(0.0, ge) + pad) / res)
    buf = res * _SQRT2 / 2.0  # half the longest edge: beyond required + buf, no edge can come too close
    idx = _near_grid(table, idx, sn, se, margin + buf, ((i0 - 1) * res, (i1 + 1) * res, (j0 - 1) * res, (j1 + 1) * res))
    on, oe = table[idx, 0] - sn, table[idx, 1] - se
    radius = table[idx, 3] / 2.0
    required = radius + margin
    notes: list[str] = []

    # the goal must be outside every obstacle and its margin: nothing can be planned there
    dgoal = np.hypot(on - gn, oe - ge)
    for k in np.nonzero(dgoal < required)[0]:  # the only ones either test below can hold for
        where = f"obstacle {int(idx[k])} at ({table[idx[k], 0]:.2f}, {table[idx[k], 1]:.2f})"
        if dgoal[k] < radius[k]:
            raise _NoPath(f"goal is inside {where}")
        if dgoal[k] < required[k] - _EPS:
            raise _NoPath(f"goal is {dgoal[k] - radius[k]:.2f} m from the surface of {where}, inside the "
                          f"{margin:g} m safety margin")  # fmt: skip

    # a start already too close may leave: for that obstacle the path keeps the distance the start has
    dstart = np.hypot(on, oe)
    for k in np.nonzero(dstart < required)[0]:
        required[k] = max(0.0, dstart[k] - _EPS)
        notes.append(f"start is {dstart[k] - radius[k]:.2f} m from the surface of obstacle {int(idx[k])}, "
                     f"inside the margin: leaving it")  # fmt: skip

    rows, cols = i1 - i0 + 3, j1 - j0 + 3
    if rows * cols > params.max_cells:
        raise _NoPath(f"grid of {rows * cols} cells exceeds max_cells={params.max_cells} "
                      f"(start-goal distance {math.hypot(gn, ge):.0f} m at {res:g} m resolution)")  # fmt: skip

    state = np.full((rows, cols), 2, dtype=np.uint8)
    state[0, :] = state[-1, :] = state[:, 0] = state[:, -1] = 0
    ns = (np.arange(rows) - 1 + i0) * res
    es = (np.arange(cols) - 1 + j0) * res
    near: dict[int, list[int]] = {}
    for k in range(idx.size):
        reach = required[k] + buf
        r_lo = max(1, math.floor((on[k] - reach) / res) - i0 + 1)
        r_hi = min(rows - 2, math.ceil((on[k] + reach) / res) - i0 + 1)
        c_lo = max(1, math.floor((oe[k] - reach) / res) - j0 + 1)
        c_hi = min(cols - 2, math.ceil((oe[k] + reach) / res) - j0 + 1)
        if r_lo > r_hi or c_lo > c_hi:
            continue
        d = np.hypot(ns[r_lo : r_hi + 1, None] - on[k], es[None, c_lo : c_hi + 1] - oe[k])
        window = state[r_lo : r_hi + 1, c_lo : c_hi + 1]
        window[d < required[k]] = 0
        band = (d < reach) & (window != 0)
        window[band] = 1
        rr, cc = np.nonzero(band)
        for flat in ((rr + r_lo) * cols + (cc + c_lo)).tolist():
            near.setdefault(flat, []).append(k)

    discs = Discs(n=on, e=oe, radius=radius, required=required, source=[int(i) for i in idx])
    start_idx = (1 - i0) * cols + (1 - j0)
    grid = Grid(res=res, i0=i0, j0=j0, rows=rows, cols=cols, state=bytearray(state.tobytes()), near=near,
                discs=discs, start=start_idx, on=on.tolist(), oe=oe.tolist(), oreq=required.tolist())  # fmt: skip
    return grid, (gn, ge), notes


def _goal_links(grid: Grid, goal: Vec2) -> dict[int, float]:
    """Cells near the goal with a clear straight leg to it, and that leg's length: the search ends on the
    exact goal, not on the centre of its cell."""
    gn, ge = goal
    res = grid.res
    rc = round(gn / res) - grid.i0 + 1
    cc = round(ge / res) - grid.j0 + 1
    links: dict[int, float] = {}
    for r in range(max(1, rc - 2), min(grid.rows - 2, rc + 2) + 1):
        for c in range(max(1, cc - 2), min(grid.cols - 2, cc + 2) + 1):
            idx = r * grid.cols + c
            if grid.state[idx] == 0:
                continue
            n, e = grid.centre(idx)
            dist = math.hypot(n - gn, e - ge)
            if dist <= 1.5 * res and grid.segment_clear(n, e, gn, ge):
                links[idx] = dist
    return links


def search(grid: Grid, goal: Vec2, max_expansions: int) -> tuple[list[Vec2] | None, int, str]:
    """A* over the grid from the start cell to the exact goal, with a binary heap as the open list.

    Entries are (f, h, cell): among equal f the deeper node (smaller h) goes first, then the smaller cell
    index, so the result never depends on anything but the input. The Euclidean heuristic is consistent,
    so a closed cell is never reopened. Returns the local points (start and goal included) or None, the
    number of expanded cells and a reason on failure."""
    links = _goal_links(grid, goal)
    if not links:
        return None, 0, "goal unreachable: no grid cell next to it has a clear straight leg to it"
    gn, ge = goal
    res, cols, state = grid.res, grid.cols, grid.state
    n_cells = grid.rows * cols
    goal_id = n_cells
    hn_row = [(r - 1 + grid.i0) * res - gn for r in range(grid.rows)]
    he_col = [(c - 1 + grid.j0) * res - ge for c in range(cols)]
    diag = res * _SQRT2
    moves = [(dr * cols + dc, dr, dc, diag if dr and dc else res)
             for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]  # fmt: skip
    g = array("d", [math.inf]) * n_cells
    parent = array("q", [-1]) * n_cells
    closed = bytearray(n_cells)
    hypot, push, pop = math.hypot, heapq.heappush, heapq.heappop
    start = grid.start
    g[start] = 0.0
    r0, c0 = divmod(start, cols)
    h0 = hypot(hn_row[r0], he_col[c0])
    heap: list[tuple[float, float, int]] = [(h0, h0, start)]
    goal_g, goal_parent = math.inf, -1
    expanded = 0
    edge_clear = grid.edge_clear
    while heap:
        _, _, cur = pop(heap)
        if cur == goal_id:
            cells = [goal_parent]
            while parent[cells[-1]] != -1:
                cells.append(parent[cells[-1]])
            pts = [grid.centre(i) for i in reversed(cells)]
            pts.append((gn, ge))
            return pts, expanded, ""
        if closed[cur]:
            continue
        closed[cur] = 1
        expanded += 1
        if expanded > max_expansions:
            return None, expanded - 1, f"expansion limit reached: {max_expansions} cells expanded before the goal"
        gc = g[cur]
        leg = links.get(cur)
        if leg is not None and gc + leg < goal_g:
            goal_g, goal_parent = gc + leg, cur
            push(heap, (goal_g, 0.0, goal_id))
        r, c = divmod(cur, cols)
        cur_free = state[cur] == 2
        for off, dr, dc, cost in moves:
            nb = cur + off
            s = state[nb]
            if s == 0 or closed[nb]:
                continue
            ng = gc + cost
            if ng >= g[nb]:
                continue
            if (s != 2 or not cur_free) and not edge_clear(cur, nb):
                continue
            g[nb] = ng
            parent[nb] = cur
            h = hypot(hn_row[r + dr], he_col[c + dc])
            push(heap, (ng + h, h, nb))
    return None, expanded, "no path: the goal is cut off from the start by obstacles and their margins within the grid"


# ----------------------------------------------------------------------------- post-processing


def _violations(pts: np.ndarray, discs: Discs) -> np.ndarray:
    """Indices i of the segments pts[i]-pts[i+1] that come closer than required to an obstacle."""
    if discs.n.size == 0 or len(pts) < 2:
        return np.zeros(0, dtype=int)
    d = _segments_min_dist(pts[:-1], pts[1:], discs.n, discs.e)
    return np.nonzero((d < discs.required[None, :] - _EPS).any(axis=1))[0]


def smooth(raw: np.ndarray, window: int) -> np.ndarray:
    """Eq. (2) moving average over ``window`` points, endpoints pinned; near the ends the window shrinks
    symmetrically so it stays centred (an off-centre window would pull the path sideways)."""
    n = len(raw)
    if window <= 1 or n < 3:
        return raw.copy()
    csum = np.vstack([np.zeros((1, 2)), np.cumsum(raw, axis=0)])
    i = np.arange(n)
    half = np.minimum(np.minimum(i, n - 1 - i), window // 2)
    return (csum[i + half + 1] - csum[i - half]) / (2 * half + 1)[:, None]


def keep_clear(path: np.ndarray, raw: np.ndarray, discs: Discs) -> tuple[np.ndarray, int]:
    """Where a smoothed segment breaks the margin, put its two points back on the grid path, until none
    does. Grid-path segments are clear by construction, so this ends; returns the path and the number
    of points put back."""
    path = path.copy()
    reverted = np.zeros(len(path), dtype=bool)
    while True:
        bad = _violations(path, discs)
        if bad.size == 0 or (reverted[bad].all() and reverted[bad + 1].all()):
            return path, int(reverted.sum())  # the second case is left to postprocess's final check
        for i in bad.tolist():
            path[i], path[i + 1] = raw[i], raw[i + 1]
            reverted[i] = reverted[i + 1] = True


def prune(path: np.ndarray, discs: Discs, tol: float) -> np.ndarray:
    """Drop the waypoints that lie within ``tol`` of the chord joining their kept neighbours, provided the
    chord itself keeps the margin (so pruning never makes a path unsafe)."""
    n = len(path)
    if n <= 2:
        return path.copy()
    keep = [0]
    anchor = 0
    j = 2
    while j < n:
        a, b = path[anchor], path[j]
        mid = path[anchor + 1 : j]
        chord = b - a
        length = math.hypot(chord[0], chord[1])
        if length > 0.0:
            dev = np.abs(chord[0] * (mid[:, 1] - a[1]) - chord[1] * (mid[:, 0] - a[0])) / length
        else:
            dev = np.hypot(mid[:, 0] - a[0], mid[:, 1] - a[1])
        ok = bool((dev <= tol + _EPS).all()) and _violations(np.vstack([a, b]), discs).size == 0
        if not ok:
            anchor = j - 1
            keep.append(anchor)
        j += 1
    keep.append(n - 1)
    return path[keep]


def densify(path: np.ndarray, max_spacing: float) -> np.ndarray:
    """Split every leg longer than ``max_spacing`` evenly, so no leg exceeds it."""
    out = [path[0]]
    for a, b in itertools.pairwise(path):
        parts = max(1, math.ceil(math.hypot(*(b - a)) / max_spacing - 1e-12))
        for k in range(1, parts + 1):
            out.append(a + (b - a) * (k / parts))
    return np.array(out)


def postprocess(raw: list[Vec2], discs: Discs, params: PathParams) -> tuple[np.ndarray, str]:
    """Paper order made safe: smooth the dense grid path (smoothing a pruned, sparse path would cut corners
    by metres), put back points where smoothing broke the margin, drop collinear points, cap the spacing.
    Returns the local path (start first) and a description."""
    raw_a = np.array(raw, dtype=float)
    step = np.hypot(*np.diff(raw_a, axis=0).T)
    raw_a = raw_a[np.concatenate([[True], step > _EPS])]  # the goal may sit on its cell's centre
    raw_a[-1] = raw[-1]
    path, reverted = keep_clear(smooth(raw_a, params.smooth_window), raw_a, discs)
    path = densify(prune(path, discs, params.collinear_tol_m), params.max_spacing_m)
    how = f"smoothed over {params.smooth_window} points"
    if reverted:
        how += f", {reverted} points kept on the grid path to hold the margin"
    if _violations(path, discs).size:  # cannot happen by construction; the grid path is the safe fallback
        path = densify(prune(raw_a, discs, 0.0), params.max_spacing_m)
        how = "unsmoothed grid path (smoothed path failed the final clearance check)"
    return path, how


# ----------------------------------------------------------------------------- entry point


def plan_path(
    start: Vec2,
    goal: Vec2,
    depth: float,
    obstacles: Sequence[Obstacle],
    params: PathParams = PathParams(),  # frozen, so a shared default is safe
) -> PathResult:
    """Plan a horizontal path at ``depth`` from start to goal around the relevant obstacles.

    Never raises on data: bad input, an unreachable goal or an exhausted budget is ok=False with the reason."""
    try:
        grid, goal_local, notes = build_grid(start, goal, depth, obstacles, params)
    except _NoPath as exc:
        return PathResult(ok=False, waypoints=[], reason=str(exc), expanded=0, length_m=0.0)
    sn, se = float(start[0]), float(start[1])
    if math.hypot(*goal_local) <= _EPS:
        return PathResult(ok=True, waypoints=[(float(goal[0]), float(goal[1]))], reason="already at the goal",
                          expanded=0, length_m=0.0)  # fmt: skip
    raw, expanded, why = search(grid, goal_local, params.max_expansions)
    if raw is None:
        return PathResult(ok=False, waypoints=[], reason=why, expanded=expanded, length_m=0.0)
    path, how = postprocess(raw, grid.discs, params)
    length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    waypoints = [(sn + float(p[0]), se + float(p[1])) for p in path[1:]]
    waypoints[-1] = (float(goal[0]), float(goal[1]))  # exact, not start + (goal - start)
    reason = "; ".join([f"path found: {len(waypoints)} waypoints, {how}", *notes])
    return PathResult(ok=True, waypoints=waypoints, reason=reason, expanded=expanded, length_m=length)
