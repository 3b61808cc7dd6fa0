"""Delete-relaxation heuristics (thesis 2.2.5-2.2.6) over the bit-set task.

All of them ignore delete effects and negative preconditions (the relaxed task P' of eq. 2.4):
- ``hmax``: cost of the costliest goal in the relaxation (admissible);
- ``hadd``: sum of the goals' relaxed costs (HSP; informative, not admissible);
- ``hff``: length of a relaxed plan extracted from the relaxed planning graph by the thesis's
  algorithm 1 (NOOP first, minimal difficulty), which also yields FF's helpful actions;
- ``blind``: 0 on goal states, 1 elsewhere.

Each is a class built once per task (the static tables) and called per state. Many searches are tiny,
so both the set-up and the per-call constant matter as much as the inner loops. The tricks used:
- a relaxed planning graph layer is a bit set: an operator whose last precondition arrives ORs its
  whole add mask into the next layer (one big-int operation instead of a loop over its add list), and
  the goal test is one AND;
- operators with a single precondition need no counter: per fact, the OR of their add masks (hmax,
  hff) or the concatenation of their add lists (hadd) is precomputed;
- per-call arrays are fresh ``[x] * n`` lists (a C-level fill, cheaper than any reuse scheme), with int
  sentinels instead of ``math.inf`` so comparisons stay int-int;
- hadd's costs are integers that only grow along the queue, so a bucket queue replaces the heap;
- hff marks "true at layer i" with one int per fact instead of a set per layer, and its helpful actions
  are computed only when asked for.

These are the pure-Python classes; the C-evaluated hmax, hadd and hff (same values, same helpful
actions) are made by planner.backend.NativeBackend, and a search gets its heuristic from the backend
in use (``backend.heuristic(name, task)``).
"""

from __future__ import annotations

import math
from functools import reduce
from operator import or_
from typing import Protocol

from planner.task import Operator, Task, bits, mask_of

INF = math.inf
_BIG = 1 << 62  # "unreached" for int arrays: above any real cost or layer, and int-int comparisons


class Heuristic(Protocol):
    name: str
    #: Admissible heuristics may prove unsolvability when infinite and keep A* optimal.
    admissible: bool

    def __call__(self, state: int) -> float: ...

    def helpful(self, state: int) -> list[Operator] | None:
        """Helpful actions of ``state`` (after evaluating it), or None if the heuristic has none."""
        ...


class _Relaxed:
    """Static tables of the delete relaxation for hmax and hff (hadd keeps its own).

    The relaxed planning graph is built one of two ways, chosen per task, with identical layers:
    - counting (the usual scheme): each operator counts its preconditions down as they arrive and,
      at zero, ORs its add mask into the next layer; cost ~ one update per (fact, operator) pair;
    - bitwise: per layer, the operators not yet enabled are the union of ``pre_ops`` (bit sets over
      operators) over the unreached facts, and an unreached fact joins the next layer iff one of its
      achievers is enabled; cost ~ a few big-int operations per unreached fact and layer.
    Bitwise wins when facts are preconditions of many operators (freecell: ~45), counting elsewhere.
    """

    name = "relaxed"
    admissible = False
    #: Counted (fact, operator) precondition pairs per fact above which the bitwise graph is used.
    BITWISE_FROM = 15

    def __init__(self, task: Task) -> None:
        self.task = task
        ops = self.ops = task.operators
        n = self.n = len(task.facts)
        self.goal = task.goal
        self.goals = bits(task.goal)
        pre = [op.pre_list for op in ops]
        pairs = sum(k for k in map(len, pre) if k > 1)
        self.bitwise = pairs > self.BITWISE_FROM * n
        if self.bitwise:
            pre_ops = [0] * n
            ach_ops = [0] * n
            for i, op in enumerate(ops):
                b = 1 << i
                for f in op.pre_list:
                    pre_ops[f] |= b
                for f in op.add_list:
                    ach_ops[f] |= b
            self.pre_ops, self.ach_ops = pre_ops, ach_ops
            self.relevant = mask_of([f for f in range(n) if pre_ops[f] or ach_ops[f]])
            self.goal_flag = [0] * n
            for g in self.goals:
                self.goal_flag[g] = 1
            return
        self.add_mask = add_mask = [op.add for op in ops]
        # Counted operators (two or more preconditions) by precondition; the single-precondition ones
        # fire as soon as their fact arrives, so only the OR of their add masks is kept per fact.
        pre_of: list[list[int]] = [[] for _ in range(n)]
        one_add = [0] * n
        no_pre_add = 0
        pre_count = []
        for i, p in enumerate(pre):
            k = len(p)
            pre_count.append(k)
            if k > 1:
                for f in p:
                    pre_of[f].append(i)
            elif k:
                one_add[p[0]] |= add_mask[i]
            else:
                no_pre_add |= add_mask[i]
        self.pre_of, self.one_add, self.no_pre_add, self.pre_count = pre_of, one_add, no_pre_add, pre_count

    def helpful(self, state: int) -> list[Operator] | None:
        return None

    def _graph(self, state: int, level: list[int] | None, layers: list[int] | None) -> int:
        """Build the relaxed planning graph from ``state`` up to the first layer holding every goal and
        return its index (hmax for unit costs), or -1 when a goal is unreachable. With ``level``, each
        reached fact not in ``state`` gets its layer written there (state facts keep what is there)
        and ``layers`` gets one bit set per layer i: counting, the facts of layer <= i (the first,
        ``state``, is the caller's); bitwise, the operators of layer <= i (as a negative int).
        The order in which a layer's facts and operators are handled does not matter: only layer
        membership is computed."""
        goal = self.goal
        if state & goal == goal:
            return 0
        if self.bitwise:
            return self._graph_bitwise(state, level, layers)
        pre_of, one_add, add_mask = self.pre_of, self.one_add, self.add_mask
        counter = self.pre_count[:]
        reached = state
        new = state | self.no_pre_add  # operators without preconditions fire in layer 0
        frontier = bits(state)
        layer = 0
        while True:
            for f in frontier:
                new |= one_add[f]
                for o in pre_of[f]:
                    c = counter[o] - 1
                    counter[o] = c
                    if not c:
                        new |= add_mask[o]
            fresh = new & ~reached
            if not fresh:
                return -1
            layer += 1
            reached = new
            frontier = bits(fresh)
            if level is not None:
                layers.append(reached)  # type: ignore[union-attr]
                for f in frontier:
                    level[f] = layer
            if reached & goal == goal:
                return layer

    def _graph_bitwise(self, state: int, level: list[int] | None, layers: list[int] | None) -> int:
        goal = self.goal
        left = len(self.goals) - (state & goal).bit_count()
        pre_get, ach_get, goal_get = self.pre_ops.__getitem__, self.ach_ops.__getitem__, self.goal_flag.__getitem__
        unreached = bits(self.relevant & ~state)
        layer = 0
        while True:
            enabled = ~reduce(or_, map(pre_get, unreached), 0)
            fresh = [f for f in unreached if ach_get(f) & enabled]
            if not fresh:
                return -1
            layer += 1
            if level is not None:
                layers.append(enabled)  # type: ignore[union-attr]
                for f in fresh:
                    level[f] = layer
            left -= sum(map(goal_get, fresh))
            if not left:
                return layer
            unreached = [f for f in unreached if not ach_get(f) & enabled]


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
        # For unit costs hmax is the index of the first graph layer that holds all goals.
        m = self._graph(state, None, None)
        return INF if m < 0 else m


