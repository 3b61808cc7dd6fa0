"""`rov campaign`: one autonomy result means little from one seed, so run scenarios over many seeds (and an
optional grid of scenario parameters) and report the statistics a reviewer asks for.

A run is one `rov run` subprocess (``python -m rov.cli run FILE --seed S --out DIR/runs/<scenario>/[p<k>/]seed-S
--no-plot``): its own process tree and its own router on a free port (the runner retries a port taken
meanwhile), so runs in parallel never share a router or a key space. Runs go to local threads that each wait
on one subprocess (``--jobs``), or to a Dask distributed cluster (``--scheduler``) whose workers start the same
subprocess. Nothing here opens zenoh, so nothing is forked after zenoh opened.

Every finished run is appended to DIR/runs.jsonl at once (fsynced), so Ctrl-C keeps what finished and
``--resume`` runs only the rest; campaign.json, runs.csv, report.md and the figures are rebuilt from the rows at
the end (and after an interruption). Layout and file format: docs/campaigns.md."""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import math
import os
import shlex
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from common.scenario import ScenarioError, load_scenario, parse_scenario, yaml_error
from rov.monitor import WALL_CLOCK_FIELDS

ROWS = "runs.jsonl"
CAMPAIGN_JSON = "campaign.json"
TABLE = "runs.csv"
REPORT = "report.md"
PLAN = "plan.json"
FIGURES = "figures"
#: each run's own output (rov run's terminal), in its run directory
RUN_LOG = "campaign-run.log"
#: lines of a crashed or timed-out run's log kept in its row
LOG_TAIL_LINES = 40
MAX_CAMPAIGN_BYTES = 1024 * 1024
MAX_RUNS = 100_000
#: the summary metrics aggregated per scenario and grid point
METRICS = ("min_clearance_m", "final_position_error_m", "mission_time_s", "replans", "collisions")
#: exit code of an interrupted campaign (128 + SIGINT, as a shell reports it)
EXIT_INTERRUPTED = 130
#: how long a run gets after SIGTERM to stop its services and write its summary, before SIGKILL
KILL_GRACE_S = 10.0
_POLL_S = 0.5


class CampaignError(ValueError):
    """Bad campaign input (exit 2); the message names the file, field or value."""


# ------------------------------------------------------------------------------------------- input
def parse_seeds(spec: str | int | list[Any]) -> list[int]:
    """``"1-50"``, ``"1,4,10-12"``, ``7`` or ``[1, 2, 3]`` -> the seeds in order. Seeds are non-negative (the
    simulator's generators need that), each at most once (a duplicate would be the same run twice)."""
    if isinstance(spec, bool):
        raise CampaignError(f"seeds: {spec!r} is not a seed or a range")
    if isinstance(spec, int):
        items: list[Any] = [spec]
    elif isinstance(spec, list):
        items = spec
    elif isinstance(spec, str):
        items = [p.strip() for p in spec.split(",")]
    else:
        raise CampaignError(f"seeds: give a range like 1-50, a list or one seed, not {type(spec).__name__}")
    seeds: list[int] = []
    for it in items:
        if isinstance(it, int) and not isinstance(it, bool):
            lo = hi = it
        elif isinstance(it, str) and it:
            a, dash, b = it.partition("-")
            try:
                lo, hi = int(a), int(b) if dash else int(a)
            except ValueError:
                raise CampaignError(f"seeds: {it!r} is not a seed (N) or a range (A-B) of integers >= 0") from None
        else:
            raise CampaignError(f"seeds: {it!r} is not a seed (N) or a range (A-B)")
        if lo < 0 or hi < 0:
            raise CampaignError(f"seeds: {it!r}: seeds are non-negative")
        if hi < lo:
            raise CampaignError(f"seeds: {it!r}: the range ends before it starts")
        if len(seeds) + hi - lo + 1 > MAX_RUNS:
            raise CampaignError(f"seeds: more than {MAX_RUNS:,} seeds")
        seeds.extend(range(lo, hi + 1))
    if not seeds:
        raise CampaignError("seeds: no seed given")
    dup = next((s for s, n in Counter(seeds).items() if n > 1), None)
    if dup is not None:
        raise CampaignError(f"seeds: seed {dup} is given more than once")
    return seeds


