"""Our planner against pyperplan 2.1 on the same problems, side by side in one run.

Baseline: pyperplan 2.1 (a bench-only dependency: pip install pyperplan==2.1), run in this process on
the same files with the matching algorithm and heuristic pairs:

    pyperplan gbf/hff   ~ ours gbfs/hff         pyperplan ehs/hff    ~ ours ehc/hff
    pyperplan astar/hadd ~ ours astar/hadd      pyperplan astar/hmax ~ ours astar/hmax
    pyperplan bfs       ~ ours breadth_first/blind

"search" is heuristic set-up plus search (both sides; ours also builds its flat tables or successor index in it),
"e2e" adds parsing and grounding, each phase timed with perf_counter around the same calls on both
sides, on a freshly parsed and grounded task per run. Each side is run --repeat times interleaved with
the other and its fastest search counts (runs over a second are timed once). Ratios are pyperplan
time / our time. Grounding compares each side's fastest grounding of a task over all its runs (every
pair's). Targets (planner issue): median search speed-up >= 10x for every pair;
grounding no slower than pyperplan's on every task; every thesis problem under 5 ms of search with
every method. `--coverage` also checks that every task pyperplan solves with gbf/hff in 60 s is solved
by ours (slow: it runs pyperplan on every task, in subprocesses with a timeout): the tasks in
tests/data/pddl by default, or every task of a full copy of pyperplan's benchmarks with --pddl-root.

Second baseline: Fast Downward (a bench-only dependency: pip install up-fast-downward, whose wheel
ships the `downward` search binary and the `fast-downward.py` driver), on the gbf/hff sample: FD runs
`fast-downward.py DOMAIN PROBLEM --search "eager_greedy([ff()])"` (eager greedy best-first on hFF, as
our gbfs/hff) and `rov plan DOMAIN PROBLEM` (gbfs/hff by default) runs beside it, each as a subprocess
timed from start to exit with perf_counter ("e2e": interpreter start-up, imports, parsing, grounding or
FD's translation, search, printing the plan), interleaved, the fastest of --repeat kept. "search" is
FD's own "Search time" from its log and ours from `rov plan`'s summary line. Target: `rov plan` end to
end no slower than Fast Downward on every task of the sample. Without the wheel the bench says so and
runs the pyperplan part; `--only-fd` runs just this part.

The IPC tasks are read from tests/data/pddl, which holds exactly the ones named here
(tests/data/pddl/README.md says where they come from).

    python bench/planner_vs_pyperplan.py [--quick] [--coverage [--pddl-root DIR]] [--repeat N] [--only-fd]

Ours runs with the C accelerator when it is built (the first line printed says which path is in use);
ROV_PLANNER_PURE=1 times the pure-Python path instead.
"""

from __future__ import annotations

import argparse
import compileall
import importlib.util
import json
import logging
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner import backend  # noqa: E402
from planner.api import METHODS, load_task, plan_task  # noqa: E402
from services.frigg_autonomy.planning import rov_tasks as rt  # noqa: E402
from services.frigg_autonomy.planning import thesis_tables as tt  # noqa: E402

PDDL = ROOT / "tests" / "data" / "pddl"
PAIRS = {  # name: (pyperplan search, pyperplan heuristic, our search, our heuristic)
    "gbf/hff": ("gbf", "hff", "gbfs", "hff"),
    "ehs/hff": ("ehs", "hff", "ehc", "hff"),
    "astar/hadd": ("astar", "hadd", "astar", "hadd"),
    "astar/hmax": ("astar", "hmax", "astar", "hmax"),
    "bfs": ("bfs", None, "breadth_first", "blind"),
}
THESIS = {
    "table7.1": (rt.GLOBAL_DOMAIN, rt.GLOBAL_TABLE_7_1),
    "at-depth": (rt.GLOBAL_DOMAIN, rt.GLOBAL_AT_DEPTH),
    "local": (rt.LOCAL_DOMAIN, rt.LOCAL_NORMAL),
    "local-lowbat": (rt.LOCAL_DOMAIN, rt.LOCAL_LOW_BATTERY),
    "table7.3": (rt.DEVICE_DOMAIN, rt.DEVICE_TABLE_7_3),
}
# tests/data/pddl tasks every pair solves within a few seconds in pyperplan (measured here); the blind
# and hmax searches get the smaller ones.
SMALL = ["blocks/task01", "blocks/task04", "gripper/task01", "logistics/task01", "depot/task01",
         "miconic/task03", "rovers/task01", "satellite/task01", "zenotravel/task02", "freecell/task01",
         "elevators/task01"]  # fmt: skip
