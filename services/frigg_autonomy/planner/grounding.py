"""Grounding: lifted PDDL -> compact STRIPS task.

Only reachable operators are instantiated: a semi-naive fixpoint over a relaxed exploration (each
round joins every action's preconditions with at least one fact new in the last round), so the work
follows what can happen rather than every type-correct combination of objects, which is where
pyperplan spends minutes on freecell. Static predicates are evaluated here and vanish from the task;
a backward relevance pass then drops operators and effects that cannot matter for the goal.
"""

from __future__ import annotations

from collections.abc import Iterator

from services.frigg_autonomy.planner.pddl_io import Atom, Domain, Equality, Problem
from services.frigg_autonomy.planner.task import Operator, Task

Fact = tuple[str, tuple[str, ...]]


class Unreachable(Exception):
    """The goal mentions a fact that no sequence of actions can make true."""


class _Store:
    """Facts of some predicates with per-(predicate, position, object) indexes for joins."""

    def __init__(self) -> None:
        self.by_pred: dict[str, list[tuple[str, ...]]] = {}
        self.index: dict[tuple[str, int, str], list[tuple[str, ...]]] = {}
        self.all: set[Fact] = set()

    def add(self, pred: str, args: tuple[str, ...]) -> bool:
        if (pred, args) in self.all:
            return False
        self.all.add((pred, args))
        self.by_pred.setdefault(pred, []).append(args)
        for i, a in enumerate(args):
            self.index.setdefault((pred, i, a), []).append(args)
        return True


class _Schema:
    """An action prepared for joining."""

    def __init__(self, a, fluent: set[str]) -> None:
        self.a = a
        self.vars = [v for v, _ in a.params]
        self.types = dict(a.params)
        self.pos_fluent = [lit.atom for lit in a.pre if lit.positive and lit.atom.predicate in fluent]
        self.pos_static = [lit.atom for lit in a.pre if lit.positive and lit.atom.predicate not in fluent]
        self.neg_fluent = [lit.atom for lit in a.pre if not lit.positive and lit.atom.predicate in fluent]
        self.neg_static = [lit.atom for lit in a.pre if not lit.positive and lit.atom.predicate not in fluent]
        self.eqs: list[Equality] = a.eqs
        self.orders: dict[int, list[tuple[Atom, bool]]] = {}

    def order(self, trigger: int | None) -> list[tuple[Atom, bool]]:
        """Join order after the trigger literal: greedily the literal sharing most bound variables
        (statics first on ties, they are usually the more selective)."""
        if trigger in self.orders:
            return self.orders[trigger]
        rest = [(x, True) for i, x in enumerate(self.pos_fluent) if i != trigger] + [
            (x, False) for x in self.pos_static
        ]
        bound = set(self.pos_fluent[trigger].args) if trigger is not None else set()
        out = []
        while rest:
            best = max(
                range(len(rest)),
                key=lambda i: (sum(1 for x in rest[i][0].args if x in bound or not x.startswith("?")), not rest[i][1]),
            )
            lit = rest.pop(best)
            out.append(lit)
            bound |= set(lit[0].args)
        self.orders[trigger] = out
        return out


def _unify(args: tuple[str, ...], fact: tuple[str, ...], b: dict[str, str], types_ok) -> dict[str, str] | None:
    nb = None
    for x, v in zip(args, fact, strict=True):
        if x[0] != "?":
            if x != v:
                return None
            continue
        cur = b.get(x) if nb is None else nb.get(x)
        if cur is None:
            if not types_ok(x, v):
                return None
            if nb is None:
                nb = dict(b)
            nb[x] = v
        elif cur != v:
            return None
    return nb if nb is not None else b


