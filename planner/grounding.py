"""Grounding: lifted PDDL -> compact STRIPS task.

Only reachable operators are instantiated: a semi-naive fixpoint over a relaxed exploration (each
round joins every action's preconditions with at least one fact new in the last round), so the work
follows what can happen rather than every type-correct combination of objects, which is where
pyperplan spends minutes on freecell. Static predicates are evaluated here and vanish from the task;
a backward relevance pass then drops operators and effects that cannot matter for the goal.

A :class:`~planner.limits.Budget` bounds the work: a problem can have millions of bindings (35 objects
and 4 parameters: 1.5 million), so the join counts down candidate facts and complete bindings and checks
the budget every ``CHECK_EVERY`` of them, raising LimitReached with how far it got. Without a budget the
countdown never reaches zero.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import reduce
from itertools import product
from math import prod
from operator import attrgetter, itemgetter, or_

from planner.limits import Budget, LimitReached
from planner.pddl_io import Atom, Domain, Equality, Problem
from planner.task import Operator, Task, bits

Fact = tuple[str, tuple[str, ...]]


class Unreachable(Exception):
    """The goal mentions a fact that no sequence of actions can make true."""


#: Join steps (candidate facts tried, complete bindings tested) between two budget checks: a check
#: costs about a microsecond (two with a memory limit), a step about one, so this bounds overshoot to
#: milliseconds at well under 0.1% overhead.
CHECK_EVERY = 4096
#: A countdown that no grounding reaches: no budget, no checks.
_NEVER = 1 << 62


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
        self.inst = _compile(self)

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


def _compile(s: _Schema) -> Callable[[tuple[str, ...]], tuple[list[Fact], ...]]:
    """Build, once per action, a function from a binding tuple to its ground (pre, neg, add, del)
    facts: instantiating thousands of operators through generic per-argument loops was most of
    grounding's time."""
    pos = {v: i for i, v in enumerate(s.vars)}

    def atom_fn(a: Atom) -> Callable[[tuple[str, ...]], Fact]:
        pred, args = a.predicate, a.args
        if all(x[0] == "?" for x in args):
            idx = [pos[x] for x in args]
            if not idx:
                return lambda b: (pred, ())
            if len(idx) == 1:
                i = idx[0]
                return lambda b: (pred, (b[i],))
            get = itemgetter(*idx)
            return lambda b: (pred, get(b))
        spec = [(pos[x], "") if x[0] == "?" else (-1, x) for x in args]
        return lambda b: (pred, tuple(b[i] if i >= 0 else c for i, c in spec))

    groups = [[atom_fn(a) for a in atoms] for atoms in (s.pos_fluent, s.neg_fluent, s.a.add, s.a.delete)]
    g_pre, g_neg, g_add, g_del = groups
    s.static_fns = ([atom_fn(a) for a in s.pos_static], [atom_fn(a) for a in s.neg_static])

    def inst(b: tuple[str, ...]) -> tuple[list[Fact], ...]:
        return [f(b) for f in g_pre], [f(b) for f in g_neg], [f(b) for f in g_add], [f(b) for f in g_del]

    return inst


#: Below this many type-correct bindings in all, enumerating them (as pyperplan does) beats the
#: semi-naive join, whose per-binding overhead dominates on small tasks.
ENUMERATE_LIMIT = 4000


