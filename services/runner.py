"""`rov run`: one command, a whole mission on one machine. Starts a router (unless --connect names
one) and the four services as separate processes, shows progress, records every sample into
DIR/mission.mcap, stops everything cleanly and writes DIR/summary.json (with the scenario's expectations
evaluated), the figures and DIR/report.md. Exit code: 0 mission completed, 1 not completed, 2 bad input.
`rov check` runs several scenarios and exits 0 only when every expectation holds."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import zenoh

from common.expect import describe, evaluate
from common.messages import SERVICES, Message, model_for_key
from common.scenario import Scenario, ScenarioError, load_scenario
from common.session import ALIVE, make_config
from services.monitor import MissionMonitor
from services.recorder import Recorder, compare_counts

LOG_NAME = "mission.mcap"
#: the resolved scenario (seed override applied), stored in the log for `rov plot`
SCENARIO_ATTACHMENT = "scenario.json"

SERVICE_MODULES = {
    "verdandi": "services.verdandi_sim",
    "njord": "services.njord_control",
    "frigg": "services.frigg_autonomy",
    "vslam": "services.vslam_obstacles",
}


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    log: IO[bytes]


def _spawn(name: str, argv: list[str], logdir: Path) -> Proc:
    log = open(logdir / f"{name}.log", "wb")  # noqa: SIM115 - closed in _stop
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    return Proc(name, p, log)


def _stop(procs: list[Proc], grace_s: float = 3.0) -> dict[str, int | None]:
    """SIGTERM everyone, wait up to ``grace_s``, then SIGKILL what is left."""
    for p in procs:
        if p.popen.poll() is None:
            p.popen.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    codes: dict[str, int | None] = {}
    for p in procs:
        try:
            codes[p.name] = p.popen.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.popen.kill()
            codes[p.name] = p.popen.wait()
        p.log.close()
    return codes


def _open_client(endpoint: str, timeout_s: float) -> zenoh.Session:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(make_config("client", [endpoint], None, 2.0))
        except zenoh.ZError:
            if time.monotonic() > deadline:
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


def recording_summary(monitor: MissionMonitor, stats: dict[str, object]) -> dict[str, object]:
    """The summary's ``recording``: published vs recorded per topic, and which services reported."""
    recorded: dict[str, int] = stats["recorded"]  # type: ignore[assignment]
    cmp = compare_counts(monitor.published_counts(), recorded)
    with monitor.lock:
        reported = sorted(monitor.published)
    return {
        "path": LOG_NAME,
        "samples": sum(recorded.values()),
        "undecodable": stats["undecodable"],
        "services_reported": reported,
        **cmp,
    }


def render_outputs(out: Path, say: Callable[..., None]) -> None:
    """Figures and report.md from the log; a failure here is reported, never fatal."""
    try:
        from services.plot import load_run, plot_run
        from services.report import write_report

        log = load_run(out)
        figures = plot_run(out, log)
        report = write_report(out, figures, log)
        say(f"figures {', '.join(str(f.name) for f in figures)}; report {report}")
    except Exception as exc:
        say(f"could not render figures or the report: {type(exc).__name__}: {exc}")


def _finish(
    monitor: MissionMonitor, out: Path, t_start: float, aborted: str | None, say: Callable[..., None], **extra: object
) -> dict[str, object]:
    """Write DIR/summary.json and print the outcome."""
    startup = (monitor.first_clock_wall or time.monotonic()) - t_start
    summary = monitor.summary(time.monotonic() - t_start, startup)
    if aborted:
        summary["end_state"], summary["completed"] = "failed", False
        summary["end_reason"] = f"aborted: {aborted}"
    summary.update(extra)
    summary["expectations"] = evaluate(monitor.scenario.expect, summary)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    rtf = summary["real_time_factor"]
    say(monitor.progress())
    say(
        f"{summary['end_state']} ({summary['end_reason']}); sim {summary['sim_time_s']} s, "
        f"wall {summary['wall_time_s']} s{f', {rtf}x real time' if rtf else ''}; "
        f"final position error {summary['final_position_error_m']} m; summary {out / 'summary.json'}"
    )
    rec = summary.get("recording")
    if isinstance(rec, dict):
        bad = [k for k, t in rec["topics"].items() if not t["match"]]
        say(
            f"log {out / LOG_NAME}: {rec['samples']} samples; published = recorded on every topic"
            if rec["all_match"]
            else f"log {out / LOG_NAME}: {rec['samples']} samples; published != recorded on {', '.join(bad) or '-'}"
        )
    for r in summary["expectations"]:
        say("expect " + describe(r))
    if monitor.scenario.expect is None:
        say("no expect: block in the scenario")
    return summary


