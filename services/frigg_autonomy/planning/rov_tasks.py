"""The ROV planning tasks as PDDL text: the global-navigation problem built from positions by the thesis's
algorithms 5-8 (section 5.2.1), the local-operation problem from the requested operations and the battery,
and the way back from a global plan to waypoints. Pure Python, so it runs anywhere the planner runs.

The 1 m rule: a location less than ``SAME_PLACE_M`` from another one gets the other's symbol, so the planner
never plans a Transit or Descent between two points the controller already treats as one."""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol

if TYPE_CHECKING:
    from common.scenario import Scenario

DOMAINS_DIR = Path(__file__).resolve().parent / "domains"
GLOBAL_DOMAIN = DOMAINS_DIR / "global_navigation.pddl"
LOCAL_DOMAIN = DOMAINS_DIR / "local_operation.pddl"
DEVICE_DOMAIN = DOMAINS_DIR / "device_replacement.pddl"
#: The shipped problems: thesis table 7.1, its start-at-depth variant, the local operation with enough and
#: with low battery, and the device replacement of table 7.3.
GLOBAL_TABLE_7_1 = DOMAINS_DIR / "global_navigation_table_7_1.pddl"
GLOBAL_AT_DEPTH = DOMAINS_DIR / "global_navigation_at_depth.pddl"
LOCAL_NORMAL = DOMAINS_DIR / "local_operation_normal.pddl"
LOCAL_LOW_BATTERY = DOMAINS_DIR / "local_operation_low_battery.pddl"
DEVICE_TABLE_7_3 = DOMAINS_DIR / "device_replacement_table_7_3.pddl"

#: Algorithms 5-8: closer than this (strictly), two locations are the same symbol.
SAME_PLACE_M = 1.0

Vec3 = tuple[float, float, float]
"""north, east, depth in metres (UTM and depth, as in the scenario files)."""


@dataclass(frozen=True)
class GlobalSymbols:
    """What algorithms 5-8 made of three positions: each location's horizontal and vertical symbol, and
    the point each symbol stands for (the first location that defined it), for mapping a plan back."""

    rov_h: str
    rov_v: str
    target_h: str
    target_v: str
    goal_h: str
    goal_v: str
    horizontal: dict[str, tuple[float, float]]
    depth: dict[str, float]


def _hdist(a: Vec3, b: Vec3) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def global_symbols(start: Vec3, target: Vec3, end: Vec3) -> GlobalSymbols:
    """Algorithms 5-8. Horizontally the goal is compared with the start first and then with the target
    (algorithm 6); vertically the target's depth V2 is the reference, so the goal is compared with it
    first and then with the start (algorithm 8 as printed repeats algorithm 7's test in its first branch;
    this is the reading that assigns the goal in every branch)."""
    target_h = "h1" if _hdist(start, target) < SAME_PLACE_M else "h2"
    if _hdist(start, end) < SAME_PLACE_M:
        goal_h = "h1"
    elif _hdist(end, target) < SAME_PLACE_M:
        goal_h = target_h
    else:
        goal_h = "h3"
    rov_v = "v2" if abs(start[2] - target[2]) < SAME_PLACE_M else "v1"
    if abs(end[2] - target[2]) < SAME_PLACE_M:
        goal_v = "v2"
    elif abs(end[2] - start[2]) < SAME_PLACE_M:
        goal_v = rov_v
    else:
        goal_v = "v3"
    horizontal: dict[str, tuple[float, float]] = {}
    for sym, p in (("h1", start), (target_h, target), (goal_h, end)):
        horizontal.setdefault(sym, (p[0], p[1]))
    depth: dict[str, float] = {}
    for sym, p in (("v2", target), (rov_v, start), (goal_v, end)):
        depth.setdefault(sym, p[2])
    return GlobalSymbols("h1", rov_v, target_h, "v2", goal_h, goal_v, dict(sorted(horizontal.items())), depth)


def _routes(symbols: GlobalSymbols, operation_done: bool) -> list[str]:
    """The legs the mission may fly (see global_navigation.pddl): to the target and on to the end, or
    straight to the end once the operation is done; vertical legs go through the target's depth, where
    Transit and Operation happen, unless nothing is left but the last vertical move."""
    s = symbols
    hlegs = [(s.rov_h, s.goal_h)] if operation_done else [(s.rov_h, s.target_h), (s.target_h, s.goal_h)]
    if operation_done and s.rov_h == s.goal_h:
        vlegs = [(s.rov_v, s.goal_v)]
    else:
        vlegs = [(s.rov_v, s.target_v), (s.target_v, s.goal_v)]
    out = [f"(hroute {a} {b})" for a, b in hlegs if a != b]
    out += [f"(vroute {a} {b})" for a, b in vlegs if a != b]
    return list(dict.fromkeys(out))


