"""The planning library: every registered search x heuristic on IPC tasks, checked by the validator;
optimal searches agree; bad input is named; random tasks (hypothesis) keep all of it honest."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.api import load_task, plan_files, plan_task, resolve
from planner.backend import STATUS, PureBackend, default_backend
from planner.heuristics import HEURISTICS
from planner.pddl_io import PlanningInputError, parse_domain, parse_problem
from planner.search import OPTIMAL, SEARCHES, USES_HELPFUL, SearchOptions
from planner.task import Action, Operator, bits, build_task
from planner.validate import parse_plan_text, validate
from tests.conftest import ROOT

#: IPC tasks as distributed with pyperplan's benchmarks, the ones these tests use (tests/data/pddl/README.md).
PDDL = ROOT / "tests" / "data" / "pddl"
#: Tasks that every combination solves in seconds on a 2-core machine.
SAMPLE = [
    "blocks/task01", "blocks/task03", "gripper/task01", "logistics/task01", "depot/task01", "miconic/task03",
    "rovers/task01", "satellite/task01", "zenotravel/task01", "elevators/task01", "freecell/task01",
]  # fmt: skip


def combos() -> list[tuple[str, str, bool]]:
    out = []
    for s in SEARCHES:
        for h in ["blind"] if s == "breadth_first" else HEURISTICS:
            out.append((s, h, False))
            if s in USES_HELPFUL and h == "hff":
                out.append((s, h, True))
    return out


def files(name: str) -> tuple[Path, Path]:
    dom, task = name.split("/")
    return PDDL / dom / "domain.pddl", PDDL / dom / f"{task}.pddl"


@pytest.fixture(scope="module")
def grounded() -> dict[str, tuple]:
    out = {}
    for name in SAMPLE:
        d, p = files(name)
        task, _, _, _ = load_task(d, p)
        dom = parse_domain(d)
        out[name] = (task, dom, parse_problem(p, dom))
    return out


@pytest.mark.parametrize("combo", combos(), ids=lambda c: f"{c[0]}-{c[1]}{'-helpful' if c[2] else ''}")
@pytest.mark.parametrize("name", SAMPLE)
def test_every_search_and_heuristic_solves_and_the_validator_agrees(name, combo, grounded):
    task, dom, prob = grounded[name]
    r = plan_task(task, *combo, time_limit_s=60)
    assert r.solved, r.reason
    assert r.length == len(r.plan) and r.expanded > 0 and r.generated >= r.expanded - 1
    v = validate(dom, prob, parse_plan_text("\n".join(r.plan)))
    assert v.valid, v.message


@pytest.mark.parametrize("name", SAMPLE)
def test_optimal_searches_agree_on_the_optimal_length(name, grounded):
    task = grounded[name][0]
    lengths = {
        (s, h): plan_task(task, s, h).length for s, h, _ in combos() if s in OPTIMAL and HEURISTICS[h].admissible
    }
    assert len(set(lengths.values())) == 1, lengths
    for s, h, helpful in combos():  # nobody beats the optimum
        r = plan_task(task, s, h, helpful)
        assert r.length >= next(iter(lengths.values()))


def test_runs_are_deterministic():
    d, p = files("logistics/task01")
    a = plan_files(d, p, "gbfs", "hff")
    b = plan_files(d, p, "gbfs", "hff")
    assert (a.plan, a.expanded, a.generated, a.evaluated) == (b.plan, b.expanded, b.generated, b.evaluated)


# ------------------------------------------------------------------ bad input and no plan


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


DOMAIN = """(define (domain door)
  (:requirements :strips :typing :negative-preconditions :equality)
  (:types room)
  (:predicates (at ?r - room) (locked) (link ?a - room ?b - room))
  (:action go :parameters (?a - room ?b - room)
     :precondition (and (at ?a) (link ?a ?b) (not (locked)) (not (= ?a ?b)))
     :effect (and (at ?b) (not (at ?a))))
  (:action lock :parameters () :precondition (not (locked)) :effect (locked)))
