"""A scenario's ``expect:`` block: what must hold at the end of a run, checked against the run summary.

Each expectation is a named check in :data:`CHECKS` (a registry: add a field to :class:`Expectations` and
a function with ``@check("name")``). A number is expected exactly (``collisions: 0``) or through
comparisons (``min_clearance_m: {gt: 0.5}``; several in one mapping all apply). Pure: no zenoh, no I/O.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

EndStateName = Literal["completed", "manual_control", "failed", "timed_out"]
OPS: dict[str, Callable[[float, float], bool]] = {
    "le": lambda x, y: x <= y,
    "lt": lambda x, y: x < y,
    "ge": lambda x, y: x >= y,
    "gt": lambda x, y: x > y,
    "eq": lambda x, y: x == y,
}


class Compare(BaseModel):
    """A number's expectation: a bare number means ``{eq: number}``; given comparisons must all hold."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    le: float | None = None
    lt: float | None = None
    ge: float | None = None
    gt: float | None = None
    eq: float | None = None

    @model_validator(mode="before")
    @classmethod
    def _bare_number(cls, v: Any) -> Any:
        if isinstance(v, bool):
            raise ValueError("expected a number or a mapping of le/lt/ge/gt/eq, got a boolean")
        if isinstance(v, int | float):
            return {"eq": v}
        return v

    @model_validator(mode="after")
    def _not_empty(self) -> Compare:
        if not self.ops():
            raise ValueError("give at least one of le, lt, ge, gt, eq")
        return self

    def ops(self) -> dict[str, float]:
        return {k: v for k in OPS if (v := getattr(self, k)) is not None}

    def holds(self, x: object) -> bool:
        if isinstance(x, bool) or not isinstance(x, int | float):
            return False
        return all(OPS[k](float(x), v) for k, v in self.ops().items())

    def shown(self) -> float | int | dict[str, float | int]:
        """As written in the scenario: a bare number for a lone ``eq``; whole numbers as integers."""
        ops: dict[str, float | int] = {k: int(v) if v.is_integer() else v for k, v in self.ops().items()}
        return ops["eq"] if list(ops) == ["eq"] else ops


class NearPoint(BaseModel):
    """A place the run must end near: ``north``, ``east``, ``depth`` and the allowed distance ``within_m``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    north: float
    east: float
    depth: float
    within_m: float = Field(gt=0.0)

    def shown(self) -> dict[str, float | int]:
        return {k: int(v) if float(v).is_integer() else v for k, v in self.model_dump().items()}


class Expectations(BaseModel):
    """The ``expect:`` block. Unknown names are kept here (extra="allow") so :func:`problems` can report
    each at its own YAML line; a scenario that has any does not load."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    completed: bool | None = Field(None, description="the mission completed (summary `completed`)")
    end_state: EndStateName | None = Field(None, description="Frigg's end state")
    obstacles_detected: list[int] | None = Field(None, description="each of these ids was reported by the feed")
    obstacles_not_detected: list[int] | None = Field(None, description="none of these ids was reported")
    collisions: Compare | None = Field(None, description="number of collisions")
    min_clearance_m: Compare | None = Field(None, description="closest approach to any obstacle's surface, m")
    final_position_error_m: Compare | None = Field(
        None, description="distance from the goal in force at the end (mission.end or the last goal change), m"
    )
    actions_include: list[str] | None = Field(None, description="these actions started, in this order")
    replans_include: list[str] | None = Field(None, description="replans with these reasons happened")
    max_speed_mps: Compare | None = Field(None, description="highest speed over ground, m/s")
    final_position_near: NearPoint | None = Field(
        None, description="the true final position is within within_m of this point (e.g. where a backtrack ends)"
    )
    faults_detected: list[str] | None = Field(
        None, description="each of these alarm codes (or code/subject, e.g. peer_lost/njord) was raised at least once"
    )
    max_position_excursion_m: Compare | None = Field(
        None,
        description="the vehicle's largest distance from where it was when the first scripted fault was applied, "
        "until that fault's alarms cleared (at most 30 s of sim time), m (summary fault_excursion_m)",
    )
    no_faults: bool | None = Field(None, description="true: no service raised any alarm; false: at least one did")
    events_include: list[str] | None = Field(
        None, description="events of these kinds (or source/kind, e.g. frigg/resumed) were published"
    )
    actions_finished: dict[str, int] | None = Field(
        None, description="each named action finished (not failed) exactly this many times, e.g. {Mapping: 1}"
    )


Check = Callable[[Any, dict[str, Any]], tuple[Any, bool]]
#: name -> check(expected, summary) -> (actual, passed)
CHECKS: dict[str, Check] = {}


def check(name: str) -> Callable[[Check], Check]:
    def register(f: Check) -> Check:
        CHECKS[name] = f
        return f

    return register


def is_subsequence(want: Sequence[str], seq: Iterable[str]) -> bool:
    """``want`` appears in ``seq`` in order, not necessarily contiguously."""
    it = iter(seq)
    return all(any(x == w for x in it) for w in want)


def _number(field: str) -> Check:
    def f(expected: Compare, summary: dict[str, Any]) -> tuple[Any, bool]:
        actual = summary.get(field)
        return actual, expected.holds(actual)

    return f


