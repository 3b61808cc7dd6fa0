"""`rov run A.yaml B.yaml [--vehicles ID,ID]` or `rov run --fleet FLEET.yaml`: several vehicles, each with its
own four services and mission, on one router, in one run (issue 16, part 3; docs/fleet.md).

Each vehicle is a whole `rov run` mission under its own id (``rov/<id>/...``): its own Verdandi (so its own
clock: in lockstep the vehicles never wait for each other and each one's summary equals its run alone), its
own MissionMonitor and supervisor (restart policy and scripted process faults of its scenario, as in
`rov run`), its own output directory ``DIR/<id>/`` (summary.json, logs, Frigg's journal, figures and
report.md exactly as a single run's, read from the fleet's log). The fleet shares one router (restarted on
failure; a scenario's ``router_restart`` is skipped, as with --connect: it would stop every vehicle) and one
log, ``DIR/mission.mcap``, with every vehicle's keys. ``DIR/summary.json`` is the fleet's: each vehicle's
outcome and exit code, and the cross-vehicle check (:func:`cross_vehicle_check`). The run ends when every
vehicle's mission has ended; a vehicle whose mission ends first has its services stopped at once.

Exit code: 0 when every vehicle completed, else the worst vehicle's (the largest of rov run's codes: 1 not
completed, 3 outputs incomplete, 4 a service kept crashing); 3 also when the fleet summary cannot be
written; 2 on bad input, before anything starts. A fleet log has no Foxglove channels (the converter is one
vehicle's: its frames would collide)."""

from __future__ import annotations

import contextlib
import json
import math
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from common.messages import SERVICES, Message
from common.scenario import YAML_LOADER, Scenario, ScenarioError, load_scenario, yaml_error
from common.session import ALIVE
from rov.faults import FaultPlan, RestartPolicy
from rov.foxglove import SCENARIO_ATTACHMENT
from rov.monitor import MissionMonitor
from rov.recorder import Recorder, describe_os_error
from rov.runner import (
    EXIT_OUTPUT_FAILED,
    EXIT_SERVICE_FAILED,
    FRIGG_STATE,
    LOG_NAME,
    POLL_S,
    ROUTER_START_S,
    SERVICE_MODULES,
    OutputError,
    _await_reports,
    _finish,
    _open_client,
    _outcome_code,
    _quiesce,
    _recording_failed,
    _Signals,
    attach_clock,
    attach_recorder,
    claim_output,
    free_endpoint,
    monitor_consumer,
    recording_summary,
    service_commands,
)
from rov.supervisor import ROUTER, Supervisor

#: a vehicle id is one key chunk of rov/<id>/..., and a directory name under the run's output
VEHICLE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
#: names a vehicle id cannot take: the fleet directory's own entries
RESERVED_IDS = frozenset({"logs"})
#: each vehicle is four processes
MAX_VEHICLES = 16
MAX_FLEET_BYTES = 1024 * 1024
#: the fleet summary's schema version
FLEET_SUMMARY_VERSION = 1


class FleetError(ValueError):
    """A fleet that cannot run (exit 2); the message names the file, entry or option and what is wrong."""


def _check_id(vid: str) -> str | None:
    """Why ``vid`` is not a usable vehicle id, or None."""
    if not VEHICLE_ID.fullmatch(vid):
        return f"{vid!r} is not a vehicle id (1 to 64 letters, digits, '_' or '-', starting with a letter or digit)"
    if vid in RESERVED_IDS:
        return f"{vid!r} is reserved (the fleet directory's {vid}/)"
    return None


class FleetEntry(BaseModel):
    """One vehicle of a fleet file."""

    model_config = ConfigDict(extra="forbid")
    scenario: str = Field(min_length=1, description="scenario file, relative to the fleet file")
    vehicle: str | None = Field(None, description="vehicle id (default: from the scenario's vehicle model)")
    seed: int | None = Field(None, description="override the scenario's seed")


class FleetFile(BaseModel):
    """A fleet file: ``vehicles:``, a list of {scenario, vehicle?, seed?}."""

    model_config = ConfigDict(extra="forbid")
    vehicles: list[FleetEntry] = Field(min_length=1, max_length=MAX_VEHICLES)


@dataclass
class Member:
    """One vehicle of the fleet, validated."""

    vehicle: str
    scenario_path: str
    scenario: Scenario
    seed: int | None = None