"""
PROBLEM = """(define (problem p) (:domain door) (:objects a b c - room)
  (:init (at a) (link a b) (link b c) (link a a))
  (:goal (and (at c) (not (at a)))))
"""


def test_negative_preconditions_and_equality(tmp_path):
    d, p = write(tmp_path, "d.pddl", DOMAIN), write(tmp_path, "p.pddl", PROBLEM)
    for s, h, helpful in combos():
        r = plan_files(d, p, s, h, helpful)
        assert r.plan == ["(go a b)", "(go b c)"], (s, h, r)


def test_locked_door_is_proven_unsolvable(tmp_path):
    d = write(tmp_path, "d.pddl", DOMAIN)
    p = write(tmp_path, "p.pddl", PROBLEM.replace("(link a a))", "(link a a) (locked))"))
    r = plan_files(d, p, "breadth_first", "blind")
    assert not r.solved and r.reason.startswith("proven unsolvable")
    r = plan_files(d, p, "gbfs", "hff")
    assert not r.solved and "unsolvable" in r.reason


def test_unreachable_goal_is_caught_by_grounding(tmp_path):
    d = write(tmp_path, "d.pddl", DOMAIN)
    p = write(tmp_path, "p.pddl", PROBLEM.replace("(link b c)", ""))
    r = plan_files(d, p, "gbfs", "hff")
    assert not r.solved and r.reason == "proven unsolvable: goal fact (at c) is unreachable"


def test_time_limit(tmp_path):
    d, p = files("elevators/task05")
    r = plan_files(d, p, "astar", "blind", time_limit_s=0.2)
    # the limit covers parsing and grounding too: on a loaded machine it may run out before the search (CI
    # once saw it expire while parsing, at a load average of 36 on 2 cores)
    assert not r.solved and r.reason.startswith("time limit 0.2 s reached while ") and r.total_time_s < 5
    assert r.limit == "time" and r.phase in ("parsing", "grounding", "searching")


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda t: t.replace(":equality)", ":equality :conditional-effects)"), "unsupported requirement"),
        (lambda t: t.replace("(at ?b)", "(at ?b ?a)"), "action go: (at ?b ?a) has 2 arguments, at takes 1"),
        (lambda t: t.replace("(locked)) :effect", "(lockd)) :effect"), "undeclared predicate lockd"),
        (lambda t: t.replace("(at ?b) (not", "(at ?z) (not"), "uses ?z, which is not a parameter"),
        (lambda t: t.replace(":effect (locked)))", ":effect (locked))"), "does not parse"),
        (lambda t: t.replace("(not (locked))", "(or (locked) (at ?a))", 1), "unsupported requirement"),
    ],
)
def test_bad_domains_name_the_file_and_problem(tmp_path, edit, expect):
    d = write(tmp_path, "d.pddl", edit(DOMAIN))
    p = write(tmp_path, "p.pddl", PROBLEM)
    with pytest.raises(PlanningInputError) as e:
        plan_files(d, p)
    assert str(e.value).startswith(str(d)) and expect in str(e.value)


def test_parse_error_gives_the_line(tmp_path):
    text = DOMAIN.replace(":effect (and (at ?b)", ":effect (and (at ?b) :oops")
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if ":oops" in ln)
    d = write(tmp_path, "d.pddl", text)
    with pytest.raises(PlanningInputError, match=rf"{d}:{line}: domain does not parse"):
        parse_domain(d)


def test_bad_problems(tmp_path):
    d = write(tmp_path, "d.pddl", DOMAIN)
    for text, expect in [
        (PROBLEM.replace("(:domain door)", "(:domain window)"), "problem is for domain window"),
        (PROBLEM.replace("(link b c)", "(link b d)"), "init: (link b d) names undeclared object d"),
        (PROBLEM.replace("a b c - room", "a b c - hall"), "undeclared type hall"),
    ]:
        with pytest.raises(PlanningInputError, match=re.escape(expect)):
            plan_files(d, write(tmp_path, "p.pddl", text))
    with pytest.raises(PlanningInputError, match="cannot read"):
        plan_files(tmp_path / "none.pddl", tmp_path / "p.pddl")


def test_resolve_checks_choices():
    assert resolve(None, None, "hffs", False, None) == ("ehc", "hff", True, 1.0)
    assert resolve("astar", "hmax", "hffs", False, None)[:2] == ("astar", "hmax")  # explicit wins
    for bad in [("dfs", None, None), (None, "lmcut", None), (None, None, "xyz")]:
        with pytest.raises(ValueError, match="unknown"):
            resolve(bad[0], bad[1], bad[2], False, None)
    with pytest.raises(ValueError, match="helpful actions need"):
        resolve("astar", "hff", None, True, None)


# ------------------------------------------------------------------ command line


def rov(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rov.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)  # fmt: skip


def test_rov_plan_json_and_ipc_output(tmp_path):
    d, p = files("blocks/task01")
    out = rov("plan", str(d), str(p), "--method", "ffs", "--json")
    assert out.returncode == 0
    j = json.loads(out.stdout)
    for k in ("solved", "plan", "length", "expanded", "generated", "evaluated", "parse_time_s", "ground_time_s",
              "search_time_s", "total_time_s"):  # fmt: skip
        assert k in j
    assert j["solved"] and j["length"] == len(j["plan"]) == 6
    ipc = rov("plan", str(d), str(p), "--search", "astar", "--heuristic", "hmax")
    assert ipc.returncode == 0 and len(ipc.stdout.splitlines()) == 6
    plan = write(tmp_path, "plan.txt", ipc.stdout)
    assert rov("validate", str(d), str(p), str(plan)).returncode == 0
    lines = ipc.stdout.splitlines()
    bad = write(tmp_path, "bad.txt", "\n".join(lines[1:]))
    v = rov("validate", str(d), str(p), str(bad))
    assert v.returncode == 1 and v.stderr.startswith("step 1 (")


def test_rov_plan_exit_codes(tmp_path):
    d = write(tmp_path, "d.pddl", DOMAIN)
    p = write(tmp_path, "p.pddl", PROBLEM.replace("(link a a))", "(link a a) (locked))"))
    r = rov("plan", str(d), str(p), "--method", "bfs")
    assert r.returncode == 1 and "no plan: proven unsolvable" in r.stderr
    r = rov("plan", str(d), str(tmp_path / "missing.pddl"))
    assert r.returncode == 2 and "cannot read" in r.stderr
    r = rov("plan", str(d), str(p), "--search", "dfs")
    assert r.returncode == 2 and "unknown search 'dfs'" in r.stderr
    r = rov("plan", "--list")
    assert r.returncode == 0 and all(s in r.stdout for s in [*SEARCHES, *HEURISTICS, "hffs"])


# ------------------------------------------------------------------ random tasks


@st.composite
def random_tasks(draw):
    n = draw(st.integers(2, 6))
    facts = [f"f{i}" for i in range(n)]
    sub = st.lists(st.sampled_from(facts), max_size=3, unique=True)
    actions = []
    for i in range(draw(st.integers(1, 7))):
        pre, add, dele = draw(sub), draw(sub), draw(sub)
        neg = draw(st.lists(st.sampled_from(facts), max_size=1, unique=True))
        actions.append(Action(f"(a{i})", tuple(pre), tuple(add), tuple(dele), tuple(neg)))
    init = draw(sub)
    goal = draw(st.lists(st.sampled_from(facts), min_size=1, max_size=3, unique=True))
    return build_task("random", init, goal, actions)


def simulate(task, plan: list[str]) -> bool:
    ops = {op.name: op for op in task.operators}
    s = task.init
    for name in plan:
        op = ops[name]
        if not op.applicable(s):
            return False
        s = op.apply(s)
    return task.is_goal(s)


@settings(max_examples=150, deadline=None)
@given(random_tasks())
def test_random_tasks(task):
    truth = plan_task(task, "breadth_first", "blind")
    for s, h, helpful in combos():
        r = plan_task(task, s, h, helpful)
        if truth.solved:
            assert r.solved, (s, h, helpful, r.reason)
            assert simulate(task, r.plan)
            if s in OPTIMAL and HEURISTICS[h].admissible:
                assert r.length == truth.length
            assert r.length >= truth.length
        else:
            assert not r.solved and r.reason in ("proven unsolvable", "dead end"), (s, h, r.reason)


# ------------------------------------------------------------------ layered breadth-first


def _bfs_pair(task, wide: int, numpy_from: int, monkeypatch) -> tuple:
    from planner import search as search_mod
    from planner import task as task_mod
    from planner.heuristics import Blind

    monkeypatch.setattr(search_mod, "WIDE_LAYER", wide)
    monkeypatch.setattr(task_mod, "NUMPY_FROM", numpy_from)
    opt = search_mod.SearchOptions()
    a = search_mod.breadth_first_layered(task, Blind(task), opt)
    b = search_mod.breadth_first_fifo(task, Blind(task), opt)
    return (a.solved, a.plan, a.expanded, a.generated, a.reason), (b.solved, b.plan, b.expanded, b.generated, b.reason)


@st.composite
def wider_tasks(draw):
    """Random tasks with up to 10 facts, so layers get wide; sometimes a negative goal."""
    n = draw(st.integers(3, 10))
    facts = [f"f{i}" for i in range(n)]
    sub = st.lists(st.sampled_from(facts), max_size=3, unique=True)
    actions = []
    for i in range(draw(st.integers(2, 14))):
        pre, add, dele = draw(sub), draw(sub), draw(sub)
        neg = draw(st.lists(st.sampled_from(facts), max_size=1, unique=True))
        actions.append(Action(f"(a{i})", tuple(pre), tuple(add), tuple(dele), tuple(neg)))
    goal = draw(st.lists(st.sampled_from(facts), min_size=1, max_size=3, unique=True))
    rest = [f for f in facts if f not in goal]
    goal_neg = draw(st.lists(st.sampled_from(rest), max_size=1)) if rest else []
    return build_task("wider", draw(sub), goal, actions, goal_neg=goal_neg)


@settings(max_examples=150, deadline=None)
@given(wider_tasks(), st.sampled_from([(1, 1), (1, 10**9), (3, 2), (10**9, 10**9)]))
def test_layered_bfs_matches_fifo_random(task, modes):
    """Wide layers, numpy or not, give the FIFO search's plan, expanded and generated counts."""
    mp = pytest.MonkeyPatch()
    try:
        a, b = _bfs_pair(task, *modes, mp)
    finally:
        mp.undo()
    assert a == b


