"""Cost as the world grows (issue 17): the real-time factor of a long transit among 4, 40, 400 and 4,000
obstacles (as many hidden as known), the A* time of a Sampling leg among 10, 100 and 1,000 known obstacles,
and the sub-planner's time for 1, 5 and 20 operations.

(a) In process: Verdandi's simulator, Njord's controller and the VSLAM feed called step for step as in
    lockstep (no zenoh), on a transit whose corridor the obstacles leave clear (the same vehicle motion at
    every size, so only the obstacles' cost differs). Each size runs with the spatial index and with the
    old full scans (``spatial_index=False``, the baseline); both runs must give the same trajectory and
    reports, which the bench checks. With ``--lockstep`` the same worlds also run as a mission of four
    processes through the router (rov.runner.run_mission), index on.
    Target: RTF(4,000) / RTF(4) >= 0.8 with the index.
(b) A*: a Sampling leg as the sub-planner's path leg plans it (obstacles grown by the wide berth), 40 m
    among K known obstacles scattered around it.
(c) The sub-planner (LocalOps.plan_steps: the local-operation PDDL problem solved) for 1, 5 and 20
    operations. Target: the 20-operation plan under 100 ms.
(d) The monitor's end-of-run min clearance (common.geometry.track_clearance) on each world, against the
    every-obstacle-every-row scan it replaced (the baseline); both must give the same figure.

Worlds are generated from ``--seed`` alone, so a run is repeatable. The curves are printed and plotted
(``--png``).

    python bench/scaling.py [--quick] [--lockstep] [--png PATH] [--seed N]
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.geometry import Obstacle  # noqa: E402
from common.scenario import Scenario, parse_scenario  # noqa: E402
from common.vehicle import load_vehicle  # noqa: E402
from services.frigg_autonomy.local_ops import PATH_EXTRA_CLEARANCE_M, LocalOps, inflated  # noqa: E402
from services.frigg_autonomy.pathplan import plan_path  # noqa: E402
from services.verdandi_sim.sim import Simulator  # noqa: E402
from services.vslam_obstacles.feed import ObstacleFeed  # noqa: E402
from tests.njord_harness import make_controller, setpoint_at  # noqa: E402

SIZES = (4, 40, 400, 4000)
KNOWN_SIZES = (10, 100, 1000)
OPERATIONS = (1, 5, 20)
RTF_TARGET = 0.8
PLAN_TARGET_MS = 100.0
START = (7036892.0, 570128.0, 10.0)
#: Half-width of the transit's clear corridor: beyond the feed's 5 m range plus the largest radius, so the
#: vehicle flies the same track at every size.
CORRIDOR_M = 7.0
#: Obstacles fill this box around the transit: north from -FIELD_MARGIN to length + FIELD_MARGIN,
#: east within +-FIELD_HALF_WIDTH (4,000 of them are one per 80 m2, a dense field).
FIELD_MARGIN = 100.0
FIELD_HALF_WIDTH = 200.0


def _obstacles(rng: random.Random, n: int, length: float, first_id: int) -> list[dict[str, float]]:
    out: list[dict[str, float]] = []
    while len(out) < n:
        dn = rng.uniform(-FIELD_MARGIN, length + FIELD_MARGIN)
        de = rng.uniform(-FIELD_HALF_WIDTH, FIELD_HALF_WIDTH)
        if abs(de) < CORRIDOR_M:
            continue
        north, east = round(START[0] + dn, 3), round(START[1] + de, 3)
        depth, dia = round(rng.uniform(2.0, 38.0), 3), round(rng.uniform(0.5, 3.0), 3)
        out.append({"id": first_id + len(out), "north": north, "east": east, "depth": depth, "diameter": dia})
    return out


def world_document(n: int, length: float, seed: int) -> dict[str, Any]:
    """A transit of ``length`` m due north at 10 m depth among ``n`` hidden and ``n`` known obstacles."""
    rng = random.Random(f"scaling-{seed}-{n}")
    n0, e0, d0 = START
    return {
        "name": f"scaling_{n}",
        "seed": seed,
        "vehicle": {"start": {"north": n0, "east": e0, "depth": d0, "heading": 0}},
        "mission": {
            "operation_site": {"north": n0 + length, "east": e0, "depth": d0},
            "end": {"north": n0 + length, "east": e0, "depth": 0},
            "operations": [],
        },
        "world": {
            "seabed_depth": 40,
            "obstacles": _obstacles(rng, n, length, 1),
            "known_obstacles": _obstacles(rng, n, length, 100_001),
        },
        "events": [],
        "limits": {"sim_time_s": round(length / 0.3 * 2 + 300)},
    }


# ----------------------------------------------------------------------------- (a) in process


def transit_in_process(sc: Scenario, seconds: float, index: bool) -> tuple[float, tuple[Any, ...]]:
    """Real-time factor of sim + controller + feed over ``seconds`` of a transit due north, in CPU time (the
    process's own, so the other loads of a shared 2-core machine do not count), and a fingerprint of what
    happened (final state, feed reports) that must not depend on ``index``."""
    v = load_vehicle(sc.vehicle.model)
    sim = Simulator(sc, v, spatial_index=index)
    feed = ObstacleFeed.from_scenario(sc)
    feed.spatial_index = index
    ctl = make_controller(sc, v)
    n0, e0, d0 = START
    goal = setpoint_at(n0 + 10_000.0, e0, d0, 0.0, speed=0.3)
    dt = sc.sim.step_s
    steps = round(seconds / dt)
    reports = []
    t0 = time.process_time()
    for k in range(steps):
        o = sim.outputs()
        rep, _pose = feed.step(o.truth)
        reports.append((rep.detected, rep.obstacle_id))
        out = ctl.step(o.sensors, goal.model_copy(update={"step": k, "t_s": round(k * dt, 9)}))
        sim.advance(tuple(out.rpm))
    cpu = time.process_time() - t0
    return seconds / cpu, (sim.state, tuple(reports))


def curve_in_process(seconds: float, repeats: int, seed: int, length: float) -> dict[str, dict[int, float]]:
    """Best-of-``repeats`` real-time factor per size, with and without the index (the best, because the
    machine is shared: the least disturbed run is the closest to the code's own cost)."""
    rtf: dict[str, dict[int, float]] = {"index": {}, "scan": {}}
    for n in SIZES:
        sc = parse_scenario(yaml.safe_dump(world_document(n, length, seed)))
        prints = set()
        for mode, reps in (("index", repeats), ("scan", max(1, repeats - 1))):
            best = 0.0
            for _ in range(reps):
                r, fp = transit_in_process(sc, seconds, mode == "index")
                best = max(best, r)
                prints.add(fp)
            rtf[mode][n] = best
        if len(prints) != 1:
            raise SystemExit(f"index and scan disagree among {n} obstacles: the index must not change results")
        print(f"  {n:>5} obstacles: index {rtf['index'][n]:7.1f}x   scan {rtf['scan'][n]:7.1f}x   (same run: yes)")
    return rtf


def curve_lockstep(seed: int, length: float, out_root: Path) -> dict[int, float]:
    """The four-process mission through the router per size (index on): its summary's real-time factor."""
    from rov.runner import run_mission

    rtf: dict[int, float] = {}
    for n in SIZES:
        path = out_root / f"scaling_{n}.yaml"
        path.write_text(yaml.safe_dump(world_document(n, length, seed)))
        code, summary = run_mission(str(path), str(out_root / f"run_{n}"), quiet=True, plot=False)
        value = (summary or {}).get("real_time_factor")
        rtf[n] = float(value) if isinstance(value, int | float) else math.nan
        state = (summary or {}).get("end_state")
        print(f"  {n:>5} obstacles: {rtf[n]:7.1f}x real time (exit {code}, end state {state})")
    return rtf


# ----------------------------------------------------------------------------- (b) A*, (c) sub-planner


def _timed_ms(fn: Any, repeats: int) -> float:
    """Median CPU ms of ``fn`` (process time: a shared machine's waits do not count)."""
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append((time.process_time() - t0) * 1e3)
    return statistics.median(times)


def astar_times(seed: int, repeats: int) -> dict[int, tuple[float, float]]:
    """Median ms of a Sampling leg's A* (grown obstacles, as _PathLeg plans) and of the grow step alone."""
    start, goal, depth = (0.0, 0.0), (30.0, 25.0), 15.0
    out: dict[int, tuple[float, float]] = {}
    for k in KNOWN_SIZES:
        rng = random.Random(f"scaling-astar-{seed}-{k}")
        obs: list[Obstacle] = []
        while len(obs) < k:
            n, e = rng.uniform(-150.0, 180.0), rng.uniform(-150.0, 175.0)
            if math.hypot(n - goal[0], e - goal[1]) < 6.0 or math.hypot(n, e) < 6.0:
                continue
            obs.append(Obstacle(n, e, rng.uniform(12.0, 18.0), rng.uniform(0.5, 2.0), len(obs)))
        res = plan_path(start, goal, depth, inflated(obs, PATH_EXTRA_CLEARANCE_M))
        if not res.ok:
            res = plan_path(start, goal, depth, obs)
        total = _timed_ms(lambda o=obs: plan_path(start, goal, depth, inflated(o, PATH_EXTRA_CLEARANCE_M)), repeats)
        grow = _timed_ms(lambda o=obs: inflated(o, PATH_EXTRA_CLEARANCE_M), repeats)
        out[k] = (total, grow)
        print(f"  {k:>5} known obstacles: A* leg {total:7.2f} ms (of which growing the obstacles {grow:5.2f} ms); "
              f"{'path' if res.ok else 'no path'}, {res.expanded} cells expanded")  # fmt: skip
    return out


def clearance_times(seed: int, length: float) -> dict[int, tuple[float, float]]:
    """The monitor's end-of-run min clearance (common.geometry.track_clearance) against the scan it replaced,
    on each world's obstacles and a track along the transit at 10 Hz; the two figures must be equal."""
    import numpy as np

    from common.geometry import _track_clearance_scan, track_clearance

    n0, e0, d0 = START
    rows = int(length / 0.3 * 10)
    track = [(round(0.1 * i, 9), n0 + length * i / rows, e0 + 0.5 * math.sin(i / 50.0), d0) for i in range(rows)]
    out: dict[int, tuple[float, float]] = {}
    for n in SIZES:
        w = world_document(n, length, seed)["world"]
        spheres = [(o["north"], o["east"], o["depth"], o["diameter"] / 2.0, 0.0) for o in w["obstacles"]]
        fast = _timed_ms(lambda sp=spheres: track_clearance(track, sp), 1)
        scan = _timed_ms(lambda sp=spheres: _track_clearance_scan(np.asarray(track), np.asarray(sp)), 1)
        same = track_clearance(track, spheres) == _track_clearance_scan(np.asarray(track), np.asarray(spheres))
        out[n] = (fast, scan)
        print(f"  {n:>5} obstacles, {rows} track rows: {fast:8.1f} ms (scan {scan:8.1f} ms), same figure: "
              f"{'yes' if same else 'NO'}")  # fmt: skip
        if not same:
            raise SystemExit("the min clearance differs from the scan's")
    return out


def subplanner_times(repeats: int) -> dict[int, float]:
    """Median ms of LocalOps.plan_steps for N operations (alternating mapping and sampling)."""
    out: dict[int, float] = {}
    for n in OPERATIONS:
        doc = world_document(0, 30.0, 0)
        n0, e0, d0 = START
        ops: list[dict[str, Any]] = []
        for i in range(n):
            c = [n0 + 5.0 + i, e0 + 5.0, 15.0]
            if i % 2:
                ops.append({"sampling": {"center": c, "radius": 1.0}})
            else:
                ops.append({"mapping": {"waypoints": [c, [c[0] + 2.0, c[1], c[2]]]}})
        doc["mission"]["operations"] = ops
        doc["world"]["dock"] = {"north": n0, "east": e0 - 5.0, "depth": d0}
        sc = parse_scenario(yaml.safe_dump(doc))
        m, dock = sc.mission, sc.world.dock
        ms = _timed_ms(lambda m=m, dock=dock: LocalOps(m.operations, m.local_method, dock).plan_steps(), repeats)
        steps = LocalOps(m.operations, m.local_method, dock).plan_steps()
        out[n] = ms
        print(f"  {n:>5} operations: {ms:7.2f} ms ({len(steps)} steps, method {m.local_method})")
    return out


# ----------------------------------------------------------------------------- plot, main


def plot(png: Path, inproc: dict[str, dict[int, float]], lock: dict[int, float] | None,
         astar: dict[int, tuple[float, float]], sub: dict[int, float]) -> None:  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    for mode, style in (("index", "o-"), ("scan", "s--")):
        ax.plot(list(inproc[mode]), list(inproc[mode].values()), style, label=f"in process, {mode}")
    if lock:
        ax.plot(list(lock), list(lock.values()), "^-", label="lockstep, 4 processes, index")
    ax.set(xscale="log", yscale="log", xlabel="obstacles (hidden, and as many known)", ylabel="real-time factor",
           title="Long transit")  # fmt: skip
    ax.legend()
    ax = axes[1]
    ax.plot(list(astar), [v[0] for v in astar.values()], "o-", label="A* Sampling leg")
    ax.plot(list(astar), [v[1] for v in astar.values()], "s--", label="of which growing the obstacles")
    ax.set(xscale="log", xlabel="known obstacles", ylabel="ms", title="A* among known obstacles")
    ax.legend()
    ax = axes[2]
    ax.plot(list(sub), list(sub.values()), "o-", label="sub-planner (LocalOps.plan_steps)")
    ax.axhline(PLAN_TARGET_MS, color="grey", ls=":", label=f"target {PLAN_TARGET_MS:g} ms")
    ax.set(xlabel="operations", ylabel="ms", title="Sub-planner")
    ax.legend()
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats (about a minute)")
    ap.add_argument("--lockstep", action="store_true", help="also run each world as a mission through the router")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--png", type=Path, default=Path(tempfile.gettempdir()) / "rov_scaling.png")
    a = ap.parse_args()
    seconds, repeats, length = (30.0, 2, 150.0) if a.quick else (120.0, 3, 600.0)
    print(f"(a) long transit, in process (sim + Njord + feed), {seconds:g} s of sim time, best of {repeats}, CPU time:")
    inproc = curve_in_process(seconds, repeats, a.seed, length)
    lock = None
    if a.lockstep:
        print("(a) the same worlds as missions through the router (index on):")
        with tempfile.TemporaryDirectory(prefix="rov-scaling-") as d:
            lock = curve_lockstep(a.seed, 60.0 if a.quick else 150.0, Path(d))
    print("(b) A* for a Sampling leg among known obstacles:")
    astar = astar_times(a.seed, 3 if a.quick else 7)
    print("(c) sub-planner for N operations:")
    sub = subplanner_times(3 if a.quick else 7)
    print("(d) the monitor's end-of-run min clearance, CPU time:")
    clear = clearance_times(a.seed, length)

    lo, hi = SIZES[0], SIZES[-1]
    ratio = inproc["index"][hi] / inproc["index"][lo]
    ratio_scan = inproc["scan"][hi] / inproc["scan"][lo]
    ok_rtf = ratio >= RTF_TARGET
    ok_plan = sub[OPERATIONS[-1]] < PLAN_TARGET_MS
    print()
    print(f"RTF({hi})/RTF({lo}) in process with the index: {ratio:.2f} (scan baseline: {ratio_scan:.2f}), "
          f"target >= {RTF_TARGET}: {'PASS' if ok_rtf else 'FAIL'}")  # fmt: skip
    print(f"gain of the index at {hi} obstacles: {inproc['index'][hi] / inproc['scan'][hi]:.1f}x")
    print(
        f"min clearance at {hi} / {lo} obstacles: {clear[hi][0]:.1f} / {clear[lo][0]:.1f} ms "
        f"(scan: {clear[hi][1]:.1f} / {clear[lo][1]:.1f} ms)"
    )
    if lock is not None and lock[lo] > 0:
        print(f"RTF({hi})/RTF({lo}) in lockstep through the router (index on): {lock[hi] / lock[lo]:.2f}")
    print(f"{OPERATIONS[-1]}-operation sub-plan: {sub[OPERATIONS[-1]]:.1f} ms, target < {PLAN_TARGET_MS:g} ms: "
          f"{'PASS' if ok_plan else 'FAIL'}")  # fmt: skip
    plot(a.png, inproc, lock, astar, sub)
    print(f"plot: {a.png}")
    return 0 if ok_rtf and ok_plan else 1


if __name__ == "__main__":
    raise SystemExit(main())
