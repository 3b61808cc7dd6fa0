"""`rov run`: one command, a whole mission on one machine. Starts a router (unless --connect names
one) and the four services as separate processes, shows progress, records every sample into
DIR/mission.mcap, stops everything cleanly and writes DIR/summary.json (with the scenario's expectations
evaluated), the figures and DIR/report.md. Exit code: 0 mission completed, 1 not completed, 2 bad input
(including an output directory that cannot be created or that another run is using), 3 the mission ran but
its log or summary could not be written completely (e.g. disk full; said on the terminal at once), 4 a
process kept crashing and its restarts ran out (the summary says which and why).
`rov check` runs several scenarios and exits 0 only when every expectation holds.

A process that exits while the mission runs (a crash, a SIGKILL) is restarted with the same arguments,
on failure, up to the scenario's ``faults.restart_retries`` times with a short backoff; the scenario's
process events (kill_service, hang_service, router_restart) are applied at their sim time (rov/supervisor.py).
Every exit, restart and applied fault is on the terminal and in summary.json's ``process_faults``.

Only the runner (to validate it before anything starts, and for the monitor) and Verdandi read the scenario
file; the other services fetch it from Verdandi's queryable. Every child dies with the runner, even on
SIGKILL: the kernel sends it SIGTERM (PR_SET_PDEATHSIG) and its Node watches the parent pid as well."""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import IO

import zenoh

from common.codec import DecodeError, decode
from common.expect import describe, evaluate
from common.messages import OPERATOR, SERVICES, Clock, Message, key, model_for_key
from common.scenario import Scenario, ScenarioError, load_scenario
from common.security import RECORDER, SERVICE_PACKAGES, SecurityError
from common.session import ALIVE, is_loopback_host, load_zenoh_file, make_config, on_signals
from rov.faults import FaultPlan, RestartPolicy
from rov.foxglove import SCENARIO_ATTACHMENT, FoxgloveConverter  # the attachment the converter reads
from rov.monitor import MissionMonitor
from rov.recorder import Recorder, compare_counts, describe_os_error
from rov.supervisor import ROUTER, Proc, Supervisor, spawn, stop_procs

LOG_NAME = "mission.mcap"
#: held (flock) for the whole run, so a second run cannot write into the same directory
LOCK_NAME = "rov-run.lock"
#: exit code: the mission ran, but its log or summary could not be written completely
EXIT_OUTPUT_FAILED = 3
#: exit code: a process kept crashing and the restart policy gave up (or it cannot be restarted)
EXIT_SERVICE_FAILED = 4
#: Frigg's mission journal, under the run's output directory (removed at the start of a run, so a fresh
#: Frigg never resumes a previous run's mission; kept across restarts within the run)
FRIGG_STATE = "frigg-state"
#: how long `rov run` waits for the router it started to accept clients
ROUTER_START_S = 60.0
#: the main loop's period: how soon an exit is noticed and a due restart or SIGCONT happens
POLL_S = 0.05
SERVICE_MODULES = dict(SERVICE_PACKAGES)
#: `rov run --secure` without a DIR: a fresh configuration (TLS on) under the run's output directory
SECURITY_DIR = "security"


def free_endpoint(tls: bool = False) -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"{'tls' if tls else 'tcp'}/127.0.0.1:{s.getsockname()[1]}"


def prepare_security(secure: str, out: Path) -> Path:
    """`rov run --secure [DIR]`: the configuration to run on, checked. Without DIR a fresh one with TLS in
    ``out/security`` (new credentials each run; nothing outlives the run that could be replayed)."""
    from common import security

    if secure:
        d = Path(secure).resolve()
    else:
        d = out.resolve() / SECURITY_DIR
        shutil.rmtree(d, ignore_errors=True)
        security.init_security(d, security.Options(tls=True))
    security.check_security(d)
    return d


def _uses_tls(sec: Path) -> bool:
    return bool(json.loads((sec / "security.json").read_text()).get("tls"))


def _identity(sec: Path | None, ident: str) -> str | None:
    from common.security import identity_config

    return str(identity_config(sec, ident)) if sec is not None else None


#: kept under their old names: the tests and tools that spawn children the runner's way use them
_spawn = spawn
_stop = stop_procs


