"""The fast PDDL reader (planner.pddl_fast) against the `pddl` library, the parser of record: the same
reading of every domain and problem in the repository, the same grounded task and plan, the library's
answer (reading or error) for everything the fast reader leaves to it, and never a file accepted that
the library would read differently or refuse."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner import pddl_fast, pddl_io
from planner.api import plan_task
from planner.grounding import ground
from planner.pddl_io import PlanningInputError
from services.frigg_autonomy.planning import rov_tasks as rt
from tests.conftest import ROOT, TRANSIT_DEMO

PDDL = ROOT / "tests" / "data" / "pddl"
IPC_DOMAINS = sorted(PDDL.glob("*/domain.pddl"))
IPC_TASKS = sorted(PDDL.glob("*/task*.pddl"))
ROV_PAIRS = [
    (rt.GLOBAL_DOMAIN, rt.GLOBAL_TABLE_7_1),
    (rt.GLOBAL_DOMAIN, rt.GLOBAL_AT_DEPTH),
    (rt.LOCAL_DOMAIN, rt.LOCAL_NORMAL),
    (rt.LOCAL_DOMAIN, rt.LOCAL_LOW_BATTERY),
    (rt.DEVICE_DOMAIN, rt.DEVICE_TABLE_7_3),
]
ALL_DOMAINS = IPC_DOMAINS + sorted({d for d, _ in ROV_PAIRS})
ALL_PAIRS = [(t.parent / "domain.pddl", t) for t in IPC_TASKS] + ROV_PAIRS


def _id(p: Path) -> str:
    return f"{p.parent.name}/{p.name}"


def _lib_domain(path: Path) -> pddl_io.Domain:
    text = path.read_text()
    return pddl_io._build_domain(pddl_io._raw_domain_from_lib(str(path), text), str(path), text)


def _lib_problem(path: Path, domain: pddl_io.Domain) -> pddl_io.Problem:
    text = path.read_text()
    return pddl_io._build_problem(pddl_io._raw_problem_from_lib(str(path), text), domain, str(path), text)


@pytest.mark.parametrize("path", ALL_DOMAINS, ids=_id)
def test_the_fast_reader_reads_every_domain_as_the_library_does(path):
    text = path.read_text()
    fast = pddl_fast.read_domain(text)
    assert fast is not None, "the fast path should read this plain STRIPS domain"
    assert fast == pddl_io._raw_domain_from_lib(str(path), text)
    assert pddl_io.parse_domain(path) == _lib_domain(path)


@pytest.mark.parametrize(("domain", "problem"), ALL_PAIRS, ids=lambda p: _id(p))
def test_the_fast_reader_reads_every_problem_as_the_library_does(domain, problem):
    d = _lib_domain(domain)
    text = problem.read_text()
    assert pddl_fast.read_problem(text, d.requirements) is not None
    assert pddl_io.parse_problem(problem, d) == _lib_problem(problem, d)


def _task_view(task):
    return (task.facts, task.init, task.goal, task.goal_neg,
            [(o.name, o.pre, o.neg, o.add, o.delete, o.cost) for o in task.operators])  # fmt: skip


@pytest.mark.parametrize(("domain", "problem"), ALL_PAIRS, ids=lambda p: _id(p))
def test_both_readings_give_the_same_grounded_task_and_plan(domain, problem, monkeypatch):
    def load():
        d = pddl_io.parse_domain(domain)
        return ground(d, pddl_io.parse_problem(problem, d))

    fast = load()
    monkeypatch.setenv("ROV_PDDL_FAST", "0")  # every file through the library
    lib = load()
    assert _task_view(fast) == _task_view(lib)
    assert plan_task(fast, "gbfs", "hff").plan == plan_task(lib, "gbfs", "hff").plan


def test_generated_rov_problems_are_read_as_the_library_reads_them():
    from common.scenario import load_scenario

    texts = [
        (rt.GLOBAL_DOMAIN, rt.global_problem_from_scenario(load_scenario(TRANSIT_DEMO))),
        (rt.GLOBAL_DOMAIN, rt.global_problem_from_scenario(load_scenario(TRANSIT_DEMO), True, True)),
        (rt.LOCAL_DOMAIN, rt.local_operation_problem([("mapping", "area-1"), ("sampling", "s2")], True, ["s2"])),
    ]
    for dpath, text in texts:
        d = _lib_domain(dpath)
        assert pddl_fast.read_problem(text, d.requirements) is not None
        lib = pddl_io._build_problem(pddl_io._raw_problem_from_lib("<p>", text), d, "<p>", text)
        assert pddl_io.parse_problem_text(text, d, "<p>") == lib


PRE = "(and (at ?r ?from) (free ?to))"
DOMAIN = """(define (domain demo)
  (:requirements :strips :typing)
  (:types place - object robot)
  (:constants home - place)
  (:predicates (at ?r - robot ?p - place) (free ?p - place))
  (:action move
    :parameters (?r - robot ?from ?to - place)
    :precondition (and (at ?r ?from) (free ?to))
    :effect (and (at ?r ?to) (not (at ?r ?from)) (free ?from) (not (free ?to)))))
