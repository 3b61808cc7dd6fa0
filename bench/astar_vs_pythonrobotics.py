"""Our A* path planner against PythonRobotics' grid A* on the same grids, side by side in one run.

Baseline: a RE-IMPLEMENTATION, written for this bench, of the algorithm and data structures of
PythonRobotics' ``PathPlanning/AStar/a_star.py`` (``AStarPlanner``, A. Sakai and N. Kanargias, MIT
licence). It is not the original file (this machine has no network): it keeps what makes that planner
what it is - node objects in dict open and closed sets keyed by grid index, ``min()`` over the whole open
set each iteration, an obstacle map of lists of booleans built by testing every cell against every
obstacle point, bounds taken from the obstacle points, the 8-move motion model with costs 1 and sqrt 2,
the robot radius as the only inflation - and drops its plotting and prints.

Same grid on both sides: the local frame of our planner (origin at the start), the same resolution, the
same start and goal cells, the margin as the baseline's robot radius. The baseline knows only points, so
each circular obstacle becomes points filling its disc (spacing <= resolution) and the grid bounds become a
wall of points, as PythonRobotics' own examples draw them; its blocked region is then "within margin of the
obstacle", ours is too (ours also tests diagonal edges exactly, the baseline only cell centres).

Times: "search" is the A* loop alone (ours: ``search``; baseline: ``planning``), "total" is everything
from obstacles to a path (ours: ``plan_path`` with smoothing and pruning; baseline: constructor + planning).
Ratios are baseline time / our time (target in issue 6: >= 10x). Timings on a shared machine are noisy.

    python bench/astar_vs_pythonrobotics.py [--repeat N] [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.frigg_autonomy.pathplan import PathParams, build_grid, plan_path, search  # noqa: E402

T = TypeVar("T")


@dataclass(frozen=True)
class Obs:
    north: float
    east: float
    depth: float
    diameter: float


# ----------------------------------------------------------------------------- the baseline (re-implemented)


class BaselineAStar:
    """Re-implementation of PythonRobotics AStarPlanner (see the module docstring); x is north, y east."""

    class Node:
        """A search node as the original keeps it: grid indices, cost so far, the parent's grid key."""

        def __init__(self, x: int, y: int, cost: float, parent_index: int) -> None:
            self.x = x
            self.y = y
            self.cost = cost
            self.parent_index = parent_index

    def __init__(self, ox: list[float], oy: list[float], resolution: float, rr: float) -> None:
        self.resolution = resolution
        self.rr = rr
        d = math.sqrt(2)
        self.motion = [
            (1, 0, 1.0),
            (0, 1, 1.0),
            (-1, 0, 1.0),
            (0, -1, 1.0),
            (-1, -1, d),
            (-1, 1, d),
            (1, -1, d),
            (1, 1, d),
        ]
        self._build_obstacle_map(ox, oy)

    def _build_obstacle_map(self, ox: list[float], oy: list[float]) -> None:
        """Bounds from the points (rounded to whole metres as the original does), then every cell tested
        against every point until one is within the robot radius."""
        self.min_x, self.min_y = round(min(ox)), round(min(oy))
        self.max_x, self.max_y = round(max(ox)), round(max(oy))
        self.x_width = round((self.max_x - self.min_x) / self.resolution)
        self.y_width = round((self.max_y - self.min_y) / self.resolution)
        self.obstacle_map = [[False] * self.y_width for _ in range(self.x_width)]
        points = list(zip(ox, oy, strict=True))
        for ix in range(self.x_width):
            x = self.position(ix, self.min_x)
            column = self.obstacle_map[ix]
            for iy in range(self.y_width):
                y = self.position(iy, self.min_y)
                for px, py in points:
                    if math.hypot(px - x, py - y) <= self.rr:
                        column[iy] = True
                        break

    def position(self, index: int, min_position: float) -> float:
        return index * self.resolution + min_position

    def index(self, position: float, min_position: float) -> int:
        return round((position - min_position) / self.resolution)

    def key(self, node: BaselineAStar.Node) -> int:
        return node.y * self.x_width + node.x

    def heuristic(self, a: BaselineAStar.Node, b: BaselineAStar.Node) -> float:
        return math.hypot(a.x - b.x, a.y - b.y)

    def valid(self, node: BaselineAStar.Node) -> bool:
        px, py = self.position(node.x, self.min_x), self.position(node.y, self.min_y)
        if px < self.min_x or py < self.min_y or px >= self.max_x or py >= self.max_y:
            return False
        return not self.obstacle_map[node.x][node.y]

    def planning(self, sx: float, sy: float, gx: float, gy: float) -> tuple[list[float], list[float], int]:
        """The original's loop: pick the open node of least cost + heuristic by scanning the open dict,
        stop when it is the goal, move it to the closed dict, relax its eight neighbours. Returns the path
        (goal first, as the original) and, for this bench, the number of closed nodes."""
        start = self.Node(self.index(sx, self.min_x), self.index(sy, self.min_y), 0.0, -1)
        goal = self.Node(self.index(gx, self.min_x), self.index(gy, self.min_y), 0.0, -1)
        open_set: dict[int, BaselineAStar.Node] = {self.key(start): start}
        closed_set: dict[int, BaselineAStar.Node] = {}
        while open_set:
            c_id = min(open_set, key=lambda k: open_set[k].cost + self.heuristic(goal, open_set[k]))
            current = open_set[c_id]
            if current.x == goal.x and current.y == goal.y:
                goal.parent_index, goal.cost = current.parent_index, current.cost
                break
            del open_set[c_id]
            closed_set[c_id] = current
            for dx, dy, step in self.motion:
                node = self.Node(current.x + dx, current.y + dy, current.cost + step, c_id)
                n_id = self.key(node)
                if not self.valid(node) or n_id in closed_set:
                    continue
                if n_id not in open_set or open_set[n_id].cost > node.cost:
                    open_set[n_id] = node
        else:
            return [], [], len(closed_set)
        rx, ry = [self.position(goal.x, self.min_x)], [self.position(goal.y, self.min_y)]
        parent = goal.parent_index
        while parent != -1:
            n = closed_set[parent]
            rx.append(self.position(n.x, self.min_x))
            ry.append(self.position(n.y, self.min_y))
            parent = n.parent_index
        return rx, ry, len(closed_set)