class HAdd(_Relaxed):
    name = "hadd"
    admissible = False

    def __init__(self, task: Task) -> None:
        # Not the shared tables: hadd needs per-fact costs, so it keeps index lists, not bit sets.
        self.task = task
        ops = self.ops = task.operators
        n = self.n = len(task.facts)
        self.goals = bits(task.goal)
        self.goal = task.goal
        self.add = [op.add_list for op in ops]
        self.is_goal = is_goal = [False] * n
        for g in self.goals:
            is_goal[g] = True
        pre_of: list[list[int]] = [[] for _ in range(n)]
        one_adds: list[list[int]] = [[] for _ in range(n)]  # facts added by single-precondition ops
        no_pre_adds: list[int] = []
        pre_count = []
        for i, op in enumerate(ops):
            p = op.pre_list
            k = len(p)
            pre_count.append(k)
            if k > 1:
                for f in p:
                    pre_of[f].append(i)
            elif k:
                one_adds[p[0]].extend(op.add_list)
            else:
                no_pre_adds.extend(op.add_list)
        self.pre_of, self.one_adds = pre_of, one_adds
        self.no_pre_adds = list(dict.fromkeys(no_pre_adds))
        # An operator's pending-precondition count and its running cost sum share one int:
        # acc = cost_sum << shift | count, so one update both adds a cost and counts it down.
        self.shift = shift = max(pre_count, default=0).bit_length()
        self.count_mask = (1 << shift) - 1
        self.acc0 = pre_count

    def __call__(self, state: int) -> float:
        goal = self.goal
        if state & goal == goal:
            return 0
        cost = [_BIG] * self.n
        is_goal, pre_of, one_adds, add = self.is_goal, self.pre_of, self.one_adds, self.add
        shift, count_mask = self.shift, self.count_mask
        acc = self.acc0[:]
        # Dijkstra with a bucket queue: costs are integers and a fact's cost exceeds that of each
        # precondition of its achiever, so buckets are emptied in increasing order. A fact may sit in
        # several buckets; only the one matching its final cost counts.
        b0 = bits(state)
        for f in b0:
            cost[f] = 0
        b1 = []
        for g in self.no_pre_adds:
            if cost[g]:
                cost[g] = 1
                b1.append(g)
        buckets = [b0, b1]
        left = len(self.goals)
        c = 0
        while c < len(buckets):
            nc1 = c + 1
            step = (c << shift) - 1  # add c to the cost sum, take 1 off the count
            for f in buckets[c]:
                if cost[f] != c:
                    continue
                if is_goal[f]:
                    left -= 1
                    if not left:
                        return sum(map(cost.__getitem__, self.goals))
                for g in one_adds[f]:
                    if nc1 < cost[g]:
                        cost[g] = nc1
                        try:
                            buckets[nc1].append(g)
                        except IndexError:
                            buckets.append([g])  # nc1 == len(buckets): only the next bucket is missing
                for o in pre_of[f]:
                    v = acc[o] + step
                    acc[o] = v
                    if not v & count_mask:
                        nc = (v >> shift) + 1
                        for g in add[o]:
                            if nc < cost[g]:
                                cost[g] = nc
                                try:
                                    buckets[nc].append(g)
                                except IndexError:
                                    buckets.extend([] for _ in range(nc + 1 - len(buckets)))
                                    buckets[nc].append(g)
            c = nc1
        return INF


