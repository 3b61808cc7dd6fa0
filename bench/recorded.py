"""A recorded run for the replay benches (njord_step, verdandi_step, frigg_step): the mission log of a
scenario run once in lockstep (deterministic: a fixed seed gives the same log) and kept in a cache, so a
fresh clone can run those benches without a log made by hand.

The cache is ``$ROV_CACHE_DIR/bench-runs`` (else ``~/.cache/rov-autonomy/bench-runs``), one directory per
scenario name; a log is recorded again when missing or when its run did not finish."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cache_dir() -> Path:
    base = os.environ.get("ROV_CACHE_DIR")
    return (Path(base) if base else Path.home() / ".cache" / "rov-autonomy") / "bench-runs"


def recorded_log(scenario: str | Path) -> Path:
    """The mission.mcap of ``scenario`` (a path, or a name in scenarios/) run with this checkout's code."""
    path = Path(scenario)
    if not path.suffix:
        path = ROOT / "scenarios" / f"{path}.yaml"
    out = cache_dir() / path.stem
    log, summary = out / "mission.mcap", out / "summary.json"
    if log.exists() and summary.exists() and json.loads(summary.read_text()).get("real_time_factor") is not None:
        return log
    print(f"recording {path.stem} once into {out} (rov run, lockstep) ...", file=sys.stderr, flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "rov.cli", "run", str(path), "--out", str(out), "--no-plot"], cwd=ROOT,
                   check=False, stdout=subprocess.DEVNULL)  # fmt: skip
    if not log.exists():
        raise SystemExit(f"could not record {path.stem}: see {out}/logs")
    return log