class CampaignFile(BaseModel):
    """A campaign file (YAML). Scenario paths are relative to the file."""

    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(None, min_length=1, description="the campaign's name (default: the file's name)")
    scenarios: list[str] = Field(min_length=1, description="scenario files")
    seeds: str | int | list[int] | None = Field(None, description='"1-50", "1,3,5-9", a list or one seed')
    grid: dict[str, list[Any]] = Field(
        default_factory=dict, description="dotted scenario path -> values; every combination is a grid point"
    )
    run_timeout_s: float | None = Field(None, gt=0, description="wall seconds a run may take before it is killed")

    @field_validator("grid")
    @classmethod
    def _values(cls, v: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for path, values in v.items():
            if not values:
                raise ValueError(f"{path}: give at least one value")
            if not path or any(not p for p in path.split(".")):
                raise ValueError(f"{path!r} is not a dotted scenario path like world.current.north")
        return v


def load_campaign_file(path: Path) -> CampaignFile:
    data = _read_yaml(path)
    if not isinstance(data, dict):
        raise CampaignError(f"{path}: a campaign file is a mapping with scenarios:, got {type(data).__name__}")
    try:
        return CampaignFile.model_validate(data)
    except ValidationError as exc:
        raise CampaignError(
            "\n".join(f"{path}: {'.'.join(map(str, e['loc'])) or '(top level)'}: {e['msg']}" for e in exc.errors())
        ) from None


def _read_yaml(path: Path) -> Any:
    try:
        if path.stat().st_size > MAX_CAMPAIGN_BYTES:
            raise CampaignError(f"{path}: more than {MAX_CAMPAIGN_BYTES:,} bytes; not a campaign or scenario file")
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{path}: not UTF-8 text") from None
    except yaml.YAMLError as exc:
        raise CampaignError(yaml_error(path, exc)) from None


def is_campaign_file(path: Path) -> bool:
    """A campaign file has ``scenarios:`` at the top; a scenario has no such field."""
    data = _read_yaml(path)
    return isinstance(data, dict) and "scenarios" in data


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``value`` at the dotted ``path`` of raw scenario data (``world.obstacles.0.north``: a number indexes
    a list, which must have that item). A missing mapping on the way is created, so a section left at its
    defaults can be varied too; the scenario model then refuses a name it does not know."""
    parts = path.split(".")
    node: Any = data
    for i, part in enumerate(parts):
        last, here = i == len(parts) - 1, ".".join(parts[:i]) or "(top level)"
        if isinstance(node, list):
            if not part.isdigit():
                raise CampaignError(f"grid: {path}: {here} is a list; give an item number, not {part!r}")
            k = int(part)
            if k >= len(node):
                raise CampaignError(f"grid: {path}: {here} has {len(node)} items, no item {k}")
            if last:
                node[k] = value
            else:
                node = node[k]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise CampaignError(f"grid: {path}: {here} is a value ({node!r}), it has no field {part!r}")


# ------------------------------------------------------------------------------------------- plan
@dataclass
class RunSpec:
    """One run of the campaign; everything a worker (local or on a cluster) needs."""

    id: str
    scenario: str
    source: str  #: the scenario file as given (absolute)
    path: str  #: the file run: ``source``, or its grid variant in DIR/scenarios
    point: int | None
    params: dict[str, Any]
    seed: int
    out: str
    timeout_s: float

    def argv(self) -> list[str]:
        return [sys.executable, "-m", "rov.cli", "run", self.path, "--seed", str(self.seed), "--out", self.out,
                "--no-plot"]  # fmt: skip

    def rerun(self) -> str:
        """The command that reruns this one alone (with figures)."""
        return shlex.join(["rov", "run", self.path, "--seed", str(self.seed), "--out", self.out])


@dataclass
class Campaign:
    name: str
    out: Path
    runs: list[RunSpec]
    scenarios: list[str]
    seeds: list[int]
    grid: dict[str, list[Any]] = field(default_factory=dict)
    #: grid variants (path, text), written once the directory is ours
    variants: list[tuple[Path, str]] = field(default_factory=list)


def default_timeout(sim_time_s: float) -> float:
    """`rov run`'s own wall limit (max(120, 4 x sim time)) plus two minutes to start and stop: the campaign's
    kill only catches a run that hangs past the runner's own abort."""
    return max(120.0, 4.0 * sim_time_s) + 120.0


def plan_campaign(
    files: list[str], seeds: str | None, out: str | None, run_timeout_s: float | None = None
) -> Campaign:
    """Resolve the arguments into the list of runs; every scenario and every grid point is validated here, so a
    bad input is an error (CampaignError, ScenarioError) before any run starts."""
    paths = [Path(f) for f in files]
    camp_files = [p for p in paths if is_campaign_file(p)]
    grid: dict[str, list[Any]] = {}
    name: str
    if camp_files:
        if len(paths) > 1:
            raise CampaignError(f"{camp_files[0]} is a campaign file: give it alone, or give scenario files")
        cf = load_campaign_file(camp_files[0])
        base = camp_files[0].parent
        scenario_paths = [(base / s) for s in cf.scenarios]
        seed_spec: Any = seeds if seeds is not None else cf.seeds
        grid = cf.grid
        run_timeout_s = run_timeout_s or cf.run_timeout_s
        name = cf.name or camp_files[0].stem
        where = f"{camp_files[0]}: seeds"
    else:
        scenario_paths = paths
        seed_spec = seeds
        stems = [p.stem for p in paths]
        name = "-".join(stems) if len(stems) <= 2 else f"{stems[0]}-and-{len(stems) - 1}-more"
        where = "--seeds"
    if seed_spec is None:
        raise CampaignError("no seeds: give --seeds (e.g. 1-50) or seeds: in the campaign file")
    try:
        seed_list = parse_seeds(seed_spec)
    except CampaignError as exc:
        raise CampaignError(f"{where}: {str(exc).removeprefix('seeds: ')}") from None
    out_dir = Path(out or f"runs/campaign/{name}").resolve()
    stems = [p.stem for p in scenario_paths]
    dup = next((s for s, n in Counter(stems).items() if n > 1), None)
    if dup is not None:
        raise CampaignError(f"two scenario files are named {dup}: their runs would share directories")
    points = [dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())] if grid else [{}]
    total = len(scenario_paths) * len(points) * len(seed_list)
    if total > MAX_RUNS:
        raise CampaignError(f"{total:,} runs, more than the limit of {MAX_RUNS:,}")
    runs: list[RunSpec] = []
    variants: list[tuple[Path, str]] = []
    for sp in scenario_paths:
        sc = load_scenario(sp)  # ScenarioError: the file, line and field
        source = str(sp.resolve())
        for k, params in enumerate(points):
            point = k if grid else None
            path, sim_time_s = source, sc.limits.sim_time_s
            if grid:
                data = yaml.safe_load(sp.read_text(encoding="utf-8"))
                for dotted, value in params.items():
                    set_path(data, dotted, value)
                text = f"# {sp} with {_label(params)} (rov campaign {name}, grid point {k})\n"
                text += yaml.safe_dump(data, sort_keys=False)
                try:
                    variant = parse_scenario(text, f"{sp} with {_label(params)}")
                except ScenarioError as exc:
                    raise CampaignError(f"grid point {k}: {exc}") from None
                sim_time_s = variant.limits.sim_time_s
                vpath = out_dir / "scenarios" / f"{sp.stem}-p{k}.yaml"
                variants.append((vpath, text))
                path = str(vpath)
            for seed in seed_list:
                rid = f"{sp.stem}/p{k}/seed-{seed}" if grid else f"{sp.stem}/seed-{seed}"
                runs.append(RunSpec(
                    id=rid, scenario=sp.stem, source=source, path=path, point=point, params=params, seed=seed,
                    out=str(out_dir / "runs" / rid), timeout_s=run_timeout_s or default_timeout(sim_time_s),
                ))  # fmt: skip
    return Campaign(name, out_dir, runs, [str(p) for p in scenario_paths], seed_list, grid, variants)


