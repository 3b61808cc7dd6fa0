"""Lockstep real-time factor of a scenario through a real zenoh router.

Baseline: the real-time clock. The figure is simulated seconds per wall-clock second while stepping
(first tick to final tick), so process start-up is reported separately, not hidden in the ratio.
Each run's ``step_costs`` (common.session.StepCosts) are printed below its ratio: per service, milliseconds
per step spent encoding and putting, decoding and in handlers, waiting for inputs, in the step, idle, and
the process's CPU per step. A second table gives every process's CPU per step, the router's and the
runner's (this process: the recorder, the monitor) included, since on two cores lockstep is CPU-bound: the
wall per step is about the whole CPU per step over the cores, and CPU figures move less with the load. The
last line says so in numbers: the factor that CPU allows at most (wall >= CPU / cores), what the run reached
of it, and how much CPU a step the target leaves beside what the floor alone takes.
Second baseline, measured beside every run (interleaved, so both see the same machine): the lockstep floor
(bench/lockstep_floor.py), the stack's samples of a step through a router with no work in any process. The
stack's factor is printed as a fraction of it: what the services' work and per-sample handling cost on top
of moving the samples at all. ``--floor-steps 0`` skips it. ``--peer-links``: the runs are
`rov run --peer-links` (the services linked directly as zenoh peers) and the floor's actors are peers too.
Targets on a 2-core machine: transit_demo at >= 20x real time (foundation issue); the full mission of
thesis 7.4.1 (thesis_7_4_1_full_mission: mapping, charging, sampling, obstacle avoidance) at >= 70x
(issue 17; issue 7 asked 30x), since CI and campaigns run whole scenario libraries in lockstep. Both run by
default.

    python bench/realtime_factor.py [SCENARIO ...] [--runs N] [--peer-links]
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(ROOT / "bench"))
import lockstep_floor  # noqa: E402

from common.session import StepCosts  # noqa: E402
from rov.runner import run_mission  # noqa: E402

TARGETS = {"transit_demo": 20.0, "thesis_7_4_1_full_mission": 70.0}
DEFAULT = [ROOT / "scenarios" / f"{name}.yaml" for name in TARGETS]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=[str(p) for p in DEFAULT])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--floor-steps", type=int, default=3000, help="steps of the floor beside each run; 0: none")
    ap.add_argument("--peer-links", action="store_true", help="rov run --peer-links (and the floor's actors as peers)")
    a = ap.parse_args()
    ok = True
    for path in a.scenarios:
        rtf, wall, start, sim, costs, cpus, floors = [], [], [], 0.0, [], [], []
        for i in range(a.runs):
            if a.floor_steps > 0:
                floors.append(lockstep_floor.measure(a.floor_steps, peer=a.peer_links))
            with tempfile.TemporaryDirectory() as d:
                before = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
                code, s = run_mission(path, d, quiet=True, plot=False, peer_links=a.peer_links)  # no figures
                after = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
            if s is None or s["real_time_factor"] is None:
                print(f"{path}: run {i} did not finish (exit {code})")
                return 1
            if not s.get("completed"):
                print(f"{path}: run {i} ended {s.get('end_state')} ({s.get('end_reason')}); its ratio still counts")
            rtf.append(s["real_time_factor"])
            wall.append(s["wall_time_s"])
            start.append(s["startup_s"])
            costs.append(s.get("step_costs") or {})
            cpus.append(process_cpu(s.get("step_costs") or {}, before, after))
            sim = s["sim_time_s"]
        name = Path(path).stem
        med = statistics.median(rtf)
        target = TARGETS.get(name)
        verdict = "" if target is None else f"  target >= {target:.0f}x: {'PASS' if med >= target else 'FAIL'}"
        ok &= target is None or med >= target
        print(
            f"{name}: lockstep real-time factor vs the wall clock: median {med:.1f}x "
            f"(min {min(rtf):.1f}x, max {max(rtf):.1f}x, {a.runs} runs; {sim:.1f} s simulated); "
            f"whole run incl. start-up {statistics.median(wall):.1f} s, start-up {statistics.median(start):.1f} s"
            f"{verdict}"
        )
        if floors:
            fl = statistics.median(f["rtf"] for f in floors)
            fcpu = statistics.median(
                f["actors_cpu_ms_per_step"] + f["router_cpu_ms_per_step"] + f["recorder_cpu_ms_per_step"]
                for f in floors
            )
            print(
                f"  lockstep floor beside it (the same samples, no work; bench/lockstep_floor.py): median {fl:.1f}x "
                f"(min {min(f['rtf'] for f in floors):.1f}x, max {max(f['rtf'] for f in floors):.1f}x), "
                f"CPU {fcpu:.3f} ms per step; the stack runs at {med / fl:.2f} of the floor"
            )
        print(breakdown(costs, sim / med if med else None))
        print(cpu_table(cpus))
        steps = statistics.median(float((c.get("verdandi") or {}).get("steps", 0)) for c in costs)
        if steps and cpus:
            total = statistics.median(sum(c.values()) for c in cpus)
            print(cpu_bound(total, sim / steps, os.cpu_count() or 1, med, target, fcpu if floors else None))
    return 0 if ok else 1


def cpu_bound(
    cpu_ms: float, step_s: float, cores: int, reached: float, target: float | None, floor_ms: float | None
) -> str:
    """The factor this much CPU a step allows at most on ``cores`` (wall >= CPU / cores: every core busy
    all the time, nothing waiting), what the run reached of it, and the CPU a step the target leaves."""
    bound = 1000.0 * step_s * cores / cpu_ms if cpu_ms > 0 else math.inf
    line = (
        f"  CPU-bound: {cpu_ms:.3f} ms of CPU a step on {cores} cores allows at most {bound:.1f}x (every core busy "
        f"all the time); the run reached {reached / bound:.2f} of that"
    )
    if target:
        line += f"; {target:.0f}x leaves at most {1000.0 * step_s * cores / target:.3f} ms of CPU a step"
        if floor_ms is not None:
            line += f", of which the floor's samples alone took {floor_ms:.3f} ms"
    return line


def _cpu_s(r: resource.struct_rusage) -> float:
    return r.ru_utime + r.ru_stime


def process_cpu(
    costs: dict[str, dict[str, float]],
    before: tuple[resource.struct_rusage, resource.struct_rusage],
    after: tuple[resource.struct_rusage, resource.struct_rusage],
) -> dict[str, float]:
    """CPU ms per step of each process of one run: the services' own accounts (``cpu_s``: from their
    session's opening, so imports and start-up are left out), the router's (every child's CPU, reaped by
    now, less each service's whole-process CPU) and the runner's (this process; its start-up, the summary
    and the checks included)."""
    steps = max((float(c.get("steps", 0)) for c in costs.values()), default=0.0) or 1.0
    out = {svc: 1000.0 * float(c.get("cpu_s", 0.0)) / steps for svc, c in costs.items()}
    children = _cpu_s(after[1]) - _cpu_s(before[1])
    whole = sum(float(c.get("process_cpu_s", c.get("cpu_s", 0.0))) for c in costs.values())
    out["router"] = max(0.0, 1000.0 * (children - whole) / steps)
    out["runner (recorder, monitor)"] = 1000.0 * (_cpu_s(after[0]) - _cpu_s(before[0])) / steps
    return out


def cpu_table(runs: list[dict[str, float]]) -> str:
    """Median CPU ms per step of each process, and their sum (the CPU one lockstep step costs)."""
    names = [n for n in runs[0]] if runs else []
    rows = ["| process | CPU ms per step |", "|---|---|"]
    for n in names:
        rows.append(f"| {n} | {statistics.median(r.get(n, 0.0) for r in runs):.3f} |")
    total = statistics.median(sum(r.values()) for r in runs) if runs else 0.0
    rows.append(f"| all processes | {total:.3f} |")
    return "\n".join("  " + r for r in rows)


PARTS = ("encode", "put", "decode", "callback", "wait_inputs", "handle", "idle", "cpu")


def breakdown(runs: list[dict[str, dict[str, float]]], stepping_s: float | None) -> str:
    """Where each service's step goes (median over the runs, ms per step): common.session.StepCosts."""
    services = sorted({svc for r in runs for svc in r})
    if not services:
        return "  (no step costs in the summaries)"
    counts = "samples out/step | carried out/step | samples in/step | carried in/step"
    head = f"| service | steps | {counts} | " + " | ".join(f"{p} ms" for p in PARTS) + " |"
    rows = [head, "|" + "---|" * (6 + len(PARTS))]
    for svc in services:
        got = [r[svc] for r in runs if svc in r]

        def med(f: str, got: list[dict[str, float]] = got) -> float:
            return statistics.median(float(g.get(f, 0.0)) for g in got)

        steps = med("steps") or 1.0
        cells = [svc, f"{steps:.0f}"] + [f"{med(c) / steps:.1f}" for c in StepCosts.COUNTS]
        cells += [f"{med(f'{p}_ms'):.3f}" for p in PARTS]
        rows.append("| " + " | ".join(cells) + " |")
    if stepping_s and runs and "verdandi" in runs[0]:
        steps = statistics.median(float(r["verdandi"].get("steps", 0)) for r in runs if "verdandi" in r)
        if steps:
            rows.append(f"wall per step (first to last tick): {1000 * stepping_s / steps:.3f} ms")
    return "\n".join("  " + r for r in rows)


if __name__ == "__main__":
    sys.exit(main())