def ground(domain: Domain, problem: Problem) -> Task:
    """The reachable, relevant STRIPS task of ``problem``. Raises Unreachable when a goal fact cannot
    be reached even in the delete relaxation (the task is then proven unsolvable)."""
    objects = problem.objects
    obj_types = {o: set(domain.ancestors(t)) for o, t in objects.items()}
    type_objs: dict[str, list[str]] = {}
    for o in sorted(objects):
        for t in obj_types[o]:
            type_objs.setdefault(t, []).append(o)

    fluent = {x.predicate for a in domain.actions for x in a.add + a.delete}
    statics, reach = _Store(), _Store()
    for atom in problem.init:
        (reach if atom.predicate in fluent else statics).add(atom.predicate, atom.args)
    schemas = [_Schema(a, fluent) for a in domain.actions]

    def types_ok_for(s: _Schema):
        types = s.types

        def ok(var: str, obj: str) -> bool:
            return types[var] in obj_types[obj]

        return ok

    def matches(atom: Atom, fluent_lit: bool, b: dict[str, str], ok) -> Iterator[dict[str, str]]:
        store = reach if fluent_lit else statics
        cand = None
        for i, x in enumerate(atom.args):
            v = x if x[0] != "?" else b.get(x)
            if v is not None:
                cand = store.index.get((atom.predicate, i, v), ())
                break
        if cand is None:
            cand = store.by_pred.get(atom.predicate, ())
        for fact in cand:
            nb = _unify(atom.args, fact, b, ok)
            if nb is not None:
                yield nb

    def complete(s: _Schema, b: dict[str, str], ok) -> Iterator[tuple[str, ...]]:
        free = [v for v in s.vars if v not in b]

        def rec(i: int, b: dict[str, str]) -> Iterator[tuple[str, ...]]:
            if i == len(free):
                val = lambda x: x if x[0] != "?" else b[x]  # noqa: E731
                for e in s.eqs:
                    if (val(e.left) == val(e.right)) != e.positive:
                        return
                for atom in s.neg_static:
                    if (atom.predicate, tuple(val(x) for x in atom.args)) in statics.all:
                        return
                yield tuple(b[v] for v in s.vars)
                return
            v = free[i]
            for o in type_objs.get(s.types[v], ()):
                nb = dict(b)
                nb[v] = o
                yield from rec(i + 1, nb)

        yield from rec(0, b)

    def join(s: _Schema, order: list[tuple[Atom, bool]], k: int, b: dict[str, str], ok) -> Iterator[tuple[str, ...]]:
        if k == len(order):
            yield from complete(s, b, ok)
            return
        atom, fl = order[k]
        for nb in matches(atom, fl, b, ok):
            yield from join(s, order, k + 1, nb, ok)

    grounded: list[tuple[_Schema, tuple[str, ...]]] = []
    seen: set[tuple[str, tuple[str, ...]]] = set()
    delta: dict[str, list[tuple[str, ...]]] = {p: list(v) for p, v in reach.by_pred.items()}
    first = True
    while delta or first:
        pending: list[Fact] = []
        for s in schemas:
            ok = types_ok_for(s)
            if not s.pos_fluent:
                if not first:
                    continue
                bindings: Iterator[tuple[str, ...]] = join(s, s.order(None), 0, {}, ok)
                runs = [bindings]
            else:
                runs = []
                for j, trig in enumerate(s.pos_fluent):
                    for fact in delta.get(trig.predicate, ()):
                        b0 = _unify(trig.args, fact, {}, ok)
                        if b0 is not None:
                            runs.append(join(s, s.order(j), 0, b0, ok))
            for run in runs:
                for binding in run:
                    key = (s.a.name, binding)
                    if key in seen:
                        continue
                    seen.add(key)
                    grounded.append((s, binding))
                    env = dict(zip(s.vars, binding, strict=True))
                    for atom in s.a.add:
                        pending.append((atom.predicate, tuple(x if x[0] != "?" else env[x] for x in atom.args)))
        first = False
        delta = {}
        for pred, args in pending:
            if reach.add(pred, args):
                delta.setdefault(pred, []).append(args)

    return _to_task(domain, problem, grounded, reach, statics)


def _to_task(domain: Domain, problem: Problem, grounded, reach: _Store, statics: _Store) -> Task:
    def inst(atom: Atom, env: dict[str, str]) -> Fact:
        return atom.predicate, tuple(x if x[0] != "?" else env[x] for x in atom.args)

    # goal: statics are checked now, fluents must be reachable
    goal_pos: list[Fact] = []
    goal_neg: list[Fact] = []
    for e in problem.goal_eqs:
        if (e.left == e.right) != e.positive:
            raise Unreachable(f"goal equality ({e.left} = {e.right}) is false")
    for lit in problem.goal:
        f = (lit.atom.predicate, lit.atom.args)
        is_static = lit.atom.predicate not in {x.predicate for a in domain.actions for x in a.add + a.delete}
        if is_static:
            if (f in statics.all) != lit.positive:
                raise Unreachable(f"goal {'' if lit.positive else 'not '}{_fmt(f)} is static and false")
            continue
        if lit.positive:
            if f not in reach.all:
                raise Unreachable(f"goal fact {_fmt(f)} is unreachable")
            goal_pos.append(f)
        else:
            goal_neg.append(f)

    raw = []
    for s, binding in grounded:
        env = dict(zip(s.vars, binding, strict=True))
        pre = [inst(a, env) for a in s.pos_fluent]
        neg = [f for f in (inst(a, env) for a in s.neg_fluent) if f in reach.all]  # never true: always holds
        add = [inst(a, env) for a in s.a.add]
        dele = [f for f in (inst(a, env) for a in s.a.delete) if f in reach.all]
        add_set = set(add)
        dele = [f for f in dele if f not in add_set]  # STRIPS: add wins over delete
        raw.append((f"({' '.join((s.a.name, *binding))})", pre, neg, add, dele))

    # backward relevance: goal facts, and the preconditions of operators touching relevant facts
    relevant = set(goal_pos) | set(goal_neg)
    changed = True
    while changed:
        changed = False
        for _, pre, neg, add, dele in raw:
            if any(f in relevant for f in add) or any(f in relevant for f in dele):
                for f in (*pre, *neg):
                    if f not in relevant:
                        relevant.add(f)
                        changed = True
    facts = sorted(relevant, key=_fmt)
    idx = {f: i for i, f in enumerate(facts)}

    def m(fs: list[Fact]) -> int:
        out = 0
        for f in fs:
            if f in idx:
                out |= 1 << idx[f]
        return out

    ops = []
    for name, pre, neg, add, dele in sorted(raw, key=lambda r: r[0]):
        a, d, pm = m(add), m(dele), m(pre)
        if d or a & ~pm:  # an operator that changes nothing is never worth applying
            ops.append(Operator(name, pm, m(neg), a, d))
    init = m([(x.predicate, x.args) for x in problem.init])
    return Task(problem.name, [_fmt(f) for f in facts], init, m(goal_pos), ops, goal_neg=m(goal_neg))


def _fmt(f: Fact) -> str:
    return f"({' '.join((f[0], *f[1]))})"