def baseline_points(obstacles: list[Obs], origin: tuple[float, float], bounds: tuple[float, float, float, float],
                    res: float) -> tuple[list[float], list[float]]:  # fmt: skip
    """Obstacle discs filled with points (rings at most ``res`` apart, points at most ``res`` apart on each)
    and a wall of points on the grid bounds, all in the local frame; points beyond the bounds are left out
    so they do not widen the baseline's grid (its bounds come from the points)."""
    n_lo, n_hi, e_lo, e_hi = bounds
    ox: list[float] = []
    oy: list[float] = []

    def add(n: float, e: float) -> None:
        if n_lo <= n <= n_hi and e_lo <= e <= e_hi:
            ox.append(n)
            oy.append(e)

    for ob in obstacles:
        cn, ce, r = ob.north - origin[0], ob.east - origin[1], ob.diameter / 2.0
        add(cn, ce)
        rings = max(1, math.ceil(r / res))
        for k in range(1, rings + 1):
            rk = r * k / rings
            m = max(6, math.ceil(2 * math.pi * rk / res))
            for a in np.linspace(0.0, 2 * math.pi, m, endpoint=False):
                add(cn + rk * math.cos(a), ce + rk * math.sin(a))
    for n in np.arange(n_lo, n_hi + res / 2, res):
        ox += [float(n), float(n)]
        oy += [e_lo, e_hi]
    for e in np.arange(e_lo, e_hi + res / 2, res):
        ox += [n_lo, n_hi]
        oy += [float(e), float(e)]
    return ox, oy


# ----------------------------------------------------------------------------- cases


@dataclass(frozen=True)
class Case:
    name: str
    start: tuple[float, float]
    goal: tuple[float, float]
    depth: float
    obstacles: list[Obs]
    params: PathParams


def cases(quick: bool) -> list[Case]:
    table_7_9 = [Obs(7036900, 570144, 15, 2), Obs(7036907, 570120, 15, 1), Obs(7036900, 570114, 15, 1),
                 Obs(7036893, 570105, 15, 2)]  # fmt: skip
    table_iv = [Obs(7036900, 570144, 15, 2), Obs(7036907, 570122, 16, 1), Obs(7036900, 570112, 15, 1),
                Obs(7036893, 570105, 15, 2)]  # fmt: skip
    out = [
        # Sampling after mapping (paper table III waypoint 06) to the thesis sampling centre
        Case("thesis table 7.9 sampling", (7036887.0, 570133.0), (7036920.0, 570112.0), 15.0, table_7_9, PathParams()),
        Case("paper table IV sampling", (7036887.0, 570133.0), (7036920.0, 570112.0), 15.0, table_iv, PathParams()),
    ]
    wall = [Obs(20.0, float(e), 15.0, 2.0) for e in range(-12, 13, 2)]
    out.append(Case("wall of 13, detour", (0.0, 0.0), (40.0, 0.0), 15.0, wall, PathParams(pad_m=18.0)))
    if not quick:
        rng = np.random.default_rng(7)
        field = [Obs(float(rng.uniform(5, 55)), float(rng.uniform(-25, 25)), 15.0, float(rng.uniform(0.5, 3.0)))
                 for _ in range(30)]  # fmt: skip
        out.append(Case("random field, 30 obstacles", (0.0, 0.0), (60.0, 5.0), 15.0, field, PathParams()))
    return out