def default_ids(scenarios: list[Scenario]) -> list[str]:
    """Each scenario's vehicle model (its file stem: ``minerva``, ``bluerov2_heavy``), made unique by a
    suffix in order (``minerva``, ``minerva-2``)."""
    out: list[str] = []
    for sc in scenarios:
        base = re.sub(r"[^A-Za-z0-9_-]", "-", Path(sc.vehicle.model).stem).strip("-_")[:60] or "vehicle"
        vid, n = base, 1
        while vid in out or vid in RESERVED_IDS:
            n += 1
            vid = f"{base}-{n}"
        out.append(vid)
    return out


def plan_fleet(
    paths: list[str], vehicles: list[str | None] | None = None, seeds: list[int | None] | None = None,
    where: str = "--vehicles",
) -> list[Member]:  # fmt: skip
    """Validate a fleet before anything starts: every scenario loads, the ids (given, or derived for the
    ``None`` ones) are valid and unique, one per scenario. FleetError (every problem, one a line) if not."""
    seeds = seeds or [None] * len(paths)
    problems: list[str] = []
    if not paths:
        raise FleetError("a fleet needs at least one scenario")
    if len(paths) > MAX_VEHICLES:
        problems.append(f"{len(paths)} vehicles: at most {MAX_VEHICLES} (each is four processes)")
    if vehicles is not None and len(vehicles) != len(paths):
        n, m = len(vehicles), len(paths)
        raise FleetError(f"{where} names {n} vehicle id{'s' if n != 1 else ''} for {m} scenario"
                         f"{'s' if m != 1 else ''}: give one id per scenario")  # fmt: skip
    scenarios: list[Scenario | None] = []
    for p, seed in zip(paths, seeds, strict=True):
        try:
            scenarios.append(load_scenario(p, seed))
        except ScenarioError as exc:
            problems.append(str(exc))
            scenarios.append(None)
    given = vehicles or [None] * len(paths)
    for vid in given:
        why = _check_id(vid) if vid is not None else None
        if why:
            problems.append(f"{where}: {why}")
    dupes = sorted({v for v in given if v is not None and given.count(v) > 1})
    if dupes:
        problems.append(f"{where}: vehicle id {', '.join(map(repr, dupes))} given more than once; each vehicle "
                        "needs its own id (its keys are rov/<id>/...)")  # fmt: skip
    if problems:
        raise FleetError("\n".join(problems))
    loaded = [s for s in scenarios if s is not None]
    taken = {v for v in given if v is not None}
    derived = iter(default_ids(loaded))
    ids: list[str] = []
    for vid in given:
        if vid is None:
            vid = next(derived)
            while vid in taken:  # a derived id never takes one given explicitly
                vid += "-x"
            taken.add(vid)
        ids.append(vid)
    return [Member(v, p, s, seed) for v, p, s, seed in zip(ids, paths, loaded, seeds, strict=True)]


def load_fleet_file(path: str, seed: int | None = None) -> list[Member]:
    """Read and validate a fleet file (YAML, :class:`FleetFile`); scenario paths are relative to it. ``seed``
    (rov run --seed) applies to the entries that give none."""
    p = Path(path)
    try:
        raw = p.read_bytes()[: MAX_FLEET_BYTES + 1]
    except OSError as exc:
        raise FleetError(f"{p}: cannot read the fleet file: {exc.strerror or exc}") from None
    if len(raw) > MAX_FLEET_BYTES:
        raise FleetError(f"{p}: a fleet file is at most {MAX_FLEET_BYTES:,} bytes")
    try:
        data = yaml.load(raw.decode("utf-8"), Loader=YAML_LOADER)  # the scenario's loader: duplicate keys refused
    except UnicodeDecodeError:
        raise FleetError(f"{p}: not UTF-8 text; a fleet file is a UTF-8 YAML file") from None
    except yaml.YAMLError as exc:
        raise FleetError(yaml_error(p, exc)) from None
    try:
        fleet = FleetFile.model_validate(data)
    except ValidationError as exc:
        lines = [f"{p}: {'.'.join(map(str, e['loc'])) or '(top level)'}: {e['msg']}" for e in exc.errors()]
        raise FleetError("\n".join(lines)) from None
    base = p.parent
    paths = [str(base / e.scenario) if not Path(e.scenario).is_absolute() else e.scenario for e in fleet.vehicles]
    return plan_fleet(paths, [e.vehicle for e in fleet.vehicles],
                      [e.seed if e.seed is not None else seed for e in fleet.vehicles], where=str(p))  # fmt: skip


def parse_vehicles(text: str) -> list[str]:
    """``--vehicles minerva,bluerov2`` as ids (validated by plan_fleet)."""
    return [v.strip() for v in text.split(",")]