@pytest.mark.parametrize("name", ["blocks/task01", "logistics/task01", "freecell/task01", "miconic/task03"])
def test_layered_bfs_matches_fifo_ipc(name, monkeypatch):
    d, t = name.split("/")
    task, *_ = load_task(PDDL / d / "domain.pddl", PDDL / d / f"{t}.pddl")
    a, b = _bfs_pair(task, 24, 48, monkeypatch)
    assert a == b and a[0]
    task, *_ = load_task(PDDL / d / "domain.pddl", PDDL / d / f"{t}.pddl")  # fresh memo, no numpy
    a2, _ = _bfs_pair(task, 1, 10**9, monkeypatch)
    assert a2 == b


# ------------------------------------------------------------------ C accelerator against pure Python

#: The backend in use (native unless ROV_PLANNER_PURE=1 or the extension is not built) and the reference.
BACKEND, PURE = default_backend(), PureBackend()
needs_accel = pytest.mark.skipif(BACKEND.name != "native", reason=f"C accelerator not in use: {STATUS}")


def _outcome(task, s: str, h: str, helpful: bool, native: bool) -> tuple:
    """One search on one backend: native (C heuristics, successors, breadth-first) or pure Python."""
    b = BACKEND if native else PURE
    r = SEARCHES[s](task, b.heuristic(h, task), SearchOptions(helpful=helpful, backend=b))
    return r.solved, r.plan, r.expanded, r.generated, r.evaluated, r.reason


