"""The planner's front door: parse, ground and search, with statistics and timings.

``plan_files`` runs on PDDL files; ``plan_task`` on a task built in Python. Searches and heuristics
come from their registries; ``METHODS`` are the thesis's four methods as named presets.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from services.frigg_autonomy.planner.grounding import Unreachable, ground
from services.frigg_autonomy.planner.heuristics import HEURISTICS
from services.frigg_autonomy.planner.pddl_io import PlanningInputError, parse_domain, parse_problem
from services.frigg_autonomy.planner.search import SEARCHES, USES_HELPFUL, SearchOptions
from services.frigg_autonomy.planner.task import Task


@dataclass(frozen=True)
class Method:
    search: str
    heuristic: str
    helpful: bool
    weight: float
    about: str


#: The thesis's four methods (tables 7.2 and 7.4) as presets. The reasoning behind each mapping is in
#: ``thesis_tables`` and docs/planner.md.
METHODS: dict[str, Method] = {
    "bfs": Method("breadth_first", "blind", False, 1.0, "BFS: breadth-first search, blind (optimal length)"),
    "hps": Method("wastar", "hadd", False, 2.0, "HPS: HSP's additive heuristic in weighted best-first, W = 2"),
    "ffs": Method("ehc", "hff", False, 1.0, "FFS: FF, enforced hill-climbing on the relaxed-plan heuristic"),
    "hffs": Method("ehc", "hff", True, 1.0, "HFFS: FFS restricted to FF's helpful actions"),
}


@dataclass
class PlanResult:
    solved: bool
    plan: list[str] = field(default_factory=list)
    length: int = 0
    expanded: int = 0
    generated: int = 0
    evaluated: int = 0
    parse_time_s: float = 0.0
    ground_time_s: float = 0.0
    search_time_s: float = 0.0
    total_time_s: float = 0.0
    reason: str = ""
    search: str = ""
    heuristic: str = ""
    helpful: bool = False
    facts: int = 0
    operators: int = 0

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def resolve(
    search: str | None, heuristic: str | None, method: str | None, helpful: bool, weight: float | None
) -> tuple[str, str, bool, float]:
    """Turn CLI-style choices into (search, heuristic, helpful, weight); a method sets defaults that
    explicit choices override. ValueError on unknown names or a combination that cannot work."""
    if method is not None:
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
        m = METHODS[method]
        own = search is None and heuristic is None  # the preset's helpful flag fits only its own pair
        search, heuristic = search or m.search, heuristic or m.heuristic
        helpful, weight = helpful or (m.helpful and own), weight if weight is not None else m.weight
    search = search or "gbfs"
    heuristic = heuristic or ("blind" if search == "breadth_first" else "hff")
    weight = 5.0 if weight is None else weight
    if search not in SEARCHES:
        raise ValueError(f"unknown search {search!r}; choose from {', '.join(SEARCHES)}")
    if heuristic not in HEURISTICS:
        raise ValueError(f"unknown heuristic {heuristic!r}; choose from {', '.join(HEURISTICS)}")
    if helpful and (search not in USES_HELPFUL or heuristic != "hff"):
        raise ValueError(f"helpful actions need the hff heuristic with {' or '.join(sorted(USES_HELPFUL))}")
    if weight < 1.0:
        raise ValueError(f"weight must be at least 1, got {weight}")
    return search, heuristic, helpful, weight


def plan_task(
    task: Task,
    search: str = "gbfs",
    heuristic: str = "hff",
    helpful: bool = False,
    weight: float = 5.0,
    time_limit_s: float | None = None,
) -> PlanResult:
    t0 = time.perf_counter()
    h = HEURISTICS[heuristic](task)
    opts = SearchOptions(weight=weight, helpful=helpful, deadline=None if time_limit_s is None else t0 + time_limit_s)
    r = SEARCHES[search](task, h, opts)
    dt = time.perf_counter() - t0
    return PlanResult(
        solved=r.solved,
        plan=r.plan,
        length=len(r.plan),
        expanded=r.expanded,
        generated=r.generated,
        evaluated=r.evaluated,
        search_time_s=dt,
        total_time_s=dt,
        reason=r.reason,
        search=search,
        heuristic=heuristic,
        helpful=helpful,
        facts=len(task.facts),
        operators=len(task.operators),
    )


def load_task(domain_path: str | Path, problem_path: str | Path) -> tuple[Task | None, str, float, float]:
    """(task or None if proven unsolvable, reason, parse seconds, ground seconds); PlanningInputError
    on bad input."""
    t0 = time.perf_counter()
    d = parse_domain(domain_path)
    p = parse_problem(problem_path, d)
    t1 = time.perf_counter()
    try:
        task = ground(d, p)
        reason = ""
    except Unreachable as exc:
        task, reason = None, f"proven unsolvable: {exc}"
    return task, reason, t1 - t0, time.perf_counter() - t1


def plan_files(
    domain_path: str | Path,
    problem_path: str | Path,
    search: str = "gbfs",
    heuristic: str = "hff",
    helpful: bool = False,
    weight: float = 5.0,
    time_limit_s: float | None = None,
) -> PlanResult:
    t0 = time.perf_counter()
    task, reason, tp, tg = load_task(domain_path, problem_path)
    if task is None:
        r = PlanResult(False, reason=reason, search=search, heuristic=heuristic, helpful=helpful)
    else:
        left = None if time_limit_s is None else max(0.0, time_limit_s - (time.perf_counter() - t0))
        r = plan_task(task, search, heuristic, helpful, weight, left)
    r.parse_time_s, r.ground_time_s = tp, tg
    r.total_time_s = time.perf_counter() - t0
    return r


__all__ = ["METHODS", "PlanResult", "PlanningInputError", "load_task", "plan_files", "plan_task", "resolve"]
