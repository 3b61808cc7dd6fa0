"""`rov plot DIR`: the thesis's figure types from a run's log (DIR/mission.mcap), as PNG files.

- ``trajectory_ne.png``: the NE plane with desired (setpoints), estimated (nav) and true positions, the true
  path coloured by action, obstacles with their safety circles (R = d/2 + e, e = 2 m, thesis 7.2.1) and the
  vehicle's position at each first detection (figs 7.2, 7.8, 7.14);
- ``trajectory_3d.png``: the 3-D NED trajectory (figs 7.9, 7.15);
- ``states.png``: execution state, north, east, depth and heading against time (figs 7.3, 7.10, 7.16).

matplotlib with the Agg backend; long series are thinned so plotting stays well under a second or two.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle

from rov.recorder import read_attachment, read_log

LOG_NAME = "mission.mcap"
SAFETY_MARGIN_M = 2.0  # thesis section 7.2.1: R = d/2 + e with e = 2
MAX_POINTS = 4000
#: the log's topics the figures use, as "service/topic" (the key after rov/<vehicle>/)
TOPICS = {
    "verdandi/truth",
    "njord/nav",
    "frigg/setpoint",
    "frigg/status",
    "vslam/obstacle",
    "vslam/pose",
    *(f"{s}/events" for s in ("verdandi", "njord", "frigg", "vslam")),
}


class PlotError(ValueError):
    """A run directory that cannot be plotted (no log, unreadable log)."""


@dataclass
class Series:
    t: list[float] = field(default_factory=list)
    n: list[float] = field(default_factory=list)
    e: list[float] = field(default_factory=list)
    d: list[float] = field(default_factory=list)
    psi: list[float] = field(default_factory=list)

    def add(self, m: dict[str, Any], heading_deg: float | None = None) -> None:
        self.t.append(m["t_s"])
        self.n.append(m["north"])
        self.e.append(m["east"])
        self.d.append(m["depth"])
        self.psi.append(heading_deg if heading_deg is not None else math.degrees(m.get("heading") or 0.0))


@dataclass
class RunLog:
    """What the figures and the report need, read once from the log."""

    scenario: dict[str, Any] | None
    truth: Series = field(default_factory=Series)
    nav: Series = field(default_factory=Series)
    desired: Series = field(default_factory=Series)
    pose: Series = field(default_factory=Series)
    status: list[tuple[float, str, str, str]] = field(default_factory=list)  # t, state, action, layer
    detections: list[dict[str, Any]] = field(default_factory=list)  # first report per obstacle, and spurious
    events: list[dict[str, Any]] = field(default_factory=list)
    obstacles: list[dict[str, Any]] = field(default_factory=list)


def load_run(directory: Path) -> RunLog:
    """The run in ``directory``'s log (one vehicle: every topic of the log)."""
    return load_runs(directory, None)[None]


def load_runs(directory: Path, vehicles: list[str] | None) -> dict[str | None, RunLog]:
    """One read of ``directory``'s log, split by vehicle: {vehicle: its RunLog} (a fleet run's log holds
    every vehicle's keys, rov/fleet.py), each with the scenario attached as ``scenario.<vehicle>.json``.
    ``vehicles`` None: one RunLog, key None, of every topic (a single-vehicle run)."""
    path = Path(directory) / LOG_NAME
    if not path.is_file():
        raise PlotError(f"{path}: no mission log (run `rov run SCENARIO --out {directory}` first)")
    try:
        logs: dict[str | None, RunLog] = {}
        for v in vehicles or [None]:
            raw = read_attachment(path, "scenario.json" if v is None else f"scenario.{v}.json")
            logs[v] = RunLog(json.loads(raw) if raw else None)
        last_truth: dict[str | None, dict[str, Any]] = {}
        seen: dict[str | None, set[int]] = {v: set() for v in logs}
        for topic, _t, m in read_log(path, TOPICS):
            v = None if vehicles is None else topic.split("/")[1]
            log = logs.get(v)
            if log is None:
                continue
            kind = topic.rsplit("/", 1)[-1]
            if kind == "truth":
                log.truth.add(m)
                last_truth[v] = m
            elif kind == "nav":
                log.nav.add(m)
            elif kind == "pose":
                log.pose.add(m)
            elif kind == "setpoint":
                log.desired.add(m)
            elif kind == "status":
                log.status.append((m["t_s"], m["state"], m["action"], m["layer"]))
            elif kind == "obstacle" and m.get("detected"):
                oid = m.get("obstacle_id")
                first = oid is not None and oid not in seen[v]
                if first or m.get("spurious"):
                    if oid is not None:
                        seen[v].add(oid)
                    lt = last_truth.get(v)
                    at = lt if lt is not None and lt["step"] == m["step"] else None
                    log.detections.append({**m, "vehicle": at})
            elif kind == "events":
                log.events.append(m)
    except (OSError, ValueError, KeyError) as exc:
        raise PlotError(f"{path}: cannot read the log: {type(exc).__name__}: {exc}") from None
    for log in logs.values():
        _add_obstacles(log)
    return logs