LARGER = ["blocks/task08", "gripper/task03", "logistics/task05", "depot/task02", "miconic/task10",
          "rovers/task05", "satellite/task04", "zenotravel/task05", "freecell/task02", "elevators/task03"]  # fmt: skip
BLIND_OK = set(SMALL) - {"elevators/task01"}


def task_files(name: str) -> tuple[Path, Path]:
    if name in THESIS:
        return THESIS[name]
    dom, t = name.split("/")
    return PDDL / dom / "domain.pddl", PDDL / dom / f"{t}.pddl"


class _Expansions(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.last: int | None = None

    def emit(self, record: logging.LogRecord) -> None:
        m = re.match(r"(\d+) Nodes expanded", record.getMessage())
        if m:
            self.last = int(m.group(1))


def pyperplan_run(domain: Path, problem: Path, search: str, heuristic: str | None) -> dict[str, object]:
    from pyperplan import grounding
    from pyperplan import search as ps
    from pyperplan.heuristics.relaxation import hAddHeuristic, hFFHeuristic, hMaxHeuristic
    from pyperplan.pddl.parser import Parser

    searches = {
        "gbf": ps.greedy_best_first_search,
        "ehs": ps.enforced_hillclimbing_search,
        "astar": ps.astar_search,
        "bfs": ps.breadth_first_search,
    }
    heuristics = {"hff": hFFHeuristic, "hadd": hAddHeuristic, "hmax": hMaxHeuristic}
    counter = _Expansions()
    root = logging.getLogger()
    root.handlers, root.level = [counter], logging.INFO
    t0 = time.perf_counter()
    parser = Parser(str(domain), str(problem))
    prob = parser.parse_problem(parser.parse_domain())
    t1 = time.perf_counter()
    task = grounding.ground(prob)
    t2 = time.perf_counter()
    plan = searches[search](task) if heuristic is None else searches[search](task, heuristics[heuristic](task))
    t3 = time.perf_counter()
    return {"parse": t1 - t0, "ground": t2 - t1, "search": t3 - t2, "e2e": t3 - t0,
            "length": len(plan) if plan is not None else None, "expanded": counter.last}  # fmt: skip


def ours_run(domain: Path, problem: Path, search: str, heuristic: str, helpful: bool = False,
             weight: float = 5.0) -> dict[str, object]:  # fmt: skip
    t0 = time.perf_counter()
    task, reason, tp, tg = load_task(domain, problem)
    if task is None:
        return {"parse": tp, "ground": tg, "search": 0.0, "e2e": time.perf_counter() - t0, "length": None,
                "expanded": 0, "reason": reason}  # fmt: skip
    r = plan_task(task, search, heuristic, helpful, weight)
    return {"parse": tp, "ground": tg, "search": r.search_time_s, "e2e": time.perf_counter() - t0,
            "length": r.length if r.solved else None, "expanded": r.expanded, "generated": r.generated}  # fmt: skip


def best_of(n: int, fn, *args) -> dict[str, object]:
    """The run with the smallest search time of n (timings on a shared machine are noisy upwards)."""
    runs = [fn(*args)]
    while len(runs) < n and runs[0]["e2e"] < 1.0:  # a slow run is long enough to time once
        runs.append(fn(*args))
    return min(runs, key=lambda r: r["search"])


def best_of_pair(n: int, fa, args_a: tuple, fb, args_b: tuple) -> tuple[dict[str, object], dict[str, object]]:
    """Both sides n times, interleaved (a, b, a, b, ...), each side's fastest search kept: a load burst
    then hits both sides alike. A side whose run takes over a second is timed once."""
    ra, rb = [fa(*args_a)], [fb(*args_b)]
    for _ in range(n - 1):
        if ra[0]["e2e"] < 1.0:
            ra.append(fa(*args_a))
        if rb[0]["e2e"] < 1.0:
            rb.append(fb(*args_b))
    best_a, best_b = min(ra, key=lambda r: r["search"]), min(rb, key=lambda r: r["search"])
    # grounding is timed by the same rule, on its own: each side's fastest grounding of these runs
    best_a["ground_best"], best_b["ground_best"] = min(r["ground"] for r in ra), min(r["ground"] for r in rb)
    return best_a, best_b


def fmt_ms(x: float) -> str:
    return f"{x * 1000:8.2f}"


def compare(tasks_by_pair: dict[str, list[str]], repeat: int) -> bool:
    ok = True
    ground_best: dict[str, list[float]] = {}  # task: [pyperplan's fastest grounding, ours], over every pair's runs
    print(f"{'pair':<11} {'task':<18} {'pp search':>9} {'our search':>10} {'x':>6}  {'pp e2e':>8} {'our e2e':>8}"
          f" {'x':>5}  {'pp exp':>7} {'our exp':>7}  {'pp len':>6} {'our len':>7}")  # fmt: skip
    for pair, tasks in tasks_by_pair.items():
        pps, pph, os_, oh = PAIRS[pair]
        ratios = []
        for name in tasks:
            d, p = task_files(name)
            a, b = best_of_pair(repeat, pyperplan_run, (d, p, pps, pph), ours_run, (d, p, os_, oh))
            x = a["search"] / max(b["search"], 1e-9)
            ratios.append(x)
            if name not in THESIS:
                gb = ground_best.setdefault(name, [1e9, 1e9])
                gb[0], gb[1] = min(gb[0], a["ground_best"]), min(gb[1], b["ground_best"])
            same = "=" if a["expanded"] == b["expanded"] else " "
            print(f"{pair:<11} {name:<18} {fmt_ms(a['search'])} {fmt_ms(b['search']):>10} {x:6.1f}  "
                  f"{fmt_ms(a['e2e'])} {fmt_ms(b['e2e'])} {a['e2e'] / b['e2e']:5.1f}  "
                  f"{a['expanded']!s:>7} {b['expanded']!s:>7}{same} {a['length']!s:>6} {b['length']!s:>7}")  # fmt: skip
        med = statistics.median(ratios)
        verdict = "PASS" if med >= 10 else "FAIL"
        ok &= med >= 10
        print(f"{pair:<11} median search speed-up {med:.1f}x (min {min(ratios):.1f}x, max {max(ratios):.1f}x)"
              f"  target >= 10x: {verdict}\n")  # fmt: skip
    ground_ratios = {k: pp / max(ours, 1e-9) for k, (pp, ours) in ground_best.items()}
    slow = {k: v for k, v in ground_ratios.items() if v < 1.0}
    print(f"grounding speed-up vs pyperplan per task: min {min(ground_ratios.values()):.2f}x, median "
          f"{statistics.median(ground_ratios.values()):.1f}x; slower on: {sorted(slow) or 'none'}"
          f"  target no slower on every task: {'PASS' if not slow else 'FAIL'}")  # fmt: skip
    return ok and not slow


def thesis_methods(repeat: int) -> bool:
    """Our four methods on the thesis problems, beside the thesis's tables 7.2 and 7.4."""
    print("\nthesis problems, our four methods (search time incl. heuristic set-up; best of "
          f"{repeat}) beside the thesis's run time / iterations / length:")  # fmt: skip
    ok = True
    for name, table in (("table7.1", tt.TABLE_7_2), ("table7.3", tt.TABLE_7_4), ("local", None),
                        ("local-lowbat", None), ("at-depth", None)):  # fmt: skip
        d, p = task_files(name)
        for m, preset in METHODS.items():
            r = best_of(repeat, ours_run, d, p, preset.search, preset.heuristic, preset.helpful, preset.weight)
            ok &= r["search"] < 0.005
            th = table.get(m.upper()) if table else None
            thesis = (f"   thesis {th['run_time_s'] * 1000:7.2f} ms, {th['iterations']:>3} it, len {th['plan_length']}"
                      if th else "")  # fmt: skip
            print(f"  {name:<13} {m:<5} ours {r['search'] * 1000:6.3f} ms, {r['expanded']:>3} expanded, "
                  f"len {r['length']}{thesis}")  # fmt: skip
    print(f"every thesis problem under 5 ms of search with every method: {'PASS' if ok else 'FAIL'}")
    return ok


def coverage(timeout: float, per_domain: int | None = None, root: Path = PDDL) -> bool:
    """Every task under `root` (one directory per domain) pyperplan's gbf/hff solves in `timeout` s must
    be solved by ours too (the first `per_domain` tasks of each domain, or all)."""
    script = ("import json,sys; sys.path.insert(0, %r); from bench.planner_vs_pyperplan import %s as f; "
              "print(json.dumps(f(*sys.argv[1:3], *sys.argv[3:5])))")  # fmt: skip
    tasks = []
    for dom in sorted(p for p in root.iterdir() if p.is_dir()):
        tasks += sorted(dom.glob("task*.pddl"))[:per_domain]
    missed, solved_pp = [], 0
    for prob in tasks:
        dom = prob.parent / "domain.pddl"
        args = [str(dom), str(prob)]
        try:
            out = subprocess.run([sys.executable, "-c", script % (str(ROOT), "pyperplan_run"), *args, "gbf", "hff"],
                                 capture_output=True, text=True, timeout=timeout)  # fmt: skip
            pp = json.loads(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else None
        except subprocess.TimeoutExpired:
            pp = None
        if not pp or pp["length"] is None:
            continue
        solved_pp += 1
        try:
            out = subprocess.run([sys.executable, "-c", script % (str(ROOT), "ours_run"), *args, "gbfs", "hff"],
                                 capture_output=True, text=True, timeout=timeout)  # fmt: skip
            ours = json.loads(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else None
        except subprocess.TimeoutExpired:
            ours = None
        status = "ok" if ours and ours["length"] is not None else "MISSED"
        if status != "ok":
            missed.append(str(prob.relative_to(root)))
        print(f"  {prob.relative_to(root)!s:<24} pyperplan {pp['e2e']:7.2f} s  ours "
              f"{(ours or {}).get('e2e', float('nan')):7.2f} s  {status}", flush=True)  # fmt: skip
    print(f"coverage: pyperplan gbf/hff solved {solved_pp} of {len(tasks)} tasks within {timeout:.0f} s; ours missed "
          f"{len(missed)}: {missed or 'none'}  {'PASS' if not missed else 'FAIL'}")  # fmt: skip
    return not missed


def fd_driver() -> Path | None:
    """The `fast-downward.py` driver of the up-fast-downward wheel, if installed (found without importing
    the package, whose __init__ needs the unified-planning library)."""
    spec = importlib.util.find_spec("up_fast_downward")
    if spec is None or not spec.submodule_search_locations:
        return None
    driver = Path(next(iter(spec.submodule_search_locations))) / "downward" / "fast-downward.py"
    return driver if driver.is_file() else None


def _rov_command() -> list[str]:
    rov = Path(sys.executable).with_name("rov")  # the console script a user runs
    return [str(rov)] if rov.is_file() else [sys.executable, "-m", "rov.cli"]


def fd_process(driver: Path, domain: Path, problem: Path) -> dict[str, object]:
    """Fast Downward, whole process, in a scratch directory (it writes output.sas and sas_plan)."""
    with tempfile.TemporaryDirectory(prefix="fd-bench-") as tmp:
        t0 = time.perf_counter()
        cmd = [sys.executable, str(driver), str(domain), str(problem), "--search", "eager_greedy([ff()])"]
        out = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, timeout=600)
        e2e = time.perf_counter() - t0
    log = out.stdout + out.stderr
    search = re.search(r"\] Search time: ([0-9.]+)s", log)
    length = re.search(r"Plan length: (\d+) step", log)
    expanded = re.search(r"Expanded (\d+) state", log)
    return {"e2e": e2e, "search": float(search.group(1)) if search else float("nan"),
            "length": int(length.group(1)) if length else None,
            "expanded": int(expanded.group(1)) if expanded else None, "ok": out.returncode == 0}  # fmt: skip


_SUMMARY = re.compile(r"; (\d+) steps, (\d+) expanded.*parse ([0-9.]+) ms, ground ([0-9.]+) ms, search ([0-9.]+) ms")


def rov_process(domain: Path, problem: Path, env: dict[str, str] | None = None) -> dict[str, object]:
    """`rov plan DOMAIN PROBLEM`, whole process, timed the same way as Fast Downward's."""
    t0 = time.perf_counter()
    out = subprocess.run([*_rov_command(), "plan", str(domain), str(problem)], capture_output=True, text=True,
                         cwd=ROOT, timeout=600, env=env)  # fmt: skip
    e2e = time.perf_counter() - t0
    m = _SUMMARY.search(out.stderr)
    if m is None:
        return {"e2e": e2e, "search": float("nan"), "parse": float("nan"), "length": None, "expanded": None,
                "ok": False}  # fmt: skip
    return {"e2e": e2e, "length": int(m.group(1)), "expanded": int(m.group(2)), "parse": float(m.group(3)) / 1000,
            "search": float(m.group(5)) / 1000, "ok": out.returncode == 0}  # fmt: skip


def compare_fd(tasks: list[str], repeat: int) -> bool:
    """`rov plan` against Fast Downward, both whole processes, on the gbf/hff sample."""
    driver = fd_driver()
    if driver is None:
        print("Fast Downward is not installed (pip install up-fast-downward): its baseline is skipped\n")
        return True
    # pip byte-compiled FD's translator at install; byte-compile ours too (an editable checkout run with
    # PYTHONDONTWRITEBYTECODE=1 would otherwise compile every module in every run, ~0.1 s)
    for pkg in ("planner", "rov", "common"):
        compileall.compile_dir(str(ROOT / pkg), quiet=1)
    print(f"\nrov plan (gbfs/hff) against Fast Downward (eager_greedy([ff()]), {driver}), whole processes, "
          f"best of {repeat} interleaved runs:")  # fmt: skip
    print(f"{'task':<18} {'our e2e':>8} {'FD e2e':>8} {'FD/our':>6}  {'our search':>10} {'FD search':>9} {'FD/our':>6}"
          f"  {'our parse':>9}  {'our len':>7} {'FD len':>6}")  # fmt: skip
    ratios, slower = [], []
    for name in tasks:
        d, p = task_files(name)
        ours, fd = [], []
        for _ in range(repeat):
            ours.append(rov_process(d, p))
            fd.append(fd_process(driver, d, p))
        o, f = min(ours, key=lambda r: r["e2e"]), min(fd, key=lambda r: r["e2e"])
        os_, fs = min(r["search"] for r in ours), min(r["search"] for r in fd)
        x = f["e2e"] / o["e2e"]
        ratios.append(x)
        if x < 1.0 or not o["ok"] or not f["ok"]:  # a failed run is not a time to compare
            slower.append(name if o["ok"] and f["ok"] else f"{name} (failed: {'ours' if not o['ok'] else 'FD'})")
        print(f"{name:<18} {fmt_ms(o['e2e'])} {fmt_ms(f['e2e'])} {x:6.2f}  {fmt_ms(os_):>10} {fmt_ms(fs):>9} "
              f"{fs / max(os_, 1e-9):6.1f}  {fmt_ms(o['parse']):>9}  {o['length']!s:>7} "
              f"{f['length']!s:>6}")  # fmt: skip
    print(f"e2e speed-up against Fast Downward: median {statistics.median(ratios):.2f}x, min {min(ratios):.2f}x "
          f"(FD e2e / our e2e; slower on: {slower or 'none'})")  # fmt: skip
    ok = not slower
    print(f"rov plan end to end no slower than Fast Downward on the sample: {'PASS' if ok else 'FAIL'}\n")
    return ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small tasks only, best of 3 (--repeat) interleaved runs")
    ap.add_argument("--coverage", action="store_true", help="also run the 60 s coverage check (slow)")
    ap.add_argument("--coverage-tasks", type=int, metavar="N", help="coverage: only the first N tasks per domain")
    ap.add_argument("--only-coverage", action="store_true", help="run just the coverage check")
    ap.add_argument("--pddl-root", type=Path, default=PDDL, metavar="DIR",
                    help="coverage: the tasks to run, one directory per domain (default: tests/data/pddl)")  # fmt: skip
    ap.add_argument("--repeat", type=int, default=3, help="runs per measurement; the fastest counts")
    ap.add_argument("--only-fd", action="store_true", help="run just the Fast Downward comparison")
    a = ap.parse_args()
    fd_tasks = SMALL + ([] if a.quick else LARGER)
    if a.only_fd:
        if fd_driver() is None:
            print("Fast Downward is not installed: pip install up-fast-downward")
            return 2
        return 0 if compare_fd(fd_tasks, a.repeat) else 1
    try:
        import pyperplan  # noqa: F401
    except ImportError:
        print("pyperplan is not installed: pip install pyperplan==2.1")
        return 2
    if a.only_coverage:
        return 0 if coverage(60.0, a.coverage_tasks, a.pddl_root) else 1
    print(f"our planner: {backend.STATUS}")
    repeat = a.repeat
    thesis = list(THESIS)
    big = [] if a.quick else LARGER
    tasks = {
        "gbf/hff": thesis + SMALL + big,
        "ehs/hff": thesis + SMALL + big,
        "astar/hadd": thesis + SMALL + [t for t in big if t != "rovers/task05"],
        "astar/hmax": thesis + SMALL + [t for t in big if t.split("/")[0] == "blocks"],
        "bfs": thesis + sorted(BLIND_OK),
    }
    ok = compare(tasks, repeat)
    ok &= compare_fd(fd_tasks, repeat)
    ok &= thesis_methods(repeat)
    if a.coverage:
        ok &= coverage(60.0, a.coverage_tasks, a.pddl_root)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
