"""DIR/report.md: a run in one readable page. The plans (with the planner's statistics), the action
timeline with the layer that owned each stretch (from Frigg's status), the replans with their reasons,
the expectations, published vs recorded counts, and the figures. Built from summary.json and the log."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rov.plot import PlotError, RunLog, load_run


def stretches(log: RunLog) -> list[dict[str, Any]]:
    """Consecutive steps with the same (action, layer) as one row: who drove the vehicle when."""
    out: list[dict[str, Any]] = []
    for t, state, action, layer in log.status:
        if out and out[-1]["action"] == action and out[-1]["layer"] == layer and out[-1]["state"] == state:
            out[-1]["end_s"] = t
        else:
            if out:
                out[-1]["end_s"] = t
            out.append({"start_s": t, "end_s": t, "action": action, "layer": layer, "state": state})
    return out


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in x.items())
    if isinstance(x, list):
        return "[" + ", ".join(_fmt(v) for v in x) + "]"
    return str(x)


def fault_timeline(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """The run's faults in time order: what `rov run` did to the processes (``process_faults``) and every
    alarm a service raised (``faults``), one row each."""
    rows: list[dict[str, Any]] = []
    for p in summary.get("process_faults") or []:
        rows.append(
            {"t_s": p.get("t_s"), "wall_s": p.get("wall_s"), "by": "rov run", "what": p.get("message", ""),
             "detected_after_s": None, "action": p.get("kind", ""), "cleared_t_s": None}
        )  # fmt: skip
    for f in summary.get("faults") or []:
        subject = f" ({f['subject']})" if f.get("subject") else ""
        rows.append(
            {"t_s": f.get("t_s"), "wall_s": None, "by": f.get("source"), "what": f"`{f.get('code')}`{subject}: "
             f"{f.get('what', '')}", "detected_after_s": f.get("detected_after_s"), "action": f.get("action") or "",
             "cleared_t_s": f.get("cleared_t_s")}
        )  # fmt: skip
    return sorted(rows, key=lambda r: (r["t_s"] if isinstance(r["t_s"], int | float) else 0.0, r["by"] != "rov run"))


FAULT_HEADER = "| t [s] | wall [s] | by | what | detected after [s] | action | cleared at [s] |"


def _num(x: Any, fmt: str = ".1f") -> str:
    return format(x, fmt) if isinstance(x, int | float) else "-"


def render(summary: dict[str, Any], log: RunLog, figures: list[Path]) -> str:
    s = summary
    lines = [
        f"# Run report: {s.get('scenario')}",
        "",
        f"- outcome: **{s.get('end_state')}** ({s.get('end_reason')}), seed {s.get('seed')}",
        f"- simulated {s.get('sim_time_s')} s in {s.get('wall_time_s')} s wall"
        + (f" ({s['real_time_factor']}x real time)" if s.get("real_time_factor") else ""),
        f"- final position error {s.get('final_position_error_m')} m; max speed {s.get('max_speed_mps')} m/s; "
        f"collisions {s.get('collisions')}; min clearance {s.get('min_clearance_m')} m",
        f"- obstacles detected {s.get('obstacles_detected')}; false detections {s.get('false_detections', 0)}",
    ]
    goal = s.get("final_goal")
    if isinstance(goal, dict):
        changes = s.get("goal_changes") or []
        lines.append(
            f"- final goal N {goal.get('north')} E {goal.get('east')} D {goal.get('depth')}"
            + (
                f" (after {len(changes)} goal change{'s' if len(changes) != 1 else ''})"
                if changes
                else " (mission.end)"
            )
        )
    rec = s.get("recording")
    if isinstance(rec, dict):
        verdict = "published = recorded on every topic" if rec.get("all_match") else "**published != recorded**"
        lines.append(f"- log `{rec.get('path')}`: {rec.get('samples')} samples, {verdict}")
    faults, process = s.get("faults") or [], s.get("process_faults") or []
    if faults or process:
        codes = sorted({str(f.get("code")) for f in faults})
        fx = s.get("fault_excursion")
        lines.append(
            f"- faults: {len(faults)} alarm{'s' if len(faults) != 1 else ''} ({', '.join(codes) or 'none'}), "
            f"{len(process)} process event{'s' if len(process) != 1 else ''}"
            + (
                f"; after {fx['fault']} at t = {fx['t0_s']:.1f} s: first alarm after "
                f"{_num(fx['detected_after_s'], '.2f')} s, excursion {fx['excursion_m']:.3g} m "
                f"until t = {fx['t1_s']:.1f} s ({fx['ended_by']})"
                if isinstance(fx, dict)
                else ""
            )
        )
    lines += ["", "## Expectations", ""]
    exps = s.get("expectations") or []
    if exps:
        lines += ["| expectation | expected | actual | |", "|---|---|---|---|"]
        lines += [
            f"| `{r['name']}` | {_fmt(r['expected'])} | {_fmt(r['actual'])} | {'pass' if r['passed'] else '**FAIL**'} |"
            for r in exps
        ]
    else:
        lines.append("The scenario has no `expect:` block.")
    lines += ["", "## Plans", ""]
    for p in s.get("plans") or []:
        stats = ", ".join(f"{k} {p[k]}" for k in ("method", "layer", "expanded", "generated", "length") if k in p)
        lines.append(f"- t = {p.get('t_s', 0):.1f} s, reason `{p.get('reason')}` ({stats}): {' '.join(p['steps'])}")
    if not s.get("plans"):
        lines.append(f"- {' '.join(s.get('plan') or []) or 'no plan on record'}")
    lines += ["", "## Action timeline", "", "| from [s] | to [s] | action | layer | state |", "|---|---|---|---|---|"]
    lines += [
        f"| {r['start_s']:.1f} | {r['end_s']:.1f} | {r['action']} | {r['layer']} | {r['state']} |"
        for r in stretches(log)
    ]
    lines += ["", "## Replans", ""]
    lines += [f"- t = {r.get('t_s', 0):.1f} s: `{r.get('reason')}`" for r in s.get("replans") or []] or ["None."]
    changes = s.get("goal_changes") or []
    if changes:
        lines += ["", "## Goal changes", ""]
        lines += [
            f"- t = {g['t_s']:.1f} s by {g['source']}: end N {g['end']['north']} E {g['end']['east']} "
            f"D {g['end']['depth']}"
            for g in changes
        ]
    if faults or process:
        lines += ["", "## Faults", "", FAULT_HEADER, "|---|---|---|---|---|---|---|"]
        lines += [
            f"| {_num(r['t_s'])} | {_num(r['wall_s'])} | {r['by']} | {r['what']} | "
            f"{_num(r['detected_after_s'], '.2f')} | {r['action']} | {_num(r['cleared_t_s'])} |"
            for r in fault_timeline(s)
        ]
    sim = s.get("sim_events") or []
    if sim:
        lines += ["", "## Simulator events", ""]
        lines += [f"- t = {e['t_s']:.1f} s {e['kind']}: {e.get('message', '')}" for e in sim]
    lines += ["", "## Figures", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figures]
    if isinstance(rec, dict):
        lines += ["", "## Recording", "", "| topic | published | recorded |", "|---|---|---|"]
        lines += [
            f"| `{k}` | {t['published']} | {t['recorded']}{'' if t['match'] else ' **≠**'} |"
            for k, t in rec.get("topics", {}).items()
        ]
    return "\n".join(lines) + "\n"


def _read_summary(directory: Path) -> dict[str, Any]:
    try:
        return json.loads((directory / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        raise PlotError(f"{directory / 'summary.json'}: cannot read the summary: {exc}") from None


def write_report(directory: Path, figures: list[Path], log: RunLog | None = None) -> Path:
    directory = Path(directory)
    summary = _read_summary(directory)
    path = directory / "report.md"
    path.write_text(render(summary, log or load_run(directory), figures))
    return path


def render_fleet(summary: dict[str, Any], figures: list[Path]) -> str:
    """A fleet run's page (rov/fleet.py): each vehicle's outcome, the cross-vehicle check, the figures with
    every vehicle; each vehicle's own report is in its directory."""
    vehicles: dict[str, dict[str, Any]] = summary.get("vehicles") or {}
    cross: dict[str, Any] = summary.get("cross_vehicle") or {}
    per = cross.get("keys_per_vehicle") or {}
    rec = summary.get("recording") or {}
    tokens = "as expected (four services a vehicle, none foreign)" if cross.get("tokens_ok") else "**not as expected**"
    lines = [
        f"# Fleet report: {len(vehicles)} vehicles",
        "",
        f"- outcome: **{'all completed' if summary.get('completed') else 'NOT all completed'}**, exit "
        f"{summary.get('exit_code')}; wall {summary.get('wall_time_s')} s",
        f"- cross-vehicle messages: **{summary.get('cross_vehicle_messages')}**; liveliness tokens "
        f"{tokens}",
        f"- log `{rec.get('path')}`: {rec.get('samples')} samples, all vehicles' keys",
        "",
        "## Vehicles",
        "",
        "| vehicle | scenario | seed | outcome | exit | sim [s] | final error [m] | expectations | recording | "
        "keys | samples | report |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for vid, v in vehicles.items():
        c = per.get(vid) or {}
        lines.append(
            f"| {vid} | {v.get('scenario')} | {v.get('seed')} | {v.get('end_state')} ({v.get('end_reason')}) | "
            f"{v.get('exit_code')} | {v.get('sim_time_s')} | {v.get('final_position_error_m')} | "
            f"{'pass' if v.get('expectations_passed') else '**FAIL**'} | "
            f"{'published = recorded' if v.get('recording_all_match') else '**published != recorded**'} | "
            f"{c.get('keys')} | {c.get('samples')} | [{vid}/report.md]({vid}/report.md) |"
        )
    found = [(k, cross.get(k)) for k in ("foreign_samples", "misplaced_samples", "extra_samples", "refused")]
    if any(x for _k, x in found) or cross.get("foreign_tokens"):
        lines += ["", "## Crossed messages", ""]
        lines += [f"- {k}: {_fmt(x)}" for k, x in found if x]
        lines += [f"- foreign tokens: {', '.join(cross['foreign_tokens'])}"] if cross.get("foreign_tokens") else []
    lines += ["", "## Figures", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figures]
    return "\n".join(lines) + "\n"


def write_fleet_report(directory: Path, figures: list[Path]) -> Path:
    """DIR/report.md of a fleet run, from its DIR/summary.json."""
    directory = Path(directory)
    summary = _read_summary(directory)
    path = directory / "report.md"
    path.write_text(render_fleet(summary, figures))
    return path
