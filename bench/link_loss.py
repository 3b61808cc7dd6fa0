"""Link loss between the routers: what the vehicle does when the tether's network goes, and whether the
mission recovers when it comes back (issue 16, part 2).

The stack runs split over three network namespaces (tests/netns.py: Verdandi and the VSLAM feed subsea
behind router B, Njord and Frigg on the vessel behind router A, B linked to A over the tether link, the
log on shore) in real time (``--realtime``). Mid-transit (sim time ``--down-at-s``) the tether link is
taken down on the vessel's side (``ip link set to-subsea down``: the subsea side sees no carrier) for
``--down-s`` wall seconds, then brought back. Two monitors record: one subsea, on router B (it sees all
Verdandi publishes, the vehicle's black box), one on shore, on router A (what the operator sees).

From the subsea log (its log times are this machine's wall clock, shared by every namespace):
- the vehicle's reaction: Verdandi's ESC watchdog / brake failsafe once Njord's commands stop, its
  alarms (esc_watchdog, peer_lost/<service>), the speed and the excursion (largest distance from where
  it was at the cut) while the link is down;
- recovery after the link is back: wall seconds to the first fresh thruster command, to the ESC alarm
  clearing and to the peers' tokens returning; and from the shore summary, whether the mission completed.
From the shore log: the vessel's alarms (Njord's sensors_lost, Frigg's) as the operator saw them, and
whether Verdandi's alarms of the outage ever reached the shore.

    sudo python bench/link_loss.py [--realtime 5] [--down-at-s 60] [--down-s 3 10] [--out-root DIR]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rov.recorder import read_log  # noqa: E402
from tests.netns import Sites, sites, start_mission  # noqa: E402

SCENARIO = ROOT / "scenarios" / "transit_demo.yaml"
PROGRESS = re.compile(r"t=\s*([0-9.]+) s")


def sim_time_now(log: Path) -> float:
    """The subsea monitor's last progress line's sim time (it prints one a second)."""
    found = PROGRESS.findall(log.read_text(errors="replace")) if log.exists() else []
    return float(found[-1]) if found else -1.0


def one_run(s: Sites, out: Path, realtime: float, down_at_s: float, down_s: float) -> dict[str, Any]:
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    procs = start_mission(s, SCENARIO, logs, out, realtime=realtime, monitors=("subsea", "shore"))
    sub_log = logs / "monitor_subsea.log"
    deadline = time.monotonic() + 300
    while sim_time_now(sub_log) < down_at_s:
        if time.monotonic() > deadline or procs["verdandi"].poll() is not None:
            raise RuntimeError(f"the run did not reach t = {down_at_s} s; see {logs}")
        time.sleep(0.05)
    t_down = time.time()
    s.link("vessel", "subsea", up=False)
    time.sleep(down_s)
    s.link("vessel", "subsea", up=True)
    t_up = time.time()
    code = procs["verdandi"].wait(timeout=600)
    for m in ("monitor_subsea", "monitor_shore"):
        procs[m].wait(timeout=60)
    s.stop_all()
    return analyse(out, t_down, t_up, code, realtime)


def _events(rows: list[tuple[str, int, Any]]) -> list[dict[str, Any]]:
    return [
        {"wall": t / 1e9, **m, "code": m.get("data", {}).get("code"), "subject": m.get("data", {}).get("subject")}
        for topic, t, m in rows
        if topic.endswith("/events") and m.get("kind") in ("alarm", "alarm_cleared")
    ]


def analyse(out: Path, t_down: float, t_up: float, verdandi_code: int, realtime: float) -> dict[str, Any]:
    sub = list(read_log(out / "subsea" / "mission.mcap", {"verdandi/truth", "verdandi/events", "njord/thrusters"}))
    shore = list(read_log(out / "shore" / "mission.mcap", {"njord/events", "frigg/events", "verdandi/events",
                                                           "verdandi/truth"}))  # fmt: skip
    truth = [(t / 1e9, m) for topic, t, m in sub if topic.endswith("verdandi/truth")]
    at_cut = min(truth, key=lambda x: abs(x[0] - t_down))[1]
    during = [m for w, m in truth if t_down <= w <= t_up]
    after = [(w, m) for w, m in truth if w > t_up]

    def dist(m: dict[str, Any]) -> float:
        return math.dist((m["north"], m["east"], m["depth"]), (at_cut["north"], at_cut["east"], at_cut["depth"]))

    # the vehicle at rest again after the cut: its speed below 2 cm/s
    rest = next((m for m in during if m["speed"] < 0.02), None)
    cmds_after = [t / 1e9 for topic, t, _m in sub if topic.endswith("njord/thrusters") and t / 1e9 > t_up]
    cmds_during = [t for topic, t, _m in sub if topic.endswith("njord/thrusters") and t_down + 0.2 < t / 1e9 < t_up]
    ev_sub, ev_shore = _events(sub), _events(shore)

    def edges(evs: list[dict[str, Any]], since: float) -> list[dict[str, Any]]:
        return [{"source": e["source"], "kind": e["kind"], "code": e["code"], "subject": e["subject"],
                 "t_s": e["t_s"], "wall_after_cut_s": round(e["wall"] - t_down, 2)}
                for e in evs if e["wall"] >= since - 0.5]  # fmt: skip

    def first(evs: list[dict[str, Any]], kind: str, code: str, since: float) -> float | None:
        w = [e["wall"] for e in evs if e["kind"] == kind and e["code"] == code and e["wall"] >= since]
        return round(min(w) - since, 2) if w else None

    summary = json.loads((out / "shore" / "summary.json").read_text())
    sim_cut = at_cut["t_s"]
    shore_truth = [t / 1e9 for topic, t, _m in shore if topic.endswith("verdandi/truth")]
    return {
        "realtime": realtime,
        "down_wall_s": round(t_up - t_down, 2),
        "down_sim_s": round((t_up - t_down) * realtime, 1),
        "cut_at_sim_s": sim_cut,
        "speed_at_cut_mps": round(at_cut["speed"], 3),
        "esc_watchdog_after_s": first(ev_sub, "alarm", "esc_watchdog", t_down),
        "peer_lost_after_s": first(ev_sub, "alarm", "peer_lost", t_down),
        "commands_during_outage": len(cmds_during),
        "at_rest_after_sim_s": round(rest["t_s"] - sim_cut, 1) if rest else None,
        "excursion_during_outage_m": round(max((dist(m) for m in during), default=0.0), 3),
        "first_command_after_link_up_s": round(cmds_after[0] - t_up, 2) if cmds_after else None,
        "esc_cleared_after_link_up_s": first(ev_sub, "alarm_cleared", "esc_watchdog", t_up),
        "peer_back_after_link_up_s": first(ev_sub, "alarm_cleared", "peer_lost", t_up),
        "moving_again_after_link_up_s": next((round(w - t_up, 2) for w, m in after if m["speed"] > 0.05), None),
        "shore_truth_gap_s": round(max((b - a for a, b in itertools.pairwise(shore_truth)), default=0.0), 2),
        "subsea_alarms": edges(ev_sub, t_down),
        "shore_alarms": edges(ev_shore, t_down),
        "completed": summary["completed"],
        "end_state": summary["end_state"],
        "final_position_error_m": summary["final_position_error_m"],
        "sim_time_s": summary["sim_time_s"],
        "min_clearance_m": summary["min_clearance_m"],
        "collisions": summary["collisions"],
        "verdandi_exit": verdandi_code,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--realtime", type=float, default=5.0)
    p.add_argument("--down-at-s", type=float, default=60.0, help="sim time of the cut (mid-transit)")
    p.add_argument("--down-s", type=float, nargs="+", default=[3.0], help="outage lengths, wall seconds")
    p.add_argument("--out-root", type=Path, default=None)
    a = p.parse_args()
    root = a.out_root or Path(tempfile.mkdtemp(prefix="link_loss-"))
    results = []
    for down in a.down_s:
        with sites() as s:
            r = one_run(s, root / f"down_{down:g}s", a.realtime, a.down_at_s, down)
        results.append(r)
        print(json.dumps(r, indent=1), flush=True)
    (root / "link_loss.json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"results in {root / 'link_loss.json'}")
    return 0 if all(r["completed"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