def _label(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in params.items()) if params else "-"


# ------------------------------------------------------------------------------------------- one run
_LIVE: set[subprocess.Popen[bytes]] = set()
_LIVE_LOCK = threading.Lock()


def _kill_tree(p: subprocess.Popen[bytes]) -> None:
    """SIGTERM the run's process group (`rov run` then stops its services and writes its summary), SIGKILL
    after KILL_GRACE_S; `rov run`'s children die with it in any case (PR_SET_PDEATHSIG)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, sig)
        try:
            p.wait(KILL_GRACE_S)
            return
        except subprocess.TimeoutExpired:
            continue


def summary_digest(summary: dict[str, Any]) -> str:
    """A hash of the summary without its wall-clock fields: equal digests mean the same run, seed for seed."""
    det = {k: v for k, v in summary.items() if k not in WALL_CLOCK_FIELDS}
    return hashlib.sha256(json.dumps(det, sort_keys=True).encode()).hexdigest()[:16]


def _tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(max(0, os.fstat(f.fileno()).st_size - 64 * 1024))
            text = f.read().decode("utf-8", "replace")
    except OSError as exc:
        return f"(no log: {exc})"
    return "\n".join(text.splitlines()[-lines:])


def execute_run(
    spec: RunSpec, stop: Callable[[], bool] | None = None, argv: list[str] | None = None
) -> dict[str, Any] | None:
    """Run one mission as a subprocess and return its row; None when ``stop`` said so meanwhile (the run is
    killed and not recorded, so a resumed campaign runs it again). ``argv`` replaces the `rov run` command
    (tests of the crash and time-out rows)."""
    out = Path(spec.out)
    t0, started = time.monotonic(), time.time()
    timed_out = False
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").unlink(missing_ok=True)  # a crash must not pass off an older run's summary
        with open(out / RUN_LOG, "wb") as log:
            p = subprocess.Popen(argv or spec.argv(), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 start_new_session=True)  # fmt: skip
            with _LIVE_LOCK:
                _LIVE.add(p)
            try:
                while True:
                    try:
                        p.wait(_POLL_S)
                        break
                    except subprocess.TimeoutExpired:
                        pass
                    if stop is not None and stop():
                        _kill_tree(p)
                        return None
                    if time.monotonic() - t0 > spec.timeout_s:
                        timed_out = True
                        _kill_tree(p)
                        break
            finally:
                with _LIVE_LOCK:
                    _LIVE.discard(p)
        rc: int | None = p.returncode
    except OSError as exc:
        return _row(spec, "crashed", None, None, time.monotonic() - t0, started, f"cannot start the run: {exc}")
    wall = time.monotonic() - t0
    summary: dict[str, Any] | None = None
    with contextlib.suppress(OSError, ValueError):
        summary = json.loads((out / "summary.json").read_text())
    if timed_out:
        status = "timeout"
    elif summary is not None and rc in (0, 1):
        status = "ok" if summary.get("completed") else "failed"
    else:
        status = "crashed"  # exit 2-4, a signal, or no summary
    tail = _tail(out / RUN_LOG) if status in ("crashed", "timeout") else None
    return _row(spec, status, rc, summary if not timed_out else None, wall, started, tail)


def _row(
    spec: RunSpec, status: str, rc: int | None, summary: dict[str, Any] | None, wall: float, started: float,
    log_tail: str | None,
) -> dict[str, Any]:
    s = summary or {}
    exps = s.get("expectations") or []
    return {
        "id": spec.id,
        "scenario": spec.scenario,
        "point": spec.point,
        "params": spec.params,
        "seed": spec.seed,
        "status": status,
        "exit_code": rc,
        "completed": s.get("completed"),
        "end_state": s.get("end_state") or {"timeout": "killed (campaign run timeout)"}.get(status, "no summary"),
        "end_reason": s.get("end_reason") or (f"no summary after {wall:.0f} s wall" if status == "timeout" else None),
        "expectations_passed": all(e.get("passed") for e in exps) if exps else None,
        "expectations_failed": [e.get("name") for e in exps if not e.get("passed")],
        "min_clearance_m": s.get("min_clearance_m"),
        "final_position_error_m": s.get("final_position_error_m"),
        "mission_time_s": s.get("sim_time_s"),
        "replans": len(s["replans"]) if isinstance(s.get("replans"), list) else None,
        "collisions": s.get("collisions"),
        "wall_s": round(wall, 2),
        "started_unix": round(started, 3),
        "host": socket.gethostname(),
        "digest": summary_digest(summary) if summary else None,
        "source": spec.source,
        "path": spec.path,
        "out": spec.out,
        "rerun": spec.rerun(),
        "log_tail": log_tail,
    }


# ------------------------------------------------------------------------------------------- executors
def run_local(specs: list[RunSpec], jobs: int, on_row: Callable[[dict[str, Any]], None]) -> None:
    """Local workers: threads, each waiting on one `rov run` subprocess. On KeyboardInterrupt every live run is
    killed (process group, then its children by their death signal) and nothing pending starts."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    stop = threading.Event()
    ex = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="rov-campaign")
    futures = [ex.submit(execute_run, s, stop.is_set) for s in specs]
    try:
        for f in as_completed(futures):
            row = f.result()
            if row is not None:
                on_row(row)
    except BaseException:
        stop.set()
        for f in futures:
            f.cancel()
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)  # the threads see ``stop`` within _POLL_S and kill their run