for _name in ("collisions", "min_clearance_m", "final_position_error_m", "max_speed_mps"):
    check(_name)(_number(_name))


@check("completed")
def _completed(expected: bool, s: dict[str, Any]) -> tuple[Any, bool]:
    return s.get("completed"), s.get("completed") is expected


@check("end_state")
def _end_state(expected: str, s: dict[str, Any]) -> tuple[Any, bool]:
    return s.get("end_state"), s.get("end_state") == expected


@check("obstacles_detected")
def _detected(expected: list[int], s: dict[str, Any]) -> tuple[Any, bool]:
    got = list(s.get("obstacles_detected") or [])
    return got, set(expected) <= set(got)


@check("obstacles_not_detected")
def _not_detected(expected: list[int], s: dict[str, Any]) -> tuple[Any, bool]:
    got = list(s.get("obstacles_detected") or [])
    return got, not set(expected) & set(got)


@check("actions_include")
def _actions(expected: list[str], s: dict[str, Any]) -> tuple[Any, bool]:
    got = [str(a.get("name")) for a in s.get("actions") or []]
    return got, is_subsequence(expected, got)


@check("replans_include")
def _replans(expected: list[str], s: dict[str, Any]) -> tuple[Any, bool]:
    got = [str(r.get("reason")) for r in s.get("replans") or []]
    need, have = Counter(expected), Counter(got)
    return got, all(have[r] >= n for r, n in need.items())


@check("faults_detected")
def _faults_detected(expected: list[str], s: dict[str, Any]) -> tuple[Any, bool]:
    faults = [f for f in s.get("faults") or [] if isinstance(f, dict)]
    raised = {str(f.get("code")) for f in faults} | {f"{f.get('code')}/{f.get('subject')}" for f in faults}
    got = sorted({str(f.get("code")) for f in faults})
    return got, all(want in raised for want in expected)


@check("max_position_excursion_m")
def _excursion(expected: Compare, s: dict[str, Any]) -> tuple[Any, bool]:
    actual = s.get("fault_excursion_m")  # null without a scripted fault: fails
    return actual, expected.holds(actual)


@check("no_faults")
def _no_faults(expected: bool, s: dict[str, Any]) -> tuple[Any, bool]:
    n = len(s.get("faults") or [])
    return n, (n == 0) is expected


@check("events_include")
def _events_include(expected: list[str], s: dict[str, Any]) -> tuple[Any, bool]:
    counts: dict[str, int] = s.get("event_counts") or {}
    kinds = set(counts) | {k.partition("/")[2] for k in counts}
    return sorted(counts), all(want in kinds for want in expected)


@check("actions_finished")
def _actions_finished(expected: dict[str, int], s: dict[str, Any]) -> tuple[Any, bool]:
    done = Counter(
        str(a.get("name")) for a in s.get("actions") or [] if a.get("end_s") is not None and not a.get("failed")
    )
    got = {name: done[name] for name in expected}
    return got, got == expected


@check("final_position_near")
def _near(expected: NearPoint, s: dict[str, Any]) -> tuple[Any, bool]:
    p = s.get("final_position")
    if not isinstance(p, dict):
        return None, False
    d = math.dist((p["north"], p["east"], p["depth"]), (expected.north, expected.east, expected.depth))
    return round(d, 4), d <= expected.within_m


def problems(exp: Expectations, obstacle_ids: set[int]) -> list[tuple[tuple[str | int, ...], str]]:
    """Unknown expectation names and obstacle ids the scenario does not have, located inside ``expect``."""
    out: list[tuple[tuple[str | int, ...], str]] = []
    for name in exp.model_extra or {}:
        out.append(((name,), f"unknown expectation '{name}' (known: {', '.join(Expectations.model_fields)})"))
    ids = sorted(obstacle_ids)  # listed once for all messages (a sort per missing id would be quadratic)
    shown = ", ".join(map(str, ids[:20])) + (" ..." if len(ids) > 20 else "")
    for name in ("obstacles_detected", "obstacles_not_detected"):
        for i, oid in enumerate(getattr(exp, name) or []):
            if oid not in obstacle_ids:
                out.append(((name, i), f"obstacle {oid} is not in the scenario (ids: [{shown}])"))
    return out


def evaluate(exp: Expectations | None, summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Every given expectation as {name, expected, actual, passed}, in declaration order."""
    if exp is None:
        return []
    out = []
    for name in Expectations.model_fields:
        want = getattr(exp, name)
        if want is None:
            continue
        actual, passed = CHECKS[name](want, summary)
        shown = want.shown() if isinstance(want, Compare | NearPoint) else want
        out.append({"name": name, "expected": shown, "actual": actual, "passed": bool(passed)})
    return out


def describe(result: dict[str, Any]) -> str:
    """One terminal line for one evaluated expectation."""
    exp = result["expected"]
    if isinstance(exp, dict) and "within_m" in exp:
        exp = f"within {exp['within_m']:.10g} m of ({exp['north']:.10g}, {exp['east']:.10g}, {exp['depth']:.10g})"
    elif isinstance(exp, dict):
        exp = " and ".join(f"{k} {v:g}" for k, v in exp.items())
    return f"{'PASS' if result['passed'] else 'FAIL'}  {result['name']}: expected {exp}, got {result['actual']}"