"""


def _outcome(text: str, monkeypatch, fast: bool) -> object:
    monkeypatch.setenv("ROV_PDDL_FAST", "1" if fast else "0")
    try:
        return pddl_io.parse_domain_text(text, "<d>")
    except PlanningInputError as exc:
        return f"error: {exc}"


#: Lenient inputs the library accepts: the fast reader must read them, and the same way.
READ_THE_SAME = {
    "as is": DOMAIN,
    "upper case and comments": DOMAIN.upper().replace("(:ACTION", "; a comment (with a paren\n(:ACTION"),
    "types without :typing": DOMAIN.replace(":strips :typing", ":strips"),
    "no requirements": DOMAIN.replace("(:requirements :strips :typing)", ""),
    "= without :equality": DOMAIN.replace(PRE, "(and (at ?r ?from) (free ?to) (not (= ?from ?to)))"),
    "nested and duplicate conjuncts": DOMAIN.replace(
        "(and (at ?r ?from) (free ?to))", "(and (at ?r ?from) (and (free ?to) (at ?r ?from)) (and))"
    ),
    "duplicate effect": DOMAIN.replace("(free ?from) (not", "(free ?from) (free ?from) (not"),
    "empty and precondition": DOMAIN.replace("(and (at ?r ?from) (free ?to))", "(and)"),
    "single-literal effect": DOMAIN.replace(
        "(and (at ?r ?to) (not (at ?r ?from)) (free ?from) (not (free ?to)))", "(not (free ?to))"
    ),
    "either in a predicate": DOMAIN.replace("(free ?p - place)", "(free ?p - (either place robot))"),
    "negative precondition declared": DOMAIN.replace(":typing)", ":typing :negative-preconditions)").replace(
        PRE, "(and (at ?r ?from) (not (at ?r ?to)))"
    ),
}

#: Inputs the fast reader leaves to the library (which reads or refuses them): its answer is the answer.
LEFT_TO_THE_LIBRARY = {
    "disjunction": DOMAIN.replace("(and (at ?r ?from) (free ?to))", "(or (at ?r ?from) (free ?to))"),
    "adl": DOMAIN.replace(":strips :typing", ":adl"),
    "functions": DOMAIN.replace("(:action", "(:functions (cost)) (:action", 1),
    "sections out of order": DOMAIN.replace("(:constants home - place)\n", "").replace(
        "(:action", "(:constants home - place) (:action"
    ),
    "object parameter": DOMAIN.replace("?from ?to - place)", "?from ?to - object)"),
    "either parameter": DOMAIN.replace("?from ?to - place)", "?from ?to - (either place robot))"),
    "duplicate constant": DOMAIN.replace("home - place", "home home - place"),
    "duplicate action": DOMAIN.replace(
        "(:action move", "(:action move :parameters () :effect (free home)) (:action move", 1
    )
    + "",
    "keyword as a name": DOMAIN.replace("(free ?p - place)", "(free ?p - place) (either ?x)"),
    "empty precondition": DOMAIN.replace("(and (at ?r ?from) (free ?to))", "()"),
    "equality in an effect": DOMAIN.replace("(free ?from) (not", "(= ?from ?to) (not"),
    "undeclared constant": DOMAIN.replace(PRE, "(and (free ?to) (free away))"),
    "a number": DOMAIN.replace(PRE, "(and (free 3))"),
    "unbalanced": DOMAIN + ")",
    "forall": DOMAIN.replace(PRE, "(and (forall (?x - place) (free ?x)))"),
    "no precondition": DOMAIN.replace(f":precondition {PRE}", ""),
    "no effect": DOMAIN.replace(":effect (and (at ?r ?to) (not (at ?r ?from)) (free ?from) (not (free ?to)))", ""),
    "no parameters keyword": DOMAIN.replace(":parameters (?r - robot ?from ?to - place)", ""),
    # read by the fast path but refused by a check: the library path reports the error
    "undeclared predicate": DOMAIN.replace(PRE, "(and (at ?r ?from) (clear ?to))"),
    "wrong arity": DOMAIN.replace(PRE, "(and (at ?r ?from) (free ?to ?r))"),
    "negative precondition undeclared": DOMAIN.replace(PRE, "(and (at ?r ?from) (not (free ?to)))"),
}


READ_THEN_REFUSED = {"undeclared predicate", "wrong arity", "negative precondition undeclared"}


@pytest.mark.parametrize("name", READ_THE_SAME)
def test_lenient_variants_are_read_by_the_fast_path_as_by_the_library(name, monkeypatch):
    text = READ_THE_SAME[name]
    assert pddl_fast.read_domain(text) is not None
    assert pddl_fast.read_domain(text) == pddl_io._raw_domain_from_lib("<d>", text)
    assert _outcome(text, monkeypatch, True) == _outcome(text, monkeypatch, False)


@pytest.mark.parametrize("name", LEFT_TO_THE_LIBRARY)
def test_the_library_answers_for_what_the_fast_path_does_not_read(name, monkeypatch):
    text = LEFT_TO_THE_LIBRARY[name]
    fast_reading = pddl_fast.read_domain(text)
    if name in READ_THEN_REFUSED:  # read, but a check refuses it: the error must be the library path's
        assert fast_reading is not None
        with pytest.raises(PlanningInputError):
            pddl_io._build_domain(fast_reading, "<d>", text)
    else:
        assert fast_reading is None
    assert _outcome(text, monkeypatch, True) == _outcome(text, monkeypatch, False)


PROBLEM = """(define (problem p1) (:domain demo)
  (:objects r1 - robot a b - place)
  (:init (at r1 a) (free b) (free home) (free b))
  (:goal (and (at r1 b) (not (free a)))))
