"""A fast reader for the plain STRIPS subset of PDDL, in front of the `pddl` library.

The `pddl` library (a lark LALR grammar and a transformer building its object model) is the parser of
record: it takes a few hundred milliseconds to import and 50-1,500 ms to parse a typical IPC file, far
more than grounding and searching it. Most files use a small part of the language: STRIPS, typing,
negative preconditions and equality, written plainly. This module reads exactly that part into the
same lifted representation (:class:`planner.pddl_io.RawDomain` / ``RawProblem``) the library's
reading is turned into, and gives up (returns None) on anything else, so that the library decides:

- anything outside the grammar it knows (``:functions``, ``:derived``, ``either``, ``forall``, ``or``,
  numbers, ``:metric``, problem ``:requirements``, sections out of the grammar's order, a bad token);
- anything the library itself would check and might refuse: a duplicate name in a typed list, a name
  that is one of the grammar's keywords, an explicit ``object`` type tag, a type tag without
  ``:typing``, a constant not declared, a requirement outside the supported four;
- an empty ``()`` precondition or effect (the library reads it as an empty ``or``), or none at all
  (the library fails on an action without both).

Where the library is lenient, this reader does what it does: a type hierarchy or ``=`` without the
requirement declared adds it (as :func:`planner.pddl_io._parse_with_lib` does), nested conjunctions
are flattened and duplicate literals dropped keeping the first (the library's ``And``), the init is a
set. The checks after reading (:func:`planner.pddl_io._build_domain`) are shared, and a file this
reader accepts but a check refuses is read again by the library, so errors are always the library
path's. tests/planner/test_pddl_fast.py compares the two readings on every domain and problem in the
repository and on variants built to hit each give-up rule.
"""

from __future__ import annotations

import re

from planner.pddl_io import ROOT_TYPE, Atom, Equality, Literal, RawAction, RawDomain, RawProblem

Sexp = str | list["Sexp"]

#: The words of the library's grammar (grammar.lark): a name equal to one is left to the library,
#: which refuses some of them as names. A superset of the library's symbol table (a test checks).
_GRAMMAR_WORDS = """( ) define domain problem :domain :requirements :types :constants :predicates :functions :action
    :parameters :precondition :effect :derived :objects :init :goal :metric forall exists when object and or
    not imply either oneof = >= > <= < - + * / assign scale-up scale-down increase decrease maximize minimize
    total-cost number :strips :typing :equality :adl :non-deterministic :negative-preconditions
    :disjunctive-preconditions :derived-predicates :conditional-effects :existential-preconditions
    :universal-preconditions :quantified-preconditions :numeric-fluents :fluents :action-costs"""
KEYWORDS = frozenset(_GRAMMAR_WORDS.split())
SUPPORTED = {"strips", "typing", "negative-preconditions", "equality"}
_NAME = re.compile(r"[a-z][a-z0-9_-]*\Z")
_TOKEN = re.compile(r"[()]|[^\s()]+")
_COMMENT = re.compile(r";[^\n]*")
_DOMAIN_SECTIONS = (":requirements", ":types", ":constants", ":predicates")


class _GiveUp(Exception):
    """The file is not in the subset read here: the library reads it."""


def _sexp(text: str) -> Sexp:
    """The one top-level list of ``text`` (already lower-cased), or _GiveUp."""
    stack: list[list[Sexp]] = [[]]
    for tok in _TOKEN.findall(_COMMENT.sub(" ", text)):
        if tok == "(":
            stack.append([])
        elif tok == ")":
            if len(stack) == 1:
                raise _GiveUp
            done = stack.pop()
            stack[-1].append(done)
        else:
            stack[-1].append(tok)
    if len(stack) != 1 or len(stack[0]) != 1 or not isinstance(stack[0][0], list):
        raise _GiveUp
    return stack[0][0]


def _name(x: Sexp) -> str:
    if isinstance(x, str) and _NAME.match(x) and x not in KEYWORDS:
        return x
    raise _GiveUp


def _var(x: Sexp) -> str:
    if isinstance(x, str) and x.startswith("?"):
        _name(x[1:])
        return x
    raise _GiveUp


def _typed(
    items: list[Sexp], item: type[str] | None = None, allow_object: bool = False
) -> list[tuple[str, str | None]]:
    """A typed list ``a b - t c``: [(a, t), (b, t), (c, None)]; _GiveUp on a duplicate, ``either``,
    an explicit ``object`` (unless ``allow_object``: the supertypes in ``:types``) or a malformed list.
    ``item``: variables (``?x``) or names."""
    out: list[tuple[str, str | None]] = []
    pending: list[str] = []
    i = 0
    while i < len(items):
        x = items[i]
        if x == "-":
            if not pending or i + 1 >= len(items):
                raise _GiveUp
            t = items[i + 1]
            t = t if allow_object and t == ROOT_TYPE else _name(t)  # `either`, a list: left to the library
            out += [(p, t) for p in pending]
            pending = []
            i += 2
            continue
        pending.append(_var(x) if item is not None else _name(x))
        i += 1
    out += [(p, None) for p in pending]
    names = [n for n, _ in out]
    if len(set(names)) != len(names):
        raise _GiveUp
    return out


