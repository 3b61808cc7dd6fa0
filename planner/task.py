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
#: Layers of at least this many states are expanded with numpy (tasks of at most 64 facts); below,
#: the fixed cost of the array calls exceeds the Python loop's.
NUMPY_FROM = 48
#: States per numpy block, which bounds the states x operators matrix.
NUMPY_CHUNK = 4096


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
    the state onto the facts their conditions and effects mention (bounded, so memory stays small).

    Because the projection covers the effects too, the change an operator makes is a function of the
    key alone: an entry stores, per applicable operator, ``delta`` with successor = state ^ delta, so a
    successor costs one XOR and a whole bucket's successors one C-level ``map``."""

    __slots__ = ("cache", "mask", "rows")
    LIMIT = 4096

    def __init__(self, ops: list[Operator]) -> None:
        self.rows = [(op.pre, op.neg, ~op.delete, op.add, op) for op in ops]
        mask = 0
        for op in ops:
            mask |= op.pre | op.neg | op.delete | op.add
        self.mask = mask
        self.cache: dict[int, tuple[list[int], list[tuple[int, Operator]]]] = {}

    def applicable(self, state: int) -> tuple[list[int], list[tuple[int, Operator]]]:
        """(deltas, [(delta, operator)]) of the operators applicable in ``state``, in operator order."""
        key = state & self.mask
        pairs = [
            (((key & keep) | add) ^ key, op)
            for pre, neg, keep, add, op in self.rows
            if key & pre == pre and not key & neg
        ]
        entry = ([d for d, _ in pairs], pairs)
        if len(self.cache) < self.LIMIT:
            self.cache[key] = entry
        return entry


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
    _np: tuple | None = field(default=None, repr=False)
    _native: object | None = field(default=None, repr=False, compare=False)  # backend.NativeBackend.tables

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

    def __getstate__(self) -> dict[str, object]:
        """Pickling and copying leave out the accelerator's tables (a C object; rebuilt on first use)."""
        state = self.__dict__.copy()
        state["_native"] = None
        return state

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
        b = self._always
        if b is not None:
            for d, op in (b.cache.get(state & b.mask) or b.applicable(state))[1]:
                out.append((op, state ^ d))
        scan = self._scan
        if scan is not None:
            for bit, b in scan:
                if state & bit:
                    for d, op in (b.cache.get(state & b.mask) or b.applicable(state))[1]:
                        out.append((op, state ^ d))
            return out
        s = state
        while s:
            low = s & -s
            s ^= low
            b = buckets.get(low.bit_length() - 1)
            if b is not None:
                for d, op in (b.cache.get(state & b.mask) or b.applicable(state))[1]:
                    out.append((op, state ^ d))
        return out

    def expand_layer(self, layer: list[int], ends: list[int] | None = None) -> list[int]:
        """The successor states of every state of ``layer``, concatenated in the order
        :meth:`successors` gives them (duplicates kept). With ``ends``, the running length of the
        output after each state is appended there, which maps a position back to its parent.
        Breadth-first search works a layer at a time through this: no per-successor Python code."""
        if self._buckets is None:
            self._index()
        if len(layer) >= NUMPY_FROM and len(self.facts) <= 64:
            return self._expand_numpy(layer, ends)
        buckets, always, scan = self._buckets, self._always, self._scan
        assert buckets is not None
        out: list[int] = []
        ext = out.extend
        for s in layer:
            if always is not None:
                ext(map(s.__xor__, (always.cache.get(s & always.mask) or always.applicable(s))[0]))
            if scan is not None:
                for bit, b in scan:
                    if s & bit:
                        ext(map(s.__xor__, (b.cache.get(s & b.mask) or b.applicable(s))[0]))
            else:
                r = s
                while r:
                    low = r & -r
                    r ^= low
                    b = buckets.get(low.bit_length() - 1)
                    if b is not None:
                        ext(map(s.__xor__, (b.cache.get(s & b.mask) or b.applicable(s))[0]))
            if ends is not None:
                ends.append(len(out))
        return out

    def _expand_numpy(self, layer: list[int], ends: list[int] | None) -> list[int]:
        """:meth:`expand_layer` for a wide layer of a task of at most 64 facts: the states x operators
        applicability matrix and the successors as uint64 array operations, operators in the order
        :meth:`successors` uses (preconditionless first, then by bucket), so row-major order is its
        order."""
        import numpy as np  # here, not at the top: `rov plan` on a small task never needs it (~100 ms)

        tables = self._np
        if tables is None:
            order = [op for *_, op in (self._always.rows if self._always else ())]
            for b in self._buckets.values():  # type: ignore[union-attr]
                order += [op for *_, op in b.rows]
            full = (1 << 64) - 1

            def col(xs: list[int]) -> object:
                return np.array(xs, dtype=np.uint64)[None, :]

            tables = self._np = (
                col([op.pre for op in order]),
                col([op.neg for op in order]),
                col([~op.delete & full for op in order])[0],
                col([op.add for op in order])[0],
                not any(op.neg for op in order),
            )
        pre, neg, keep, add, no_neg = tables
        out: list[int] = []
        for lo in range(0, len(layer), NUMPY_CHUNK):
            states = np.array(layer[lo : lo + NUMPY_CHUNK], dtype=np.uint64)
            cand = states[:, None]
            ok = (cand & pre) == pre
            if not no_neg:
                ok &= (cand & neg) == 0
            si, oi = np.nonzero(ok)
            out += ((states[si] & keep[oi]) | add[oi]).tolist()
            if ends is not None:
                ends += (np.cumsum(ok.sum(axis=1)) + (len(out) - len(si))).tolist()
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
