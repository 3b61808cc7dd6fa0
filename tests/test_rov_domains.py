"""The shipped ROV domains and the problem builder, solved by our planner with every registered search,
heuristic and helpful-action setting: the plans must be the thesis's (tables 7.1 and 7.3)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from common.scenario import load_scenario
from planner.api import load_task, plan_task
from planner.backend import STATUS, PureBackend, default_backend
from planner.heuristics import HEURISTICS
from planner.search import OPTIMAL, SEARCHES, USES_HELPFUL, SearchOptions
from services.frigg_autonomy.planning import rov_tasks as rt
from services.frigg_autonomy.planning import thesis_tables as tt

ROOT = Path(__file__).resolve().parents[1]
TRANSIT_DEMO = ROOT / "scenarios" / "transit_demo.yaml"
DEMO_START = (7036892.0, 570128.0, 10.0)
DEMO_TARGET = (7036902.0, 570125.0, 15.0)
DEMO_END = (7036932.0, 570112.0, 0.0)


def _combos() -> dict[str, tuple[str, str, bool]]:
    """Every registered search x heuristic (breadth-first is blind), plus helpful actions where used."""
    out = {}
    for s in SEARCHES:
        for h in ["blind"] if s == "breadth_first" else HEURISTICS:
            out[f"{s}-{h}"] = (s, h, False)
            if s in USES_HELPFUL and h == "hff":
                out[f"{s}-{h}-helpful"] = (s, h, True)
    return out


METHODS = _combos()
#: Combinations that must return optimal plans: optimal searches with admissible heuristics.
OPTIMAL_METHODS = [m for m, (s, h, _) in METHODS.items() if s in OPTIMAL and HEURISTICS[h].admissible]


class _Task:
    """Our grounded task behind the small interface these tests use."""

    def __init__(self, task: Any) -> None:
        self.task = task
        self.operators = task.operators
        self.initial_state = task.init

    def goal_reached(self, state: int) -> bool:
        return self.task.is_goal(state)


TABLE_7_1 = [
    "(launch rov)",
    "(descent rov v1 v2)",
    "(transit rov h1 h2 v2 target)",
    "(operation rov target h2 v2)",
    "(transit rov h2 h3 v2 target)",
    "(descent rov v2 v3)",
]
TABLE_7_3 = [
    "(approach tool device-site tool-stand)",
    "(putdown new-device tool-stand)",
    "(pickup tool tool-stand)",
    "(approach valve tool-stand valve-panel)",
    "(switch valve on off tool valve-panel)",
    "(approach new-device valve-panel tool-stand)",
    "(putdown tool tool-stand)",
    "(pickup new-device tool-stand)",
    "(approach old-device tool-stand device-site)",
    "(install old-device new-device device-site valve)",
    "(approach tool device-site tool-stand)",
    "(putdown old-device tool-stand)",
    "(pickup tool tool-stand)",
    "(approach valve tool-stand valve-panel)",
    "(switch valve off on tool valve-panel)",
    "(approach old-device valve-panel tool-stand)",
    "(putdown tool tool-stand)",
    "(pickup old-device tool-stand)",
]


def ground(domain: Path, problem: Path | str, tmp_path: Path | None = None) -> Any:
    """Our task from files, or from problem text written to tmp_path."""
    if isinstance(problem, str):
        assert tmp_path is not None
        path = tmp_path / "problem.pddl"
        path.write_text(problem)
        problem = path
    task, reason, _, _ = load_task(domain, problem)
    assert task is not None, reason
    return _Task(task)


def solve(task: Any, method: str = "breadth_first-blind") -> list[str]:
    search, heuristic, helpful = METHODS[method]
    r = plan_task(task.task, search, heuristic, helpful, time_limit_s=30)
    assert r.solved, f"{method} found no plan: {r.reason}"
    return r.plan


def valid(task: Any, plan: list[str]) -> bool:
    """Each step applicable in turn, and the goal reached at the end."""
    ops = {op.name: op for op in task.operators}
    state = task.initial_state
    for step in plan:
        if step not in ops or not ops[step].applicable(state):
            return False
        state = ops[step].apply(state)
    return task.goal_reached(state)


def count_optimal_plans(task: Any) -> tuple[int, int]:
    """(optimal length, number of distinct optimal action sequences), by breadth-first layers."""
    layer: dict[frozenset[str], int] = {task.initial_state: 1}
    seen = {task.initial_state}
    depth = 0
    while layer:
        goals = [n for s, n in layer.items() if task.goal_reached(s)]
        if goals:
            return depth, sum(goals)
        nxt: dict[frozenset[str], int] = {}
        for state, n in layer.items():
            for op in task.operators:
                if op.applicable(state):
                    succ = op.apply(state)
                    if succ not in seen:
                        nxt[succ] = nxt.get(succ, 0) + n
        seen |= nxt.keys()
        layer = nxt
        depth += 1
    raise AssertionError("unsolvable")


# --- shipped problems -------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_global_navigation_table_7_1(method: str) -> None:
    assert solve(ground(rt.GLOBAL_DOMAIN, rt.GLOBAL_TABLE_7_1), method) == TABLE_7_1


@pytest.mark.parametrize("method", METHODS)
def test_global_navigation_starting_at_depth_needs_no_first_descent(method: str) -> None:
    assert solve(ground(rt.GLOBAL_DOMAIN, rt.GLOBAL_AT_DEPTH), method) == [
        "(launch rov)",
        "(transit rov h1 h2 v2 target)",
        "(operation rov target h2 v2)",
        "(transit rov h2 h3 v2 target)",
        "(descent rov v2 v3)",
    ]


def test_table_7_1_is_the_only_optimal_plan() -> None:
    assert count_optimal_plans(ground(rt.GLOBAL_DOMAIN, rt.GLOBAL_TABLE_7_1)) == (6, 1)


@pytest.mark.parametrize("method", OPTIMAL_METHODS)
def test_device_replacement_table_7_3(method: str) -> None:
    assert solve(ground(rt.DEVICE_DOMAIN, rt.DEVICE_TABLE_7_3), method) == TABLE_7_3


@pytest.mark.parametrize("method", [m for m in METHODS if m not in OPTIMAL_METHODS])
def test_device_replacement_satisficing_methods_find_a_valid_plan(method: str) -> None:
    """Satisficing searches need not return table 7.3 (a free Approach ties with Approach(tool) under
    hFF), but their plans must be valid and cannot beat the optimum."""
    task = ground(rt.DEVICE_DOMAIN, rt.DEVICE_TABLE_7_3)
    plan = solve(task, method)
    assert valid(task, plan) and len(plan) >= len(TABLE_7_3)


def test_the_thesis_methods_on_device_replacement() -> None:
    """The presets as the thesis ran them (table 7.4: every method found the 18-step plan)."""
    from planner.api import METHODS as PRESETS

    task = ground(rt.DEVICE_DOMAIN, rt.DEVICE_TABLE_7_3)
    for name, m in PRESETS.items():
        r = plan_task(task.task, m.search, m.heuristic, m.helpful, m.weight)
        assert r.solved and valid(task, r.plan), name
        assert r.length == 18, (name, r.plan)


def test_table_7_3_is_the_only_optimal_plan() -> None:
    assert count_optimal_plans(ground(rt.DEVICE_DOMAIN, rt.DEVICE_TABLE_7_3)) == (18, 1)


def test_table_7_3_plan_reads_as_printed_in_the_thesis() -> None:
    """The PDDL plan names the same things, step by step, as table 7.3 (first argument = what is acted on)."""
    words = {"tool": "tool", "new-device": "new device", "old-device": "old device", "valve": "valve"}
    printed = [s.lower().split("(")[0] for s in tt.TABLE_7_3_PLAN]
    ours = [rt.parse_step(s)[0] for s in TABLE_7_3]
    assert ours == printed
    for step, thesis in zip(TABLE_7_3, tt.TABLE_7_3_PLAN, strict=True):
        assert words[rt.parse_step(step)[1][0]] in thesis.lower()
    assert len(TABLE_7_3) == tt.TABLE_7_4["BFS"]["plan_length"]


@pytest.mark.parametrize("method", METHODS)
def test_local_operation_enough_battery_has_no_charging(method: str) -> None:
    plan = solve(ground(rt.LOCAL_DOMAIN, rt.LOCAL_NORMAL), method)
    assert sorted(plan) == ["(mapping rov area1)", "(sampling rov site1)"]


@pytest.mark.parametrize("method", METHODS)
def test_local_operation_low_battery_charges_first_then_resumes(method: str) -> None:
    plan = solve(ground(rt.LOCAL_DOMAIN, rt.LOCAL_LOW_BATTERY), method)
    assert plan[0] == "(charging rov dock1)"
    assert sorted(plan[1:]) == ["(mapping rov area1)", "(sampling rov site1)"]


# --- algorithms 5-8 ----------------------------------------------------------------------------------------


def facts(problem: str, section: str) -> set[str]:
    """The atoms of ':init' or ':goal' in generated problem text."""
    body = problem.split(f"(:{section}", 1)[1].split("\n", 1)[0]
    return {"(" + a.strip("() ") + ")" for a in body.replace("(and", "").split(")") if a.strip("() ")}


def test_transit_demo_symbols() -> None:
    s = rt.global_symbols(DEMO_START, DEMO_TARGET, DEMO_END)
    assert (s.rov_h, s.rov_v, s.target_h, s.target_v, s.goal_h, s.goal_v) == ("h1", "v1", "h2", "v2", "h3", "v3")
    problem = rt.global_problem_from_scenario(load_scenario(TRANSIT_DEMO))
    assert problem == rt.global_navigation_problem(DEMO_START, DEMO_TARGET, DEMO_END, name="global-transit_demo")
    assert facts(problem, "init") == {
        "(hloc rov h1)",
        "(vloc rov v1)",
        "(hloc target h2)",
        "(vloc target v2)",
        "(not-started rov)",
        "(not-finished target)",
        "(hroute h1 h2)",
        "(hroute h2 h3)",
        "(vroute v1 v2)",
        "(vroute v2 v3)",
    }
    assert facts(problem, "goal") == {"(hloc rov h3)", "(vloc rov v3)", "(started rov)", "(finished target)"}


def test_transit_demo_solves_as_table_7_1_and_maps_to_waypoints(tmp_path: Path) -> None:
    problem = rt.global_problem_from_scenario(load_scenario(TRANSIT_DEMO))
    task = ground(rt.GLOBAL_DOMAIN, problem, tmp_path)
    for method in METHODS:
        assert solve(task, method) == TABLE_7_1, method
    steps = rt.plan_waypoints(TABLE_7_1, rt.global_symbols(DEMO_START, DEMO_TARGET, DEMO_END))
    assert [(st.action, st.waypoint) for st in steps] == [
        ("launch", DEMO_START),
        ("descent", (DEMO_START[0], DEMO_START[1], 15.0)),
        ("transit", DEMO_TARGET),
        ("operation", DEMO_TARGET),
        ("transit", (DEMO_END[0], DEMO_END[1], 15.0)),
        ("descent", DEMO_END),
    ]


START = (0.0, 0.0, 5.0)
TARGET = (10.0, 0.0, 20.0)
END = (20.0, 0.0, 0.0)

# (start, target, end, started, operation_done) -> (symbols rov_h rov_v target_h goal_h goal_v, plan)
EDGE_CASES: dict[str, tuple[tuple[Any, ...], tuple[str, ...], list[str]]] = {
    "target-within-1m-horizontally": (
        (START, (0.6, 0.6, 20.0), END, False, False),
        ("h1", "v1", "h1", "h3", "v3"),
        [
            "(launch rov)",
            "(descent rov v1 v2)",
            "(operation rov target h1 v2)",
            "(transit rov h1 h3 v2 target)",
            "(descent rov v2 v3)",
        ],
    ),
    "end-within-1m-of-start": (
        (START, TARGET, (0.0, 0.9, 5.5), False, False),
        ("h1", "v1", "h2", "h1", "v1"),
        [
            "(launch rov)",
            "(descent rov v1 v2)",
            "(transit rov h1 h2 v2 target)",
            "(operation rov target h2 v2)",
            "(transit rov h2 h1 v2 target)",
            "(descent rov v2 v1)",
        ],
    ),
    "end-within-1m-of-target": (
        (START, TARGET, (10.5, 0.5, 0.0), False, False),
        ("h1", "v1", "h2", "h2", "v3"),
        [
            "(launch rov)",
            "(descent rov v1 v2)",
            "(transit rov h1 h2 v2 target)",
            "(operation rov target h2 v2)",
            "(descent rov v2 v3)",
        ],
    ),
    "start-at-target-depth": (
        ((*START[:2], 19.2), TARGET, END, False, False),
        ("h1", "v2", "h2", "h3", "v3"),
        [
            "(launch rov)",
            "(transit rov h1 h2 v2 target)",
            "(operation rov target h2 v2)",
            "(transit rov h2 h3 v2 target)",
            "(descent rov v2 v3)",
        ],
    ),
    "end-at-target-depth": (
        (START, TARGET, (*END[:2], 20.9), False, False),
        ("h1", "v1", "h2", "h3", "v2"),
        [
            "(launch rov)",
            "(descent rov v1 v2)",
            "(transit rov h1 h2 v2 target)",
            "(operation rov target h2 v2)",
            "(transit rov h2 h3 v2 target)",
        ],
    ),
    "exactly-1m-is-a-different-place": (
        (START, (1.0, 0.0, 20.0), END, False, False),
        ("h1", "v1", "h2", "h3", "v3"),
        TABLE_7_1,
    ),
    "replan-after-the-operation": (
        (START, TARGET, END, True, True),
        ("h1", "v1", "h2", "h3", "v3"),
        ["(descent rov v1 v2)", "(transit rov h1 h3 v2 target)", "(descent rov v2 v3)"],
    ),
    "replan-after-the-operation-above-the-end": (
        ((*END[:2], 12.0), TARGET, END, True, True),
        ("h1", "v1", "h2", "h1", "v3"),
        ["(descent rov v1 v3)"],
    ),
    "all-in-one-place": (
        ((0.0, 0.0, 0.0), (0.5, 0.0, 0.5), (0.0, 0.5, 0.2), True, False),
        ("h1", "v2", "h1", "h1", "v2"),
        ["(operation rov target h1 v2)"],
    ),
}


@pytest.mark.parametrize("case", EDGE_CASES)
def test_one_metre_rule(case: str, tmp_path: Path) -> None:
    (start, target, end, started, done), symbols, plan = EDGE_CASES[case]
    s = rt.global_symbols(start, target, end)
    assert (s.rov_h, s.rov_v, s.target_h, s.goal_h, s.goal_v) == symbols
    problem = rt.global_navigation_problem(start, target, end, started=started, operation_done=done)
    init = facts(problem, "init")
    assert {f"(hloc rov {s.rov_h})", f"(vloc rov {s.rov_v})", f"(hloc target {s.target_h})"} <= init
    assert ("(started rov)" in init) == started and ("(finished target)" in init) == done
    assert facts(problem, "goal") == {f"(hloc rov {s.goal_h})", f"(vloc rov {s.goal_v})"} | {
        "(started rov)",
        "(finished target)",
    }
    task = ground(rt.GLOBAL_DOMAIN, problem, tmp_path)
    for method in ("breadth_first-blind", "astar-hmax", "gbfs-hff", "ehc-hff", "ehc-hff-helpful"):
        assert solve(task, method) == plan, method


def test_vertical_goal_checks_the_target_depth_first() -> None:
    """Algorithm 8: the end is within 1 m of both the start and the target depth -> the target's V2."""
    s = rt.global_symbols((0.0, 0.0, 10.0), (10.0, 0.0, 11.5), (20.0, 0.0, 10.8))
    assert (s.rov_v, s.goal_v) == ("v1", "v2")


