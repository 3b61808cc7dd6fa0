"""PDDL in: parse with the `pddl` library, check what it leaves unchecked, and turn it into a small
lifted representation the grounder works on.

Supported: STRIPS with ``:typing``, ``:negative-preconditions`` and ``:equality`` (a superset of what
pyperplan accepts). Anything else is refused with the file, a line and what is wrong, since a planner
that silently ignores a construct returns wrong plans.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from planner.limits import LimitReached

if TYPE_CHECKING:
    from pddl.parser.base import BaseParser

# The `pddl` library (and lark under it) is imported only when a file goes through it: importing them
# costs more than parsing a typical file on the fast path (planner.pddl_fast).

SUPPORTED_REQUIREMENTS = {"strips", "typing", "negative-preconditions", "equality"}
ROOT_TYPE = "object"


class PlanningInputError(ValueError):
    """Bad planning input; the message names the file, a line where known, and the problem."""

    def __init__(self, path: str, message: str, line: int | None = None) -> None:
        self.path, self.line = path, line
        super().__init__(f"{path}{f':{line}' if line else ''}: {message}")


@dataclass(frozen=True)
class Atom:
    predicate: str
    args: tuple[str, ...]  # variables start with "?"

    def __str__(self) -> str:
        return f"({' '.join((self.predicate, *self.args))})"


@dataclass(frozen=True)
class Literal:
    atom: Atom
    positive: bool = True


@dataclass(frozen=True)
class Equality:
    left: str
    right: str
    positive: bool = True


@dataclass
class ActionSchema:
    name: str
    params: list[tuple[str, str]]  # (?var, type)
    pre: list[Literal]
    eqs: list[Equality]
    add: list[Atom]
    delete: list[Atom]


@dataclass
class Domain:
    name: str
    requirements: set[str]
    parents: dict[str, str]  # type -> parent type
    constants: dict[str, str]  # name -> type
    predicates: dict[str, int]  # name -> arity
    actions: list[ActionSchema]
    path: str = ""

    def ancestors(self, t: str) -> list[str]:
        out = [t]
        while t in self.parents and self.parents[t] != t:
            t = self.parents[t]
            out.append(t)
        if ROOT_TYPE not in out:
            out.append(ROOT_TYPE)
        return out


@dataclass
class Problem:
    name: str
    domain_name: str
    objects: dict[str, str]  # name -> type, constants of the domain included
    init: list[Atom]
    goal: list[Literal]
    goal_eqs: list[Equality] = field(default_factory=list)
    path: str = ""


def _line(text: str, pattern: str) -> int | None:
    m = re.search(pattern, text, re.IGNORECASE)
    return text.count("\n", 0, m.start()) + 1 if m else None


def read_text_file(path: str | Path, what: str = "PDDL") -> str:
    """The file as UTF-8 text. PlanningInputError naming the file (and the line of the first bad
    byte) when it cannot be read or is not text: a bare UnicodeDecodeError names no file, and it is a
    ValueError, so callers printing "error: ..." would show only a byte offset."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise PlanningInputError(str(path), f"cannot read: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise PlanningInputError(
            str(path), f"not a UTF-8 text {what} file: byte 0x{data[exc.start]:02x} at offset {exc.start}", line
        ) from None
    if "\0" in text:
        line = text.count("\n", 0, text.index("\0")) + 1
        raise PlanningInputError(str(path), f"not a text {what} file: it contains NUL bytes", line)
    return text


def _read(path: str | Path) -> str:
    return read_text_file(path)


def _add_requirement(text: str, req: str) -> str:
    m = re.search(r"\(\s*:requirements", text)
    if m:
        return text[: m.end()] + f" :{req}" + text[m.end() :]
    m = re.search(r"\(\s*domain\s+[^\s)]+\s*\)", text)
    if m is None:
        return text
    return text[: m.end()] + f" (:requirements :{req})" + text[m.end() :]


_PARSERS: dict[str, Callable[[str], object]] = {}


