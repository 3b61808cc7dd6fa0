"""Forward state-space searches, one signature, one registry.

Every search is ``fn(task, heuristic, options) -> SearchResult``. Ties break on insertion order
(a counter in the open list), so a run is deterministic. Counting follows pyperplan so the numbers
compare: ``expanded`` counts states taken off the open list for expansion (the goal state included),
``generated`` the successors produced, ``evaluated`` the heuristic calls.

The speed backend (planner.backend: C or pure Python) comes in ``SearchOptions.backend``: the searches
take their successor function and breadth-first search from it and never choose one themselves. With no
backend (None) they run the pure-Python path, the task's own :meth:`Task.successors`.
"""

from __future__ import annotations

import heapq
import math
import time
from bisect import bisect_right
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from itertools import filterfalse
from operator import indexOf
from typing import TYPE_CHECKING

from planner.heuristics import Heuristic
from planner.task import Operator, Task

if TYPE_CHECKING:
    from planner.backend import Backend

INF = math.inf


@dataclass(frozen=True)
class SearchOptions:
    weight: float = 5.0  # wastar: f = g + W h (thesis eq. 2.6)
    helpful: bool = False  # restrict successors to helpful actions (ehc, gbfs)
    deadline: float | None = None  # a value of ``clock``
    #: What the deadline checks read: time.perf_counter, or a Budget's clock, which jumps past any
    #: deadline when memory runs out (the search then stops as at a deadline, its counts kept).
    clock: Callable[[], float] = time.perf_counter
    #: Successors and breadth-first search from this backend (planner.backend); None: pure Python.
    backend: Backend | None = None


@dataclass
class SearchResult:
    solved: bool
    plan: list[str] = field(default_factory=list)
    expanded: int = 0
    generated: int = 0
    evaluated: int = 0
    reason: str = ""  # why there is no plan: "proven unsolvable", "dead end", "time limit"


def _extract(parents: dict[int, tuple[int, Operator] | None], state: int) -> list[str]:
    plan = []
    while True:
        link = parents[state]
        if link is None:
            return plan[::-1]
        state, op = link
        plan.append(op.name)


#: Breadth-first layers of fewer states are expanded state by state (parent links kept as in the FIFO
#: search); wider ones in one :meth:`Task.expand_layer` call, their parents recovered only for the plan.
WIDE_LAYER = 24
#: Under a deadline, a wide layer is expanded this many states at a time with a clock check between
#: (a layer can hold millions of states, seconds of work); the same as the numpy block size, so the
#: blocks, and the results, are those of one call.
LAYER_CHUNK = 4096


def _successor_fn(task: Task, opt: SearchOptions) -> Callable[[int], list[tuple[Operator, int]]]:
    """The backend's successor function for ``task`` (the C one: same order, no index to build), or
    :meth:`Task.successors` without a backend. Searches fetch it once per run."""
    return task.successors if opt.backend is None else opt.backend.successors(task)