def _dask_task(spec: RunSpec, stop_event: str) -> dict[str, Any] | None:
    """On a Dask worker: the run, with the campaign's stop event polled (at most once a second)."""
    from distributed import Event

    ev = Event(stop_event)
    last = [0.0, False]

    def stop() -> bool:
        if time.monotonic() - last[0] >= 1.0:
            last[0], last[1] = time.monotonic(), bool(ev.is_set())
        return bool(last[1])

    return execute_run(spec, stop)


def run_dask(specs: list[RunSpec], scheduler: str, on_row: Callable[[dict[str, Any]], None]) -> None:
    """The cluster path: each run a task on the scheduler's workers (start them with ``--nthreads 1``: one
    mission per worker process). The run directory must be on a file system the workers share with us."""
    from distributed import Client, Event, as_completed

    tag = uuid.uuid4().hex[:8]
    with Client(scheduler, timeout="30s") as client:
        ev_name = f"rov-campaign-stop-{tag}"
        ev = Event(ev_name, client=client)
        futures = {
            client.submit(_dask_task, s, ev_name, key=f"rov-run-{tag}-{i}", pure=False): s for i, s in enumerate(specs)
        }
        try:
            for f in as_completed(futures):
                if f.status == "error":
                    exc = f.exception()
                    row = _row(futures[f], "crashed", None, None, 0.0, time.time(),
                               f"the Dask task failed: {type(exc).__name__}: {exc}")  # fmt: skip
                else:
                    row = f.result()
                if row is not None:
                    on_row(row)
        except BaseException:
            ev.set()  # running tasks kill their run within a second or two
            client.cancel(list(futures))
            deadline = time.monotonic() + KILL_GRACE_S + 5
            while any(f.status == "pending" for f in futures) and time.monotonic() < deadline:
                time.sleep(0.2)
            raise


