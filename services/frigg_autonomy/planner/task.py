"""The compact STRIPS task every search and heuristic works on.

Facts are integers 0..n-1 and a state is a Python int used as a bit set: applicability is two AND
operations and a successor is one AND-NOT and one OR, far cheaper than the frozensets of strings
pyperplan uses. Operators carry both masks (for search) and index lists (for the relaxed heuristics).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

#: Up to this many successor buckets, scan them; beyond, walk the set bits of the state.
SCAN_BUCKETS = 64


@dataclass(slots=True)
class Operator:
    name: str
    pre: int  # facts that must be true
    neg: int  # facts that must be false (negative preconditions)
    add: int
    delete: int
    cost: int = 1
    pre_list: tuple[int, ...] = ()
    add_list: tuple[int, ...] = ()

    def applicable(self, state: int) -> bool:
        return state & self.pre == self.pre and not state & self.neg

    def apply(self, state: int) -> int:
        return (state & ~self.delete) | self.add


def bits(mask: int) -> list[int]:
    """Indices of the set bits of ``mask``, ascending."""
    out = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


def mask_of(indices: list[int] | tuple[int, ...]) -> int:
    m = 0
    for i in indices:
        m |= 1 << i
    return m


class _Bucket:
    """Operators sharing a trigger fact, with their applicable subsets memoised by the projection of
    the state onto the facts their conditions mention (bounded, so memory stays small)."""

    __slots__ = ("cache", "mask", "rows")
    LIMIT = 4096

    def __init__(self, ops: list[Operator]) -> None:
        self.rows = [(op.pre, op.neg, ~op.delete, op.add, op) for op in ops]
        mask = 0
        for op in ops:
            mask |= op.pre | op.neg
        self.mask = mask
        self.cache: dict[int, list[tuple[int, int, Operator]]] = {}

    def applicable(self, state: int) -> list[tuple[int, int, Operator]]:
        key = state & self.mask
        rows = [(keep, add, op) for pre, neg, keep, add, op in self.rows if key & pre == pre and not key & neg]
        if len(self.cache) < self.LIMIT:
            self.cache[key] = rows
        return rows


@dataclass
class Task:
    """A grounded STRIPS task. ``goal`` must be true and ``goal_neg`` false in a goal state."""

    name: str
    facts: list[str]
    init: int
    goal: int
    operators: list[Operator]
    goal_neg: int = 0
    _buckets: dict[int, _Bucket] | None = field(default=None, repr=False)
    _always: _Bucket | None = field(default=None, repr=False)
    _scan: list[tuple[int, _Bucket]] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for op in self.operators:
            if not op.pre_list and op.pre:
                op.pre_list = tuple(bits(op.pre))
            if not op.add_list and op.add:
                op.add_list = tuple(bits(op.add))

    def _index(self) -> None:
        """Successor generator. Each operator sits in the bucket of one of its preconditions (the one
        most operators share), so a state only looks at buckets whose fact holds.
        Within a bucket, which operators apply depends only on the facts the bucket's conditions
        mention, so the answer is memoised per bucket on the state projected onto those facts: a
        dict lookup replaces checking each operator. Built lazily, on first use: it belongs to
        search, not to grounding."""
        groups: dict[int, list[Operator]] = {}
        always: list[Operator] = []
        freq: dict[int, int] = {}
        for op in self.operators:
            for x in op.pre_list:
                freq[x] = freq.get(x, 0) + 1
        for op in self.operators:
            if not op.pre_list:
                always.append(op)
                continue
            # the most shared precondition: few, large buckets, each one memoised lookup
            f = max(op.pre_list, key=lambda x: (freq[x], -x))
            groups.setdefault(f, []).append(op)
        buckets: dict[int, _Bucket] = {}
        for f in sorted(groups):
            buckets[f] = _Bucket(groups[f])
        self._always = _Bucket(always) if always else None
        self._buckets = buckets
        # few buckets: testing each bucket's bit beats walking the state's set bits (same order)
        self._scan = [(1 << f, b) for f, b in buckets.items()] if len(buckets) <= SCAN_BUCKETS else None

    def is_goal(self, state: int) -> bool:
        return state & self.goal == self.goal and not state & self.goal_neg

    def successors(self, state: int) -> list[tuple[Operator, int]]:
        """Applicable operators and their successor states, in a fixed order (operators without
        preconditions, then buckets by fact number, then the operators' order), so ties break the
        same way every run."""
        buckets = self._buckets
        if buckets is None:
            self._index()
            buckets = self._buckets
        out: list[tuple[Operator, int]] = []
        if self._always is not None:
            for keep, add, op in self._always.applicable(state):
                out.append((op, (state & keep) | add))
        scan = self._scan
        if scan is not None:
            for bit, b in scan:
                if state & bit:
                    rows = b.cache.get(state & b.mask)
                    if rows is None:
                        rows = b.applicable(state)
                    for keep, add, op in rows:
                        out.append((op, (state & keep) | add))
            return out
        s = state
        while s:
            low = s & -s
            s ^= low
            b = buckets.get(low.bit_length() - 1)
            if b is not None:
                rows = b.cache.get(state & b.mask)
                if rows is None:
                    rows = b.applicable(state)
                for keep, add, op in rows:
                    out.append((op, (state & keep) | add))
        return out

    def applicable(self, state: int) -> list[Operator]:
        return [op for op, _ in self.successors(state)]

    def describe(self, state: int) -> list[str]:
        return [self.facts[i] for i in bits(state)]


@dataclass(frozen=True)
class Action:
    """A ground action for :func:`build_task`, in fact names."""

    name: str
    pre: tuple[str, ...] = ()
    add: tuple[str, ...] = ()
    delete: tuple[str, ...] = ()
    neg: tuple[str, ...] = ()  # facts that must be false


def build_task(
    name: str, init: Sequence[str], goal: Sequence[str], actions: Sequence[Action], goal_neg: Sequence[str] = ()
) -> Task:
    """Build a task straight from Python (the ROV layers do this from a scenario), no PDDL needed.
    Facts are any strings; they are numbered in sorted order so the task does not depend on the
    order of the lists."""
    names = sorted({*init, *goal, *goal_neg, *(f for a in actions for f in (*a.pre, *a.add, *a.delete, *a.neg))})
    idx = {f: i for i, f in enumerate(names)}

    def m(fs: Sequence[str]) -> int:
        return mask_of([idx[f] for f in fs])

    ops = []
    for a in actions:
        add = m(a.add)
        ops.append(Operator(a.name, m(a.pre), m(a.neg), add, m(a.delete) & ~add))
    return Task(name, names, m(init), m(goal), ops, goal_neg=m(goal_neg))