def cache_dir() -> Path | None:
    """Where the parser tables are kept between processes (env ROV_CACHE_DIR, else the user's cache
    directory); None if it cannot be made, and then every process builds them anew."""
    root = os.environ.get("ROV_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "rov-autonomy"
    )
    try:
        os.makedirs(root, mode=0o700, exist_ok=True)
    except OSError:
        return None
    return Path(root) if os.access(root, os.W_OK) else None


def _with_cache(cls: type[BaseParser]) -> BaseParser:
    """The library's parser, built with lark's grammar-analysis cache. Building the LALR tables from the
    library's grammar takes 1-3 s per parser kind, in every process that plans (Frigg stalled its first
    real-time step that long; ``rov plan`` spent most of its time there); lark keeps the tables in a file
    keyed by the grammar's hash, so a changed grammar (another ``pddl`` release) is built anew. The
    file is a pickle, so it lives in the user's own cache directory, not in a shared temporary one."""
    import pddl
    from lark import Lark, Transformer
    from pddl.parser import GRAMMAR_FILE, PARSERS_DIRECTORY

    where = cache_dir()
    if where is None:
        return cls()
    parser = cls.__new__(cls)
    Transformer.__init__(parser)
    parser._transformer = cls.transformer_cls()
    parser._parser = Lark(
        GRAMMAR_FILE.read_text(),
        parser="lalr",
        import_paths=[PARSERS_DIRECTORY],
        start=cls.start_symbol,
        transformer=parser._transformer,
        cache=str(where / f"pddl-{cls.start_symbol}-{pddl.__version__}.lark"),
    )
    return parser


def warm_parsers() -> None:
    """Build both parsers now (a service calls this at start-up, before its first real-time step)."""
    _parser("domain")
    _parser("problem")


def _parser(kind: str) -> Callable[[str], object]:
    """Building the library's lark parser costs more than parsing a small file: keep one per kind."""
    if kind not in _PARSERS:
        from pddl.parser.domain import DomainParser
        from pddl.parser.problem import ProblemParser

        _PARSERS[kind] = _with_cache(DomainParser if kind == "domain" else ProblemParser)
    return _PARSERS[kind]


def _parse_with_lib(kind: str, path: str, text: str) -> object:
    import pddl.exceptions

    low = text.lower()  # PDDL is case-insensitive; the library's keywords are not
    for _ in range(len(SUPPORTED_REQUIREMENTS) + 1):
        try:
            parser = _parser(kind)
            # The library's transformer keeps what it read of the last file (its requirements, types,
            # constants and objects) and a file without such a section would be read against them:
            # the same text then parsed differently the second time. Reset it before every file.
            transformer = getattr(parser, "_transformer", None)  # None: a stand-in parser (tests)
            if transformer is not None:
                transformer.__init__()
            return parser(low)
        except pddl.exceptions.PDDLMissingRequirementError as exc:
            _PARSERS.pop(kind, None)  # the library's parser keeps state from a failed parse
            # Like pyperplan, accept a supported feature used without being declared (many IPC
            # files use types without :typing); refuse the rest.
            m = re.search(r":([a-z-]+) not found", str(exc))
            if kind != "domain" or m is None or m.group(1) not in SUPPORTED_REQUIREMENTS:
                raise PlanningInputError(path, f"unsupported requirement: {exc}") from None
            low = _add_requirement(low, m.group(1))
        except (LimitReached, MemoryError):  # not the file's fault: the run's limits ran out mid-parse
            _PARSERS.pop(kind, None)
            raise
        except Exception as exc:
            _PARSERS.pop(kind, None)
            _raise_parse_error(kind, path, exc)
    raise PlanningInputError(path, f"{kind} does not parse: requirements could not be completed")


def _raise_parse_error(kind: str, path: str, exc: Exception) -> None:
    """lark's errors carry line and column; the pddl library's own do not."""
    line = getattr(exc, "line", None)
    col = getattr(exc, "column", None)
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    where = f" (column {col})" if col and col > 0 else ""
    raise PlanningInputError(
        path, f"{kind} does not parse{where}: {msg}", line if line and line > 0 else None
    ) from None


def _name(x: object) -> str:
    return str(x.name if hasattr(x, "name") else x).lower()  # type: ignore[attr-defined]