def _add_obstacles(log: RunLog) -> None:
    """The scenario's obstacles and those its new_obstacle events added."""
    if log.scenario:
        log.obstacles = [{**o, "since_s": 0.0} for o in log.scenario["world"]["obstacles"]]
    for ev in log.events:
        if ev.get("source") == "verdandi" and ev.get("kind") == "event_applied":
            d = ev.get("data", {})
            if d.get("event") == "new_obstacle":
                log.obstacles.append(
                    {
                        "id": d.get("obstacle_id"),
                        "north": d.get("obstacle_north"),
                        "east": d.get("obstacle_east"),
                        "depth": d.get("obstacle_depth"),
                        "diameter": d.get("obstacle_diameter"),
                        "since_s": ev.get("t_s"),
                    }
                )


def _thin(xs: list[float], every: int) -> list[float]:
    return xs[::every] if every > 1 else xs


def _every(n: int) -> int:
    return max(1, math.ceil(n / MAX_POINTS))


def _segments(log: RunLog) -> list[tuple[str, float, float]]:
    """(action, start, end) stretches of the status' action."""
    out: list[tuple[str, float, float]] = []
    for t, _state, action, _layer in log.status:
        if out and out[-1][0] == action:
            out[-1] = (action, out[-1][1], t)
        else:
            out.append((action, t, t))
    return out


