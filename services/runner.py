"""`rov run`: one command, a whole mission on one machine. Starts a router (unless --connect names
one) and the four services as separate processes, shows progress, stops everything cleanly and writes
DIR/summary.json. Exit code: 0 mission completed, 1 not completed, 2 bad input."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import zenoh

from common.codec import DecodeError, decode
from common.messages import model_for_key
from common.scenario import Scenario, ScenarioError, load_scenario
from common.session import make_config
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
    interrupted = threading.Event()
    old_handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(_s: int, _f: object) -> None:
        interrupted.set()
        monitor.finished.set()

    for s in old_handlers:
        signal.signal(s, on_signal)
    try:
        session = _open_client(endpoint, 10.0)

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

        sub = session.declare_subscriber(f"rov/{vehicle}/**", on_sample)
        common = ["--connect", endpoint, "--vehicle", vehicle]
        seed_args = ["--seed", str(seed)] if seed is not None else []
        for name, module in SERVICE_MODULES.items():
            argv = [sys.executable, "-m", module, "--scenario", scenario_path, *seed_args, *common]
            if name == "verdandi":
                argv += ["--exit-on-finish"] + (["--realtime", str(realtime)] if realtime else [])
            procs.append(_spawn(name, argv, logdir))
        limit = wall_timeout_s or max(120.0, 4.0 * scenario.limits.sim_time_s / (realtime or 1.0))
        last_print = 0.0
        crashed: str | None = None
        while not monitor.finished.wait(0.25):
            now = time.monotonic()
            dead = [p for p in procs + ([router] if router else []) if p.popen.poll() is not None]
            if dead:
                crashed = ", ".join(f"{p.name} (exit {p.popen.returncode})" for p in dead)
                break
            if now - t_start > limit:
                crashed = f"wall-clock limit {limit:.0f} s"
                break
            if now - last_print >= 1.0 and monitor.first_clock_wall is not None:
                say(monitor.progress())
                last_print = now
        _quiesce(monitor)  # the last events of the final step may still be on their way
        startup = (monitor.first_clock_wall or time.monotonic()) - t_start
        if interrupted.is_set():
            crashed = crashed or "interrupted"
        codes = _stop(procs)
        sub.undeclare()
        summary = monitor.summary(time.monotonic() - t_start, startup)
        if crashed:
            summary["end_state"], summary["completed"] = "failed", False
            summary["end_reason"] = f"aborted: {crashed}"
        summary["exit_codes"] = codes
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        say(monitor.progress())
        say(
            f"rov run: {summary['end_state']} ({summary['end_reason']}); sim {summary['sim_time_s']} s, "
            f"wall {summary['wall_time_s']} s, {summary['real_time_factor']}x real time; "
            f"final position error {summary['final_position_error_m']} m; summary {out / 'summary.json'}"
        )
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
        for s, h in old_handlers.items():
            signal.signal(s, h)
    return code, summary