def _term(t: object) -> str:
    n = _name(t)
    return f"?{n}" if type(t).__name__ == "Variable" else n


def _type_of(tags: frozenset[str], path: str, what: str) -> str:
    if len(tags) > 1:
        raise PlanningInputError(path, f"{what}: 'either' types are not supported")
    return next(iter(tags)).lower() if tags else ROOT_TYPE


def _literals(f: object, path: str, text: str, where: str) -> tuple[list[Literal], list[Equality]]:
    """Flatten a conjunction of literals and (in)equalities; refuse anything else."""
    from pddl.logic.base import And, Not
    from pddl.logic.predicates import EqualTo, Predicate

    lits: list[Literal] = []
    eqs: list[Equality] = []

    def walk(x: object, positive: bool) -> None:
        if x is None:
            return
        if isinstance(x, And):
            if not positive:
                raise PlanningInputError(
                    path, f"{where}: a negated conjunction is not STRIPS", _line(text, r"\(\s*not\s*\(\s*and")
                )
            for op in x.operands:
                walk(op, True)
        elif isinstance(x, Not):
            walk(x.argument, not positive)
        elif isinstance(x, EqualTo):
            eqs.append(Equality(_term(x.left), _term(x.right), positive))
        elif isinstance(x, Predicate):
            lits.append(Literal(Atom(_name(x), tuple(_term(t) for t in x.terms)), positive))
        else:
            kind = type(x).__name__
            raise PlanningInputError(
                path,
                f"{where}: {kind} conditions are not supported (STRIPS, typing, negative preconditions, equality)",
                _line(text, r"\((or|imply|exists|forall|when)\b"),
            )

    walk(f, True)
    return lits, eqs


def _effects(f: object, path: str, text: str, where: str) -> tuple[list[Atom], list[Atom]]:
    lits, eqs = _literals(f, path, text, where)
    if eqs:
        raise PlanningInputError(path, f"{where}: equality in an effect", _line(text, r"\(\s*="))
    return [lit.atom for lit in lits if lit.positive], [lit.atom for lit in lits if not lit.positive]


#: Parsed files are checked by the same code whichever parser read them; the fast path's output for
#: one action: (name, params, pre, eqs, add, delete).
RawAction = tuple[str, list[tuple[str, str]], list[Literal], list[Equality], list[Atom], list[Atom]]


@dataclass
class RawDomain:
    """What a parser read from a domain file, before the checks of :func:`_build_domain`."""

    name: str
    requirements: set[str]
    parents: dict[str, str]
    constants: dict[str, str]
    predicates: dict[str, int]
    actions: list[RawAction]  # sorted by name


@dataclass
class RawProblem:
    """What a parser read from a problem file, before the checks of :func:`_build_problem`."""

    name: str
    domain_name: str
    objects: list[tuple[str, str]]  # (name, type) in the file's order
    init: list[Atom]
    goal: list[Literal]
    goal_eqs: list[Equality]


def _fast_enabled() -> bool:
    """ROV_PDDL_FAST=0 sends every file through the `pddl` library, without the fast reader and
    without the cache of its readings (e.g. to compare the two)."""
    return os.environ.get("ROV_PDDL_FAST", "1") != "0"


#: Bump when the cached form of a reading changes (the key also covers this module's source and the
#: `pddl` release, so a new release or an edit here is a miss, never a stale hit).
READING_CACHE_FORMAT = 1


def _reading_cache_file(kind: str, text: str) -> Path | None:
    """Where the library's reading of ``text`` is kept between processes: ``<cache_dir>/parsed/<key>.json``,
    the key a SHA-256 of the kind, the text, this module and the `pddl` release (its version file, found
    without importing the library). The directory is safe to delete; None when there is no cache."""
    if not _fast_enabled():
        return None
    where = cache_dir()
    if where is None:
        return None
    import hashlib
    import importlib.util

    spec = importlib.util.find_spec("pddl")
    if spec is None or spec.origin is None:
        return None
    h = hashlib.sha256(f"{kind}\0{READING_CACHE_FORMAT}\0".encode())
    for f in (Path(spec.origin).with_name("__version__.py"), Path(__file__)):
        try:
            h.update(f.read_bytes())
        except OSError:
            return None
    h.update(b"\0" + text.encode())
    return where / "parsed" / f"{h.hexdigest()}.json"