# ------------------------------------------------------------------------------------------- results
def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of runs.jsonl; a torn last line (killed mid-write) is skipped."""
    rows: list[dict[str, Any]] = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        return rows
    for line in lines:
        with contextlib.suppress(ValueError):
            r = json.loads(line)
            if isinstance(r, dict) and "id" in r:
                rows.append(r)
    return rows


def stats(values: Iterable[float | int | None]) -> dict[str, float | int | None]:
    v = [x for x in values if isinstance(x, int | float) and math.isfinite(x)]
    if not v:
        return {"n": 0, "min": None, "median": None, "max": None, "mean": None}
    return {"n": len(v), "min": min(v), "median": round(statistics.median(v), 6), "max": max(v),
            "mean": round(statistics.fmean(v), 6)}  # fmt: skip


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scenario and grid point: runs, success rate, end states, expectations, the metrics' statistics and
    the failed runs with the command that reruns each."""
    groups: dict[tuple[str, int | None], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r.get("point")), []).append(r)
    out = []
    for (scenario, point), rs in groups.items():
        judged = [r for r in rs if r.get("expectations_passed") is not None]
        ok = sum(r["status"] == "ok" for r in rs)
        out.append({
            "scenario": scenario,
            "point": point,
            "params": rs[0].get("params") or {},
            "runs": len(rs),
            "ok": ok,
            "success_rate": round(ok / len(rs), 4),
            "statuses": dict(Counter(r["status"] for r in rs).most_common()),
            "end_states": dict(Counter(r.get("end_state") for r in rs).most_common()),
            "expectations_passed": sum(bool(r["expectations_passed"]) for r in judged),
            "expectations_judged": len(judged),
            "metrics": {m: stats(r.get(m) for r in rs) for m in METRICS},
            "wall_s": stats(r.get("wall_s") for r in rs),
            "failed": [
                {k: r.get(k) for k in ("id", "seed", "status", "end_state", "end_reason", "exit_code", "rerun")}
                for r in sorted(rs, key=lambda r: r["seed"]) if r["status"] != "ok"
            ],
        })  # fmt: skip
    return out