def _same_heuristics(task, states) -> None:
    """Every relaxed heuristic gives the same value and helpful actions on both backends."""
    for name in ("hmax", "hadd", "hff"):
        c, p = BACKEND.heuristic(name, task), PURE.heuristic(name, task)
        assert type(c) is not type(p)
        for st_ in states:
            assert c(st_) == p(st_), (name, task.describe(st_))
            if name == "hff":
                assert c.helpful(st_) == p.helpful(st_), task.describe(st_)


def _some_states(task, limit: int) -> list[int]:
    """The first ``limit`` states of a breadth-first sweep, with and without the goal facts."""
    seen, queue = {task.init: None}, [task.init]
    while queue and len(seen) < limit:
        nxt = []
        for s in queue:
            for _, t in task.successors(s):
                if t not in seen and len(seen) < limit:
                    seen[t] = None
                    nxt.append(t)
        queue = nxt
    return [*seen, *(s | task.goal for s in list(seen)[:20])]


@needs_accel
@pytest.mark.parametrize("name", SAMPLE)
def test_native_heuristics_and_searches_match_pure_on_ipc(name, grounded):
    task = grounded[name][0]
    _same_heuristics(task, _some_states(task, 300))
    for s, h, helpful in combos():
        assert _outcome(task, s, h, helpful, True) == _outcome(task, s, h, helpful, False), (s, h, helpful)