def _atoms_json(atoms: list[Atom]) -> list[object]:
    return [[a.predicate, list(a.args)] for a in atoms]


def _lits_json(lits: list[Literal]) -> list[object]:
    return [[lit.atom.predicate, list(lit.atom.args), lit.positive] for lit in lits]


def _eqs_json(eqs: list[Equality]) -> list[object]:
    return [[e.left, e.right, e.positive] for e in eqs]


def _atoms(xs: list) -> list[Atom]:
    return [Atom(str(p), tuple(map(str, args))) for p, args in xs]


def _lits(xs: list) -> list[Literal]:
    return [Literal(Atom(str(p), tuple(map(str, args))), bool(pos)) for p, args, pos in xs]


def _eqs(xs: list) -> list[Equality]:
    return [Equality(str(a), str(b), bool(pos)) for a, b, pos in xs]


def _reading_to_json(raw: RawDomain | RawProblem) -> dict[str, object]:
    if isinstance(raw, RawDomain):
        return {
            "name": raw.name,
            "requirements": sorted(raw.requirements),
            "parents": raw.parents,
            "constants": raw.constants,
            "predicates": raw.predicates,
            "actions": [
                [n, [list(p) for p in ps], _lits_json(pre), _eqs_json(eqs), _atoms_json(add), _atoms_json(dele)]
                for n, ps, pre, eqs, add, dele in raw.actions
            ],
        }
    return {
        "name": raw.name,
        "domain_name": raw.domain_name,
        "objects": [list(o) for o in raw.objects],
        "init": _atoms_json(raw.init),
        "goal": _lits_json(raw.goal),
        "goal_eqs": _eqs_json(raw.goal_eqs),
    }


def _reading_from_json(kind: str, j: dict) -> RawDomain | RawProblem:
    if kind == "domain":
        actions: list[RawAction] = [
            (str(n), [(str(v), str(t)) for v, t in ps], _lits(pre), _eqs(eqs), _atoms(add), _atoms(dele))
            for n, ps, pre, eqs, add, dele in j["actions"]
        ]
        return RawDomain(
            str(j["name"]),
            set(map(str, j["requirements"])),
            dict(j["parents"]),
            dict(j["constants"]),
            {str(k): int(v) for k, v in j["predicates"].items()},
            actions,
        )
    return RawProblem(
        str(j["name"]),
        str(j["domain_name"]),
        [(str(n), str(t)) for n, t in j["objects"]],
        _atoms(j["init"]),
        _lits(j["goal"]),
        _eqs(j["goal_eqs"]),
    )


def _lib_reading(kind: str, path: str, text: str) -> RawDomain | RawProblem:
    """The `pddl` library's reading of ``text``, from the cache when this exact text (and library, and
    reader) was read before. Only readings are kept; a file the library refuses is parsed again, so its
    error is always the library's own."""
    import json

    where = _reading_cache_file(kind, text)
    if where is not None:
        try:
            return _reading_from_json(kind, json.loads(where.read_text()))
        except (OSError, ValueError, KeyError, TypeError, AttributeError):  # a miss, or a damaged entry
            pass
    raw = _raw_domain_from_lib(path, text) if kind == "domain" else _raw_problem_from_lib(path, text)
    if where is not None:
        try:
            where.parent.mkdir(mode=0o700, exist_ok=True)
            tmp = where.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(_reading_to_json(raw)))
            os.replace(tmp, where)  # whole or not at all, for a reader in another process
        except OSError:
            pass
    return raw


