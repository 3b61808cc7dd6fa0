"""`rov run`: one command, a whole mission on one machine. Starts a router (unless --connect names
one) and the four services as separate processes, shows progress, stops everything cleanly and writes
DIR/summary.json. Exit code: 0 mission completed, 1 not completed, 2 bad input."""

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

from common.codec import DecodeError, decode
from common.messages import model_for_key
from common.scenario import Scenario, ScenarioError, load_scenario
from common.session import ALIVE, make_config
from services.monitor import MissionMonitor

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


def attach_monitor(session: zenoh.Session, vehicle: str, monitor: MissionMonitor) -> zenoh.Subscriber:
    """Count and fold every sample on rov/<vehicle>/** into ``monitor``."""

    def on_sample(sample: zenoh.Sample) -> None:
        ke = str(sample.key_expr)
        monitor.count(ke)
        model = model_for_key(ke)
        if model is None:
            return
        try:
            monitor.feed(decode(sample.payload.to_bytes(), model, ke), time.monotonic())
        except DecodeError:
            monitor.bad_payload("monitor")

    return session.declare_subscriber(f"rov/{vehicle}/**", on_sample)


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
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    rtf = summary["real_time_factor"]
    say(monitor.progress())
    say(
        f"{summary['end_state']} ({summary['end_reason']}); sim {summary['sim_time_s']} s, "
        f"wall {summary['wall_time_s']} s{f', {rtf}x real time' if rtf else ''}; "
        f"final position error {summary['final_position_error_m']} m; summary {out / 'summary.json'}"
    )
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
    try:
        sub = attach_monitor(session, vehicle, monitor)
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
        summary = _finish(monitor, Path(out_dir), t_start, "interrupted" if signals.hit.is_set() else None, say)
        return 0 if summary["completed"] else 1
    finally:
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
    code = 1
    summary: dict[str, object] | None = None
    signals = _Signals(monitor)
    try:
        session = _open_client(endpoint, 10.0)
        sub = attach_monitor(session, vehicle, monitor)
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
        codes = _stop(procs)
        sub.undeclare()
        summary = _finish(monitor, out, t_start, aborted, lambda *a: say("rov run:", *a), exit_codes=codes)
        code = 0 if summary["completed"] else 1
    except zenoh.ZError as exc:
        print(f"error: cannot reach the zenoh router at {endpoint}: {exc}", file=sys.stderr)
        code = 1
    finally:
        _stop(procs)
        if session is not None:
            session.close()
        if router is not None:
            _stop([router])
        signals.restore()
    return code, summary
