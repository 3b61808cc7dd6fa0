"""The compact STRIPS task every search and heuristic works on.

Facts are integers 0..n-1 and a state is a Python int used as a bit set: applicability is two AND
operations and a successor is one AND-NOT and one OR, far cheaper than the frozensets of strings
pyperplan uses. Operators carry both masks (for search) and index lists (for the relaxed heuristics).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field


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


@dataclass
class Task:
    """A grounded STRIPS task. ``goal`` must be true and ``goal_neg`` false in a goal state."""

    name: str
    facts: list[str]
    init: int
    goal: int
    operators: list[Operator]
    goal_neg: int = 0
    _buckets: dict[int, list[Operator]] = field(default_factory=dict, repr=False)
    _always: list[Operator] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        for op in self.operators:
            if not op.pre_list:
                op.pre_list = tuple(bits(op.pre))
            if not op.add_list:
                op.add_list = tuple(bits(op.add))
        self._index()

    def _index(self) -> None:
        """Successor generator: each operator sits in the bucket of one of its preconditions, chosen
        to be false initially where possible, so a state only looks at operators whose bucket fact
        holds (each operator is checked at most once per state)."""
        self._buckets, self._always = {}, []
        for op in self.operators:
            if not op.pre_list:
                self._always.append(op)
                continue
            off = [f for f in op.pre_list if not self.init >> f & 1]
            cands = off or list(op.pre_list)
            f = min(cands, key=lambda x: len(self._buckets.get(x, ())))
            self._buckets.setdefault(f, []).append(op)

    def is_goal(self, state: int) -> bool:
        return state & self.goal == self.goal and not state & self.goal_neg

    def successors(self, state: int) -> list[tuple[Operator, int]]:
        """Applicable operators and their successor states, in a fixed order (bucket order, then the
        operators' order), so ties break the same way every run."""
        out = []
        buckets = self._buckets
        s = state
        for op in self._always:
            if not state & op.neg:
                out.append((op, (state & ~op.delete) | op.add))
        while s:
            low = s & -s
            s ^= low
            ops = buckets.get(low.bit_length() - 1)
            if ops:
                for op in ops:
                    if state & op.pre == op.pre and not state & op.neg:
                        out.append((op, (state & ~op.delete) | op.add))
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