def _raw_domain_from_lib(path: str, text: str) -> RawDomain:
    d = _parse_with_lib("domain", path, text)
    reqs = {str(r).lstrip(":").lower() for r in d.requirements}  # type: ignore[attr-defined]
    parents = {str(k).lower(): (str(v).lower() if v else ROOT_TYPE) for k, v in d.types.items()}  # type: ignore[attr-defined]
    constants = {_name(c): _type_of(c.type_tags, path, f"constant {_name(c)}") for c in d.constants}  # type: ignore[attr-defined]
    predicates = {_name(p): len(p.terms) for p in d.predicates}  # type: ignore[attr-defined]
    actions: list[RawAction] = []
    for a in sorted(d.actions, key=_name):  # type: ignore[attr-defined]  # a set: fix the order
        name = _name(a)
        where = f"action {name}"
        params = [(_term(v), _type_of(v.type_tags, path, f"{where} parameter {_term(v)}")) for v in a.parameters]
        pre, eqs = _literals(a.precondition, path, text, f"{where} precondition")
        add, delete = _effects(a.effect, path, text, f"{where} effect")
        actions.append((name, params, pre, eqs, add, delete))
    return RawDomain(_name(d), reqs, parents, constants, predicates, actions)


def _build_domain(raw: RawDomain, path: str, text: str) -> Domain:
    """The checks the `pddl` library leaves undone, on what either parser read."""
    reqs, predicates, constants = raw.requirements, raw.predicates, raw.constants
    bad = sorted(reqs - SUPPORTED_REQUIREMENTS)
    if bad:
        raise PlanningInputError(
            path,
            f"unsupported requirement(s) {', '.join(':' + b for b in bad)}; supported: "
            + ", ".join(":" + s for s in sorted(SUPPORTED_REQUIREMENTS)),
            _line(text, r":requirements"),
        )
    known_types = set(raw.parents) | {ROOT_TYPE}
    actions: list[ActionSchema] = []
    for name, params, pre, eqs, add, delete in raw.actions:
        where = f"action {name}"
        pvars = {v for v, _ in params}
        for v, t in params:
            if t not in known_types:
                raise PlanningInputError(
                    path,
                    f"{where}: parameter {v} has undeclared type {t}",
                    _line(text, rf"\(:action\s+{re.escape(name)}\b"),
                )
        for atom in [lit.atom for lit in pre] + add + delete:
            if atom.predicate not in predicates:
                raise PlanningInputError(
                    path,
                    f"{where}: undeclared predicate {atom.predicate}",
                    _line(text, rf"\(\s*{re.escape(atom.predicate)}[\s)]"),
                )
            if len(atom.args) != predicates[atom.predicate]:
                raise PlanningInputError(
                    path,
                    f"{where}: {atom} has {len(atom.args)} arguments, "
                    f"{atom.predicate} takes {predicates[atom.predicate]}",
                    _line(text, rf"\(\s*{re.escape(atom.predicate)}[\s)]"),
                )
            for x in atom.args:
                if x.startswith("?") and x not in pvars:
                    raise PlanningInputError(
                        path,
                        f"{where}: {atom} uses {x}, which is not a parameter",
                        _line(text, rf"\(:action\s+{re.escape(name)}\b"),
                    )
                if not x.startswith("?") and x not in constants:
                    raise PlanningInputError(
                        path,
                        f"{where}: {atom} uses {x}, which is not a declared constant",
                        _line(text, rf"\(:action\s+{re.escape(name)}\b"),
                    )
        if any(not lit.positive for lit in pre) and "negative-preconditions" not in reqs:
            raise PlanningInputError(
                path, f"{where}: negative precondition without :negative-preconditions", _line(text, r":requirements")
            )
        if eqs and "equality" not in reqs:
            raise PlanningInputError(path, f"{where}: '=' without :equality", _line(text, r":requirements"))
        actions.append(ActionSchema(name, params, pre, eqs, add, delete))
    return Domain(raw.name, reqs, raw.parents, constants, predicates, actions, path)


def _fast_or_none(kind: str, text: str, *args: object) -> object | None:
    """The fast path's reading, or None when it leaves the file to the library."""
    if not _fast_enabled():
        return None
    from planner import pddl_fast

    return pddl_fast.read_domain(text) if kind == "domain" else pddl_fast.read_problem(text, *args)


def parse_domain(path: str | Path) -> Domain:
    return parse_domain_text(_read(str(path)), str(path))