def _either_to_names(items: list[Sexp], types_used: list[str]) -> list[Sexp]:
    """A predicate's typed list with each ``(either t1 t2 ...)`` replaced by its first type, all of
    them noted as used: the planner keeps only a predicate's arity, the library checks every type."""
    out: list[Sexp] = []
    for x in items:
        if isinstance(x, list):
            if len(x) < 2 or x[0] != "either":
                raise _GiveUp
            members = [_name(t) for t in x[1:]]
            types_used += members
            out.append(members[0])
        else:
            out.append(x)
    return out


def _keyed(section: Sexp) -> tuple[str, list[Sexp]]:
    if not isinstance(section, list) or not section or not isinstance(section[0], str):
        raise _GiveUp
    return section[0], section[1:]


def _requirements(args: list[Sexp]) -> set[str]:
    if not args:
        raise _GiveUp
    reqs = set()
    for r in args:
        if not isinstance(r, str) or not r.startswith(":") or r[1:] not in SUPPORTED:
            raise _GiveUp
        reqs.add(r[1:])
    return reqs


class _Conj:
    """A flattened conjunction of literals and (in)equalities, first occurrence of each kept."""

    def __init__(self) -> None:
        self.lits: list[Literal] = []
        self.eqs: list[Equality] = []
        self.seen: set[object] = set()
        self.uses_eq = False

    def add(self, item: Literal | Equality) -> None:
        if item not in self.seen:
            self.seen.add(item)
            (self.lits if isinstance(item, Literal) else self.eqs).append(item)


def _term(x: Sexp, constants: dict[str, str] | None) -> str:
    """A variable, or a name: in a domain a declared constant (the library refuses others)."""
    if isinstance(x, str) and x.startswith("?"):
        if constants is None:  # a variable in a problem: the library's to judge
            raise _GiveUp
        return _var(x)
    n = _name(x)
    if constants is not None and n not in constants:
        raise _GiveUp
    return n


def _atom_or_eq(x: list[Sexp], positive: bool, constants: dict[str, str] | None, conj: _Conj) -> None:
    if not x:
        raise _GiveUp
    if x[0] == "=":
        if len(x) != 3:
            raise _GiveUp
        conj.uses_eq = True
        conj.add(Equality(_term(x[1], constants), _term(x[2], constants), positive))
        return
    conj.add(Literal(Atom(_name(x[0]), tuple(_term(t, constants) for t in x[1:])), positive))


def _gd(x: Sexp, constants: dict[str, str] | None, conj: _Conj) -> None:
    """A goal description of the subset: (and gd*), (not atom), (not (= t t)), atom, (= t t)."""
    if not isinstance(x, list) or not x:
        raise _GiveUp
    head = x[0]
    if head == "and":
        for y in x[1:]:
            _gd(y, constants, conj)
    elif head == "not":
        if len(x) != 2 or not isinstance(x[1], list) or not x[1] or x[1][0] in ("and", "not"):
            raise _GiveUp
        _atom_or_eq(x[1], False, constants, conj)
    else:
        _atom_or_eq(x, True, constants, conj)


def _effect(x: Sexp, constants: dict[str, str], conj: _Conj) -> None:
    """(and p_effect*) or one p_effect, p_effect = atom or (not atom): the library's grammar."""
    if not isinstance(x, list) or not x:
        raise _GiveUp
    for e in x[1:] if x[0] == "and" else [x]:
        if not isinstance(e, list) or not e or e[0] == "and":
            raise _GiveUp
        positive = e[0] != "not"
        if not positive:
            if len(e) != 2 or not isinstance(e[1], list):
                raise _GiveUp
            e = e[1]
        if not e or e[0] in ("=", "not"):  # the library reads `=` as an equality: an error there
            raise _GiveUp
        _atom_or_eq(e, positive, constants, conj)


def _action(args: list[Sexp], constants: dict[str, str], types_used: list[str]) -> tuple[RawAction, bool]:
    if len(args) < 3 or args[1] != ":parameters" or not isinstance(args[2], list):
        raise _GiveUp
    name = _name(args[0])
    params = _typed(args[2], item=str)
    types_used += [t for _, t in params if t is not None]
    rest = args[3:]
    # the grammar makes both optional, but the library (0.5) fails on an action without either
    if len(rest) != 4 or rest[0] != ":precondition" or rest[2] != ":effect" or [] in (rest[1], rest[3]):
        raise _GiveUp
    pre, eff = _Conj(), _Conj()
    _gd(rest[1], constants, pre)
    _effect(rest[3], constants, eff)
    add = [lit.atom for lit in eff.lits if lit.positive]
    delete = [lit.atom for lit in eff.lits if not lit.positive]
    ps = [(v, t or ROOT_TYPE) for v, t in params]
    return (name, ps, pre.lits, pre.eqs, add, delete), pre.uses_eq


