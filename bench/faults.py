"""Fault detection time and the vehicle's excursion, per fault, in real-time runs through a real router.

Each fault (Njord killed, Frigg killed, the feed killed, a router restart, the depth sensor frozen) is
scripted into transit_demo's mission mid-transit (t = 50 s, the vehicle at cruise speed) and the run is
`rov run --realtime FACTOR`: real processes, the embedded router, the restart policy. From its summary:

- detection: wall seconds from the moment `rov run` applied the fault (or Verdandi applied the sensor fault)
  to the arrival of the first alarm any service raised after it (``fault_excursion.detected_after_wall_s``);
- excursion (not judged for the sensor freeze, after which the vehicle goes on with its mission by
  design): the vehicle's largest distance from where it was at the fault, until the fault's alarms have
  all cleared (the fault is over and every service is back) or 30 s (``fault_excursion_m``; the precise
  definition is in docs/scenarios.md). That window holds the time until the vehicle is safe, and more.

Targets (issue 13): detection <= 1 s, excursion <= 1 m at 0.3 m/s. Baseline, named in the same run: the
stack as it was before issue 13, when a dead controller left the thrusters on the last command and the
vehicle went on at the speed it had (measured then: 0.29 m/s, 5.9 m in 20 s): speed at the fault x the
window's length. The ratio excursion / baseline says how much of that drift the mitigation removed.

    python bench/faults.py [--realtime 4] [--only njord_killed ...] [--out-root DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rov.recorder import read_log  # noqa: E402
from rov.runner import run_mission  # noqa: E402

AT_S = 50.0
#: the fault's event in YAML flow style, per fault
FAULTS = {
    "njord_killed": f"{{at_s: {AT_S}, event: kill_service, service: njord, restart_after_s: 2.0}}",
    "frigg_killed": f"{{at_s: {AT_S}, event: kill_service, service: frigg, restart_after_s: 2.0}}",
    "feed_killed": f"{{at_s: {AT_S}, event: kill_service, service: vslam, restart_after_s: 3.0}}",
    "router_restart": f"{{at_s: {AT_S}, event: router_restart, down_s: 2.0}}",
    "sensor_freeze": f"{{at_s: {AT_S}, event: freeze_sensor, sensor: depth, duration_s: 10}}",
}
#: faults judged on detection only: after a sensor fault the vehicle carries on with its mission on the
#: remaining sensors by design, so its distance from the fault's position is the mission, not a drift
DETECTION_ONLY = frozenset({"sensor_freeze"})
DETECTION_TARGET_S = 1.0
EXCURSION_TARGET_M = 1.0
CRUISE_MPS = 0.3


def scenario_text(event: str, sim_time_s: float) -> str:
    text = (ROOT / "scenarios" / "transit_demo.yaml").read_text()
    text = text.replace("events: []", f"events: [{event}]")
    text = text.replace("limits: {sim_time_s: 1200}", f"limits: {{sim_time_s: {sim_time_s}}}")
    return text.split("\nexpect:")[0] + "\n"  # the mission's own expectations are not this bench's question


def speed_at(out: Path, t0: float) -> float | None:
    """The true speed over ground at the last truth sample at or before ``t0``."""
    best = None
    for _topic, _ns, m in read_log(out / "mission.mcap", {"verdandi/truth"}):
        if m["t_s"] <= t0 + 1e-9 and (best is None or m["t_s"] >= best[0]):
            best = (m["t_s"], m["speed"])
    return best[1] if best else None


def measure(name: str, event: str, realtime: float, root: Path) -> dict[str, Any]:
    sc = root / f"{name}.yaml"
    sc.write_text(scenario_text(event, AT_S + 35.0))
    out = root / name
    code, s = run_mission(str(sc), str(out), realtime=realtime, quiet=True, plot=False)
    row: dict[str, Any] = {"fault": name, "code": code, "end": s["end_reason"] if s else "no summary"}
    fx = (s or {}).get("fault_excursion")
    if not fx:
        return row
    alarm = fx.get("first_alarm") or {}
    v0 = speed_at(out, fx["t0_s"])
    window = fx["t1_s"] - fx["t0_s"]
    baseline = v0 * window if v0 is not None else None
    row.update(
        alarm=f"{alarm.get('code')}/{alarm.get('subject')}".rstrip("/") if alarm else "-",
        by=alarm.get("source", "-"),
        detect_wall=fx.get("detected_after_wall_s"),
        detect_sim=fx.get("detected_after_s"),
        excursion=fx["excursion_m"],
        window=window,
        ended_by=fx["ended_by"],
        v0=v0,
        baseline=baseline,
        ratio=(fx["excursion_m"] / baseline) if baseline else None,
        faults=sorted({f"{f['code']}/{f['subject']}".rstrip("/") for f in s["faults"]}),  # type: ignore[index]
    )
    return row


def fmt(x: Any, f: str = ".2f") -> str:
    return format(x, f) if isinstance(x, int | float) else "-"


def verdict(r: dict[str, Any]) -> str:
    det, exc = r.get("detect_wall"), r.get("excursion")
    if not isinstance(det, int | float) or not isinstance(exc, int | float):
        return "FAIL (no detection)" if "excursion" in r else "FAIL (no fault record)"
    # the excursion target is stated at 0.3 m/s: scale it to the speed the vehicle had
    v0 = r.get("v0") or CRUISE_MPS
    limit = EXCURSION_TARGET_M * max(1.0, v0 / CRUISE_MPS)
    checks = [("detection", det <= DETECTION_TARGET_S)]
    checks += [] if r["fault"] in DETECTION_ONLY else [("excursion", exc <= limit)]
    bad = [w for w, ok in checks if not ok]
    return "PASS" if not bad else "FAIL (" + ", ".join(bad) + ")"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--realtime", type=float, default=4.0, help="real-time factor of the runs (default 4)")
    ap.add_argument("--only", action="append", choices=sorted(FAULTS), help="run only these faults")
    ap.add_argument("--out-root", help="keep the runs here (default: a temporary directory)")
    ap.add_argument("--json", action="store_true", help="also print the rows as JSON")
    a = ap.parse_args()
    names = a.only or list(FAULTS)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(a.out_root or tmp)
        root.mkdir(parents=True, exist_ok=True)
        rows = []
        for n in names:
            print(f"bench/faults.py: {n} ...", file=sys.stderr, flush=True)
            rows.append(measure(n, FAULTS[n], a.realtime, root))
    print(f"\nfaults at t = {AT_S:g} s of transit_demo, real time x{a.realtime:g}; targets: detection <= "
          f"{DETECTION_TARGET_S:g} s, excursion <= {EXCURSION_TARGET_M:g} m at {CRUISE_MPS:g} m/s; baseline: "
          "speed at the fault x window (the vehicle on its last command, as before issue 13)\n")  # fmt: skip
    head = ("fault", "first alarm", "by", "detect wall s", "detect sim s", "excursion m", "window s", "v0 m/s",
            "baseline m", "exc/base", "verdict")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    ok = True
    for r in rows:
        v = verdict(r)
        ok &= v == "PASS"
        cells = (r["fault"], r.get("alarm", "-"), r.get("by", "-"), fmt(r.get("detect_wall"), ".3f"),
                 fmt(r.get("detect_sim")), fmt(r.get("excursion"), ".3f"),
                 f"{fmt(r.get('window'), '.1f')} ({r.get('ended_by', '-')})", fmt(r.get("v0"), ".3f"),
                 fmt(r.get("baseline")), fmt(r.get("ratio")), v)  # fmt: skip
        print("| " + " | ".join(map(str, cells)) + " |")
    for r in rows:
        print(f"- {r['fault']}: rov run exit {r['code']}, {r['end']}; alarms {r.get('faults', [])}")
    if a.json:
        print(json.dumps(rows, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