def parse_domain_text(text: str, path: str = "<domain>") -> Domain:
    """A domain from text; ``path`` names it in errors.

    The fast path (:mod:`planner.pddl_fast`) reads the common subset (STRIPS, typing, negative
    preconditions, equality, written plainly); whatever it does not read, and every file it reads but
    that then fails a check, goes through the `pddl` library, the parser of record, whose reading or
    error is the answer. The tests check both give the same domain on every file the fast path reads."""
    raw = _fast_or_none("domain", text)
    if isinstance(raw, RawDomain):
        try:
            return _build_domain(raw, path, text)
        except PlanningInputError:
            pass  # the error, if any, is the library's path's to report
    return _build_domain(_lib_reading("domain", path, text), path, text)  # type: ignore[arg-type]


def parse_problem(path: str | Path, domain: Domain) -> Problem:
    return parse_problem_text(_read(str(path)), domain, str(path))


def _raw_problem_from_lib(path: str, text: str) -> RawProblem:
    from pddl.logic.predicates import Predicate

    p = _parse_with_lib("problem", path, text)
    objects = [(_name(o), _type_of(o.type_tags, path, f"object {_name(o)}")) for o in p.objects]  # type: ignore[attr-defined]
    init = []
    for f in p.init:  # type: ignore[attr-defined]
        if not isinstance(f, Predicate):
            raise PlanningInputError(path, f"init: {f} is not a ground atom", _line(text, r":init"))
        init.append(Atom(_name(f), tuple(_term(t) for t in f.terms)))
    goal, geqs = _literals(p.goal, path, text, "goal")  # type: ignore[attr-defined]
    return RawProblem(_name(p), str(p.domain_name).lower(), objects, init, goal, geqs)  # type: ignore[attr-defined]


def _build_problem(raw: RawProblem, domain: Domain, path: str, text: str) -> Problem:
    dname = raw.domain_name
    if dname != domain.name:
        raise PlanningInputError(path, f"problem is for domain {dname}, not {domain.name}", _line(text, r":domain"))
    objects = dict(domain.constants)
    known_types = set(domain.parents) | {ROOT_TYPE}
    for o, t in raw.objects:
        if t not in known_types:
            raise PlanningInputError(path, f"object {o} has undeclared type {t}", _line(text, rf"\b{re.escape(o)}\b"))
        objects[o] = t

    def check(atom: Atom, where: str) -> Atom:
        if atom.predicate not in domain.predicates:
            raise PlanningInputError(
                path,
                f"{where}: undeclared predicate {atom.predicate}",
                _line(text, rf"\(\s*{re.escape(atom.predicate)}[\s)]"),
            )
        if len(atom.args) != domain.predicates[atom.predicate]:
            raise PlanningInputError(
                path,
                f"{where}: {atom} has the wrong number of arguments",
                _line(text, rf"\(\s*{re.escape(atom.predicate)}[\s)]"),
            )
        for x in atom.args:
            if x not in objects:
                raise PlanningInputError(
                    path, f"{where}: {atom} names undeclared object {x}", _line(text, rf"\b{re.escape(x)}\b")
                )
        return atom

    init = [check(a, "init") for a in raw.init]
    goal = raw.goal
    for lit in goal:
        check(lit.atom, "goal")
    if any(not lit.positive for lit in goal) and "negative-preconditions" not in domain.requirements:
        raise PlanningInputError(
            path, "negative goal without :negative-preconditions in the domain", _line(text, r":goal")
        )
    init.sort(key=str)  # the library hands back sets; a fixed order keeps grounding deterministic
    return Problem(raw.name, dname, objects, init, goal, raw.goal_eqs, path)


def parse_problem_text(text: str, domain: Domain, path: str = "<problem>") -> Problem:
    """A problem from text (the ROV layers generate theirs); ``path`` names it in errors. The fast path
    and the library as for :func:`parse_domain_text`."""
    raw = _fast_or_none("problem", text, domain.requirements)
    if isinstance(raw, RawProblem):
        try:
            return _build_problem(raw, domain, path, text)
        except PlanningInputError:
            pass
    return _build_problem(_lib_reading("problem", path, text), domain, path, text)  # type: ignore[arg-type]