# ---------------------------------------------------------------- the cross-vehicle check (pure)


def _vehicle_of(key: str) -> str:
    parts = key.split("/")
    return parts[1] if len(parts) > 2 and parts[0] == "rov" else ""


def cross_vehicle_check(
    vehicles: list[str],
    recorded: dict[str, int],
    published: dict[str, dict[str, int]],
    tokens: set[str],
    strays: dict[str, int],
    partial: dict[str, set[str]] | None = None,
) -> dict[str, Any]:
    """Whether any message crossed between vehicles, from the fleet's log and what the services said.
    ``recorded``: samples per key in the log; ``published[v]``: v's services' final publish counts per key;
    ``tokens``: every liveliness token ``rov/*/*/alive`` seen; ``strays[v]``: messages v's services refused
    as not their vehicle's (a publisher that is not their own service: zenoh's identity tokens are per
    vehicle); ``partial[v]``: v's services restarted (a killed instance never reports, so its keys cannot
    be checked for extra samples). A message counts as crossed when it is

    - in the log under no fleet vehicle's prefix (``foreign_samples``),
    - reported by v's services under another prefix (``misplaced_samples``: published outside its own),
    - recorded under v's prefix beyond what v's services published (``extra_samples``: someone else's), or
    - consumed and refused by v's services (``refused``).

    ``cross_vehicle_messages`` is their sum; 0 is the acceptance criterion. ``keys_per_vehicle`` counts keys
    and samples under each prefix; every vehicle must have had exactly its four services' tokens."""
    partial = partial or {}
    fleet = set(vehicles)
    per: dict[str, dict[str, int]] = {v: {"keys": 0, "samples": 0} for v in vehicles}
    foreign: dict[str, int] = {}
    for k, n in recorded.items():
        v = _vehicle_of(k)
        if v in fleet:
            per[v]["keys"] += 1
            per[v]["samples"] += n
        else:
            foreign[k] = n
    misplaced: dict[str, int] = {}
    extra: dict[str, int] = {}
    for v in vehicles:
        for k, n in published.get(v, {}).items():
            if _vehicle_of(k) != v:
                misplaced[f"{v}: {k}"] = n
        for k, r in recorded.items():
            if _vehicle_of(k) != v or k.split("/")[2] in partial.get(v, set()):
                continue
            p = published.get(v, {}).get(k)
            if p is not None and r > p:
                extra[k] = r - p
    alive: dict[str, list[str]] = {v: [] for v in vehicles}
    foreign_tokens: list[str] = []
    for t in sorted(tokens):
        v = _vehicle_of(t)
        if v in fleet:
            alive[v].append(t.split("/")[2])
        else:
            foreign_tokens.append(t)
    tokens_ok = not foreign_tokens and all(sorted(alive[v]) == sorted(SERVICES) for v in vehicles)
    refused = {v: n for v, n in strays.items() if n}
    total = sum(foreign.values()) + sum(misplaced.values()) + sum(extra.values()) + sum(refused.values())
    return {
        "cross_vehicle_messages": total,
        "keys_per_vehicle": per,
        "foreign_samples": foreign,
        "misplaced_samples": misplaced,
        "extra_samples": extra,
        "refused": refused,
        "tokens": {v: sorted(s) for v, s in alive.items()},
        "foreign_tokens": foreign_tokens,
        "tokens_ok": tokens_ok,
    }


def refused_messages(monitor: MissionMonitor) -> int:
    """Messages the vehicle's services refused as stray (their ``stray_message`` events carry each service's
    running total; the last one of each service is its count)."""
    with monitor.lock:
        last: dict[str, int] = {}
        for e in monitor.events:
            if e.get("kind") == "stray_message" and isinstance(e.get("total"), int):
                last[e["source"]] = max(last.get(e["source"], 0), e["total"])
    return sum(last.values())


# ---------------------------------------------------------------- the run


@dataclass
class _Vehicle:
    """One vehicle's part of the run."""

    m: Member
    out: Path
    lock: IO[str]
    monitor: MissionMonitor
    sup: Supervisor | None = None
    clock_sub: zenoh.Subscriber | None = None
    aborted: str | None = None
    gave_up: bool = False
    stopped: bool = False
    codes: dict[str, int | None] = field(default_factory=dict)
    code: int = 1
    summary: dict[str, Any] | None = None


