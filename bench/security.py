"""What security costs: the same missions unsecured and secured (every process on its own identity, user/password,
default-deny access control, TLS on the router's listener), in lockstep, through `rov run` and its own router.

Baseline: the unsecured run of the same scenario, measured in the same invocation, alternating with the secured
one so that the machine's load (2 cores, other work) weighs on both alike. The figure is the secured real-time
factor over the unsecured one (1.00 = free); start-up is shown apart (TLS handshakes, config validation). The
outcome (end state, final position error) must be the same: security changes who may speak, never what is said.

    python bench/security.py [SCENARIO ...] [--runs N] [--mtls]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import security  # noqa: E402
from rov.runner import run_mission  # noqa: E402

DEFAULT = [ROOT / "scenarios" / "thesis_7_4_1_full_mission.yaml"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=[str(p) for p in DEFAULT])
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--mtls", action="store_true", help="mutual TLS instead of TLS")
    a = ap.parse_args()
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        conf = security.init_security(Path(tmp) / "security", security.Options(tls=True, mtls=a.mtls))
        for path in a.scenarios:
            runs: dict[str, list[dict[str, object]]] = {"unsecured": [], "secured": []}
            for i in range(a.runs):
                for label, secure in (("unsecured", None), ("secured", str(conf))):
                    with tempfile.TemporaryDirectory() as d:
                        code, s = run_mission(path, d, quiet=True, plot=False, secure=secure)
                    if s is None or s["real_time_factor"] is None:
                        print(f"{path}: {label} run {i} did not finish (exit {code})")
                        return 1
                    runs[label].append(s)
            name = Path(path).stem
            med = {k: statistics.median(float(s["real_time_factor"]) for s in v) for k, v in runs.items()}  # type: ignore[arg-type]
            up = {k: statistics.median(float(s["startup_s"]) for s in v) for k, v in runs.items()}  # type: ignore[arg-type]
            outcome = {k: {(s["end_state"], s["final_position_error_m"]) for s in v} for k, v in runs.items()}
            same &= outcome["secured"] == outcome["unsecured"]
            link = "mutual TLS" if a.mtls else "TLS"
            print(f"{name} ({a.runs} run(s) each, lockstep, {runs['secured'][0]['sim_time_s']} s simulated):")
            print(f"  {'':<10} {'real-time factor':>17} {'start-up s':>11}  outcome")
            for k in ("unsecured", "secured"):
                print(f"  {k:<10} {med[k]:>16.1f}x {up[k]:>11.1f}  {sorted(outcome[k])}")
            ratio, up_ratio = med["secured"] / med["unsecured"], up["secured"] / up["unsecured"]
            print(f"  secured ({link}, ACL, user/password) / unsecured: real-time factor x{ratio:.2f}, "
                  f"start-up x{up_ratio:.2f}; same outcome: {outcome['secured'] == outcome['unsecured']}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