def _enumerate(
    schemas: list[_Schema],
    type_objs: dict[str, list[str]],
    statics: _Store,
    reach: _Store,
    budget: Budget | None = None,
) -> list | None:
    """Ground small tasks by enumeration: every type-correct binding that passes the static and
    equality checks, then a relaxed-reachability fixpoint over those. None if the task is too big."""
    static_facts = statics.all

    def domain(s: _Schema, v: str) -> list[str]:
        # unary static preconditions (the "types as predicates" of untyped domains) filter up front
        objs = type_objs.get(s.types[v], [])
        for a in s.pos_static:
            if a.args == (v,):
                objs = [o for o in objs if (a.predicate, (o,)) in static_facts]
        return objs

    domains = [[domain(s, v) for v in s.vars] for s in schemas]
    total = 0
    for doms in domains:
        n = 1
        for d in doms:
            n *= len(d)
        total += n
    if total > ENUMERATE_LIMIT:
        return None
    cands = []
    for s, doms in zip(schemas, domains, strict=True):
        pos_fns, neg_fns = s.static_fns
        at = {v: i for i, v in enumerate(s.vars)}
        eqs = [(at.get(e.left, -1), e.left, at.get(e.right, -1), e.right, e.positive) for e in s.eqs]
        inst = s.inst
        if not (pos_fns or neg_fns or eqs):  # nothing to check (e.g. blocks): no per-binding tests at all
            cands += [(s, b, inst(b)) for b in product(*doms)]
            continue
        for b in product(*doms):
            if pos_fns and any(f(b) not in static_facts for f in pos_fns):
                continue
            if neg_fns and any(f(b) in static_facts for f in neg_fns):
                continue
            if eqs and any(((b[i] if i >= 0 else x) == (b[j] if j >= 0 else y)) != pos for i, x, j, y, pos in eqs):
                continue
            cands.append((s, b, inst(b)))
    reached = reach.all  # only the fact set is needed from here on, not the join indexes
    covers = reached.issuperset
    todo = cands
    out = []
    while True:
        left = []
        for c in todo:
            facts = c[2]
            if covers(facts[0]):
                out.append(c)
                reached.update(facts[2])
            else:
                left.append(c)
        if len(left) == len(todo):
            return out
        todo = left
        if budget is not None:  # a long chain of enablings takes up to len(cands) rounds
            budget.check(f"{len(out)} of at most {len(cands)} action bindings reachable")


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


def ground(domain: Domain, problem: Problem, budget: Budget | None = None) -> Task:
    """The reachable, relevant STRIPS task of ``problem``. Raises Unreachable when a goal fact cannot
    be reached even in the delete relaxation (the task is then proven unsolvable), LimitReached when
    ``budget`` runs out first."""
    if budget is not None:
        budget.enter("grounding")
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

    total = sum(prod(len(type_objs.get(t, ())) for _, t in s.a.params) for s in schemas)
    grounded: list[tuple[_Schema, tuple[str, ...], tuple]] = []
    countdown = CHECK_EVERY if budget is not None and budget.limited else _NEVER

    def tick() -> None:
        """The countdown reached zero: check the budget (raises LimitReached) and restart it."""
        nonlocal countdown
        countdown = CHECK_EVERY
        budget.check(f"{len(grounded)} of at most {total} type-correct action bindings instantiated")  # type: ignore[union-attr]

    def matches(atom: Atom, fluent_lit: bool, b: dict[str, str], ok) -> Iterator[dict[str, str]]:
        nonlocal countdown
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
            countdown -= 1
            if not countdown:
                tick()
            nb = _unify(atom.args, fact, b, ok)
            if nb is not None:
                yield nb

    def complete(s: _Schema, b: dict[str, str], ok) -> Iterator[tuple[str, ...]]:
        free = [v for v in s.vars if v not in b]

        def rec(i: int, b: dict[str, str]) -> Iterator[tuple[str, ...]]:
            nonlocal countdown
            if i == len(free):
                countdown -= 1
                if not countdown:
                    tick()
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

    limited = budget if countdown != _NEVER else None
    small = _enumerate(schemas, type_objs, statics, reach, limited)
    if small is not None:
        return _to_task(problem, fluent, small, reach, statics, limited)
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
                    facts = s.inst(binding)
                    grounded.append((s, binding, facts))
                    pending.extend(facts[2])
        first = False
        delta = {}
        for pred, args in pending:
            if reach.add(pred, args):
                delta.setdefault(pred, []).append(args)

    return _to_task(problem, fluent, grounded, reach, statics, limited)


def _checked(rows: list, budget: Budget | None, what: str) -> Iterator:
    """``rows``, checking ``budget`` every CHECK_EVERY items (the list itself without a budget, so an
    unlimited run pays nothing)."""
    if budget is None:
        yield from rows
        return
    n = len(rows)
    for k, row in enumerate(rows):
        if k and not k % CHECK_EVERY:  # not at 0: the relevance pass starts dozens of short passes
            budget.check(f"{what}: {k} of {n}")
        yield row


def mask_bytes(n: int) -> int:
    """About what numbering ``n`` facts as one-bit ints costs: fact i's mask takes i / 8 bytes, so
    n**2 / 16 in all, plus an int object and a dict slot per fact. Quadratic: 100 000 facts take
    600 MB, a million 60 GB; checked against the memory limit before allocating."""
    return n * n // 16 + 100 * n


