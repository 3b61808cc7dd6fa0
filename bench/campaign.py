"""Campaign throughput: missions per minute of `rov campaign` with 1, 2 and N local jobs on this machine.

Baseline, measured in the same run: the same runs one after another, each `rov run` started when the last
ended (no campaign around them). Each figure is missions per minute, with its ratio to that baseline; the
campaign's own cost (planning, rows, report and figures) is in its wall time. Every run of a scenario cut to
``--sim-time-s`` seconds (default 15: a timed-out run is a whole mission's start, stepping and stop).

    python bench/campaign.py [SCENARIO] [--runs 4] [--sim-time-s 15] [--jobs 1 2 N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rov.campaign import RunSpec, default_timeout, execute_run  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "transit_demo.yaml"))
    ap.add_argument("--runs", type=int, default=4, help="missions per measurement (seeds 1..RUNS)")
    ap.add_argument("--sim-time-s", type=float, default=15.0, help="cut every run to this sim time (0: as is)")
    ap.add_argument("--jobs", type=int, nargs="+", default=sorted({1, 2, os.cpu_count() or 1}))
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        text = Path(a.scenario).read_text()
        if a.sim_time_s:
            import yaml

            data = yaml.safe_load(text)
            data.setdefault("limits", {})["sim_time_s"] = a.sim_time_s
            text = yaml.safe_dump(data, sort_keys=False)
        sc = d / f"{Path(a.scenario).stem}.yaml"
        sc.write_text(text)
        t0 = time.monotonic()
        for seed in range(1, a.runs + 1):
            out = d / "seq" / f"seed-{seed}"
            spec = RunSpec(id=f"seq/{seed}", scenario=sc.stem, source=str(sc), path=str(sc), point=None, params={},
                           seed=seed, out=str(out), timeout_s=default_timeout(a.sim_time_s or 1200.0))  # fmt: skip
            row = execute_run(spec)
            if row is None or row["status"] in ("crashed", "timeout"):
                print(f"sequential run {seed} {row and row['status']}: {row and row['log_tail']}")
                return 1
        seq = 60.0 * a.runs / (time.monotonic() - t0)
        print(f"{sc.stem} ({a.sim_time_s or 'full'} s sim), {a.runs} runs; baseline, one `rov run` after another: "
              f"{seq:.2f} missions/min")  # fmt: skip
        for jobs in a.jobs:
            out = d / f"jobs-{jobs}"
            t0 = time.monotonic()
            argv = [sys.executable, "-m", "rov.cli", "campaign", str(sc), "--seeds", f"1-{a.runs}", "--jobs", str(jobs),
                    "--out", str(out), "--quiet"]  # fmt: skip
            p = subprocess.run(argv, capture_output=True, text=True)
            wall = time.monotonic() - t0
            if p.returncode not in (0, 1):
                print(f"rov campaign --jobs {jobs}: exit {p.returncode}\n{p.stderr}")
                return 1
            mpm = 60.0 * a.runs / wall
            print(f"rov campaign --jobs {jobs}: {mpm:.2f} missions/min ({mpm / seq:.2f}x the baseline; {wall:.0f} s "
                  "whole command)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