def _fan_out(consumers: list[Callable[[str, Message | None, float], None]]) -> Callable[..., None]:
    """The recorder's one consumer: every vehicle's monitor_consumer (each keeps its own prefix)."""

    def consume(key: str, msg: Message | None, wall: float) -> None:
        for c in consumers:
            c(key, msg, wall)

    return consume


def _vehicle_stats(stats: dict[str, Any], vehicle: str) -> dict[str, Any]:
    """The recorder's statistics restricted to one vehicle's keys, for its recording check."""
    prefix = f"rov/{vehicle}/"
    mine = {k: v for k, v in stats.items() if k in ("recorded", "undecodable", "lost")}
    return {**stats, **{k: {kk: n for kk, n in d.items() if kk.startswith(prefix)} for k, d in mine.items()}}


def run_fleet(
    members: list[Member],
    out_dir: str,
    realtime: float | None = None,
    connect: str | None = None,
    quiet: bool = False,
    wall_timeout_s: float | None = None,
    plot: bool = True,
) -> tuple[int, dict[str, Any] | None]:
    """Run every member's mission at once on one router; return (exit code, fleet summary)."""
    say = (lambda *_a: None) if quiet else (lambda *a: print(*a, flush=True))
    if realtime is not None and not (math.isfinite(realtime) and realtime > 0):
        print(f"error: --realtime must be a finite factor > 0, got {realtime}", file=sys.stderr)
        return 2, None
    out = Path(out_dir)
    fleet: list[_Vehicle] = []
    try:
        lock = claim_output(out, stale=("logs/router.log",))
        for m in members:
            vout = out / m.vehicle
            vlock = claim_output(vout, stale=tuple(f"logs/{n}.log" for n in SERVICE_MODULES))
            fleet.append(_Vehicle(m, vout, vlock, MissionMonitor(m.scenario)))
            shutil.rmtree(vout / FRIGG_STATE, ignore_errors=True)  # a fresh run never resumes an old mission
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        for v in fleet:
            v.lock.close()
        return 2, None
    ids = [v.m.vehicle for v in fleet]
    try:
        recorder = Recorder(out / LOG_NAME, _fan_out([monitor_consumer(v.monitor, v.m.vehicle) for v in fleet]),
                            _recording_failed("rov run"))  # fmt: skip
    except OSError as exc:
        print(f"error: cannot write {out / LOG_NAME}: {describe_os_error(exc)}", file=sys.stderr)
        for v in fleet:
            v.lock.close()
        lock.close()
        return 2, None
    for v in fleet:
        recorder.attach(f"scenario.{v.m.vehicle}.json", "application/json", v.m.scenario.model_dump_json().encode())
    if len(fleet) == 1:  # `rov plot` and the replay read a log's scenario from here
        recorder.attach(SCENARIO_ATTACHMENT, "application/json", fleet[0].m.scenario.model_dump_json().encode())
    t_start = time.monotonic()
    endpoint = connect or free_endpoint()
    retries = max(v.m.scenario.faults.restart_retries for v in fleet)
    router_sup = Supervisor(out / "logs", RestartPolicy(retries), FaultPlan.from_events([]), lambda _e: None, say,
                            t_start)  # fmt: skip
    session: zenoh.Session | None = None
    tokens: set[str] = set()
    tokens_lock = threading.Lock()
    signals = _Signals(fleet[0].monitor)
    code = 1
    fleet_summary: dict[str, Any] | None = None

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            with tokens_lock:
                tokens.add(str(sample.key_expr))

    try:
        if connect is None:
            router_sup.start(ROUTER, [sys.executable, "-m", "rov.cli", "router", "--listen", endpoint])
        say(f"rov run: fleet of {len(fleet)}: " + ", ".join(f"{v.m.vehicle} ({v.m.scenario.name}, seed "
            f"{v.m.scenario.seed})" for v in fleet) + f"; router {endpoint}, output {out}")  # fmt: skip
        router_up = (lambda: router_sup.managed[ROUTER].proc.popen.poll() is None) if connect is None else None
        session = _open_client(endpoint, ROUTER_START_S if connect is None else 10.0, router_up)
        sub = attach_recorder(session, recorder)
        token_sub = session.liveliness().declare_subscriber(ALIVE.format(vehicle="*", service="*"), on_token,
                                                            history=True)  # fmt: skip
        for v in fleet:
            tag = f"rov run [{v.m.vehicle}]:"
            v.monitor.wall0 = t_start
            v.sup = Supervisor(v.out / "logs", RestartPolicy(v.m.scenario.faults.restart_retries),
                               FaultPlan.from_events(v.m.scenario.events), v.monitor.note_process_fault,
                               lambda *a, _t=tag: say(_t, *(x.removeprefix("rov run: ") for x in a)),
                               t_start)  # fmt: skip
            v.clock_sub = attach_clock(session, v.m.vehicle, v.sup.on_clock, v.sup.on_final_clock)
            for name, argv in service_commands(v.m.scenario_path, endpoint, v.m.vehicle, v.m.seed, realtime,
                                               v.out).items():  # fmt: skip
                v.sup.start(name, argv)
        longest = max(v.m.scenario.limits.sim_time_s for v in fleet)
        limit = wall_timeout_s or max(120.0, 4.0 * len(fleet) * longest / (realtime or 1.0))
        last_print = 0.0
        while not all(v.stopped for v in fleet):
            time.sleep(POLL_S)
            now = time.monotonic()
            if connect is None:
                why = router_sup.poll()
                if why:
                    for v in fleet:
                        v.aborted, v.gave_up = v.aborted or why, v.gave_up or router_sup.gave_up
            for v in fleet:
                if v.stopped:
                    continue
                assert v.sup is not None
                if signals.hit.is_set():
                    v.aborted = v.aborted or "interrupted"
                elif now - t_start > limit:
                    v.aborted = v.aborted or f"wall-clock limit {limit:.0f} s"
                elif not v.aborted:
                    why = v.sup.poll(v.monitor.finished.is_set())
                    if why:
                        v.aborted, v.gave_up = why, v.sup.gave_up
                if v.aborted or (v.monitor.finished.is_set() and not signals.hit.is_set()):
                    _stop_vehicle(v, recorder, interrupted=signals.hit.is_set())
                    say(f"rov run [{v.m.vehicle}]: mission over"
                        + (f" ({v.aborted})" if v.aborted else "") + "; services stopped")  # fmt: skip
            if now - last_print >= 1.0:
                running = [v for v in fleet if not v.stopped and v.monitor.first_clock_wall is not None]
                for v in running:
                    say(f"[{v.m.vehicle}] " + v.monitor.progress() + (" [NOT RECORDING]" if recorder.error else ""))
                last_print = now if running else last_print
        token_sub.undeclare()
        sub.undeclare()
        stats = recorder.close()
        router_restarts = router_sup.restarted()
        published: dict[str, dict[str, int]] = {}
        for v in fleet:
            assert v.sup is not None
            restarted = {**v.sup.restarted(), **router_restarts}
            rec = recording_summary(v.monitor, _vehicle_stats(stats, v.m.vehicle), restarted)
            rec["path"] = f"../{LOG_NAME}"  # the fleet's log, beside this vehicle's directory
            tell = lambda *a, _t=f"rov run [{v.m.vehicle}]:": say(_t, *a)  # noqa: E731
            v.summary, written = _finish(v.monitor, v.out, t_start, v.aborted, tell, exit_codes=v.codes,
                                         restarts=restarted, recording=rec)  # fmt: skip
            v.code = _outcome_code(v.summary, written, rec, f"rov run [{v.m.vehicle}]")
            if v.gave_up and v.code != EXIT_OUTPUT_FAILED:
                print(f"error: rov run [{v.m.vehicle}]: {v.aborted}", file=sys.stderr, flush=True)
                v.code = EXIT_SERVICE_FAILED
            published[v.m.vehicle] = v.monitor.published_counts()
        with tokens_lock:
            seen = set(tokens)
        cross = cross_vehicle_check(
            ids, stats["recorded"], published, seen, {v.m.vehicle: refused_messages(v.monitor) for v in fleet},
            {v.m.vehicle: set(v.sup.restarted() if v.sup else {}) for v in fleet},
        )  # fmt: skip
        code = max(v.code for v in fleet)
        fleet_summary = {
            "fleet": FLEET_SUMMARY_VERSION,
            "vehicles": {v.m.vehicle: _vehicle_entry(v) for v in fleet},
            "completed": all(v.summary is not None and v.summary["completed"] for v in fleet),
            "exit_code": code,
            "wall_time_s": round(time.monotonic() - t_start, 3),
            "cross_vehicle_messages": cross["cross_vehicle_messages"],
            "cross_vehicle": cross,
            "recording": {
                "path": LOG_NAME,
                "samples": sum(stats["recorded"].values()),
                "error": stats["error"],
                "router_down": router_restarts.get(ROUTER, 0),
            },
        }
        try:
            (out / "summary.json").write_text(json.dumps(fleet_summary, indent=2) + "\n")
            written = True
        except OSError as exc:
            print(f"error: cannot write {out / 'summary.json'}: {describe_os_error(exc)}", file=sys.stderr)
            written, code = False, max(code, EXIT_OUTPUT_FAILED)
            fleet_summary["exit_code"] = code
        for v in fleet:
            s = v.summary or {}
            say(f"rov run [{v.m.vehicle}]: {s.get('end_state')} ({s.get('end_reason')}), exit {v.code}")
        say(f"rov run: fleet {'completed' if fleet_summary['completed'] else 'NOT completed'}; cross-vehicle "
            f"messages {cross['cross_vehicle_messages']}; keys per vehicle " + ", ".join(
                f"{k} {c['keys']} ({c['samples']} samples)" for k, c in cross["keys_per_vehicle"].items())
            + f"; liveliness {'ok' if cross['tokens_ok'] else 'NOT as expected'}; exit {code}"
            + (f"; summary {out / 'summary.json'}" if written else ""))  # fmt: skip
        if plot and written and not stats["error"]:
            render_fleet(out, [v for v in fleet if v.summary is not None], say)
        elif plot:
            say("rov run: figures and report skipped: the outputs are incomplete")
    except zenoh.ZError as exc:
        print(f"error: cannot reach the zenoh router at {endpoint}: {exc}", file=sys.stderr)
        code = 1
    except OSError as exc:
        print(f"error: rov run: {describe_os_error(exc)} ({getattr(exc, 'filename', None) or out})", file=sys.stderr)
        code = 1
    finally:
        for v in fleet:
            if v.sup is not None:
                v.sup.stop()
        recorder.close()
        if session is not None:
            session.close()
        router_sup.stop()
        signals.restore()
        for v in fleet:
            v.lock.close()
        lock.close()
    return code, fleet_summary