def test_horizontal_goal_checks_the_start_first() -> None:
    """Algorithm 6: the end is within 1 m of both the start and the target -> the start's H1."""
    s = rt.global_symbols((0.0, 0.0, 0.0), (1.5, 0.0, 20.0), (0.8, 0.0, 0.0))
    assert (s.target_h, s.goal_h) == ("h2", "h1")


# --- local operation problems -------------------------------------------------------------------------------


def test_local_operation_problem_low_battery_resumes_what_is_left(tmp_path: Path) -> None:
    requested: list[tuple[rt.OperationKind, str]] = [("mapping", "survey"), ("sampling", "site-a")]
    problem = rt.local_operation_problem(requested, battery_low=True, done=["survey"])
    assert facts(problem, "init") == {"(battery-low rov)", "(mapped survey)"}
    assert facts(problem, "goal") == {"(mapped survey)", "(sampled site-a)"}
    task = ground(rt.LOCAL_DOMAIN, problem, tmp_path)
    for method in METHODS:
        assert solve(task, method) == ["(charging rov dock1)", "(sampling rov site-a)"], method


def test_local_operation_problem_matches_the_shipped_ones(tmp_path: Path) -> None:
    requested: list[tuple[rt.OperationKind, str]] = [("mapping", "area1"), ("sampling", "site1")]
    for low, shipped in ((False, rt.LOCAL_NORMAL), (True, rt.LOCAL_LOW_BATTERY)):
        task = ground(rt.LOCAL_DOMAIN, rt.local_operation_problem(requested, battery_low=low), tmp_path)
        assert solve(task) == solve(ground(rt.LOCAL_DOMAIN, shipped))