class OutputError(Exception):
    """The output directory cannot be used (exit 2); the message names it."""


def claim_output(out: Path, stale: tuple[str, ...] = ()) -> IO[str]:
    """Create ``out``, take its run lock and return the locked file (keep it open for the whole run; the
    kernel releases the lock when it is closed or the process dies, however). A directory no run holds may
    be reused: the outputs a previous run left there (summary, report, log, figures, ``stale``) are removed
    first, so none of them can pass for this run's."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = open(out / LOCK_NAME, "a+")  # noqa: SIM115 - returned; "a+" keeps a holder's note intact
    except OSError as exc:
        raise OutputError(f"cannot create the output directory {out}: {describe_os_error(exc)}") from None
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        lock.seek(0)
        holder = lock.read().strip()
        lock.close()
        if isinstance(exc, BlockingIOError):
            raise OutputError(
                f"the output directory {out} is in use by another run ({holder or 'holder unknown'}); "
                "wait for it to end or give another --out"
            ) from None
        raise OutputError(f"cannot lock the output directory {out}: {describe_os_error(exc)}") from None
    try:
        lock.seek(0)
        lock.truncate()
        lock.write(f"pid {os.getpid()}, since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        lock.flush()
        figures: tuple[str, ...] = ()
        if any(out.glob("*.png")):
            from rov.plot import FIGURES  # matplotlib: only imported when there are figures to remove

            figures = tuple(FIGURES)
        for name in ("summary.json", "report.md", LOG_NAME, *figures, *stale):
            (out / name).unlink(missing_ok=True)
        (out / "logs").mkdir(exist_ok=True)
    except OSError as exc:
        lock.close()
        raise OutputError(f"cannot write in the output directory {out}: {describe_os_error(exc)}") from None
    return lock


def _open_client(
    endpoint: str, timeout_s: float, alive: Callable[[], bool] | None = None, zenoh_config: str | None = None
) -> zenoh.Session:
    """A client session to ``endpoint``, retried until ``timeout_s``; gives up early once ``alive`` (our own
    router's process) says the router is gone. ``zenoh_config``: the recorder's identity (validated first;
    SecurityError if unusable)."""
    deadline = time.monotonic() + timeout_s
    base = load_zenoh_file(zenoh_config, (RECORDER,))[0] if zenoh_config else None
    config = make_config("client", [endpoint], None, 2.0, base)  # with make_config's fast reconnection
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError:
            if time.monotonic() > deadline or (alive is not None and not alive()):
                raise
            time.sleep(0.1)


def _quiesce(monitor: MissionMonitor, quiet_s: float = 0.3, max_s: float = 3.0) -> None:
    """Wait until no message has arrived for ``quiet_s`` (zenoh orders samples per key, not across
    keys, so events can trail the final tick)."""
    deadline = time.monotonic() + max_s
    last = -1
    while time.monotonic() < deadline:
        with monitor.lock:
            n = sum(monitor.messages.values())
        if n == last:
            return
        last = n
        time.sleep(quiet_s)


def monitor_consumer(monitor: MissionMonitor, vehicle: str) -> Callable[[str, Message | None, float], None]:
    """The recorder's consumer: fold this vehicle's decoded samples into ``monitor``."""
    prefix = f"rov/{vehicle}/"

    def consume(key: str, msg: Message | None, wall: float) -> None:
        if not key.startswith(prefix):
            return
        monitor.count(key)
        if msg is None:
            if model_for_key(key) is not None:
                monitor.bad_payload("monitor")
            return
        monitor.feed(msg, wall)

    return consume


#: GIL switch interval while recording: zenoh's receive thread must get the GIL quickly while the writer
#: thread works, or the router holds the publishers back (congestion control BLOCK) and the run slows down
SWITCH_INTERVAL_S = 0.0002


def attach_recorder(session: zenoh.Session, recorder: Recorder) -> zenoh.Subscriber:
    """Every sample on rov/** into ``recorder``; the callback only queues (it must never block zenoh)."""
    sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))

    def on_sample(sample: zenoh.Sample) -> None:
        recorder.submit(str(sample.key_expr), sample.payload.to_bytes())

    return session.declare_subscriber("rov/**", on_sample)


def _await_reports(monitor: MissionMonitor, recorder: Recorder, timeout_s: float = 5.0) -> None:
    """Wait for every service's final publish counts, then until the recorder has written that many
    samples of every key (zenoh orders per key only, so the report can overtake the data)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with monitor.lock:
            if all(s in monitor.published for s in SERVICES):
                break
        time.sleep(0.05)
    recorder.wait_for(monitor.published_counts(), max(0.5, deadline - time.monotonic()))


def recording_summary(
    monitor: MissionMonitor, stats: dict[str, object], restarted: dict[str, int] | None = None
) -> dict[str, object]:
    """The summary's ``recording``: published vs recorded per topic, and which services reported.
    ``restarted``: processes that ended during the run (a killed instance never reports its counts, so a
    restarted service's topics are checked as recorded >= what its last instance published; a router
    restart loses what was published while it was down, said as ``router_down``)."""
    recorded: dict[str, int] = stats["recorded"]  # type: ignore[assignment]
    restarted = restarted or {}
    partial = {s for s in restarted if s != ROUTER}
    cmp = compare_counts(monitor.published_counts(), recorded, partial)
    with monitor.lock:
        reported = sorted(monitor.published)
    return {
        "path": LOG_NAME,
        "samples": sum(recorded.values()),
        "undecodable": stats["undecodable"],
        "services_reported": reported,
        "error": stats.get("error"),
        "lost": sum(stats.get("lost", {}).values()),  # type: ignore[union-attr]
        "restarted": dict(sorted(restarted.items())),
        "router_down": restarted.get(ROUTER, 0),
        **cmp,
    }


def render_outputs(out: Path, say: Callable[..., None]) -> None:
    """Figures and report.md from the log; a failure here is reported, never fatal."""
    try:
        from rov.plot import load_run, plot_run
        from rov.report import write_report

        log = load_run(out)
        figures = plot_run(out, log)
        report = write_report(out, figures, log)
        say(f"figures {', '.join(str(f.name) for f in figures)}; report {report}")
    except Exception as exc:
        say(f"could not render figures or the report: {type(exc).__name__}: {exc}")


def _finish(
    monitor: MissionMonitor, out: Path, t_start: float, aborted: str | None, say: Callable[..., None], **extra: object
) -> tuple[dict[str, object], bool]:
    """Write DIR/summary.json and print the outcome; (summary, whether summary.json was written)."""
    startup = (monitor.first_clock_wall or time.monotonic()) - t_start
    summary = monitor.summary(time.monotonic() - t_start, startup)
    if aborted:
        summary["end_state"], summary["completed"] = "failed", False
        summary["end_reason"] = f"aborted: {aborted}"
    summary.update(extra)
    summary["expectations"] = evaluate(monitor.scenario.expect, summary)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        written = True
    except OSError as exc:  # e.g. the disk is full: the outcome is still printed below
        print(f"error: cannot write {out / 'summary.json'}: {describe_os_error(exc)}", file=sys.stderr, flush=True)
        written = False
    rtf = summary["real_time_factor"]
    say(monitor.progress())
    say(
        f"{summary['end_state']} ({summary['end_reason']}); sim {summary['sim_time_s']} s, "
        f"wall {summary['wall_time_s']} s{f', {rtf}x real time' if rtf else ''}; "
        f"final position error {summary['final_position_error_m']} m; "
        + (f"summary {out / 'summary.json'}" if written else "no summary.json (see the error above)")
    )
    rec = summary.get("recording")
    if isinstance(rec, dict):
        bad = [k for k, t in rec["topics"].items() if not t["match"]]
        log = out / str(rec.get("path") or LOG_NAME)  # a fleet's vehicle: ../mission.mcap (rov/fleet.py)
        say(
            f"log {log}: {rec['samples']} samples; published = recorded on every topic"
            if rec["all_match"]
            else f"log {log}: {rec['samples']} samples; published != recorded on {', '.join(bad) or '-'}"
        )
    for r in summary["expectations"]:
        say("expect " + describe(r))
    if monitor.scenario.expect is None:
        say("no expect: block in the scenario")
    return summary, written


def _recording_failed(tool: str) -> Callable[[str], None]:
    """The recorder's on_error: on the terminal at once (even with quiet), from the writer thread."""

    def tell(message: str) -> None:
        print(f"{tool}: RECORDING FAILED: {message}; the mission goes on unrecorded", file=sys.stderr, flush=True)

    return tell


def _outcome_code(summary: dict[str, object], written: bool, rec: dict[str, object], tool: str) -> int:
    """0/1 by the mission's outcome, EXIT_OUTPUT_FAILED (with a last message) if its outputs are incomplete."""
    if rec.get("error") or not written:
        why = [f"the recording failed: {rec['error']}"] if rec.get("error") else []
        why += [] if written else ["summary.json could not be written"]
        print(f"error: {tool}: {'; '.join(why)}", file=sys.stderr, flush=True)
        return EXIT_OUTPUT_FAILED
    return 0 if summary["completed"] else 1


class _Signals:
    """SIGINT/SIGTERM end the wait for the run (and are restored afterwards; common.session.on_signals)."""

    def __init__(self, monitor: MissionMonitor) -> None:
        self.hit = threading.Event()

        def on_signal(_s: int) -> None:
            self.hit.set()
            monitor.finished.set()

        self.restore = on_signals(on_signal)


def watch_mission(
    scenario_path: str,
    out_dir: str,
    connect: str,
    seed: int | None = None,
    vehicle: str = "minerva",
    quiet: bool = False,
    plot: bool = True,
    zenoh_config: str | None = None,
) -> int:
    """`rov monitor`: attach to a running system, follow one run, write its summary. Declares the
    liveliness token rov/<vehicle>/monitor/alive once subscribed, so Verdandi can wait for it
    (``--also-wait monitor``) and no message of the run is missed."""
    say = (lambda *_a: None) if quiet else (lambda *a: print(*a, flush=True))
    try:
        scenario = load_scenario(scenario_path, seed)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(out_dir)
    try:
        lock = claim_output(out)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    monitor = MissionMonitor(scenario)
    try:
        recorder = Recorder(
            out / LOG_NAME,
            monitor_consumer(monitor, vehicle),
            _recording_failed("rov monitor"),
            derive=FoxgloveConverter(vehicle),  # the log opens in Foxglove's 3D panel as it is
        )
    except OSError as exc:
        print(f"error: cannot write {out / LOG_NAME}: {describe_os_error(exc)}", file=sys.stderr)
        lock.close()
        return 2
    recorder.attach(SCENARIO_ATTACHMENT, "application/json", scenario.model_dump_json().encode())
    signals = _Signals(monitor)
    t_start = time.monotonic()
    try:
        session = _open_client(connect, 3600.0, zenoh_config=zenoh_config)
    except SecurityError as exc:
        print(f"error: security configuration: {exc}", file=sys.stderr)
        signals.restore()
        recorder.close()
        lock.close()
        return 2
    except zenoh.ZError as exc:
        print(f"error: cannot reach the zenoh router at {connect}: {exc}", file=sys.stderr)
        signals.restore()
        recorder.close()
        lock.close()
        return 1
    try:
        sub = attach_recorder(session, recorder)
        token = session.liveliness().declare_token(ALIVE.format(vehicle=vehicle, service="monitor"))
        say(f"rov monitor: following {scenario.name} on {connect}")
        last = 0.0
        while not monitor.finished.wait(0.25):
            if time.monotonic() - last >= 1.0 and monitor.first_clock_wall is not None:
                say(monitor.progress() + (" [NOT RECORDING]" if recorder.error else ""))
                last = time.monotonic()
        _quiesce(monitor)
        token.undeclare()
        sub.undeclare()
        # the services keep running here, so their final publish counts are usually not in yet
        rec = recording_summary(monitor, recorder.close())
        aborted = "interrupted" if signals.hit.is_set() else None
        summary, written = _finish(monitor, out, t_start, aborted, say, recording=rec)
        if plot and written and not rec["error"]:
            render_outputs(out, say)
        elif plot:
            say("figures and report skipped: the outputs are incomplete")
        return _outcome_code(summary, written, rec, "rov monitor")
    finally:
        recorder.close()
        session.close()
        signals.restore()
        lock.close()


def run_mission(
    scenario_path: str,
    out_dir: str,
    seed: int | None = None,
    realtime: float | None = None,
    connect: str | None = None,
    vehicle: str = "minerva",
    quiet: bool = False,
    wall_timeout_s: float | None = None,
    plot: bool = True,
    gui: str | None = None,
    secure: str | None = None,
    rt_priority: int = 0,
    peer_links: bool = False,
) -> tuple[int, dict[str, object] | None]:
    """Run one mission; return (exit code, summary). ``gui``: also start the operator station (rov gui) on
    this HOST:PORT; it is not supervised (no restarts) and stops with the run. ``secure``: every process on
    its own identity through a router that denies by default (docs/security.md): "" writes a fresh
    configuration (TLS on) into DIR/security, a path uses that configuration (checked first).
    ``rt_priority``: SCHED_FIFO at this priority for the sensor-to-thruster path (:data:`RT_PATH`), 0: none.
    ``peer_links``: the four services as zenoh peers that link to each other directly on loopback (the
    router still carries everything to and from its clients: the recorder, the GUI); :func:`peer_links_error`
    says when it cannot be used."""
    say = (lambda *_a: None) if quiet else (lambda *a: print(*a, flush=True))
    why = peer_links_error(connect, secure) if peer_links else ""
    if why:
        print(f"error: --peer-links: {why}", file=sys.stderr)
        return 2, None
    try:
        scenario: Scenario = load_scenario(scenario_path, seed)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2, None
    if realtime is not None and not (math.isfinite(realtime) and realtime > 0):
        print(f"error: --realtime must be a finite factor > 0, got {realtime}", file=sys.stderr)
        return 2, None
    if connect is not None and any(e.event == "router_restart" for e in scenario.events):
        say("rov run: warning: router_restart events are skipped: the router is not ours (--connect)")
    out = Path(out_dir)
    logdir = out / "logs"
    try:
        lock = claim_output(out, stale=tuple(f"logs/{n}.log" for n in ("router", *SERVICE_MODULES)))
        shutil.rmtree(out / FRIGG_STATE, ignore_errors=True)  # a fresh run never resumes an old mission
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2, None
    sec: Path | None = None
    if secure is not None:
        try:
            sec = prepare_security(secure, out)
        except SecurityError as exc:
            print(f"error: security configuration: {exc}", file=sys.stderr)
            lock.close()
            return 2, None
    monitor = MissionMonitor(scenario)
    try:
        recorder = Recorder(
            out / LOG_NAME,
            monitor_consumer(monitor, vehicle),
            _recording_failed("rov run"),
            derive=FoxgloveConverter(vehicle),  # the log opens in Foxglove's 3D panel as it is
        )
    except OSError as exc:
        print(f"error: cannot write {out / LOG_NAME}: {describe_os_error(exc)}", file=sys.stderr)
        lock.close()
        return 2, None
    recorder.attach(SCENARIO_ATTACHMENT, "application/json", scenario.model_dump_json().encode())
    t_start = time.monotonic()
    monitor.wall0 = t_start
    endpoint = connect or free_endpoint(tls=sec is not None and _uses_tls(sec))
    session: zenoh.Session | None = None
    gui_proc: Proc | None = None
    code = 1
    summary: dict[str, object] | None = None
    signals = _Signals(monitor)
    policy = RestartPolicy(scenario.faults.restart_retries)
    sup = Supervisor(logdir, policy, FaultPlan.from_events(scenario.events), monitor.note_process_fault, say, t_start)
    try:
        if connect is None:
            endpoint = _start_router(sup, sec, endpoint, logdir, say, rt_priority)
        say(f"rov run: scenario {scenario.name} (seed {scenario.seed}), router {endpoint}, output {out}"
            + (f", secured by {sec}" if sec is not None else ""))
        # a Python router can take many seconds to start on a loaded machine; its death ends the wait at once
        router_up = (lambda: sup.managed[ROUTER].proc.popen.poll() is None) if connect is None else None
        session = _open_client(endpoint, ROUTER_START_S if connect is None else 10.0, router_up,
                               _identity(sec, RECORDER))  # fmt: skip
        sub = attach_recorder(session, recorder)
        clock_sub = attach_clock(session, vehicle, sup.on_clock, sup.on_final_clock)
        if gui is not None:  # before the services, so the page sees the first plan
            gui_proc = start_gui(gui, endpoint, vehicle, logdir, say, _identity(sec, OPERATOR))
        for name, argv in service_commands(scenario_path, endpoint, vehicle, seed, realtime, out, sec,
                                          rt_priority, peer_links).items():
            sup.start(name, argv)
        limit = wall_timeout_s or max(120.0, 4.0 * scenario.limits.sim_time_s / (realtime or 1.0))
        last_print = 0.0
        aborted: str | None = None
        gave_up = False
        while not monitor.finished.wait(POLL_S):
            now = time.monotonic()
            why = sup.poll(monitor.finished.is_set())
            if why:
                aborted, gave_up = why, sup.gave_up
                break
            if now - t_start > limit:
                aborted = f"wall-clock limit {limit:.0f} s"
                break
            if now - last_print >= 1.0 and monitor.first_clock_wall is not None:
                say(monitor.progress() + (" [NOT RECORDING]" if recorder.error else ""))
                last_print = now
        if not aborted and not signals.hit.is_set():
            # Verdandi exits once it has published the end of the run (--exit-on-finish); its samples
            # are then all at the router, so the quiet wait below only covers the last hop.
            with contextlib.suppress(subprocess.TimeoutExpired):
                sup.managed["verdandi"].proc.popen.wait(10.0)
        _quiesce(monitor)  # the last events of the final step may still be on their way
        if signals.hit.is_set():
            aborted = aborted or "interrupted"
        sup.stop(set(SERVICE_MODULES))  # each service's last sample is its publish counts (Node.close)
        codes: dict[str, int | None] = {n: sup.managed[n].proc.popen.returncode for n in SERVICE_MODULES}
        _await_reports(monitor, recorder)
        clock_sub.undeclare()
        sub.undeclare()
        restarted = sup.restarted()
        rec = recording_summary(monitor, recorder.close(), restarted)
        tell = lambda *a: say("rov run:", *a)  # noqa: E731
        summary, written = _finish(
            monitor, out, t_start, aborted, tell, exit_codes=codes, restarts=restarted, recording=rec
        )
        if plot and written and not rec["error"]:
            render_outputs(out, tell)
        elif plot:
            tell("figures and report skipped: the outputs are incomplete")
        code = _outcome_code(summary, written, rec, "rov run")
        if gave_up and code != EXIT_OUTPUT_FAILED:
            print(f"error: rov run: {aborted}", file=sys.stderr, flush=True)
            code = EXIT_SERVICE_FAILED
    except zenoh.ZError as exc:
        print(f"error: cannot reach the zenoh router at {endpoint}: {exc}", file=sys.stderr)
        code = 1
    except RouterStartError as exc:
        print(f"error: rov run: {exc}", file=sys.stderr)
        code = 1
    except SecurityError as exc:
        print(f"error: security configuration: {exc}", file=sys.stderr)
        code = 2
    except OSError as exc:  # e.g. a service's log file cannot be created
        print(f"error: rov run: {describe_os_error(exc)} ({getattr(exc, 'filename', None) or out})", file=sys.stderr)
        code = 1
    finally:
        if gui_proc is not None:
            stop_procs([gui_proc])
        sup.stop(set(SERVICE_MODULES))
        recorder.close()
        if session is not None:
            session.close()
        sup.stop({ROUTER})
        signals.restore()
        lock.close()  # last: until here the directory is ours
    return code, summary


#: how many free ports `rov run` tries for its router: another process can take the one free_endpoint found
#: before the router binds it (parallel campaign runs), and zenoh then refuses to listen ("Address already in use")
ROUTER_PORT_TRIES = 5
#: what `rov router` logs once it listens, and what zenoh says when the port is taken
_ROUTER_LISTENING = b"zenoh router listening on"
_PORT_TAKEN = b"Address already in use"


def _start_router(
    sup: Supervisor, sec: Path | None, endpoint: str, logdir: Path, say: Callable[..., None], rt_priority: int = 0
) -> str:
    """Start our router and wait until it listens; return its endpoint. Without this wait a run whose port was
    taken in the meantime would connect its services to the other process's router (another run's: the data of
    two runs would cross on one router). A taken port gets a new free one, up to ROUTER_PORT_TRIES times; any
    other early exit is left to the supervisor (restarts, then exit 4) and the client's connect, as before."""
    router_cfg = ["--config", str(sec / "router.json5")] if sec is not None else []
    router_cfg += ["--rt-priority", str(rt_priority)]
    log_path = logdir / f"{ROUTER}.log"
    for attempt in range(1, ROUTER_PORT_TRIES + 1):
        offset = log_path.stat().st_size if log_path.exists() else 0
        proc = sup.start(ROUTER, [sys.executable, "-m", "rov.cli", "router", "--listen", endpoint, *router_cfg])
        deadline = time.monotonic() + ROUTER_START_S
        while time.monotonic() < deadline:
            exited = proc.popen.poll() is not None
            with open(log_path, "rb") as f:
                f.seek(offset)
                text = f.read()
            if _ROUTER_LISTENING in text:
                return endpoint
            if exited:
                break
            time.sleep(0.05)
        else:
            return endpoint  # slow to start: the client's own wait decides
        if _PORT_TAKEN not in text:
            return endpoint  # the supervisor sees the exit and reports it
        taken = endpoint
        m = sup.managed[ROUTER]
        stop_procs([p for p in (m.proc, m.standby) if p is not None])
        if attempt == ROUTER_PORT_TRIES:
            break
        endpoint = free_endpoint(tls=taken.startswith("tls/"))
        say(f"rov run: {taken} was taken before the router could listen on it; trying {endpoint}")
    raise RouterStartError(f"the router found no free port to listen on in {ROUTER_PORT_TRIES} tries (last {endpoint})")


class RouterStartError(Exception):
    """Our router could not listen on any of the free ports it tried (never run on another's router)."""


def start_gui(
    http: str, endpoint: str, vehicle: str, logdir: Path, say: Callable[..., None], zenoh_config: str | None = None
) -> Proc:
    """`rov run --gui`: the operator station as one more child (its output in logs/gui.log), and its URL."""
    argv = [sys.executable, "-m", "rov.gui", "--http", http, "--connect", endpoint, "--vehicle", vehicle]
    argv += ["--zenoh-config", zenoh_config] if zenoh_config else []
    proc = spawn("gui", argv, logdir)
    host, _, port = http.rpartition(":")
    say(f"rov run: operator station on http://{host}:{port}/ (log {logdir / 'gui.log'})")
    return proc


#: the processes on the sensor-to-thruster path, which `rov run --rt-priority` puts on SCHED_FIFO (with the
#: router): Verdandi's sensors go to Njord and its command comes back. Frigg (planning, which can take tens of
#: milliseconds) and VSLAM stay at normal priority: a replan must never delay a thruster command.
RT_PATH = ("verdandi", "njord")


def peer_links_error(connect: str | None, secure: str | None) -> str:
    """Why the services cannot run as directly linked peers ("" if they can): a peer's data bypasses the
    router's access rules (docs/security.md), and each peer listens on loopback, which only processes on
    this machine can reach, so the router must be on this machine too."""
    if secure is not None:
        return "peers bypass the router's access rules, so it cannot be combined with --secure"
    if connect is not None and not _loopback(connect):
        return f"the peers listen on loopback: the router must be on this machine too, not {connect}"
    return ""


def _loopback(endpoint: str) -> bool:
    """``proto/host:port`` on this machine's loopback (127.0.0.0/8, ::1 or localhost)."""
    return is_loopback_host(endpoint.partition("/")[2].rpartition(":")[0])


def service_commands(
    scenario_path: str, endpoint: str, vehicle: str, seed: int | None, realtime: float | None, out: Path,
    sec: Path | None = None, rt_priority: int = 0, peer_links: bool = False,
) -> dict[str, list[str]]:
    """Each service's command line; a restart runs the same one. Only Verdandi reads the scenario file (the
    others fetch it from its queryable); Frigg journals its mission state under ``out/frigg-state``, tagged
    with this run's id, so a restarted Frigg resumes this run and never another's. Every service is told its
    scheduling (``rt_priority`` for :data:`RT_PATH`, normal for the others), so a ``ROV_RT_PRIORITY`` in the
    environment cannot put Frigg's planning ahead of the control loop. ``peer_links``: each service is a
    zenoh peer listening on a loopback port of its own; the router's gossip tells the peers of each other and
    they link directly, so a step's samples skip the router hop (bench/realtime_factor.py --peer-links)."""
    common = ["--connect", endpoint, "--vehicle", vehicle]
    run_id = uuid.uuid4().hex
    seed_args = ["--seed", str(seed)] if seed is not None else []
    cmds = {}
    for name, module in SERVICE_MODULES.items():
        argv = [sys.executable, "-m", module, *seed_args, *common]
        argv += ["--rt-priority", str(rt_priority if name in RT_PATH else 0)]
        argv += ["--mode", "peer", "--listen", free_endpoint()] if peer_links else []
        argv += ["--zenoh-config", str(_identity(sec, name))] if sec is not None else []
        if name == "verdandi":
            argv += ["--scenario", scenario_path, "--exit-on-finish"]
            argv += ["--realtime", repr(realtime)] if realtime else []
        if name == "frigg":
            argv += ["--state-dir", str(out / FRIGG_STATE), "--run-id", run_id]
        cmds[name] = argv
    return cmds


def attach_clock(
    session: zenoh.Session, vehicle: str, on_tick: Callable[[float], None], on_final: Callable[[], None] | None = None
) -> zenoh.Subscriber:
    """Verdandi's ticks, straight from zenoh (not through the recorder's queue, which can lag), so a
    scripted fault lands within a step of its ``at_s``, and the final tick is known to have arrived even
    while the recorder (which feeds the monitor) still works through a backlog on a loaded machine."""
    ke = key(Clock, vehicle)

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            clock = decode(sample.payload.to_bytes(), Clock, ke)
        except DecodeError:
            return
        if not clock.final:
            on_tick(clock.t_s)
        elif on_final is not None:
            on_final()

    return session.declare_subscriber(ke, on_sample)


def check_scenarios(
    paths: list[str], out_root: str, seed: int | None = None, plot: bool = True, quiet: bool = False
) -> int:
    """`rov check`: run each scenario and judge its expectations. Every file is validated before the
    first run (exit 2 if any is bad). Exit 0 only if every expectation of every scenario passed; a
    scenario without an ``expect:`` block passes with a warning (it states nothing to check)."""
    say = (lambda *_a: None) if quiet else (lambda *a: print(*a, flush=True))
    bad = False
    for p in paths:
        try:
            load_scenario(p, seed)
        except ScenarioError as exc:
            print(f"error: {exc}", file=sys.stderr)
            bad = True
    if bad:
        return 2
    try:
        Path(out_root).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: cannot create the output directory {out_root}: {describe_os_error(exc)}", file=sys.stderr)
        return 2
    verdicts: list[tuple[str, str]] = []
    for p in paths:
        code, summary = run_mission(p, str(Path(out_root) / Path(p).stem), seed=seed, quiet=quiet, plot=plot)
        if summary is None:
            verdicts.append((p, f"FAIL (rov run exit {code}, no summary)"))
            continue
        results: list[dict[str, object]] = summary.get("expectations") or []  # type: ignore[assignment]
        failed = [str(r["name"]) for r in results if not r["passed"]]
        rec = summary.get("recording")
        if code == EXIT_OUTPUT_FAILED:
            why = rec.get("error") if isinstance(rec, dict) and rec.get("error") else "summary.json not written"
            verdicts.append((p, f"FAIL (outputs incomplete: {why})"))
        elif not results:
            verdicts.append((p, "PASS (warning: no expect: block, nothing checked)"))
        elif failed:
            verdicts.append((p, f"FAIL ({len(failed)} of {len(results)}: {', '.join(failed)})"))
        else:
            verdicts.append((p, f"PASS ({len(results)} expectations)"))
    say("rov check:")
    for p, v in verdicts:
        say(f"  {v.split(' ', 1)[0]:<4} {p}  {v.split(' ', 1)[1] if ' ' in v else ''}")
    return 0 if all(v.startswith("PASS") for _, v in verdicts) else 1