class _Signals:
    """SIGINT/SIGTERM end the wait for the run (and are restored afterwards)."""

    def __init__(self, monitor: MissionMonitor) -> None:
        self.hit = threading.Event()
        self._old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def on_signal(_s: int, _f: object) -> None:
            self.hit.set()
            monitor.finished.set()

        for sig in self._old:
            signal.signal(sig, on_signal)

    def restore(self) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)


def watch_mission(
    scenario_path: str,
    out_dir: str,
    connect: str,
    seed: int | None = None,
    vehicle: str = "minerva",
    quiet: bool = False,
    plot: bool = True,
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
    monitor = MissionMonitor(scenario)
    signals = _Signals(monitor)
    t_start = time.monotonic()
    try:
        session = _open_client(connect, 3600.0)
    except zenoh.ZError as exc:
        print(f"error: cannot reach the zenoh router at {connect}: {exc}", file=sys.stderr)
        signals.restore()
        return 1
    out = Path(out_dir)
    recorder = Recorder(out / LOG_NAME, monitor_consumer(monitor, vehicle))
    recorder.attach(SCENARIO_ATTACHMENT, "application/json", scenario.model_dump_json().encode())
    try:
        sub = attach_recorder(session, recorder)
        token = session.liveliness().declare_token(ALIVE.format(vehicle=vehicle, service="monitor"))
        say(f"rov monitor: following {scenario.name} on {connect}")
        last = 0.0
        while not monitor.finished.wait(0.25):
            if time.monotonic() - last >= 1.0 and monitor.first_clock_wall is not None:
                say(monitor.progress())
                last = time.monotonic()
        _quiesce(monitor)
        token.undeclare()
        sub.undeclare()
        # the services keep running here, so their final publish counts are usually not in yet
        rec = recording_summary(monitor, recorder.close())
        aborted = "interrupted" if signals.hit.is_set() else None
        summary = _finish(monitor, out, t_start, aborted, say, recording=rec)
        if plot:
            render_outputs(out, say)
        return 0 if summary["completed"] else 1
    finally:
        recorder.close()
        session.close()
        signals.restore()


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
) -> tuple[int, dict[str, object] | None]:
    """Run one mission; return (exit code, summary)."""
    say = (lambda *_a: None) if quiet else (lambda *a: print(*a, flush=True))
    try:
        scenario: Scenario = load_scenario(scenario_path, seed)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2, None
    if realtime is not None and realtime <= 0:
        print("error: --realtime must be a positive factor", file=sys.stderr)
        return 2, None
    out = Path(out_dir)
    logdir = out / "logs"
    logdir.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    procs: list[Proc] = []
    router: Proc | None = None
    endpoint = connect
    if endpoint is None:
        endpoint = free_endpoint()
        router = _spawn("router", [sys.executable, "-m", "services.cli", "router", "--listen", endpoint], logdir)
    say(f"rov run: scenario {scenario.name} (seed {scenario.seed}), router {endpoint}, output {out}")
    session: zenoh.Session | None = None
    monitor = MissionMonitor(scenario)
    recorder = Recorder(out / LOG_NAME, monitor_consumer(monitor, vehicle))
    recorder.attach(SCENARIO_ATTACHMENT, "application/json", scenario.model_dump_json().encode())
    code = 1
    summary: dict[str, object] | None = None
    signals = _Signals(monitor)
    try:
        session = _open_client(endpoint, 10.0)
        sub = attach_recorder(session, recorder)
        common = ["--connect", endpoint, "--vehicle", vehicle]
        seed_args = ["--seed", str(seed)] if seed is not None else []
        for name, module in SERVICE_MODULES.items():
            argv = [sys.executable, "-m", module, "--scenario", scenario_path, *seed_args, *common]
            if name == "verdandi":
                argv += ["--exit-on-finish"] + (["--realtime", str(realtime)] if realtime else [])
            procs.append(_spawn(name, argv, logdir))
        limit = wall_timeout_s or max(120.0, 4.0 * scenario.limits.sim_time_s / (realtime or 1.0))
        last_print = 0.0
        aborted: str | None = None
        while not monitor.finished.wait(0.25):
            now = time.monotonic()
            dead = [p for p in procs + ([router] if router else []) if p.popen.poll() is not None]
            # Verdandi exits 0 right after publishing the final clock (--exit-on-finish): the run has ended
            # and the monitor is about to see it, so that is no abort. Give its last samples time to land.
            ended = [p.name for p in dead] == ["verdandi"] and dead[0].popen.returncode == 0
            if ended and monitor.finished.wait(10.0):
                break
            if dead:
                aborted = ", ".join(f"{p.name} (exit {p.popen.returncode})" for p in dead)
                break
            if now - t_start > limit:
                aborted = f"wall-clock limit {limit:.0f} s"
                break
            if now - last_print >= 1.0 and monitor.first_clock_wall is not None:
                say(monitor.progress())
                last_print = now
        if not aborted and not signals.hit.is_set():
            # Verdandi exits once it has published the end of the run (--exit-on-finish); its samples
            # are then all at the router, so the quiet wait below only covers the last hop.
            with contextlib.suppress(subprocess.TimeoutExpired):
                next(p for p in procs if p.name == "verdandi").popen.wait(10.0)
        _quiesce(monitor)  # the last events of the final step may still be on their way
        if signals.hit.is_set():
            aborted = aborted or "interrupted"
        codes = _stop(procs)  # each service's last sample is its publish counts (Node.close)
        _await_reports(monitor, recorder)
        sub.undeclare()
        rec = recording_summary(monitor, recorder.close())
        tell = lambda *a: say("rov run:", *a)  # noqa: E731
        summary = _finish(monitor, out, t_start, aborted, tell, exit_codes=codes, recording=rec)
        if plot:
            render_outputs(out, tell)
        code = 0 if summary["completed"] else 1
    except zenoh.ZError as exc:
        print(f"error: cannot reach the zenoh router at {endpoint}: {exc}", file=sys.stderr)
        code = 1
    finally:
        _stop(procs)
        recorder.close()
        if session is not None:
            session.close()
        if router is not None:
            _stop([router])
        signals.restore()
    return code, summary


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
    verdicts: list[tuple[str, str]] = []
    for p in paths:
        code, summary = run_mission(p, str(Path(out_root) / Path(p).stem), seed=seed, quiet=quiet, plot=plot)
        if summary is None:
            verdicts.append((p, f"FAIL (rov run exit {code}, no summary)"))
            continue
        results: list[dict[str, object]] = summary.get("expectations") or []  # type: ignore[assignment]
        failed = [str(r["name"]) for r in results if not r["passed"]]
        if not results:
            verdicts.append((p, "PASS (warning: no expect: block, nothing checked)"))
        elif failed:
            verdicts.append((p, f"FAIL ({len(failed)} of {len(results)}: {', '.join(failed)})"))
        else:
            verdicts.append((p, f"PASS ({len(results)} expectations)"))
    say("rov check:")
    for p, v in verdicts:
        say(f"  {v.split(' ', 1)[0]:<4} {p}  {v.split(' ', 1)[1] if ' ' in v else ''}")
    return 0 if all(v.startswith("PASS") for _, v in verdicts) else 1