class HFF(_Relaxed):
    """FF's heuristic with the thesis's relaxed plan extraction (algorithm 1)."""

    name = "hff"
    admissible = False

    def __init__(self, task: Task) -> None:
        super().__init__(task)
        ops = self.ops
        self.pre = [op.pre_list for op in ops]
        self.add = [op.add_list for op in ops]
        if not self.bitwise:
            self.pre_mask = [op.pre for op in ops]
            achievers: list[list[int]] = [[] for _ in range(self.n)]
            for i, op in enumerate(ops):
                for f in op.add_list:
                    achievers[f].append(i)
            self.achievers = achievers
        self._helpful_for: int | None = None
        self._helpful: list[Operator] | None = []
        self._layer0 = 0  # the last state's layer-0 bit set (see _graph)
        self._subgoals1: list[int] = []  # and its layer-1 subgoals, for the helpful actions

    def __call__(self, state: int) -> float:
        n = self.n
        level = [0] * n  # layers of reached facts; only those are ever read
        layers = [state]
        m = self._graph(state, level, layers)
        self._helpful_for, self._helpful, self._subgoals1 = state, [], []
        if m <= 0:
            return INF if m < 0 else 0
        bitwise = self.bitwise
        if bitwise:
            layers.pop(0)  # bitwise layers are operator sets, from layer 0
            ach_ops = self.ach_ops
        else:
            achievers, pre_mask = self.achievers, self.pre_mask
        pre, add = self.pre, self.add
        lget = level.__getitem__
        goals_at: list[list[int]] = [[] for _ in range(m + 1)]
        queued = [False] * n  # a fact is a subgoal of its own layer at most once
        for g in self.goals:
            lv = level[g]
            if lv:
                queued[g] = True
                goals_at[lv].append(g)
        # true_at[i] of algorithm 1 as one int per fact: the lowest layer i whose chosen operators
        # add it (layers go downwards); adding at layer i makes a fact true at i and i - 1.
        marked = [_BIG] * n
        chosen = 0  # an operator is chosen in at most one layer (its own) and once in it
        for i in range(m, 0, -1):
            # The achievers of a fact of layer i lie in operator layer i - 1 or above, so those of
            # layer i - 1 are the ones whose preconditions are all reached by then (bitwise: the
            # operators enabled by then); either way in the achievers' (ascending) order.
            before = layers[i - 1]
            for g in goals_at[i]:
                if marked[g] <= i + 1:  # true at layer i already
                    continue
                best, best_d = -1, _BIG
                if bitwise:
                    cand = ach_ops[g] & before
                    while cand:
                        low = cand & -cand
                        cand ^= low
                        o = low.bit_length() - 1
                        d = sum(map(lget, pre[o]))
                        if d < best_d:
                            best, best_d = o, d
                else:
                    for o in achievers[g]:
                        pm = pre_mask[o]
                        if before & pm == pm:
                            d = sum(map(lget, pre[o]))
                            if d < best_d:
                                best, best_d = o, d
                chosen += 1
                for f in pre[best]:
                    lf = level[f]
                    if lf and marked[f] != i and not queued[f]:
                        queued[f] = True
                        goals_at[lf].append(f)
                for f in add[best]:
                    marked[f] = i
        self._layer0, self._subgoals1 = layers[0], goals_at[1]
        self._helpful = None  # computed on demand
        return chosen

    def helpful(self, state: int) -> list[Operator] | None:
        """FF's helpful actions: applicable in ``state`` (layer 0) and adding a layer-1 subgoal, in
        operator order."""
        if self._helpful_for != state:
            self(state)
        if self._helpful is None:
            ops = self.ops
            if self.bitwise:
                hs = bits(reduce(or_, map(self.ach_ops.__getitem__, self._subgoals1), 0) & self._layer0)
            else:
                achievers, pre_mask = self.achievers, self.pre_mask
                hs = sorted({o for g in self._subgoals1 for o in achievers[g] if state & pre_mask[o] == pre_mask[o]})
            self._helpful = [ops[o] for o in hs]
        return self._helpful


#: The heuristics by name: the registry the searches, the CLI and the backends use. These are the
#: pure-Python classes (always available); planner.backend.NativeBackend evaluates hmax, hadd and hff in C
#: under the same names, with identical values and helpful actions.
HEURISTICS: dict[str, type] = {"blind": Blind, "hmax": HMax, "hadd": HAdd, "hff": HFF}
