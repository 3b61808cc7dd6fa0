"""The planner's limits and input checks (issue 11): the tests' IPC tasks live in the repository; files
that are not text are named; CLI numbers are checked by argparse; time and memory limits bound
parsing, grounding and search, on the C and the pure-Python path, and say which phase ran out."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings

from planner import api, grounding, pddl_fast, pddl_io
from planner import search as search_mod
from planner import task as task_mod
from planner.api import plan_files, plan_task, resolve
from planner.backend import STATUS, PureBackend, default_backend
from planner.heuristics import Blind
from planner.limits import Budget, LimitReached, process_limits
from planner.pddl_io import PlanningInputError, parse_domain
from planner.task import Action, build_task
from planner.validate import validate_files
from rov.cli import build_parser
from tests.conftest import ROOT
from tests.planner.test_planner import DOMAIN, PROBLEM, wider_tasks

DATA = ROOT / "tests" / "data" / "pddl"
BENCH = ROOT / "bench" / "planner_vs_pyperplan.py"
TEST_PLANNER = ROOT / "tests" / "planner" / "test_planner.py"
BLOCKS = DATA / "blocks"
TASK_NAME = re.compile(r"""["'](\w+)/(task\d\d)["']""")


def rov(*args: str, timeout: float = 120, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rov.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env={**os.environ, **(env or {})})  # fmt: skip


def write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


# ------------------------------------------------------------------ 1: the IPC tasks are in the repository


def _load_bench():
    spec = importlib.util.spec_from_file_location("planner_vs_pyperplan", BENCH)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _named_tasks(*sources: Path) -> set[str]:
    return {f"{d}/{t}" for src in sources for d, t in TASK_NAME.findall(src.read_text())}


def test_the_ipc_tasks_the_tests_and_bench_use_are_in_the_repository():
    """A clone alone runs the tests: every task they name is under tests/data/pddl, nothing is read from
    beside the repository, and the folder holds only what is used (plus its README)."""
    from tests.planner import test_planner

    bench = _load_bench()
    for pddl in (test_planner.PDDL, bench.PDDL):
        assert pddl.resolve() == DATA.resolve()
    for src in (TEST_PLANNER, BENCH):
        text = src.read_text()
        assert not re.search(r"ROOT\.parent|\.\./shared|\"shared\" / ", text), src
    used = _named_tasks(TEST_PLANNER, BENCH, Path(__file__))
    assert {*test_planner.SAMPLE, *bench.SMALL, *bench.LARGER} <= used
    for name in used:
        for f in (*test_planner.files(name), *bench.task_files(name)):
            assert f.is_file() and f.resolve().is_relative_to(ROOT.resolve()), f
    present = {str(p.relative_to(DATA).with_suffix("")) for p in DATA.glob("*/task*.pddl")}
    assert present == used, present ^ used
    assert {p.parent.name for p in DATA.glob("*/domain.pddl")} == {n.split("/")[0] for n in used}
    readme = (DATA / "README.md").read_text()
    assert "pyperplan" in readme.lower() and "International Planning Competitions" in readme


def test_the_bench_coverage_root_defaults_to_the_repository_and_can_be_moved(tmp_path, monkeypatch):
    bench = _load_bench()
    monkeypatch.setattr(sys, "argv", ["bench", "--only-coverage"])
    seen: list[Path] = []
    monkeypatch.setattr(bench, "coverage", lambda timeout, per, root: seen.append(root) or True)
    monkeypatch.setitem(sys.modules, "pyperplan", type(sys)("pyperplan"))  # main() only checks it imports
    assert bench.main() == 0
    monkeypatch.setattr(sys, "argv", ["bench", "--only-coverage", "--pddl-root", str(tmp_path)])
    assert bench.main() == 0
    assert seen == [DATA, tmp_path]


# ------------------------------------------------------------------ 2: files that are not text are named

BINARY = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe"


@pytest.mark.parametrize("which", ["domain", "problem"])
def test_rov_plan_names_a_binary_file(tmp_path, which):
    files = {"domain": write(tmp_path, "d.pddl", DOMAIN), "problem": write(tmp_path, "p.pddl", PROBLEM)}
    files[which] = write(tmp_path, "binary.pddl", BINARY)
    r = rov("plan", str(files["domain"]), str(files["problem"]))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(f"error: {files[which]}:") and "not a UTF-8 text PDDL file" in r.stderr, r.stderr


@pytest.mark.parametrize("which", ["domain", "problem", "plan"])
def test_rov_validate_names_a_binary_file(tmp_path, which):
    files = {
        "domain": write(tmp_path, "d.pddl", DOMAIN),
        "problem": write(tmp_path, "p.pddl", PROBLEM),
        "plan": write(tmp_path, "plan.txt", "(go a b)\n(go b c)\n"),
    }
    assert rov("validate", *map(str, files.values())).returncode == 0
    files[which] = write(tmp_path, "binary.bin", BINARY)
    r = rov("validate", *map(str, files.values()))
    assert r.returncode == 2 and r.stderr.startswith(f"error: {files[which]}:"), r.stderr


def test_a_non_utf8_byte_gives_file_and_line(tmp_path):
    latin1 = DOMAIN.replace("(:types room)", "(:types room) ; pi\xe8ce").encode("latin-1")
    d = write(tmp_path, "d.pddl", latin1)
    line = DOMAIN.splitlines().index("  (:types room)") + 1
    bad_byte = rf"^{re.escape(str(d))}:{line}: not a UTF-8 text PDDL file: byte 0xe8"
    with pytest.raises(PlanningInputError, match=bad_byte):
        parse_domain(d)
    nul = write(tmp_path, "n.pddl", DOMAIN.replace("(locked)", "(lock\0ed)", 1))
    with pytest.raises(PlanningInputError, match=rf"^{re.escape(str(nul))}:\d+: not a text PDDL file: .*NUL"):
        parse_domain(nul)
    plan = write(tmp_path, "plan.txt", b"(go a b)\n\xff\n")
    with pytest.raises(PlanningInputError, match=rf"^{re.escape(str(plan))}:2: not a UTF-8 text plan file"):
        validate_files(write(tmp_path, "ok.pddl", DOMAIN), write(tmp_path, "p.pddl", PROBLEM), plan)


# ------------------------------------------------------------------ 3: CLI numbers are checked by argparse


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--time-limit", "-1"),
        ("--time-limit", "0"),
        ("--time-limit", "nan"),
        ("--time-limit", "-inf"),
        ("--time-limit", "soon"),
        ("--weight", "nan"),
        ("--weight", "-1"),
        ("--weight", "0.5"),
        ("--weight", "inf"),
        ("--memory-limit", "0"),
        ("--memory-limit", "-5"),
        ("--memory-limit", "nan"),
    ],
)
def test_bad_numbers_are_refused_by_argparse_naming_the_option(option, value, capsys):
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(["plan", "d.pddl", "p.pddl", f"{option}={value}"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"rov plan: error: argument {option}: " in err and repr(value) in err, err


def test_inf_means_no_limit_and_the_api_refuses_nan():
    a = build_parser().parse_args(["plan", "d", "p", "--time-limit", "inf", "--memory-limit", "inf", "--weight", "2"])
    assert (a.time_limit, a.memory_limit, a.weight) == (math.inf, math.inf, 2.0)
    d, p = BLOCKS / "domain.pddl", BLOCKS / "task01.pddl"
    r = plan_files(d, p, "breadth_first", "blind", time_limit_s=math.inf, memory_limit_mb=math.inf)
    assert r.solved and r.length == 6 and (r.limit, r.phase) == ("", "")
    for bad in ({"time_limit_s": math.nan}, {"time_limit_s": -1.0}, {"memory_limit_mb": math.nan}):
        with pytest.raises(ValueError, match="non-negative"):
            plan_files(d, p, **bad)
    for w in (math.nan, math.inf, 0.5):
        with pytest.raises(ValueError, match="weight must be a finite number of at least 1"):
            resolve("wastar", "hadd", None, False, w)


def test_rov_plan_exits_2_on_a_nan_time_limit():
    r = rov("plan", str(BLOCKS / "domain.pddl"), str(BLOCKS / "task01.pddl"), "--time-limit", "nan")
    assert r.returncode == 2 and "argument --time-limit: must be a positive number of seconds" in r.stderr


# ------------------------------------------------------------------ 4: limits bound parsing, grounding, search

#: 35 objects, one action of 4 parameters whose preconditions hold for every binding: 35**4 = 1 500 625
#: reachable operators and as many facts, and nothing static to prune with. Unbounded, grounding it
#: runs for minutes and gigabytes.
HUGE_DOMAIN = """(define (domain huge) (:requirements :strips :typing) (:types obj)
  (:predicates (p ?x - obj) (q ?a ?b ?c ?d - obj))
  (:action act :parameters (?a ?b ?c ?d - obj)
     :precondition (and (p ?a) (p ?b) (p ?c) (p ?d)) :effect (q ?a ?b ?c ?d)))
"""
HUGE_BINDINGS = 35**4


def huge(tmp_path: Path) -> tuple[Path, Path]:
    objs = " ".join(f"o{i}" for i in range(35))
    init = " ".join(f"(p o{i})" for i in range(35))
    problem = f"(define (problem h) (:domain huge) (:objects {objs} - obj) (:init {init}) (:goal (q o1 o2 o3 o4)))"
    return write(tmp_path, "huge-domain.pddl", HUGE_DOMAIN), write(tmp_path, "huge-problem.pddl", problem)


GROUNDING_PROGRESS = rf"\(\d+ of at most {HUGE_BINDINGS} type-correct action bindings instantiated\)"


def test_rov_plan_time_limit_bounds_grounding(tmp_path):
    d, p = huge(tmp_path)
    t0 = time.monotonic()
    # 3 s: parsing (a cold parser) takes 0.5 s, over 2 s at load 6 on 2 cores; grounding takes minutes
    r = rov("plan", str(d), str(p), "--time-limit", "3", "--json", timeout=60)
    wall = time.monotonic() - t0
    assert r.returncode == 1, r.stderr
    j = json.loads(r.stdout)
    assert not j["solved"] and (j["limit"], j["phase"]) == ("time", "grounding")
    assert re.fullmatch(rf"time limit 3 s reached while grounding {GROUNDING_PROGRESS}", j["reason"]), j["reason"]
    assert 2.9 < j["total_time_s"] < 3.5 and wall < 12  # plus start-up (~0.6 s) and exit, on a loaded machine
    assert f"no plan: {j['reason']}" in r.stderr


def test_rov_plan_memory_limit_bounds_grounding(tmp_path):
    d, p = huge(tmp_path)
    r = rov("plan", str(d), str(p), "--memory-limit", "40", "--time-limit", "60", "--json", timeout=90)
    assert r.returncode == 1, r.stderr
    j = json.loads(r.stdout)
    assert (j["limit"], j["phase"]) == ("memory", "grounding")
    assert re.fullmatch(rf"memory limit 40 MB reached while grounding {GROUNDING_PROGRESS}", j["reason"]), j["reason"]


def test_plan_files_limits_cover_parsing_and_grounding(tmp_path):
    d, p = huge(tmp_path)
    r = plan_files(d, p, time_limit_s=1.0)
    assert (r.solved, r.limit, r.phase) == (False, "time", "grounding") and r.total_time_s < 1.5, r.reason
    assert r.ground_time_s > 0 and r.search_time_s == 0
    r = plan_files(d, p, time_limit_s=0.0)  # nothing left after parsing the domain
    assert (r.limit, r.phase) == ("time", "parsing") and r.reason.startswith("time limit 0 s reached while parsing")


def test_a_limit_inside_the_pddl_parser_is_not_a_parse_error(tmp_path, monkeypatch):
    """The CLI's alarm or an address-space cap can interrupt the pddl library's parser: that is the
    limit, reported in the parsing phase, not "does not parse"."""
    d, p = write(tmp_path, "d.pddl", DOMAIN), write(tmp_path, "p.pddl", PROBLEM)
    for exc, kind, reason in [
        (LimitReached("time"), "time", "time limit 3 s reached while parsing"),
        (MemoryError(), "memory", "out of memory while parsing"),
    ]:

        def boom(*args: object, exc: BaseException = exc) -> None:
            raise exc

        with monkeypatch.context() as m:  # the library's parser (the fast reader off)
            m.setenv("ROV_PDDL_FAST", "0")
            m.setattr(pddl_io, "_parser", lambda kind: boom)
            r = plan_files(d, p, time_limit_s=3)
            assert (r.limit, r.phase, r.reason) == (kind, "parsing", reason)
        with monkeypatch.context() as m:  # the fast reader: neither is taken for "not in its subset"
            m.setattr(pddl_fast, "_read_domain", boom)
            r = plan_files(d, p, time_limit_s=3)
            assert (r.limit, r.phase, r.reason) == (kind, "parsing", reason)


def test_a_memory_error_while_grounding_is_reported_as_such(tmp_path, monkeypatch):
    def exhausted(domain, problem, budget):
        budget.enter("grounding")
        raise MemoryError

    monkeypatch.setattr(api, "ground", exhausted)
    r = plan_files(write(tmp_path, "d.pddl", DOMAIN), write(tmp_path, "p.pddl", PROBLEM), memory_limit_mb=500)
    assert (r.solved, r.limit, r.phase) == (False, "memory", "grounding")
    assert r.reason == "memory limit 500 MB reached while grounding"


def test_grounding_refuses_fact_masks_that_would_not_fit(tmp_path, monkeypatch):
    """Fact masks cost n**2 / 16 bytes for n reachable facts; over the memory left, grounding stops
    before allocating them."""
    monkeypatch.setattr(grounding, "mask_bytes", lambda n: 1 << 60)
    d, p = write(tmp_path, "d.pddl", DOMAIN), write(tmp_path, "p.pddl", PROBLEM)
    r = plan_files(d, p, memory_limit_mb=1000)
    assert (r.limit, r.phase) == ("memory", "grounding")
    assert re.fullmatch(r"memory limit 1000 MB reached while grounding \(numbering \d+ reachable facts would take "
                        r"about \d+ MB more\)", r.reason), r.reason  # fmt: skip
    assert plan_files(d, p).solved  # no limit: no estimate


def test_the_address_space_cap_turns_a_big_allocation_into_memory_error():
    """In a fresh process (the cap is process-wide): under process_limits(memory 50 MB) a 1 GB allocation
    fails, and the previous limit is back afterwards."""
    code = (
        "import resource; from planner.limits import process_limits\n"
        "before = resource.getrlimit(resource.RLIMIT_AS)\n"
        "with process_limits(None, 50):\n"
        "    try:\n        bytearray(1 << 30); print('allocated')\n"
        "    except MemoryError:\n        print('MemoryError')\n"
        "print(resource.getrlimit(resource.RLIMIT_AS) == before, len(bytearray(1 << 28)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.stdout.split() == ["MemoryError", "True", str(1 << 28)], out.stderr


def test_the_alarm_interrupts_code_that_does_not_check():
    t0 = time.monotonic()
    with pytest.raises(LimitReached) as e, process_limits(0.2, None):
        while True:
            sum(range(1000))
    assert e.value.kind == "time" and time.monotonic() - t0 < 2
    done = Budget(0.1)
    done.stopped = True  # e.g. freeing a half-built task after the limit: the alarm leaves it alone
    with process_limits(0.1, None, done):
        end = time.monotonic() + 0.6
        while time.monotonic() < end:
            sum(range(1000))


def test_rov_plan_time_limit_interrupts_the_pddl_parser(tmp_path):
    """The pddl library parses a 350 KB problem in about 4 s and cannot check a deadline: rov plan's
    alarm stops it, reported in the parsing phase. The library's path itself (the fast reader off, no
    cached reading): the fast reader reads this plain STRIPS file well within the limit."""
    objs = " ".join(f"o{i}" for i in range(35))
    init = " ".join(f"(q o{i % 35} o{i // 35 % 35} o{i // 1225 % 35} o{i % 7})" for i in range(20000))
    problem = f"(define (problem h) (:domain huge) (:objects {objs} - obj) (:init {init}) (:goal (q o1 o2 o3 o4)))"
    d, p = write(tmp_path, "d.pddl", HUGE_DOMAIN), write(tmp_path, "p.pddl", problem)
    r = rov("plan", str(d), str(p), "--time-limit", "0.5", "--json", timeout=60,
            env={"ROV_PDDL_FAST": "0", "ROV_CACHE_DIR": str(tmp_path / "cache")})  # fmt: skip
    assert r.returncode == 1, r.stderr
    j = json.loads(r.stdout)
    assert (j["limit"], j["phase"]) == ("time", "parsing") and j["reason"].startswith("time limit 0.5 s reached while")
    assert j["total_time_s"] < 1.5  # 0.5 s + the alarm's 0.25 s grace


def trap(n: int = 24):
    """a and b exclude each other and (make-g) needs both: the goal is reachable in the delete
    relaxation (no heuristic proves it unsolvable) but not really, so every search explores the 2**(n+1)
    states of the n free toggles until a limit stops it."""
    acts = [Action("(set-a)", (), ("a",), ("b",)), Action("(set-b)", (), ("b",), ("a",)),
            Action("(make-g)", ("a", "b"), ("g",))]  # fmt: skip
    for i in range(n):
        acts += [Action(f"(on x{i})", (), (f"x{i}",)), Action(f"(off x{i})", (f"x{i}",), (), (f"x{i}",))]
    return build_task("trap", ["a"], ["g"], acts)


SEARCH_COMBOS = [
    ("breadth_first", "blind", False),
    ("gbfs", "hff", False),
    ("gbfs", "hff", True),
    ("astar", "hmax", False),
    ("wastar", "hadd", False),
    ("ehc", "hff", True),
]


def _combo_id(c: tuple[str, str, bool]) -> str:
    return f"{c[0]}-{c[1]}{'-helpful' if c[2] else ''}"


PATHS = [
    pytest.param(default_backend(), id="C",
                 marks=pytest.mark.skipif(default_backend().name != "native", reason=STATUS)),
    pytest.param(PureBackend(), id="pure"),
]  # fmt: skip


@pytest.mark.parametrize("backend", PATHS)
@pytest.mark.parametrize("combo", SEARCH_COMBOS, ids=_combo_id)
def test_every_search_stops_at_the_time_limit_on_both_paths(combo, backend):
    t0 = time.perf_counter()
    r = plan_task(trap(), *combo, time_limit_s=0.3, backend=backend)
    assert (r.solved, r.limit, r.phase) == (False, "time", "searching"), r.reason
    assert re.fullmatch(r"time limit 0.3 s reached while searching \(\d+ states expanded\)", r.reason)
    assert time.perf_counter() - t0 < 1.5


@pytest.mark.parametrize("backend", PATHS)
@pytest.mark.parametrize("combo", [("breadth_first", "blind", False), ("astar", "blind", False)], ids=_combo_id)
def test_searches_stop_at_the_memory_limit_on_both_paths(combo, backend):
    r = plan_task(trap(), *combo, time_limit_s=60, memory_limit_mb=25, backend=backend)
    assert (r.solved, r.limit, r.phase) == (False, "memory", "searching"), r.reason
    assert r.reason.startswith("memory limit 25 MB reached while searching (") and r.search_time_s < 30


def test_pure_breadth_first_reads_the_clock_within_wide_layers():
    """A layer can hold millions of states; under a deadline it is expanded LAYER_CHUNK states at a time,
    so the limit is not overrun by a whole layer."""
    task = trap()
    sizes: list[int] = []
    took: list[float] = []
    expand = task.expand_layer

    def counting(layer, ends=None):
        sizes.append(len(layer))
        t = time.perf_counter()
        try:
            return expand(layer, ends)
        finally:
            took.append(time.perf_counter() - t)

    task.expand_layer = counting  # type: ignore[method-assign]
    r = plan_task(task, "breadth_first", "blind", time_limit_s=1.0, backend=PureBackend())
    assert r.limit == "time"
    assert max(sizes) <= search_mod.LAYER_CHUNK < r.expanded
    # the overrun is at most the chunk in hand (and the bookkeeping around it), not a layer: measured against
    # the slowest chunk of this very run, so a loaded machine slows both sides (a fixed 2.5 s bound flaked)
    assert r.search_time_s < 1.0 + max(took) + 0.5, (r.search_time_s, max(took))


@settings(max_examples=100, deadline=None)
@given(wider_tasks())
def test_chunked_layers_match_fifo(task):
    """With a (distant) deadline, wide layers go chunk by chunk: plan and counts stay the FIFO search's."""
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(search_mod, "WIDE_LAYER", 2)
        mp.setattr(search_mod, "LAYER_CHUNK", 3)
        mp.setattr(task_mod, "NUMPY_FROM", 4)
        opt = search_mod.SearchOptions(deadline=time.perf_counter() + 1e6)
        a = search_mod.breadth_first_layered(task, Blind(task), opt)
        b = search_mod.breadth_first_fifo(task, Blind(task), search_mod.SearchOptions())
    finally:
        mp.undo()
    assert (a.solved, a.plan, a.expanded, a.generated) == (b.solved, b.plan, b.expanded, b.generated)
    assert a.reason == b.reason


def test_a_budget_spans_the_phases():
    b = Budget(10.0, None)
    assert b.phase == "parsing" and b.search_deadline() == b.deadline
    b.enter("grounding")
    b.enter("searching")
    assert b.phase_seconds("parsing") >= 0 and b.phase_seconds("grounding") >= 0
    assert Budget(None, 100).search_deadline() is not None and Budget().search_deadline() is None
    spent = Budget(0.0)
    spent.enter("searching")
    time.sleep(0.001)
    with pytest.raises(LimitReached, match="time limit reached while searching"):
        spent.check()