@needs_accel
def test_native_successors_match_pure(grounded):
    for task, _, _ in grounded.values():
        fast = BACKEND.successors(task)
        for s in _some_states(task, 200):
            assert fast(s) == task.successors(s)


@needs_accel
@settings(max_examples=150, deadline=None)
@given(st.one_of(random_tasks(), wider_tasks()))
def test_native_matches_pure_on_random_tasks(task):
    states = range(1 << len(task.facts)) if len(task.facts) <= 8 else _some_states(task, 256)
    _same_heuristics(task, states)
    fast = BACKEND.successors(task)
    assert all(fast(s) == task.successors(s) for s in states)
    for s, h, helpful in combos():
        assert _outcome(task, s, h, helpful, True) == _outcome(task, s, h, helpful, False), (s, h, helpful)


@st.composite
def multiword_tasks(draw):
    """A random task whose facts straddle 64-bit words: 70 padding facts, true throughout, sort between
    the task's odd and even facts, so the accelerator's multi-word path (more than 64 facts) is used."""
    base = draw(wider_tasks())
    name = {f: (f"a{f}" if i % 2 else f"z{f}") for i, f in enumerate(base.facts)}

    def names(mask: int) -> tuple[str, ...]:
        return tuple(name[base.facts[i]] for i in bits(mask))

    actions = [Action(op.name, names(op.pre), names(op.add), names(op.delete), names(op.neg)) for op in base.operators]
    pad = [f"m{j:03d}" for j in range(70)]
    return build_task("multiword", [*names(base.init), *pad], names(base.goal), actions, goal_neg=names(base.goal_neg))


@needs_accel
@settings(max_examples=60, deadline=None)
@given(multiword_tasks())
def test_native_matches_pure_on_tasks_of_more_than_64_facts(task):
    assert len(task.facts) > 64
    states = _some_states(task, 256)
    _same_heuristics(task, states)
    fast = BACKEND.successors(task)
    assert all(fast(s) == task.successors(s) for s in states)
    for s, h, helpful in combos():
        assert _outcome(task, s, h, helpful, True) == _outcome(task, s, h, helpful, False), (s, h, helpful)


@needs_accel
@pytest.mark.parametrize("name", ["depot/task02", "elevators/task02"])
def test_native_matches_pure_on_ipc_tasks_of_more_than_64_facts(name):
    task, *_ = load_task(*files(name))
    assert len(task.facts) > 64
    _same_heuristics(task, _some_states(task, 200))
    fast = BACKEND.successors(task)
    assert all(fast(s) == task.successors(s) for s in _some_states(task, 200))
    for s, h, helpful in [
        ("gbfs", "hff", False),
        ("gbfs", "hff", True),
        ("ehc", "hff", True),
        ("wastar", "hadd", False),
    ]:
        assert _outcome(task, s, h, helpful, True) == _outcome(task, s, h, helpful, False)