def _read_domain(text: str) -> RawDomain:
    top = _sexp(text)
    if len(top) < 2 or top[0] != "define":
        raise _GiveUp
    head, dargs = _keyed(top[1])
    if head != "domain" or len(dargs) != 1:
        raise _GiveUp
    dname = _name(dargs[0])
    reqs: set[str] = set()
    parents: dict[str, str] = {}
    constants: dict[str, str] = {}
    predicates: dict[str, int] = {}
    types_used: list[str] = []
    actions: list[RawAction] = []
    has_hierarchy = uses_eq = False
    stage = 0  # the grammar's order: requirements, types, constants, predicates, then actions
    for section in top[2:]:
        key, args = _keyed(section)
        if key in _DOMAIN_SECTIONS:
            at = _DOMAIN_SECTIONS.index(key) + 1
            if at <= stage or actions:
                raise _GiveUp
            stage = at
            if key == ":requirements":
                reqs = _requirements(args)
            elif key == ":types":
                typed = _typed(args, allow_object=True)
                has_hierarchy = any(t is not None for _, t in typed)
                parents = {n: t or ROOT_TYPE for n, t in typed}  # `object` as a name: _name gave up
            elif key == ":constants":
                typed = _typed(args)
                types_used += [t for _, t in typed if t is not None]
                constants = {n: t or ROOT_TYPE for n, t in typed}
            else:
                if not args:
                    raise _GiveUp
                for p in args:
                    if not isinstance(p, list) or not p:
                        raise _GiveUp
                    pname = _name(p[0])
                    pvars = _typed(_either_to_names(p[1:], types_used), item=str)
                    types_used += [t for _, t in pvars if t is not None]
                    if pname in predicates:
                        raise _GiveUp
                    predicates[pname] = len(pvars)
        elif key == ":action":
            act, eq = _action(args, constants, types_used)
            uses_eq |= eq
            actions.append(act)
        else:
            raise _GiveUp
    # As the library path does (pddl_io._parse_with_lib): a type hierarchy or `=` without its
    # requirement declared adds it.
    if has_hierarchy:
        reqs.add("typing")
    if uses_eq:
        reqs.add("equality")
    declared = set(parents)
    if types_used and "typing" not in reqs:
        raise _GiveUp
    if any(t not in declared for t in types_used):
        raise _GiveUp
    names = [a[0] for a in actions]
    if len(set(names)) != len(names):
        raise _GiveUp
    actions.sort(key=lambda a: a[0])
    return RawDomain(dname, reqs, parents, constants, predicates, actions)


def _read_problem(text: str, domain_requirements: set[str]) -> RawProblem:
    top = _sexp(text)
    if len(top) < 5 or top[0] != "define":
        raise _GiveUp
    head, pargs = _keyed(top[1])
    if head != "problem" or len(pargs) != 1:
        raise _GiveUp
    pname = _name(pargs[0])
    head, dargs = _keyed(top[2])
    if head != ":domain" or len(dargs) != 1:
        raise _GiveUp
    dname = _name(dargs[0])
    sections = top[3:]
    objects: list[tuple[str, str]] = []
    key, args = _keyed(sections[0])
    if key == ":objects":
        typed = _typed(args)
        if any(t is not None for _, t in typed) and "typing" not in domain_requirements:
            raise _GiveUp
        objects = [(n, t or ROOT_TYPE) for n, t in typed]
        sections = sections[1:]
    if len(sections) != 2:
        raise _GiveUp
    key, args = _keyed(sections[0])
    if key != ":init":
        raise _GiveUp
    init: set[Atom] = set()
    for f in args:
        if not isinstance(f, list) or not f or f[0] in ("not", "="):
            raise _GiveUp
        init.add(Atom(_name(f[0]), tuple(_name(t) for t in f[1:])))
    key, args = _keyed(sections[1])
    if key != ":goal" or len(args) != 1:
        raise _GiveUp
    goal = _Conj()
    _gd(args[0], None, goal)
    if goal.uses_eq:  # the library refuses `=` in a problem (its requirement is never in scope there)
        raise _GiveUp
    return RawProblem(pname, dname, objects, sorted(init, key=str), goal.lits, goal.eqs)


def read_domain(text: str) -> RawDomain | None:
    """The domain in ``text`` if it is in the subset read here, else None (the library reads it)."""
    try:
        return _read_domain(text.lower())  # PDDL is case-insensitive; the library reads it lower-cased too
    except (_GiveUp, RecursionError):
        return None


def read_problem(text: str, domain_requirements: set[str]) -> RawProblem | None:
    """The problem in ``text`` if it is in the subset read here, else None (the library reads it)."""
    try:
        return _read_problem(text.lower(), domain_requirements)
    except (_GiveUp, RecursionError):
        return None