# ----------------------------------------------------------------------------- timing


def best(fn: Callable[[], T], repeat: int) -> tuple[float, T]:
    """Shortest wall time of ``repeat`` calls (the least disturbed by other load) and the last result."""
    t0 = time.perf_counter()
    out = fn()
    times = [time.perf_counter() - t0]
    for _ in range(repeat - 1):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def run_case(case: Case, repeat: int, base_repeat: int) -> dict[str, Any]:
    p = case.params
    grid, goal_local, _ = build_grid(case.start, case.goal, case.depth, case.obstacles, p)
    # our grid's real cells span these local bounds; the baseline's walls sit on them
    n_lo = grid.i0 * p.resolution_m
    n_hi = (grid.i0 + grid.rows - 3) * p.resolution_m
    e_lo = grid.j0 * p.resolution_m
    e_hi = (grid.j0 + grid.cols - 3) * p.resolution_m
    relevant = [case.obstacles[i] for i in grid.discs.source]
    ox, oy = baseline_points(relevant, case.start, (n_lo, n_hi, e_lo, e_hi), p.resolution_m)

    t_ours_total, res = best(lambda: plan_path(case.start, case.goal, case.depth, case.obstacles, p), repeat)
    t_ours_grid, _ = best(lambda: build_grid(case.start, case.goal, case.depth, case.obstacles, p), repeat)
    t_ours_search, found = best(lambda: search(grid, goal_local, p.max_expansions), repeat)
    raw, ours_expanded, _ = found

    t_base_map, planner = best(lambda: BaselineAStar(ox, oy, p.resolution_m, p.margin_m), base_repeat)
    t_base_search, (rx, ry, base_expanded) = best(lambda: planner.planning(0.0, 0.0, *goal_local), base_repeat)

    ours_len = sum(math.dist(a, b) for a, b in itertools.pairwise(raw)) if raw else math.nan
    base_len = sum(math.hypot(rx[i + 1] - rx[i], ry[i + 1] - ry[i]) for i in range(len(rx) - 1)) if rx else math.nan
    return {
        "case": case.name,
        "cells_ours": (grid.rows - 2) * (grid.cols - 2),
        "cells_base": planner.x_width * planner.y_width,
        "points_base": len(ox),
        "ok": f"{res.ok}/{bool(rx)}",
        "exp_ours": ours_expanded,
        "exp_base": base_expanded,
        "len_ours": ours_len,
        "len_base": base_len,
        "ours_search": t_ours_search,
        "base_search": t_base_search,
        "ours_total": t_ours_total,
        "base_total": t_base_map + t_base_search,
        "ours_grid": t_ours_grid,
        "base_map": t_base_map,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=20, help="runs of ours per case (best reported)")
    ap.add_argument("--base-repeat", type=int, default=3, help="runs of the baseline per case")
    ap.add_argument("--quick", action="store_true", help="leave out the largest case")
    args = ap.parse_args()
    print("baseline = a re-implementation of PythonRobotics PathPlanning/AStar/a_star.py, not the original file")
    print(f"python {sys.version.split()[0]}; best of {args.repeat} (ours) / {args.base_repeat} (baseline) runs")
    head = (f"{'case':28} {'cells':>6} {'exp ours/base':>14} {'grid len ours/base m':>21} "
            f"{'search ms ours/base':>21} {'x':>6} {'total ms ours/base':>22} {'x':>6}")  # fmt: skip
    print(head)
    ratios_search, ratios_total = [], []
    for case in cases(args.quick):
        r = run_case(case, args.repeat, args.base_repeat)
        xs = r["base_search"] / r["ours_search"]
        xt = r["base_total"] / r["ours_total"]
        ratios_search.append(xs)
        ratios_total.append(xt)
        print(f"{r['case']:28} {r['cells_ours']:>6} {r['exp_ours']:>6}/{r['exp_base']:<7} "
              f"{r['len_ours']:>10.1f}/{r['len_base']:<10.1f} "
              f"{1e3 * r['ours_search']:>9.2f}/{1e3 * r['base_search']:<11.1f} {xs:>6.1f} "
              f"{1e3 * r['ours_total']:>9.2f}/{1e3 * r['base_total']:<12.1f} {xt:>6.1f}")  # fmt: skip
        print(f"{'':28} found ours/base {r['ok']}; baseline grid {r['cells_base']} cells from {r['points_base']} "
              f"points, its map took {1e3 * r['base_map']:.0f} ms; our grid {1e3 * r['ours_grid']:.2f} ms")  # fmt: skip
    print(f"speed-up (baseline/ours): search min {min(ratios_search):.1f}x median "
          f"{statistics.median(ratios_search):.1f}x; total min {min(ratios_total):.1f}x median "
          f"{statistics.median(ratios_total):.1f}x (target >= 10x)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