@needs_accel
def test_native_tables_reject_bad_input():
    task = build_task("t", ["a"], ["b"], [Action("(go)", ("a",), ("b",), ("a",))])
    h = BACKEND.heuristic("hff", task)
    ext = BACKEND.ext  # the C extension planner._accel
    assert h(task.init) == 1 and h(task.goal) == 0
    with pytest.raises(ValueError, match="non-negative"):
        h(-1)
    with pytest.raises(TypeError, match="int bit set"):
        h("a")
    with pytest.raises(ValueError, match=r"operator 0: \.add has fact 5 beyond the task's 2 facts"):
        ext.Tables(2, [Operator("(x)", 1, 0, 1 << 5, 0)], 2, 0)
    with pytest.raises(ValueError, match=r"operator 0: \.pre is not a bit set"):
        ext.Tables(2, [Operator("(x)", -1, 0, 1, 0)], 2, 0)
    with pytest.raises(AttributeError):
        ext.Tables(2, ["not an operator"], 2, 0)
    with pytest.raises(RuntimeError, match="not called"):
        ext.Tables.__new__(ext.Tables).successors(0)
    with pytest.raises(ValueError, match="kind must be"):
        ext.Evaluator(BACKEND.tables(task), 9)
    big = build_task("big", ["f0"], ["f99"], [Action(f"(s{i})", (f"f{i}",), (f"f{i + 1}",)) for i in range(99)])
    with pytest.raises(ValueError, match="beyond the task's facts"):
        BACKEND.heuristic("hadd", big)(1 << 200)
    assert BACKEND.heuristic("hadd", big)(big.init) == 99  # a chain: f_k costs k


def test_a_searched_task_still_copies_and_pickles():
    import copy
    import pickle

    task = build_task("t", ["a"], ["c"], [Action("(ab)", ("a",), ("b",)), Action("(bc)", ("b",), ("c",))])
    first = plan_task(task, "gbfs", "hff")
    for twin in (copy.deepcopy(task), pickle.loads(pickle.dumps(task))):
        assert plan_task(twin, "gbfs", "hff").plan == first.plan == ["(ab)", "(bc)"]


def test_pure_fallback_is_forced_by_the_environment():
    d, p = files("blocks/task01")
    code = (
        "from planner import backend, heuristics; "
        "from planner.api import plan_files; "
        f"r = plan_files({str(d)!r}, {str(p)!r}, 'breadth_first', 'blind'); "
        "b = backend.default_backend(); "
        "print(b.name, b.heuristics['hff'] is heuristics.HFF, r.solved, r.length, backend.STATUS == b.status)"
    )
    env = {**__import__("os").environ, "ROV_PLANNER_PURE": "1"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, check=True)
    assert out.stdout.split() == ["pure", "True", "True", "6", "True"]


def test_the_backend_is_chosen_once_and_injected():
    """The factory picks native or pure; plan_task uses the default unless given one, with the same result."""
    from planner.backend import NativeBackend, load_backend

    assert default_backend() is BACKEND and BACKEND.status == STATUS
    assert isinstance(load_backend(pure=True), PureBackend)
    if BACKEND.name == "native":
        assert isinstance(BACKEND, NativeBackend)
    task, *_ = load_task(*files("blocks/task01"))
    runs = [plan_task(task, "gbfs", "hff", True, backend=b) for b in (None, BACKEND, PURE)]
    assert len({(tuple(r.plan), r.expanded, r.generated, r.evaluated) for r in runs}) == 1


def test_the_planner_imports_without_the_services():
    """planner/ is a package of its own: importing and running it loads nothing of services, rov or common,
    and ``import planner.limits`` (the CLI's argument checks) stays light."""
    code = (
        "import sys, planner.limits; light = 'numpy' not in sys.modules and 'planner.api' not in sys.modules; "
        "import planner; r = planner.plan_task(planner.build_task('t', ['a'], ['b'], [planner.Action('(go)', ('a',), "
        "('b',), ('a',))])); "
        "print(light, r.plan, sorted({m.split('.')[0] for m in sys.modules} & {'services', 'rov', 'common', 'zenoh'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split() == ["True", "['(go)']", "[]"], out.stderr