"""
PROBLEM_LEFT_TO_THE_LIBRARY = {
    "requirements": PROBLEM.replace("(:objects", "(:requirements :strips) (:objects"),
    "metric": PROBLEM.replace("(not (free a)))))", "(not (free a)))) (:metric minimize (total-cost)))"),
    "negative init": PROBLEM.replace("(free b))", "(not (free a)))"),
    "equality goal": PROBLEM.replace("(not (free a))", "(not (= a b))"),
    "variable in the goal": PROBLEM.replace("(at r1 b)", "(at r1 ?x)"),
    "duplicate object": PROBLEM.replace("a b - place", "a a b - place"),
    "object type": PROBLEM.replace("a b - place", "a b - object"),
    "undeclared object": PROBLEM.replace("(at r1 b)", "(at r1 c)"),
}


def test_problems_the_fast_path_reads_and_those_it_leaves(monkeypatch):
    d = pddl_io.parse_domain_text(DOMAIN.replace(":typing)", ":typing :negative-preconditions)"))
    assert pddl_fast.read_problem(PROBLEM, d.requirements) is not None

    def outcome(text: str, fast: bool) -> object:
        monkeypatch.setenv("ROV_PDDL_FAST", "1" if fast else "0")
        try:
            return pddl_io.parse_problem_text(text, d)
        except PlanningInputError as exc:
            return f"error: {exc}"

    assert outcome(PROBLEM, True) == outcome(PROBLEM, False)
    for name, text in PROBLEM_LEFT_TO_THE_LIBRARY.items():
        if name != "undeclared object":  # read, then refused by the shared check
            assert pddl_fast.read_problem(text, d.requirements) is None, name
        assert outcome(text, True) == outcome(text, False), name


def test_the_keyword_table_covers_the_librarys_symbols():
    from pddl.parser.symbols import ALL_SYMBOLS

    assert set(ALL_SYMBOLS) <= pddl_fast.KEYWORDS


_TOKENS = re.compile(r"[()]|[^\s()]+")


def _lib_outcome(text: str) -> object:
    try:
        return pddl_io._raw_domain_from_lib("<d>", text)
    except PlanningInputError:
        return "refused"


@settings(max_examples=120, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_whatever_the_fast_path_reads_the_library_reads_the_same(data):
    """Mutations of real domains (a token dropped, duplicated, swapped with a neighbour or replaced by
    another of the file's tokens): when the fast reader reads one, the library must read it the same."""
    path = data.draw(st.sampled_from([*ALL_DOMAINS[:4], rt.LOCAL_DOMAIN]))
    tokens = _TOKENS.findall(re.sub(r";[^\n]*", " ", path.read_text()))
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(tokens) - 1))
        op = data.draw(st.sampled_from(["drop", "dup", "swap", "replace"]))
        if op == "drop":
            del tokens[i]
        elif op == "dup":
            tokens.insert(i, tokens[i])
        elif op == "swap" and i + 1 < len(tokens):
            tokens[i], tokens[i + 1] = tokens[i + 1], tokens[i]
        elif op == "replace":
            tokens[i] = data.draw(st.sampled_from(tokens))
    text = " ".join(tokens)
    fast = pddl_fast.read_domain(text)
    if fast is not None:
        assert _lib_outcome(text) == fast