def _stop_vehicle(v: _Vehicle, recorder: Recorder, interrupted: bool) -> None:
    """One vehicle's mission is over: its last samples in, its services stopped (each one's last sample is
    its publish counts), those counts recorded. The other vehicles run on meanwhile."""
    assert v.sup is not None
    if not v.aborted and not interrupted:
        with contextlib.suppress(subprocess.TimeoutExpired):  # Verdandi exits once it has said the end
            v.sup.managed["verdandi"].proc.popen.wait(10.0)
    _quiesce(v.monitor)
    v.sup.stop(set(SERVICE_MODULES))
    v.codes = {n: v.sup.managed[n].proc.popen.returncode for n in SERVICE_MODULES}
    _await_reports(v.monitor, recorder)
    if v.clock_sub is not None:
        v.clock_sub.undeclare()
    v.stopped = True


def _vehicle_entry(v: _Vehicle) -> dict[str, Any]:
    s = v.summary or {}
    rec = s.get("recording") if isinstance(s.get("recording"), dict) else {}
    return {
        "scenario": s.get("scenario"),
        "scenario_path": v.m.scenario_path,
        "seed": s.get("seed"),
        "completed": s.get("completed"),
        "end_state": s.get("end_state"),
        "end_reason": s.get("end_reason"),
        "exit_code": v.code,
        "sim_time_s": s.get("sim_time_s"),
        "final_position_error_m": s.get("final_position_error_m"),
        "expectations_passed": all(r["passed"] for r in s.get("expectations") or []),
        "recording_all_match": rec.get("all_match"),  # type: ignore[union-attr]
        "summary": f"{v.m.vehicle}/summary.json",
    }


def render_fleet(out: Path, fleet: list[_Vehicle], say: Callable[..., None]) -> None:
    """Each vehicle's figures and report.md in its directory (as a single run's), the fleet's figures (every
    vehicle on one plot) and report.md in ``out``; from one read of the log. A failure is said, never fatal."""
    try:
        from rov.plot import load_runs, plot_fleet, plot_run
        from rov.report import write_fleet_report, write_report

        logs = load_runs(out, [v.m.vehicle for v in fleet])
        for v in fleet:
            figures = plot_run(v.out, logs[v.m.vehicle])
            write_report(v.out, figures, logs[v.m.vehicle])
        figures = plot_fleet(out, {v.m.vehicle: logs[v.m.vehicle] for v in fleet})
        report = write_fleet_report(out, figures)
        say(f"rov run: figures {', '.join(f.name for f in figures)} and per vehicle in <id>/; report {report}")
    except Exception as exc:
        say(f"rov run: could not render figures or the report: {type(exc).__name__}: {exc}")