def _colours(names: list[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    uniq = list(dict.fromkeys(names))
    return {a: cmap(i % 10) for i, a in enumerate(uniq)}


def plot_ne(log: RunLog, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 7))
    tr = log.truth
    segs = _segments(log)
    colours = _colours([s[0] for s in segs])
    k = _every(len(tr.t))
    labelled: set[str] = set()
    j = 0
    for action, _t0, t1 in segs:  # the true path, one colour per action (the thesis's action segments)
        i0 = j
        while j < len(tr.t) and tr.t[j] <= t1 + 1e-9:
            j += 1
        if j > i0:
            sl = slice(max(0, i0 - 1), j)
            lab = f"true: {action}" if action not in labelled else None
            labelled.add(action)
            ax.plot(_thin(tr.e[sl], k), _thin(tr.n[sl], k), "-", color=colours[action], lw=2.0, label=lab)
    if not segs and tr.t:
        ax.plot(_thin(tr.e, k), _thin(tr.n, k), "-", color="C0", lw=2.0, label="true")
    if log.desired.t:
        kd = _every(len(log.desired.t))
        ax.plot(_thin(log.desired.e, kd), _thin(log.desired.n, kd), "--", color="k", lw=1.0, label="desired")
    if log.nav.t:
        kn = _every(len(log.nav.t))
        ax.plot(_thin(log.nav.e, kn), _thin(log.nav.n, kn), ":", color="0.4", lw=1.2, label="estimated (nav)")
    if log.pose.t:
        kp = _every(len(log.pose.t))
        ax.plot(_thin(log.pose.e, kp), _thin(log.pose.n, kp), "-.", color="tab:purple", lw=0.8, label="VSLAM pose")
    for o in log.obstacles:
        r = o["diameter"] / 2.0
        ax.add_patch(Circle((o["east"], o["north"]), r, color="tab:red", alpha=0.5))
        ax.add_patch(Circle((o["east"], o["north"]), r + SAFETY_MARGIN_M, fill=False, ls="--", color="tab:red"))
        ax.annotate(f"obstacle {o['id']}", (o["east"], o["north"] + r + SAFETY_MARGIN_M), ha="center", fontsize=8)
    real = [d for d in log.detections if not d.get("spurious") and d["vehicle"]]
    false = [d for d in log.detections if d.get("spurious") and d["vehicle"]]
    if real:
        ax.plot([d["vehicle"]["east"] for d in real], [d["vehicle"]["north"] for d in real], "kx", ms=9, mew=2,
                label="first detection")  # fmt: skip
    if false:
        ax.plot([d["east"] for d in false], [d["north"] for d in false], ".", color="0.5", ms=4,
                label="false detections")  # fmt: skip
    sc = log.scenario
    if sc:
        st, end, site = sc["vehicle"]["start"], sc["mission"]["end"], sc["mission"]["operation_site"]
        ax.plot(st["east"], st["north"], "go", ms=8, label="start")
        ax.plot(end["east"], end["north"], "rs", ms=8, label="end")
        ax.plot(site["east"], site["north"], "b^", ms=8, label="operation site")
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.set_title(f"{sc['name'] if sc else ''}: NE-plane trajectory".strip(": "))
    ax.set_aspect("equal", adjustable="datalim")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_3d(log: RunLog, path: Path) -> Path:
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    for s, style, lab in ((log.truth, "-", "true"), (log.desired, "--", "desired"), (log.nav, ":", "estimated")):
        if s.t:
            k = _every(len(s.t))
            ax.plot(_thin(s.e, k), _thin(s.n, k), _thin(s.d, k), style, label=lab)
    for o in log.obstacles:
        ax.scatter([o["east"]], [o["north"]], [o["depth"]], s=60 * o["diameter"] ** 2, color="tab:red", alpha=0.5)
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.set_zlabel("Depth [m]")
    ax.invert_zaxis()
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_title("3-D trajectory (NED)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_states(log: RunLog, path: Path) -> Path:
    fig, axes = plt.subplots(5, 1, figsize=(9, 11), sharex=True)
    names = list(dict.fromkeys(a for _t, _s, a, _l in log.status))
    idx = {a: i for i, a in enumerate(names)}
    if log.status:
        k = _every(len(log.status))
        st = log.status[::k]
        axes[0].step([s[0] for s in st], [idx[s[2]] for s in st], where="post", color="k")
        axes[0].set_yticks(range(len(names)), names, fontsize=7)
    axes[0].set_ylabel("execution state")
    rows = (("n", "North [m]"), ("e", "East [m]"), ("d", "Depth [m]"), ("psi", "Heading [deg]"))
    for ax, (attr, label) in zip(axes[1:], rows, strict=True):
        for s, style, lab in ((log.desired, "--", "desired"), (log.nav, ":", "estimated"), (log.truth, "-", "true")):
            if s.t:
                k = _every(len(s.t))
                t, y = _thin(s.t, k), _thin(getattr(s, attr), k)
                if attr == "psi":
                    t, y = _break_at_wraps(t, y)
                ax.plot(t, y, style, label=lab, lw=1.2)
        ax.set_ylabel(label)
        ax.ticklabel_format(axis="y", useOffset=False, style="plain")
        ax.grid(True, alpha=0.3)
    axes[3].invert_yaxis()
    axes[1].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _break_at_wraps(t: list[float], y: list[float]) -> tuple[list[float], list[float]]:
    """Heading lives on (-180, 180]: a gap where it wraps, so the plot shows no false 360 degree jump
    (the thesis's figures 7.10 and 7.16 have them)."""
    tt: list[float] = []
    yy: list[float] = []
    for i, (a, b) in enumerate(zip(t, y, strict=True)):
        if i and abs(b - y[i - 1]) > 180.0:
            tt.append(math.nan)
            yy.append(math.nan)
        tt.append(a)
        yy.append(b)
    return tt, yy


#: figure file name -> renderer; add a figure type here
FIGURES = {"trajectory_ne.png": plot_ne, "trajectory_3d.png": plot_3d, "states.png": plot_states}


def plot_run(directory: Path, log: RunLog | None = None) -> list[Path]:
    """Render every figure of :data:`FIGURES` into ``directory``; return their paths."""
    directory = Path(directory)
    log = log or load_run(directory)
    return [render(log, directory / name) for name, render in FIGURES.items()]


#: a fleet run's own figures (rov/fleet.py), in its output directory: every vehicle on one plot
FLEET_FIGURES = ("trajectory_ne.png", "trajectory_3d.png")


def _fleet_obstacles(logs: dict[str, RunLog]) -> list[dict[str, Any]]:
    """Every vehicle's obstacles, each drawn once (vehicles that share a world share its obstacles)."""
    out: dict[tuple[Any, ...], dict[str, Any]] = {}
    for log in logs.values():
        for o in log.obstacles:
            out.setdefault((o.get("id"), o.get("north"), o.get("east"), o.get("depth")), o)
    return list(out.values())


def plot_fleet(directory: Path, logs: dict[str, RunLog]) -> list[Path]:
    """The fleet's NE-plane and 3-D trajectories, one colour per vehicle (true solid, desired dashed); each
    vehicle's later line is thinner, so vehicles on the same path (the same scenario) stay visible."""
    directory = Path(directory)
    colours = {v: plt.get_cmap("tab10")(i % 10) for i, v in enumerate(logs)}
    widths = {v: max(0.8, 3.0 - 1.0 * i) for i, v in enumerate(logs)}
    fig, ax = plt.subplots(figsize=(8, 7))
    for v, log in logs.items():
        c, name = colours[v], (log.scenario or {}).get("name", "?")
        tr = log.truth
        if tr.t:
            k = _every(len(tr.t))
            ax.plot(_thin(tr.e, k), _thin(tr.n, k), "-", color=c, lw=widths[v], label=f"{v} ({name}): true")
        if log.desired.t:
            kd = _every(len(log.desired.t))
            ax.plot(_thin(log.desired.e, kd), _thin(log.desired.n, kd), "--", color=c, lw=0.8, alpha=0.7,
                    label=f"{v}: desired")  # fmt: skip
        if log.scenario:
            st, end = log.scenario["vehicle"]["start"], log.scenario["mission"]["end"]
            ax.plot(st["east"], st["north"], "o", color=c, ms=8, mec="k")
            ax.plot(end["east"], end["north"], "s", color=c, ms=8, mec="k")
    for o in _fleet_obstacles(logs):
        r = o["diameter"] / 2.0
        ax.add_patch(Circle((o["east"], o["north"]), r, color="tab:red", alpha=0.5))
        ax.add_patch(Circle((o["east"], o["north"]), r + SAFETY_MARGIN_M, fill=False, ls="--", color="tab:red"))
    ax.plot([], [], "o", color="0.6", mec="k", label="start")
    ax.plot([], [], "s", color="0.6", mec="k", label="end")
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.set_title(f"fleet of {len(logs)}: NE-plane trajectories")
    ax.set_aspect("equal", adjustable="datalim")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    ne = directory / FLEET_FIGURES[0]
    fig.savefig(ne, dpi=100)
    plt.close(fig)

    fig = plt.figure(figsize=(8, 7))
    ax3 = fig.add_subplot(projection="3d")
    for v, log in logs.items():
        if log.truth.t:
            s, k = log.truth, _every(len(log.truth.t))
            ax3.plot(_thin(s.e, k), _thin(s.n, k), _thin(s.d, k), "-", color=colours[v], lw=widths[v], label=v)
    for o in _fleet_obstacles(logs):
        ax3.scatter([o["east"]], [o["north"]], [o["depth"]], s=60 * o["diameter"] ** 2, color="tab:red", alpha=0.5)
    ax3.set_xlabel("East [m]")
    ax3.set_ylabel("North [m]")
    ax3.set_zlabel("Depth [m]")
    ax3.invert_zaxis()
    ax3.ticklabel_format(useOffset=False, style="plain")
    ax3.set_title(f"fleet of {len(logs)}: 3-D trajectories (NED)")
    ax3.legend(fontsize=8)
    fig.tight_layout()
    d3 = directory / FLEET_FIGURES[1]
    fig.savefig(d3, dpi=100)
    plt.close(fig)
    return [ne, d3]