def test_rov_plan_imports_neither_the_pddl_library_nor_numpy():
    """The CLI on a plain STRIPS task stays light: the fast path, no lark, no numpy, no zenoh."""
    d, p = PDDL / "blocks" / "domain.pddl", PDDL / "blocks" / "task01.pddl"
    code = (
        "import sys, io, contextlib\n"
        "from rov.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
        f"    assert main(['plan', {str(d)!r}, {str(p)!r}]) == 0\n"
        "print(sorted(m for m in ('pddl', 'lark', 'numpy', 'zenoh', 'pydantic') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_librarys_readings_are_cached_by_content_and_a_changed_file_is_read_again(tmp_path, monkeypatch):
    """A file the fast reader leaves to the library (here a problem with its own :requirements) is
    read by the library once; later reads of the same text come from the cache, without the library;
    a changed file, or a damaged entry, is read by the library again."""
    monkeypatch.setenv("ROV_CACHE_DIR", str(tmp_path / "cache"))
    d = pddl_io.parse_domain_text(DOMAIN.replace(":typing)", ":typing :negative-preconditions)"))
    path = tmp_path / "p.pddl"
    path.write_text(PROBLEM.replace("(:objects", "(:requirements :strips) (:objects"))
    assert pddl_fast.read_problem(path.read_text(), d.requirements) is None
    first = pddl_io.parse_problem(path, d)
    entries = list((tmp_path / "cache" / "parsed").glob("*.json"))
    assert len(entries) == 1

    read_by_library = []
    real = pddl_io._raw_problem_from_lib

    def counting(p: str, text: str) -> pddl_io.RawProblem:
        read_by_library.append(p)
        return real(p, text)

    monkeypatch.setattr(pddl_io, "_raw_problem_from_lib", counting)
    assert pddl_io.parse_problem(path, d) == first and read_by_library == []  # from the cache

    path.write_text(path.read_text().replace("a b - place", "a b c - place"))  # the file changes
    changed = pddl_io.parse_problem(path, d)
    assert read_by_library == [str(path)] and changed.objects["c"] == "place" and changed != first
    assert len(list((tmp_path / "cache" / "parsed").glob("*.json"))) == 2

    entries[0].write_text("{not json")  # a damaged entry is a miss, read and written again
    path.write_text(path.read_text().replace("a b c - place", "a b - place"))
    assert pddl_io.parse_problem(path, d) == first and len(read_by_library) == 2
    assert pddl_io.parse_problem(path, d) == first and len(read_by_library) == 2

    monkeypatch.setenv("ROV_PDDL_FAST", "0")  # the library, uncached
    assert pddl_io.parse_problem(path, d) == first and len(read_by_library) == 3


def test_the_librarys_refusals_are_not_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("ROV_CACHE_DIR", str(tmp_path / "cache"))
    text = LEFT_TO_THE_LIBRARY["disjunction"]
    for _ in range(2):
        with pytest.raises(PlanningInputError, match=r"unsupported requirement: .*:disjunctive-preconditions"):
            pddl_io.parse_domain_text(text, "<d>")
    assert not list((tmp_path / "cache").glob("parsed/*.json"))