CSV_FIELDS = ("id", "scenario", "point", "params", "seed", "status", "exit_code", "completed", "end_state",
              "end_reason", "expectations_passed", *METRICS, "wall_s", "host", "digest", "rerun")  # fmt: skip


def write_outputs(
    camp: Campaign, rows: list[dict[str, Any]], meta: dict[str, Any], figures: bool = True
) -> dict[str, Any]:
    """campaign.json, runs.csv, the figures and report.md from the rows (in plan order)."""
    order = {s.id: i for i, s in enumerate(camp.runs)}
    rows = sorted((r for r in rows if r["id"] in order), key=lambda r: order[r["id"]])
    aggs = aggregate(rows)
    doc = {
        "name": camp.name,
        **meta,
        "scenarios": camp.scenarios,
        "seeds": camp.seeds,
        "grid": camp.grid,
        "runs_planned": len(camp.runs),
        "runs_finished": len(rows),
        "aggregates": aggs,
        "failed": [f for a in aggs for f in a["failed"]],
        "rows": rows,
    }
    out = camp.out
    (out / CAMPAIGN_JSON).write_text(json.dumps(doc, indent=2) + "\n")
    with open(out / TABLE, "w", newline="") as f:
        w = csv.DictWriter(f, CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({**r, "params": json.dumps(r.get("params") or {})})
    figs = plot_campaign(out / FIGURES, rows, aggs) if figures and rows else []
    (out / REPORT).write_text(report_md(doc, figs))
    return doc


def _group_label(a: dict[str, Any]) -> str:
    return a["scenario"] + (f" p{a['point']}" if a.get("point") is not None else "")


def plot_campaign(figdir: Path, rows: list[dict[str, Any]], aggs: list[dict[str, Any]]) -> list[Path]:
    """One figure per metric: a histogram (groups overlaid) and a box plot per scenario and grid point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figdir.mkdir(parents=True, exist_ok=True)
    paths = []
    for m in METRICS:
        series = [
            (_group_label(a), [r[m] for r in rows if (r["scenario"], r.get("point")) == (a["scenario"], a["point"])
                               and isinstance(r.get(m), int | float)])
            for a in aggs
        ]  # fmt: skip
        series = [(lab, v) for lab, v in series if v]
        if not series:
            continue
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        for lab, v in series:
            ax1.hist(v, bins=min(20, max(5, len(v) // 2)), alpha=0.6, label=f"{lab} (n={len(v)})")
        ax1.set_xlabel(m)
        ax1.set_ylabel("runs")
        ax1.legend(fontsize="small")
        ax2.boxplot([v for _, v in series], tick_labels=[lab for lab, _ in series], vert=True)
        ax2.set_ylabel(m)
        ax2.tick_params(axis="x", labelrotation=20, labelsize="small")
        fig.suptitle(m)
        fig.tight_layout()
        p = figdir / f"{m}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
    return paths


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"
    return str(x)


def report_md(doc: dict[str, Any], figs: list[Path]) -> str:
    lines = [f"# Campaign {doc['name']}", ""]
    lines.append(f"{doc['runs_finished']} of {doc['runs_planned']} runs finished"
                 + (" (interrupted: `rov campaign ... --resume` runs the rest)" if doc.get("interrupted") else "")
                 + f"; seeds {_seed_text(doc['seeds'])}; executor {doc.get('executor', '-')}; "
                 f"wall {doc.get('wall_s', 0):.0f} s this session"
                 + (f", {doc['missions_per_minute']:.2f} missions/min" if doc.get("missions_per_minute") else "")
                 + ".")  # fmt: skip
    if doc["grid"]:
        lines += ["", "Grid: " + "; ".join(f"`{k}` in {json.dumps(v)}" for k, v in doc["grid"].items())]
    lines += ["", "## Results", "",
              "| scenario | grid point | runs | success | end states | expectations passed | min clearance m "
              "(min / median / max) | final position error m (median / max) | mission time s (median / max) | "
              "replans (median / max) | collisions (total) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for a in doc["aggregates"]:
        m = a["metrics"]
        coll = sum(r["collisions"] or 0 for r in doc["rows"] if (r["scenario"], r.get("point")) ==
                   (a["scenario"], a["point"]))  # fmt: skip
        lines.append(
            f"| {a['scenario']} | {_label(a['params'])} | {a['runs']} | {a['success_rate'] * 100:.0f}% | "
            + ", ".join(f"{k} {v}" for k, v in a["end_states"].items())
            + f" | {a['expectations_passed']}/{a['expectations_judged']} | "
            f"{_fmt(m['min_clearance_m']['min'])} / {_fmt(m['min_clearance_m']['median'])} / "
            f"{_fmt(m['min_clearance_m']['max'])} | {_fmt(m['final_position_error_m']['median'])} / "
            f"{_fmt(m['final_position_error_m']['max'])} | {_fmt(m['mission_time_s']['median'])} / "
            f"{_fmt(m['mission_time_s']['max'])} | {_fmt(m['replans']['median'])} / {_fmt(m['replans']['max'])} | "
            f"{coll} |"
        )
    lines += ["", "## Runs that did not complete", ""]
    if doc["failed"]:
        lines += ["| run | seed | status | end state | reason | rerun alone |", "|---|---|---|---|---|---|"]
        for f in doc["failed"]:
            reason = str(f.get("end_reason") or "").replace("|", "/")
            lines.append(f"| {f['id']} | {f['seed']} | {f['status']} | {f['end_state']} | {reason} | "
                         f"`{f['rerun']}` |")  # fmt: skip
        crashed = [r for r in doc["rows"] if r.get("log_tail")]
        for r in crashed:
            lines += ["", f"### {r['id']}: {r['status']} (exit {r['exit_code']}), last lines of its log", "",
                      "```", r["log_tail"], "```"]  # fmt: skip
    else:
        lines.append("None: every run completed.")
    if figs:
        lines += ["", "## Distributions", ""]
        lines += [f"![{p.stem}]({FIGURES}/{p.name})" for p in figs]
    lines += ["", f"Every run: `{CAMPAIGN_JSON}` (rows and aggregates), `{TABLE}`; each run's outputs under `runs/`.",
              ""]  # fmt: skip
    return "\n".join(lines)


def _seed_text(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ",".join(map(str, seeds))


# ------------------------------------------------------------------------------------------- the command
def run_campaign(
    files: list[str],
    seeds: str | None = None,
    out: str | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    run_timeout_s: float | None = None,
    quiet: bool = False,
) -> int:
    """`rov campaign`: 0 when every run completed, 1 when some did not, 2 on bad input (nothing run),
    130 when interrupted (finished runs kept; --resume continues)."""
    from rov.runner import OutputError, claim_output

    say = (lambda *_a: None) if quiet else (lambda *a: print(*a, flush=True))
    if scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            print("error: --scheduler needs Dask distributed: pip install 'rov-autonomy[campaign]'",
                  file=sys.stderr)  # fmt: skip
            return 2
    try:
        camp = plan_campaign(files, seeds, out, run_timeout_s)
    except (CampaignError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        lock = claim_output(camp.out)
    except OutputError as exc:
        print(f"error: {exc}".replace("another run", "another run or campaign"), file=sys.stderr)
        return 2
    try:
        return _run_claimed(camp, jobs, scheduler, resume, quiet, say)
    finally:
        lock.close()


def _run_claimed(
    camp: Campaign, jobs: int | None, scheduler: str | None, resume: bool, quiet: bool, say: Callable[..., None]
) -> int:
    rows_path = camp.out / ROWS
    earlier = read_rows(rows_path)
    if earlier and not resume:
        print(f"error: {camp.out} holds {len(earlier)} finished runs of a campaign; --resume continues it, "
              "or give another --out", file=sys.stderr)  # fmt: skip
        return 2
    by_id = {s.id: s for s in camp.runs}
    done: dict[str, dict[str, Any]] = {}
    for r in earlier:
        s = by_id.get(r["id"])
        if s is None:
            continue
        if (r.get("seed"), r.get("params") or {}, r.get("source")) != (s.seed, s.params, s.source):
            print(f"error: {rows_path}: run {r['id']} was made with another scenario or parameters than this "
                  "campaign's; give another --out", file=sys.stderr)  # fmt: skip
            return 2
        done[r["id"]] = r
    for path, text in camp.variants:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    (camp.out / PLAN).write_text(json.dumps([asdict(s) for s in camp.runs], indent=1) + "\n")
    todo = [s for s in camp.runs if s.id not in done]
    jobs = jobs or os.cpu_count() or 1
    executor = f"dask {scheduler}" if scheduler else f"local, {jobs} job{'s' if jobs > 1 else ''}"
    say(f"rov campaign {camp.name}: {len(camp.runs)} runs ({len(camp.scenarios)} scenario(s)"
        + (f" x {len(camp.runs) // (len(camp.scenarios) * len(camp.seeds))} grid points" if camp.grid else "")
        + f" x {len(camp.seeds)} seeds), {len(done)} already finished, {len(todo)} to run on {executor}; "
        f"output {camp.out}")  # fmt: skip
    rows = list(done.values())
    counts = Counter(r["status"] for r in rows)
    from tqdm import tqdm

    bar = tqdm(total=len(camp.runs), initial=len(done), unit="run", disable=quiet, dynamic_ncols=True,
               file=sys.stderr)  # fmt: skip
    bar.set_postfix(counts)
    lock = threading.Lock()

    def on_row(row: dict[str, Any]) -> None:
        with lock, open(rows_path, "a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
            rows.append(row)
            counts[row["status"]] += 1
            if row["status"] != "ok":
                bar.write(f"{row['status']}: {row['id']} ({row['end_state']}: {row['end_reason']}); "
                          f"rerun: {row['rerun']}")  # fmt: skip
            bar.set_postfix(counts)
            bar.update(1)

    t0 = time.monotonic()
    interrupted = False
    old_term = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    try:
        if todo and scheduler:
            run_dask(todo, scheduler, on_row)
        elif todo:
            run_local(todo, jobs, on_row)
    except KeyboardInterrupt:
        interrupted = True
    except OSError as exc:  # e.g. the scheduler cannot be reached
        bar.close()
        print(f"error: rov campaign: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, old_term)
        bar.close()
    wall = time.monotonic() - t0
    ran = len(rows) - len(done)
    meta = {"executor": executor, "interrupted": interrupted, "wall_s": round(wall, 2),
            "missions_per_minute": round(60.0 * ran / wall, 3) if ran and wall > 0 else None,
            "command": shlex.join(sys.argv)}  # fmt: skip
    doc = write_outputs(camp, rows, meta)
    for a in doc["aggregates"]:
        ends = ", ".join(f"{k} {v}" for k, v in a["end_states"].items())
        say(f"  {_group_label(a)} {_label(a['params']) if a['params'] else ''}: {a['ok']}/{a['runs']} completed "
            f"({a['success_rate'] * 100:.0f}%); end states {ends}")
    say(f"rov campaign: {doc['runs_finished']}/{doc['runs_planned']} runs finished, {ran} this session in "
        f"{wall:.0f} s; {len(doc['failed'])} did not complete; report {camp.out / REPORT}")  # fmt: skip
    if interrupted:
        say("rov campaign: interrupted; the finished runs are kept (--resume runs the rest)")
        return EXIT_INTERRUPTED
    return 0 if not doc["failed"] and doc["runs_finished"] == doc["runs_planned"] else 1


def _sigterm_as_interrupt(*_a: object) -> None:
    raise KeyboardInterrupt