def breadth_first(task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
    """Blind breadth-first search with duplicate detection, optimal in plan length: the backend's (the C
    FIFO search, or :func:`breadth_first_layered` in pure Python; the latter without a backend). Both
    equal :func:`breadth_first_fifo` in plan, expanded and generated."""
    if opt.backend is None:
        return breadth_first_layered(task, h, opt)
    return opt.backend.breadth_first(task, h, opt)


def breadth_first_layered(task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
    """Pure-Python blind breadth-first search with duplicate detection: optimal in plan length.

    It runs a layer at a time. A narrow layer is expanded state by state; a wide one with all its
    successors from one call, first occurrences kept and known states dropped by C-level filters.
    The goal is looked for once per layer. The order is the FIFO queue's, so ``expanded`` (states
    dequeued up to and including the goal), ``generated`` and the plan equal those of the
    one-state-at-a-time search (:func:`breadth_first_fifo`)."""
    goal, gneg, init = task.goal, task.goal_neg, task.init
    deadline, clock = opt.deadline, opt.clock
    succ = task.successors
    layers: list[list[int]] = [[init]]
    # per expanded layer: None (narrow: parent links in ``parents``) or (successors with duplicates, ends)
    flat: list[tuple[list[int], list[int]] | None] = []
    parents: dict[int, tuple[int, Operator] | None] = {init: None}
    known = parents.__contains__
    expanded = generated = 0
    layer = [init]
    while layer:
        j = _first_goal(layer, goal, gneg)
        if j >= 0:
            expanded += j + 1
            generated += len(task.expand_layer(layer[:j]))
            return SearchResult(True, _layer_plan(task, layers, flat, parents, j), expanded, generated, 0)
        if deadline is not None and clock() > deadline:
            return SearchResult(False, [], expanded, generated, 0, "time limit")
        expanded += len(layer)
        if len(layer) < WIDE_LAYER:
            nxt = []
            for s in layer:
                kids = succ(s)
                generated += len(kids)
                for op, t in kids:
                    if t not in parents:
                        parents[t] = (s, op)
                        nxt.append(t)
            flat.append(None)
        elif deadline is None or len(layer) <= LAYER_CHUNK:
            ends: list[int] = []
            kids_all = task.expand_layer(layer, ends)
            generated += len(kids_all)
            nxt = list(filterfalse(known, dict.fromkeys(kids_all)))
            parents.update(dict.fromkeys(nxt))
            flat.append((kids_all, ends))
        else:
            # chunk by chunk, duplicates dropped per chunk too (states of earlier chunks are known by then, so
            # the first occurrences and their order are the whole layer's): the clock is read between chunks
            # and no step after the last read is a whole layer's (the dedup of 7 M successors took ~1 s)
            kids_all, ends, nxt = [], [], []
            for lo in range(0, len(layer), LAYER_CHUNK):
                if lo and clock() > deadline:
                    return SearchResult(False, [], expanded - len(layer) + lo, generated, 0, "time limit")
                part_ends: list[int] = []
                part = task.expand_layer(layer[lo : lo + LAYER_CHUNK], part_ends)
                base = len(kids_all)
                ends += [base + e for e in part_ends]
                kids_all += part
                generated += len(part)
                new = list(filterfalse(known, dict.fromkeys(part)))
                parents.update(dict.fromkeys(new))
                nxt += new
            flat.append((kids_all, ends))
        layers.append(nxt)
        layer = nxt
    return SearchResult(False, [], expanded, generated, 0, "proven unsolvable")


def _first_goal(layer: list[int], goal: int, gneg: int) -> int:
    """Index of the first goal state of ``layer``, or -1 (C-level when there are no negative goals)."""
    if not gneg:
        return indexOf(map(goal.__and__, layer), goal) if goal in map(goal.__and__, layer) else -1
    for i, s in enumerate(layer):
        if s & goal == goal and not s & gneg:
            return i
    return -1


def _layer_plan(
    task: Task,
    layers: list[list[int]],
    flat: list[tuple[list[int], list[int]] | None],
    parents: dict[int, tuple[int, Operator] | None],
    j: int,
) -> list[str]:
    """Walk back from state ``j`` of the last layer. Below a wide layer, the parent is the state
    whose successors first produced it (what the FIFO search records) and the operator the first of
    that state's to do so; below a narrow one the link was recorded."""
    plan = []
    k = len(layers) - 1
    s = layers[k][j]
    while k:
        wide = flat[k - 1]
        if wide is None:
            parent, op = parents[s]  # type: ignore[misc]
            plan.append(op.name)
        else:
            kids, ends = wide
            parent = layers[k - 1][bisect_right(ends, kids.index(s))]
            plan.append(next(op.name for op, t in task.successors(parent) if t == s))
        s, k = parent, k - 1
    return plan[::-1]


def breadth_first_fifo(task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
    """The textbook one-state-at-a-time breadth-first search; the reference :func:`breadth_first`
    must match exactly (kept for the tests, not registered)."""
    parents: dict[int, tuple[int, Operator] | None] = {task.init: None}
    queue = deque([task.init])
    pop, push, succ = queue.popleft, queue.append, task.successors  # the pure-Python reference
    goal, gneg = task.goal, task.goal_neg
    deadline, clock = opt.deadline, opt.clock
    expanded = generated = 0
    while queue:
        s = pop()
        expanded += 1
        if s & goal == goal and not s & gneg:
            return SearchResult(True, _extract(parents, s), expanded, generated, 0)
        if deadline is not None and not expanded & 255 and clock() > deadline:
            return SearchResult(False, [], expanded, generated, 0, "time limit")
        kids = succ(s)
        generated += len(kids)
        for op, t in kids:
            if t not in parents:
                parents[t] = (s, op)
                push(t)
    return SearchResult(False, [], expanded, generated, 0, "proven unsolvable")


def _best_first(task: Task, h: Heuristic, opt: SearchOptions, weight: float | None, prune: bool) -> SearchResult:
    """Eager best-first search on f = g + weight * h (weight None: f = h, greedy), ties broken on
    smaller h, then insertion order; a state reached again more cheaply is re-opened."""
    evaluated = 1
    h0 = h(task.init)
    if h0 == INF:
        return SearchResult(False, [], 0, 0, 1, "proven unsolvable" if h.admissible or not prune else "dead end")
    g_of = {task.init: 0}
    parents: dict[int, tuple[int, Operator] | None] = {task.init: None}
    tie = 0
    first = h0 if weight is None else weight * h0
    open_: list[tuple[float, float, int, int, int]] = [(first, h0, 0, 0, task.init)]
    pop, push, succ = heapq.heappop, heapq.heappush, _successor_fn(task, opt)
    goal, gneg, deadline, clock = task.goal, task.goal_neg, opt.deadline, opt.clock
    get_g = g_of.get
    helpful = h.helpful
    expanded = generated = 0
    while open_:
        _f, _h, _t, g, s = pop(open_)
        if g_of[s] != g:
            continue  # a stale entry: the state was reached more cheaply since
        expanded += 1
        if s & goal == goal and not s & gneg:
            return SearchResult(True, _extract(parents, s), expanded, generated, evaluated)
        if deadline is not None and not expanded & 127 and clock() > deadline:
            return SearchResult(False, [], expanded, generated, evaluated, "time limit")
        kids = succ(s)
        if prune:
            allowed = {id(op) for op in (helpful(s) or ())}
            kids = [(op, t) for op, t in kids if id(op) in allowed]
        generated += len(kids)
        for op, t in kids:
            ng = g + op.cost
            if ng < get_g(t, INF):
                ht = h(t)
                evaluated += 1
                if ht == INF:
                    continue
                g_of[t] = ng
                parents[t] = (s, op)
                tie += 1
                push(open_, (ht if weight is None else ng + weight * ht, ht, tie, ng, t))
    return SearchResult(False, [], expanded, generated, evaluated, "dead end" if prune else "proven unsolvable")


def gbfs(task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
    """Greedy best-first on h. With helpful actions, successors are pruned to them; if that pruned
    search fails, it is rerun unpruned, so the answer stays complete."""
    r = _best_first(task, h, opt, None, prune=opt.helpful)
    if r.solved or not opt.helpful or r.reason == "time limit":
        return r
    r2 = _best_first(task, h, opt, None, prune=False)
    r2.expanded += r.expanded
    r2.generated += r.generated
    r2.evaluated += r.evaluated
    return r2


def astar(task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
    """A*: f = g + h; optimal with an admissible heuristic (blind, hmax)."""
    return _best_first(task, h, opt, 1.0, prune=False)


def wastar(task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
    """Weighted A*, thesis eq. 2.6: f = g + W h (W from options, default 5)."""
    return _best_first(task, h, opt, opt.weight, prune=False)


def ehc(task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
    """Enforced hill-climbing (thesis algorithm 2): breadth-first from the current state to any
    state of strictly smaller h, commit, repeat. On a dead end, fall back as FF does to a complete
    best-first search (weighted A*, W = 5) from the initial state. Each breadth-first episode keeps
    parent links, so the path is only built for the state it commits to."""
    succ_fn, helpful_fn, use_helpful = _successor_fn(task, opt), h.helpful, opt.helpful
    goal, gneg, deadline, clock = task.goal, task.goal_neg, opt.deadline, opt.clock
    s = task.init
    hs = h(s)
    expanded, generated, evaluated = 0, 0, 1
    plan: list[str] = []
    if hs == INF:
        return SearchResult(False, [], 0, 0, 1, "proven unsolvable" if h.admissible else "dead end")
    # States recur across episodes (each breadth-first search starts afresh): their h is computed once.
    h_of: dict[int, float] = {s: hs}
    h_get = h_of.get
    while not (hs == 0 and s & goal == goal and not s & gneg):
        found: tuple[int, float] | None = None
        parent: dict[int, tuple[int, Operator] | None] = {s: None}
        queue = deque([s])
        while queue and found is None:
            u = queue.popleft()
            expanded += 1
            if deadline is not None and not expanded & 127 and clock() > deadline:
                return SearchResult(False, [], expanded, generated, evaluated, "time limit")
            kids = succ_fn(u)
            if use_helpful:
                allowed = {id(op) for op in (helpful_fn(u) or ())}
                kids = [(op, t) for op, t in kids if id(op) in allowed]
            for op, t in kids:
                generated += 1
                if t in parent:
                    continue
                parent[t] = (u, op)
                ht = h_get(t)
                if ht is None:
                    ht = h_of[t] = h(t)
                    evaluated += 1
                if ht == INF:
                    continue
                if ht < hs or (ht == 0 and t & goal == goal and not t & gneg):
                    found = (t, ht)
                    break
                queue.append(t)
        if found is None:
            break
        t, hs = found
        steps = []
        link = parent[t]
        while link is not None:
            steps.append(link[1].name)
            link = parent[link[0]]
        plan += reversed(steps)
        s = t
        if s & goal == goal and not s & gneg:
            return SearchResult(True, plan, expanded, generated, evaluated)
    if s & goal == goal and not s & gneg:
        return SearchResult(True, plan, expanded, generated, evaluated)
    # dead end: FF's fallback
    r = wastar(task, h, replace(opt, weight=5.0, helpful=False))  # same deadline and clock
    r.expanded += expanded
    r.generated += generated
    r.evaluated += evaluated
    return r


SEARCHES: dict[str, Callable[[Task, Heuristic, SearchOptions], SearchResult]] = {
    "breadth_first": breadth_first,
    "gbfs": gbfs,
    "astar": astar,
    "wastar": wastar,
    "ehc": ehc,
}
#: Searches that return optimal plans when given an admissible heuristic.
OPTIMAL = {"breadth_first", "astar"}
#: Searches that can use helpful actions.
USES_HELPFUL = {"gbfs", "ehc"}