def global_navigation_problem(
    start: Vec3,
    target: Vec3,
    end: Vec3,
    started: bool = False,
    operation_done: bool = False,
    name: str = "global-navigation",
) -> str:
    """The PDDL problem for global_navigation.pddl: thesis section 7.1.1's initial state and goals with
    the symbols of algorithms 5-8. ``started`` and ``operation_done`` let a replan start mid-mission."""
    s = global_symbols(start, target, end)
    hs = " ".join(sorted({s.rov_h, s.target_h, s.goal_h}))
    vs = " ".join(sorted({s.rov_v, s.target_v, s.goal_v}))
    init = [
        f"(hloc rov {s.rov_h})",
        f"(vloc rov {s.rov_v})",
        f"(hloc target {s.target_h})",
        f"(vloc target {s.target_v})",
        "(started rov)" if started else "(not-started rov)",
        "(finished target)" if operation_done else "(not-finished target)",
        *_routes(s, operation_done),
    ]
    goal = [f"(hloc rov {s.goal_h})", f"(vloc rov {s.goal_v})", "(started rov)", "(finished target)"]
    return (
        f"(define (problem {name})\n"
        "  (:domain rov-global-navigation)\n"
        f"  (:objects rov - vehicle target - site {hs} - hpos {vs} - vpos)\n"
        f"  (:init {' '.join(init)})\n"
        f"  (:goal (and {' '.join(goal)})))\n"
    )


class _Point(Protocol):
    north: float
    east: float
    depth: float


def _point(p: _Point) -> Vec3:
    return (float(p.north), float(p.east), float(p.depth))


def global_problem_from_scenario(scenario: Scenario, started: bool = False, operation_done: bool = False) -> str:
    """The global-navigation problem of a scenario: from vehicle.start via mission.operation_site to
    mission.end."""
    return global_navigation_problem(
        _point(scenario.vehicle.start),
        _point(scenario.mission.operation_site),
        _point(scenario.mission.end),
        started=started,
        operation_done=operation_done,
        name=f"global-{_pddl_name(scenario.name)}",
    )


def _pddl_name(text: str) -> str:
    """A PDDL name from free text: letters, digits, '-' and '_', starting with a letter."""
    s = re.sub(r"[^a-z0-9_-]+", "-", text.lower()).strip("-_") or "x"
    return s if s[0].isalpha() else f"x-{s}"


_NAME = re.compile(r"^[a-z][a-z0-9_-]*$")
OperationKind = Literal["mapping", "sampling"]
_GOAL = {"mapping": ("area", "mapped"), "sampling": ("sample-site", "sampled")}


def local_operation_problem(
    requested: Sequence[tuple[OperationKind, str]],
    battery_low: bool = False,
    done: Iterable[str] = (),
    dock: str = "dock1",
    name: str = "local-operation",
) -> str:
    """The PDDL problem for local_operation.pddl (thesis section 5.2.2): ``requested`` operations as
    (kind, name) pairs, the battery state from the power system, and the names already ``done`` so a
    replan after Charging resumes with what is left. Charging is never a goal; a low battery makes it
    the first step."""
    names = [n for _, n in requested]
    bad = [n for n in [*names, dock] if not _NAME.match(n)]
    if bad:
        raise ValueError(f"not PDDL names (lower case, start with a letter): {bad}")
    if len(set(names)) != len(names) or dock in names:
        raise ValueError(f"operation and dock names must be unique: {[*names, dock]}")
    unknown_kind = [k for k, _ in requested if k not in _GOAL]
    if unknown_kind:
        raise ValueError(f"unknown operation kinds {unknown_kind}; known: {sorted(_GOAL)}")
    done_set = set(done)
    if not done_set <= set(names):
        raise ValueError(f"done names that were not requested: {sorted(done_set - set(names))}")
    objects = ["rov - vehicle"] + [f"{n} - {_GOAL[k][0]}" for k, n in requested] + [f"{dock} - dock"]
    init = ["(battery-low rov)" if battery_low else "(battery-enough rov)"]
    init += [f"({_GOAL[k][1]} {n})" for k, n in requested if n in done_set]
    goal = [f"({_GOAL[k][1]} {n})" for k, n in requested]
    return (
        f"(define (problem {name})\n"
        "  (:domain rov-local-operation)\n"
        f"  (:objects {' '.join(objects)})\n"
        f"  (:init {' '.join(init)})\n"
        f"  (:goal (and {' '.join(goal)})))\n"
    )


@dataclass(frozen=True)
class PlanStep:
    """One global-navigation action and the point the vehicle should be at when it is done."""

    action: str
    args: tuple[str, ...]
    waypoint: Vec3


def parse_step(step: str) -> tuple[str, tuple[str, ...]]:
    """'(transit rov h1 h2 v2 target)' or 'transit rov h1 h2 v2 target' -> ('transit', ('rov', ...))."""
    parts = step.strip().strip("()").lower().split()
    if not parts:
        raise ValueError(f"empty plan step: {step!r}")
    return parts[0], tuple(parts[1:])


def plan_waypoints(plan: Iterable[str], symbols: GlobalSymbols) -> list[PlanStep]:
    """Map a global-navigation plan back to positions: Descent changes the depth to its target symbol's,
    Transit the north/east, Launch and Operation stay where the vehicle is. Each symbol stands for the
    location that defined it (h1 the start, h2 the target, h3 the end; v2 the target's depth, v1 the
    start's, v3 the end's), so a symbol the 1 m rule merged stands for the other location."""
    n, e = symbols.horizontal[symbols.rov_h]
    d = symbols.depth[symbols.rov_v]
    out: list[PlanStep] = []
    for raw in plan:
        action, args = parse_step(raw)
        if action == "descent":
            d = symbols.depth[args[2]]
        elif action == "transit":
            n, e = symbols.horizontal[args[2]]
        elif action not in ("launch", "operation"):
            raise ValueError(f"not a global-navigation action: {raw!r}")
        out.append(PlanStep(action, args, (n, e, d)))
    return out
