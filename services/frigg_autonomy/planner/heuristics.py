"""Delete-relaxation heuristics (thesis 2.2.5-2.2.6) over the bit-set task.

All of them ignore delete effects and negative preconditions (the relaxed task P' of eq. 2.4):
- ``hmax``: cost of the costliest goal in the relaxation (admissible);
- ``hadd``: sum of the goals' relaxed costs (HSP; informative, not admissible);
- ``hff``: length of a relaxed plan extracted from the relaxed planning graph by the thesis's
  algorithm 1 (NOOP first, minimal difficulty), which also yields FF's helpful actions;
- ``blind``: 0 on goal states, 1 elsewhere.

Each is a class built once per task (the static tables) and called per state; per-call work uses flat
lists indexed by fact and operator numbers, which is what makes them fast in Python.
"""

from __future__ import annotations

import heapq
import math
from typing import Protocol

from services.frigg_autonomy.planner.task import Operator, Task, bits

INF = math.inf


class Heuristic(Protocol):
    name: str
    #: Admissible heuristics may prove unsolvability when infinite and keep A* optimal.
    admissible: bool

    def __call__(self, state: int) -> float: ...

    def helpful(self, state: int) -> list[Operator] | None:
        """Helpful actions of ``state`` (after evaluating it), or None if the heuristic has none."""
        ...


class _Relaxed:
    """Static tables of the delete relaxation."""

    name = "relaxed"
    admissible = False

    def __init__(self, task: Task) -> None:
        self.task = task
        self.ops = task.operators
        n = len(task.facts)
        self.n = n
        self.pre = [op.pre_list for op in self.ops]
        self.add = [op.add_list for op in self.ops]
        self.pre_count = [len(p) for p in self.pre]
        self.pre_of: list[list[int]] = [[] for _ in range(n)]
        self.achievers: list[list[int]] = [[] for _ in range(n)]
        for i, op in enumerate(self.ops):
            for f in op.pre_list:
                self.pre_of[f].append(i)
            for f in op.add_list:
                self.achievers[f].append(i)
        self.no_pre = [i for i, c in enumerate(self.pre_count) if c == 0]
        self.goals = bits(task.goal)
        self.goal_set = set(self.goals)

    def helpful(self, state: int) -> list[Operator] | None:
        return None

    def layers(self, state: int) -> tuple[list[float], list[float]] | None:
        """Fact and operator layer memberships of the relaxed planning graph (hmax for unit costs);
        None when a goal is unreachable."""
        level = [INF] * self.n
        op_level = [INF] * len(self.ops)
        counter = self.pre_count[:]
        pre_of, add = self.pre_of, self.add
        frontier = bits(state)
        for f in frontier:
            level[f] = 0
        missing = sum(1 for g in self.goals if level[g] != 0)
        layer = 0
        ready = list(self.no_pre)
        while missing:
            nxt: list[int] = []
            for f in frontier:
                for o in pre_of[f]:
                    counter[o] -= 1
                    if counter[o] == 0:
                        ready.append(o)
            if not ready:
                return None
            for o in ready:
                op_level[o] = layer
                for g in add[o]:
                    if level[g] == INF:
                        level[g] = layer + 1
                        nxt.append(g)
            ready = []
            layer += 1
            missing -= sum(1 for g in nxt if g in self.goal_set)
            if not nxt:
                return None
            frontier = nxt
        return level, op_level


class Blind(_Relaxed):
    name = "blind"
    admissible = True

    def __init__(self, task: Task) -> None:
        self.task = task

    def __call__(self, state: int) -> float:
        return 0 if self.task.is_goal(state) else 1


class HMax(_Relaxed):
    name = "hmax"
    admissible = True

    def __call__(self, state: int) -> float:
        r = self.layers(state)
        if r is None:
            return INF
        level = r[0]
        return max((level[g] for g in self.goals), default=0)


class HAdd(_Relaxed):
    name = "hadd"
    admissible = False

    def __call__(self, state: int) -> float:
        cost = [INF] * self.n
        counter = self.pre_count[:]
        opcost = [0] * len(self.ops)
        pre_of, add = self.pre_of, self.add
        heap: list[tuple[int, int]] = []
        for f in bits(state):
            cost[f] = 0
            heap.append((0, f))
        for o in self.no_pre:
            for g in add[o]:
                if cost[g] > 1:
                    cost[g] = 1
                    heap.append((1, g))
        heapq.heapify(heap)
        goal_set = self.goal_set
        left = len(goal_set)
        pop, push = heapq.heappop, heapq.heappush
        while heap:
            c, f = pop(heap)
            if c > cost[f]:
                continue
            if f in goal_set:
                left -= 1
                if not left:
                    break
            for o in pre_of[f]:
                counter[o] -= 1
                opcost[o] += c
                if counter[o] == 0:
                    nc = opcost[o] + 1
                    for g in add[o]:
                        if nc < cost[g]:
                            cost[g] = nc
                            push(heap, (nc, g))
        if left:
            return INF
        return sum(cost[g] for g in self.goals)


class HFF(_Relaxed):
    """FF's heuristic with the thesis's relaxed plan extraction (algorithm 1)."""

    name = "hff"
    admissible = False

    def __init__(self, task: Task) -> None:
        super().__init__(task)
        self._helpful_for: int | None = None
        self._helpful: list[Operator] = []

    def __call__(self, state: int) -> float:
        r = self.layers(state)
        if r is None:
            self._helpful_for, self._helpful = state, []
            return INF
        level, op_level = r
        pre, add, achievers = self.pre, self.add, self.achievers
        m = max((int(level[g]) for g in self.goals), default=0)
        goals_at: list[list[int]] = [[] for _ in range(m + 1)]
        queued: list[set[int]] = [set() for _ in range(m + 1)]
        for g in self.goals:
            lv = int(level[g])
            if lv > 0 and g not in queued[lv]:
                queued[lv].add(g)
                goals_at[lv].append(g)
        true_at: list[set[int]] = [set() for _ in range(m + 1)]
        chosen: set[int] = set()
        for i in range(m, 0, -1):
            gi = goals_at[i]
            k = 0
            while k < len(gi):
                g = gi[k]
                k += 1
                if g in true_at[i]:
                    continue
                best, best_d = -1, INF
                for o in achievers[g]:
                    if op_level[o] == i - 1:
                        d = sum(level[p] for p in pre[o])
                        if d < best_d:
                            best, best_d = o, d
                chosen.add(best)
                for f in pre[best]:
                    lf = level[f]
                    if lf != 0 and f not in true_at[i - 1] and f not in queued[int(lf)]:
                        queued[int(lf)].add(f)
                        goals_at[int(lf)].append(f)
                for f in add[best]:
                    true_at[i].add(f)
                    true_at[i - 1].add(f)
        # helpful actions: applicable now (layer 0) and adding a subgoal of layer 1
        helpful: set[int] = set()
        for g in goals_at[1] if m >= 1 else ():
            helpful.update(o for o in achievers[g] if op_level[o] == 0)
        self._helpful_for = state
        self._helpful = [self.ops[o] for o in sorted(helpful)]
        return len(chosen)

    def helpful(self, state: int) -> list[Operator] | None:
        if self._helpful_for != state:
            self(state)
        return self._helpful


HEURISTICS: dict[str, type[_Relaxed]] = {"blind": Blind, "hmax": HMax, "hadd": HAdd, "hff": HFF}
