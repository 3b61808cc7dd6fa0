"""The planner's front door: parse, ground and search, with statistics and timings.

``plan_files`` runs on PDDL files; ``plan_task`` on a task built in Python. Searches and heuristics
come from their registries; ``METHODS`` are the thesis's four methods as named presets. Both run on the
speed backend chosen at import (``backend.default_backend()``: C or pure Python) unless given one.

A time limit covers every phase ``plan_files`` runs (parsing, grounding, search), since grounding a big
problem can take far longer than searching it; a memory limit bounds the growth of the process's
resident memory over the run. A run that runs out returns an unsolved result whose ``limit`` ("time" or
"memory") and ``phase`` say which limit ran out where, and whose ``reason`` also says how far it got.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from planner.backend import Backend, default_backend
from planner.grounding import Unreachable, ground
from planner.heuristics import HEURISTICS
from planner.limits import Budget, LimitReached
from planner.pddl_io import PlanningInputError, parse_domain, parse_problem
from planner.search import SEARCHES, USES_HELPFUL, SearchOptions
from planner.task import Task


@dataclass(frozen=True)
class Method:
    search: str
    heuristic: str
    helpful: bool
    weight: float
    about: str


#: The thesis's four methods (tables 7.2 and 7.4) as presets: the one table of them (Frigg's
#: services/frigg_autonomy/planning/thesis_tables.py derives its METHOD_PRESETS from it). The reasoning
#: behind each mapping is in that module's docstring and docs/planner.md.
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
    limit: str = ""  # "time" or "memory" when that limit ran out
    phase: str = ""  # then where: "parsing", "grounding" or "searching"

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
    if not (math.isfinite(weight) and weight >= 1.0):  # NaN compares false with everything
        raise ValueError(f"weight must be a finite number of at least 1, got {weight}")
    return search, heuristic, helpful, weight


def plan_task(
    task: Task,
    search: str = "gbfs",
    heuristic: str = "hff",
    helpful: bool = False,
    weight: float = 5.0,
    time_limit_s: float | None = None,
    *,
    memory_limit_mb: float | None = None,
    budget: Budget | None = None,
    backend: Backend | None = None,
) -> PlanResult:
    """Search ``task``. Limits: ``time_limit_s`` and ``memory_limit_mb`` (None or inf: none), or a
    ``budget`` already running (plan_files passes its own, so the search gets what parsing and
    grounding left). ValueError on a NaN or negative limit. ``backend``: the speed backend (default:
    :func:`~planner.backend.default_backend`); every backend gives the same plan and counts."""
    t0 = time.perf_counter()
    if budget is None:
        budget = Budget(time_limit_s, memory_limit_mb)
    if backend is None:
        backend = default_backend()
    budget.enter("searching")
    clock = budget.clock if budget.limited else time.perf_counter
    try:
        h = backend.heuristic(heuristic, task)
        opts = SearchOptions(
            weight=weight, helpful=helpful, deadline=budget.search_deadline(), clock=clock, backend=backend
        )
        r = SEARCHES[search](task, h, opts)
    except LimitReached as exc:  # from a caller's signal handler (rov plan), raised mid-search
        kind, progress = exc.kind, exc.progress
    except MemoryError:  # an address-space limit (rov plan --memory-limit) or the system's
        kind, progress = "memory", ""
    else:
        kind = ""
    budget.stopped = True
    if kind:
        dt = time.perf_counter() - t0
        out = PlanResult(False, reason=budget.reason(kind, "searching", progress), search=search,
                         heuristic=heuristic, helpful=helpful, facts=len(task.facts), operators=len(task.operators),
                         limit=kind, phase="searching", search_time_s=dt, total_time_s=dt)  # fmt: skip
        return out
    dt = time.perf_counter() - t0
    limit = phase = ""
    reason = r.reason
    if r.reason == "time limit":
        limit, phase = budget.tripped or "time", "searching"
        reason = budget.reason(limit, phase, f"{r.expanded} states expanded")
    return PlanResult(
        solved=r.solved,
        plan=r.plan,
        length=len(r.plan),
        expanded=r.expanded,
        generated=r.generated,
        evaluated=r.evaluated,
        search_time_s=dt,
        total_time_s=dt,
        reason=reason,
        search=search,
        heuristic=heuristic,
        helpful=helpful,
        facts=len(task.facts),
        operators=len(task.operators),
        limit=limit,
        phase=phase,
    )


def load_task(
    domain_path: str | Path, problem_path: str | Path, *, budget: Budget | None = None
) -> tuple[Task | None, str, float, float]:
    """(task or None if proven unsolvable, reason, parse seconds, ground seconds); PlanningInputError
    on bad input; LimitReached when ``budget`` runs out (checked between the files and in grounding)."""
    t0 = time.perf_counter()
    if budget is not None:
        budget.enter("parsing")
    d = parse_domain(domain_path)
    if budget is not None:
        budget.check(f"domain {domain_path} parsed")
    p = parse_problem(problem_path, d)
    if budget is not None:
        budget.check(f"domain and problem parsed, {len(p.objects)} objects, {len(p.init)} init facts")
    t1 = time.perf_counter()
    try:
        task = ground(d, p, budget)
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
    *,
    memory_limit_mb: float | None = None,
    budget: Budget | None = None,
    backend: Backend | None = None,
) -> PlanResult:
    """Parse, ground and search, all within ``time_limit_s`` and ``memory_limit_mb`` (or ``budget``), on
    ``backend`` (default: the one chosen at import). PlanningInputError on bad input, ValueError on a NaN
    or negative limit; a limit that runs out gives an unsolved result naming the phase."""
    t0 = time.perf_counter()
    if budget is None:
        budget = Budget(time_limit_s, memory_limit_mb)
    try:
        task, reason, tp, tg = load_task(domain_path, problem_path, budget=budget)
    except LimitReached as exc:
        kind, phase, progress = exc.kind, exc.phase or budget.phase, exc.progress or budget.progress
    except MemoryError:  # the traceback holds the half-built task: only note where, build the result after
        kind, phase, progress = "memory", budget.phase, budget.progress
    else:
        kind = ""
    if kind:
        budget.stopped = True
        tp, tg = budget.phase_seconds("parsing"), budget.phase_seconds("grounding")
        r = PlanResult(False, reason=budget.reason(kind, phase, progress), search=search, heuristic=heuristic,
                       helpful=helpful, limit=kind, phase=phase)  # fmt: skip
    elif task is None:
        budget.stopped = True
        r = PlanResult(False, reason=reason, search=search, heuristic=heuristic, helpful=helpful)
    else:
        r = plan_task(task, search, heuristic, helpful, weight, budget=budget, backend=backend)
    r.parse_time_s, r.ground_time_s = tp, tg
    r.total_time_s = time.perf_counter() - t0
    return r


__all__ = [
    "METHODS",
    "Backend",
    "Budget",
    "LimitReached",
    "Method",
    "PlanResult",
    "PlanningInputError",
    "load_task",
    "plan_files",
    "plan_task",
    "resolve",
]
