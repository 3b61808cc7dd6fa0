"""The recorder's CPU per sample without and with the live Foxglove channels (rov/foxglove.py).

The recorder thread writes every sample of a run, on a 2-core machine where the services need the CPU, so
what the derived channels add must stay small. The samples of a recorded ``mission.mcap`` (its recorded
topics only, re-encoded as the msgpack the services publish) are submitted to a :class:`Recorder` without a
deriver (the baseline, measured in the same run) and with :class:`FoxgloveConverter`; the process CPU time
of submitting them and closing the log is divided by the number of samples. Rounds alternate, the best of
each is kept.

    python bench/recorder_foxglove.py [RUN_DIR_OR_MCAP] [--rounds 3]

Without a log, a lockstep `rov run transit_demo` (about a minute here) makes one.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import msgpack

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rov.foxglove import SCENARIO_ATTACHMENT, FoxgloveConverter  # noqa: E402
from rov.recorder import Recorder, read_attachment, read_log  # noqa: E402


def load(path: Path) -> tuple[list[tuple[str, bytes]], bytes | None]:
    samples = [(k, msgpack.packb(m, use_bin_type=True)) for k, _ns, m in read_log(path)]
    return samples, read_attachment(path, SCENARIO_ATTACHMENT)


def once(samples: list[tuple[str, bytes]], scenario: bytes | None, out: Path, derive: bool) -> tuple[float, dict]:
    """CPU seconds to record ``samples`` (submit all, then close: the writer thread's work is all in it)."""
    t = time.process_time()
    rec = Recorder(out, derive=FoxgloveConverter() if derive else None)
    if scenario is not None:
        rec.attach(SCENARIO_ATTACHMENT, "application/json", scenario)
    for key, payload in samples:
        rec.submit(key, payload)
    stats = rec.close()
    return time.process_time() - t, stats


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("log", nargs="?", help="a run's directory or its mission.mcap (default: run transit_demo)")
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if a.log is None:
            from rov.runner import run_mission

            run = Path(tmp) / "run"
            code, _ = run_mission(str(ROOT / "scenarios" / "transit_demo.yaml"), str(run), quiet=True, plot=False)
            if code != 0:
                print(f"error: the transit_demo run failed (exit {code})", file=sys.stderr)
                return 1
            log = run / "mission.mcap"
        else:
            log = Path(a.log)
            log = log / "mission.mcap" if log.is_dir() else log
        samples, scenario = load(log)
        best = {False: float("inf"), True: float("inf")}
        size: dict[bool, int] = {}
        derived: dict[str, int] = {}
        for r in range(a.rounds):
            for derive in (False, True):
                out = Path(tmp) / f"bench-{derive}-{r}.mcap"
                cpu, stats = once(samples, scenario, out, derive)
                best[derive] = min(best[derive], cpu)
                size[derive] = out.stat().st_size
                derived = stats["derived"] or derived
                out.unlink()
    n = len(samples)
    base, fox = (best[d] / n * 1e6 for d in (False, True))
    print(f"log {log}: {n} samples; derived messages: {sum(derived.values())} ({derived})")
    print(f"recorder CPU per sample: baseline (no derived channels) {base:.1f} us, with Foxglove's {fox:.1f} us")
    print(f"ratio with / baseline: {fox / base:.2f} (best of {a.rounds} rounds each)")
    mb = {d: size[d] / 1e6 for d in size}
    print(f"log size: baseline {mb[False]:.2f} MB, with {mb[True]:.2f} MB ({mb[True] / mb[False]:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