def test_local_operation_problem_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="PDDL names"):
        rt.local_operation_problem([("mapping", "Area 1")])
    with pytest.raises(ValueError, match="unique"):
        rt.local_operation_problem([("mapping", "a"), ("sampling", "a")])
    with pytest.raises(ValueError, match="not requested"):
        rt.local_operation_problem([("mapping", "a")], done=["b"])
    with pytest.raises(ValueError, match="kinds"):
        rt.local_operation_problem([("welding", "a")])  # type: ignore[list-item]


def test_plan_waypoints_rejects_foreign_actions() -> None:
    with pytest.raises(ValueError, match="global-navigation"):
        rt.plan_waypoints(["(mapping rov area1)"], rt.global_symbols(START, TARGET, END))


# --- the thesis's numbers -----------------------------------------------------------------------------------


def test_thesis_tables_are_consistent() -> None:
    assert len(tt.TABLE_7_1_PLAN) == 6 and len(tt.TABLE_7_3_PLAN) == 18
    for table, length in ((tt.TABLE_7_2, 6), (tt.TABLE_7_4, 18)):
        assert set(table) == set(tt.METHOD_NAMES)
        assert all(row["plan_length"] == length for row in table.values())
    assert set(tt.METHOD_PRESETS) == {m.lower() for m in tt.METHOD_NAMES}
    # derived from the planner's one table, planner.api.METHODS
    assert tt.METHOD_PRESETS["hps"] == {"search": "wastar", "heuristic": "hadd", "helpful": False, "weight": 2.0}
    assert tt.METHOD_PRESETS["hffs"] == {"search": "ehc", "heuristic": "hff", "helpful": True}
    assert tt.MISSION_START_7_2_1 == DEMO_START and tt.MISSION_END_7_2_1 == DEMO_END


@pytest.mark.skipif(default_backend().name != "native", reason=f"C accelerator not in use: {STATUS}")
@pytest.mark.parametrize(
    "problem",
    [
        (rt.GLOBAL_DOMAIN, rt.GLOBAL_TABLE_7_1),
        (rt.GLOBAL_DOMAIN, rt.GLOBAL_AT_DEPTH),
        (rt.LOCAL_DOMAIN, rt.LOCAL_NORMAL),
        (rt.LOCAL_DOMAIN, rt.LOCAL_LOW_BATTERY),
        (rt.DEVICE_DOMAIN, rt.DEVICE_TABLE_7_3),
    ],
    ids=lambda p: p[1].stem,
)
def test_c_accelerator_matches_pure_python_on_the_thesis_problems(problem) -> None:
    """Same plan and the same expanded / generated / evaluated counts on both paths, every combination."""
    task = load_task(*problem)[0]
    for s, h, helpful in METHODS.values():
        runs = []
        for b in (default_backend(), PureBackend()):
            r = SEARCHES[s](task, b.heuristic(h, task), SearchOptions(helpful=helpful, backend=b))
            runs.append((r.solved, r.plan, r.expanded, r.generated, r.evaluated))
        assert runs[0] == runs[1], (s, h, helpful)