def _to_task(
    problem: Problem, fluent: set[str], grounded, reach: _Store, statics: _Store, budget: Budget | None = None
) -> Task:
    # goal: statics are checked now, fluents must be reachable
    goal_pos: list[Fact] = []
    goal_neg: list[Fact] = []
    for e in problem.goal_eqs:
        if (e.left == e.right) != e.positive:
            raise Unreachable(f"goal equality ({e.left} = {e.right}) is false")
    for lit in problem.goal:
        f = (lit.atom.predicate, lit.atom.args)
        if lit.atom.predicate not in fluent:
            if (f in statics.all) != lit.positive:
                raise Unreachable(f"goal {'' if lit.positive else 'not '}{_fmt(f)} is static and false")
            continue
        if lit.positive:
            if f not in reach.all:
                raise Unreachable(f"goal fact {_fmt(f)} is unreachable")
            goal_pos.append(f)
        else:
            goal_neg.append(f)

    # number the reachable facts (sorted as tuples: deterministic, no string formatting needed)
    facts_all = sorted(reach.all)
    n = len(facts_all)
    if budget is None:
        bit = {f: 1 << i for i, f in enumerate(facts_all)}
    else:
        need = mask_bytes(n)
        if need > budget.memory_left():
            raise LimitReached(
                "memory", budget.phase, f"numbering {n} reachable facts would take about {need / 2**20:.0f} MB more"
            )
        bit = {}
        for lo in range(0, n, CHECK_EVERY):  # fact masks grow with n: a chunk of big ones is slow
            budget.check(f"numbering reachable facts: {lo} of {n}")
            bit.update({f: 1 << i for i, f in enumerate(facts_all[lo : lo + CHECK_EVERY], lo)})
    bit_of = bit.__getitem__

    def m(fs: list[Fact]) -> int:
        """Mask of the reachable facts of ``fs`` (a negative condition or a delete on a never-true fact
        changes nothing: dropped)."""
        out = 0
        for f in fs:
            b = bit.get(f)
            if b is not None:
                out |= b
        return out

    # Preconditions and adds are reachable by construction: their masks are C-level reductions.
    rows = []
    for s, b, (pre, neg, add, dele) in _checked(grounded, budget, "building operator masks"):
        am = reduce(or_, map(bit_of, add), 0)
        try:
            dm = reduce(or_, map(bit_of, dele), 0) & ~am  # STRIPS: add wins over delete
        except KeyError:
            dm = m(dele) & ~am
        rows.append((s, b, reduce(or_, map(bit_of, pre), 0), m(neg) if neg else 0, am, dm))

    # backward relevance from the goal: an operator matters if it adds or deletes a relevant fact, and
    # then its conditions are relevant too; each pass only looks at the operators not yet used
    rel = m(goal_pos) | m(goal_neg)
    left = list(range(len(rows)))
    while True:
        grow = rel
        rest = []
        for k in _checked(left, budget, "relevance pass over operators"):
            row = rows[k]
            if (row[4] | row[5]) & grow:
                grow |= row[2] | row[3]
            else:
                rest.append(k)
        done = grow == rel
        rel, left = grow, rest
        if done:
            break
    unused = set(left)

    # renumber the relevant facts densely (nothing to do when every reachable fact is relevant)
    keep = bits(rel)
    identity = len(keep) == n
    remap = [0] * n
    for new, old in enumerate(keep):
        remap[old] = 1 << new
    re_of = remap.__getitem__

    def dense(mask: int) -> int:
        return mask if identity else reduce(or_, map(re_of, bits(mask & rel)), 0)

    ops = []
    for k, (s, b, pm, nm, am, dm) in enumerate(_checked(rows, budget, "renumbering operators")):
        if k in unused:
            continue
        am, dm = am & rel, dm & rel
        if not dm and not am & ~pm:  # an operator that changes nothing is never worth applying
            continue
        ops.append(Operator(f"({' '.join((s.a.name, *b))})", dense(pm), dense(nm), dense(am), dense(dm)))
    ops.sort(key=attrgetter("name"))
    init = dense(m([(x.predicate, x.args) for x in problem.init]) & rel)
    return Task(
        problem.name, [_fmt(facts_all[i]) for i in keep], init, dense(m(goal_pos)), ops, goal_neg=dense(m(goal_neg))
    )


def _fmt(f: Fact) -> str:
    return f"({' '.join((f[0], *f[1]))})"
