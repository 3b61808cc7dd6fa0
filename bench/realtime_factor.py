"""Lockstep real-time factor of a scenario through a real zenoh router.

Baseline: the real-time clock. The figure is simulated seconds per wall-clock second while stepping
(first tick to final tick), so process start-up is reported separately, not hidden in the ratio.
Target (foundation issue): transit_demo at >= 20x real time on a 2-core machine.

    python bench/realtime_factor.py [SCENARIO ...] [--runs N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.runner import run_mission  # noqa: E402

TARGETS = {"transit_demo": 20.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=[str(ROOT / "scenarios" / "transit_demo.yaml")])
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    ok = True
    for path in a.scenarios:
        rtf, wall, start, sim = [], [], [], 0.0
        for i in range(a.runs):
            with tempfile.TemporaryDirectory() as d:
                code, s = run_mission(path, d, quiet=True)
            if s is None or s["real_time_factor"] is None:
                print(f"{path}: run {i} failed (exit {code})")
                return 1
            rtf.append(s["real_time_factor"])
            wall.append(s["wall_time_s"])
            start.append(s["startup_s"])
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
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
