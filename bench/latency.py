"""Real-time mode at 20 Hz through a real router: sensor-to-thruster latency and every service's step jitter.

Issue 17's target: the latency from Verdandi's sensor sample of step k to Njord's thruster command for step k,
p99 under 2 ms over a 10-minute run. The run is `rov run SCENARIO --realtime 1` (router, four services and the
recorder as separate processes; ``--launch services`` starts the four services without `rov run`'s recorder)
on a scenario rewritten to the rate asked for (``sim.step_s`` = 1 / --rate-hz) and to a time limit past the
run's end, so it cannot stop before --minutes: the thesis 7.4.1 full mission lasts ~1,500 s of vehicle time.

What is measured, all on one machine (one CLOCK_MONOTONIC):

- **observer**: a separate process with its own client session on the same router subscribes to the sensors,
  the thruster commands, the clock and every ack, and stamps each sample's arrival (``time.monotonic_ns`` first
  thing in zenoh's callback; decoding waits until the run is over). Latency of step k = arrival of Njord's
  ``njord/thrusters`` for step k - arrival of Verdandi's ``verdandi/sensors`` for step k. The observer's own
  delivery delay is in both arrivals and cancels to first order; what remains is Verdandi's put reaching Njord
  through the router (in real time Verdandi puts its tick, which Njord steps on, first and the step's data
  after it, so "sensors -> tick" is negative), Njord's compute and publish, and one extra hop (Njord -> router
  -> observer) in place of the sensor's router -> observer.
- **router-stamped**: the router stamps every sample on arrival (zenoh's HLC timestamp, the router's clock),
  so the same difference taken on those stamps is Verdandi's sensors reaching the router -> Njord's command
  reaching the router, free of any observer delay. Reported beside the first when the stamps are present, and
  the verdict's figure then. By default (``--stamps publisher``) every process is started with
  ``ROV_ZENOH_TIMESTAMPS=1`` (common.session: ``timestamping/enabled``), so each sample carries its publisher's
  own put time instead: Verdandi's put of the sensors -> Njord's put of the command, no delivery delay at
  all; the bench tells the two apart by the stamps' ids and says "publisher-stamped".
- **jitter**: per service, the inter-arrival (at the observer) of its per-step output, Verdandi's ticks and
  each peer's acks: |dt - n * period| (n = steps between the two outputs, 1 unless steps were skipped), p50 /
  p99 / max; *missed* = steps in the window with no output; *late* = an output arriving more than one period
  after Verdandi's tick of its step (Verdandi: after its schedule, k periods from the least-delayed tick).
- **baseline** (same run, same router, same time): a ping-pong of a 64-byte payload between two client
  sessions in two more processes at the same rate; the round trip p50 / p99, and the latency as a multiple of
  the one-way hop (RTT / 2), so what is ours and what is the transport's shows.

    python bench/latency.py [--minutes 10] [--rate-hz 20] [--scenario FILE] [--peer-links] [--json OUT]
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_SCENARIO = ROOT / "scenarios" / "thesis_7_4_1_full_mission.yaml"
TARGET_P99_MS = 2.0
PING_KEY = "bench/latency/ping"  # outside rov/**: the recorder and the services never see it
PONG_KEY = "bench/latency/pong"
PING_BYTES = 64
#: what a helper process prints once its subscriptions are declared, and the observer on the first tick
READY, FIRST_TICK = "ready", "first-tick"
#: how long the run may take to reach its first tick (a Python router and four services on a loaded machine)
START_TIMEOUT_S = 180.0
NS = 1_000_000_000


# ---------------------------------------------------------------- pure statistics (tests/rov/test_latency_bench.py)


def percentile(values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile (a value that occurred, no interpolation): p99 of 12,000 steps is the 120th worst."""
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))]


def summarize(values_ns: Sequence[int | float]) -> dict[str, float]:
    """n, p50, p99 and max in milliseconds."""
    ms = [v / 1e6 for v in values_ns]
    return {"n": len(ms), "p50_ms": percentile(ms, 50), "p99_ms": percentile(ms, 99),
            "max_ms": max(ms) if ms else math.nan}  # fmt: skip


def first_arrivals(rows: Iterable[tuple[int, int]]) -> dict[int, int]:
    """step -> earliest arrival of (step, time) rows: a re-sent sample does not count as a new one."""
    out: dict[int, int] = {}
    for step, t in rows:
        if step not in out or t < out[step]:
            out[step] = t
    return out


def pair_by_step(sensors: dict[int, int], commands: dict[int, int], steps: range) -> tuple[list[int], list[int]]:
    """(latencies of the steps in ``steps`` that have both a sensor sample and a command, in step order; the steps
    with a sensor sample and no command). A negative latency (a command seen before its sensors: zenoh orders
    samples per key only) is kept, not hidden."""
    lat, unmatched = [], []
    for k in steps:
        s = sensors.get(k)
        if s is None:
            continue
        c = commands.get(k)
        if c is None:
            unmatched.append(k)
        else:
            lat.append(c - s)
    return lat, unmatched


@dataclass
class Jitter:
    """One service's step jitter over the window (milliseconds, counts)."""

    service: str
    topic: str
    outputs: int
    p50_ms: float
    p99_ms: float
    max_ms: float
    missed: int
    late: int


def step_jitter(
    service: str, topic: str, arrivals: dict[int, int], period_ns: int, steps: range, ticks: dict[int, int] | None
) -> Jitter:
    """The jitter of ``arrivals`` (step -> arrival) within ``steps``: |dt - n * period| between outputs in arrival
    order, n the step difference (a skipped step is counted as missed, not as jitter); late against ``ticks``
    (the clock's arrivals), or, for the clock itself (``ticks`` None), against its schedule: k periods from the
    least-delayed tick."""
    got = sorted((t, k) for k, t in arrivals.items() if k in steps)
    dev = [abs((t1 - t0) - (k1 - k0) * period_ns) for (t0, k0), (t1, k1) in itertools.pairwise(got)]
    missed = len(steps) - len(got)
    if ticks is None:
        origin = min((t - k * period_ns for t, k in got), default=0)
        late = sum(1 for t, k in got if t - (origin + k * period_ns) > period_ns)
    else:
        late = sum(1 for t, k in got if k in ticks and t - ticks[k] > period_ns)
    s = summarize(dev)
    return Jitter(service, topic, len(got), s["p50_ms"], s["p99_ms"], s["max_ms"], missed, late)


# ---------------------------------------------------------------- helper processes


def _open(endpoint: str) -> Any:
    import zenoh

    from common.session import make_config

    return zenoh.open(make_config("client", [endpoint], None, 30.0))


def _until_signalled() -> threading.Event:
    """SIGTERM/SIGINT set the event: the helper then closes its session (a callback thread keeps it alive)."""
    from common.session import on_signals

    stop = threading.Event()
    on_signals(lambda _s: stop.set())
    return stop


def observe(endpoint: str, vehicle: str, out: Path) -> int:
    """The observer: arrival stamps of sensors, thruster commands, ticks and acks; written to ``out`` as JSON
    (key -> [[step, monotonic ns, router ns or 0], ...]) once signalled. The callback only appends."""
    from common.codec import DecodeError, decode
    from common.messages import Ack, Clock, Sensors, ThrusterCommand, key, model_for_key

    stop = _until_signalled()
    session = _open(endpoint)
    rows: list[tuple[str, int, Any, bytes]] = []
    clock_key = key(Clock, vehicle)
    ticked = threading.Event()

    def on_sample(sample: Any) -> None:
        t = time.monotonic_ns()
        ke = str(sample.key_expr)
        rows.append((ke, t, sample.timestamp, sample.payload.to_bytes()))  # converted after the run
        if ke == clock_key:
            ticked.set()

    keys = [key(Sensors, vehicle), clock_key, key(ThrusterCommand, vehicle), key(Ack, vehicle, "*")]
    subs = [session.declare_subscriber(k, on_sample) for k in keys]
    print(READY, flush=True)
    said = False
    while not stop.wait(0.05):
        if ticked.is_set() and not said:
            print(FIRST_TICK, flush=True)
            said = True
    for s in subs:
        s.undeclare()
    session.close()
    by_key: dict[str, list[list[int]]] = {}
    stampers: dict[str, set[str]] = {}
    bad = 0
    for ke, t, ts, payload in rows:
        model = model_for_key(ke)
        try:
            msg = decode(payload, model, ke)  # type: ignore[arg-type]
        except DecodeError:
            bad += 1
            continue
        if isinstance(msg, Clock) and msg.final:
            continue
        stamp = ts.get_time_as_ntp64().as_nanos() if ts is not None else 0
        if ts is not None:
            stampers.setdefault(ke, set()).add(str(ts.get_id()))
        by_key.setdefault(ke, []).append([msg.step, t, stamp])  # type: ignore[attr-defined]
    ids = {k: sorted(v) for k, v in stampers.items()}
    out.write_text(json.dumps({"topics": by_key, "stamped_by": ids, "undecodable": bad}))
    return 0


def ping(endpoint: str, rate_hz: float, out: Path) -> int:
    """The baseline's pinger: a 64-byte put on PING_KEY every period; the round trip of each pong. Written to
    ``out`` as [[send monotonic ns, rtt ns or -1 if lost], ...] once signalled. Same QoS as the services
    (BLOCK, express): a batched ping among express traffic waited for its batch (RTT p50 0.7 -> 2.1 ms)."""
    import zenoh

    from common.session import EXPRESS

    stop = _until_signalled()
    session = _open(endpoint)
    sent: dict[int, int] = {}
    rtt: dict[int, int] = {}

    def on_pong(sample: Any) -> None:
        t = time.monotonic_ns()
        seq = int.from_bytes(sample.payload.to_bytes()[:8], "big")
        t0 = sent.get(seq)
        if t0 is not None and seq not in rtt:
            rtt[seq] = t - t0

    sub = session.declare_subscriber(PONG_KEY, on_pong)
    pub = session.declare_publisher(PING_KEY, congestion_control=zenoh.CongestionControl.BLOCK, express=EXPRESS)
    print(READY, flush=True)
    period, start, seq = 1.0 / rate_hz, time.monotonic(), 0
    while not stop.wait(max(0.0, start + seq * period - time.monotonic())):
        sent[seq] = time.monotonic_ns()
        pub.put(seq.to_bytes(8, "big") + bytes(PING_BYTES - 8))
        seq += 1
    time.sleep(0.2)  # the last pong
    sub.undeclare()
    pub.undeclare()
    session.close()
    out.write_text(json.dumps([[t0, rtt.get(s, -1)] for s, t0 in sorted(sent.items())]))
    return 0


def pong(endpoint: str) -> int:
    """The baseline's echo: every ping back on PONG_KEY from zenoh's callback, as a service's handler would."""
    import zenoh

    from common.session import EXPRESS

    stop = _until_signalled()
    session = _open(endpoint)
    pub = session.declare_publisher(PONG_KEY, congestion_control=zenoh.CongestionControl.BLOCK, express=EXPRESS)
    sub = session.declare_subscriber(PING_KEY, lambda sample: pub.put(sample.payload))
    print(READY, flush=True)
    stop.wait()
    sub.undeclare()
    pub.undeclare()
    session.close()
    return 0


# ---------------------------------------------------------------- the run


def prepare_scenario(src: Path, rate_hz: float, minutes: float, out: Path) -> Path:
    """``src`` at ``rate_hz`` (sim.step_s = 1 / rate) with a time limit well past the measurement, as a file
    (JSON, which YAML reads) that load_scenario validates; ValueError if the rate does not fit physics_hz."""
    from common.scenario import load_scenario

    sc = load_scenario(src)
    d = sc.model_dump(mode="json", exclude_unset=True)
    d.setdefault("sim", {})["step_s"] = 1.0 / rate_hz
    d.setdefault("limits", {})["sim_time_s"] = max(sc.limits.sim_time_s, 1.5 * minutes * 60.0 + 120.0)
    path = out / f"{sc.name}_{rate_hz:g}hz.yaml"
    path.write_text(json.dumps(d))
    try:
        load_scenario(path)
    except Exception as exc:
        raise ValueError(f"{src} at {rate_hz:g} Hz: {exc}") from None
    return path


class Helper:
    """A child process whose stdout lines (READY, FIRST_TICK) are read on a thread."""

    def __init__(self, name: str, argv: list[str], logdir: Path) -> None:
        self.name = name
        self.log = open(logdir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=self.log, text=True,
                                     start_new_session=True)  # fmt: skip
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.strip())
                self._cond.notify_all()

    def wait_for(self, word: str, timeout_s: float, also_alive: subprocess.Popen[bytes] | None = None) -> None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while word not in self.lines:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"{self.name} exited ({self.proc.returncode}) before '{word}'")
                if also_alive is not None and also_alive.poll() is not None:
                    raise RuntimeError(f"the run exited ({also_alive.returncode}) before the observer's '{word}'")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RuntimeError(f"{self.name}: no '{word}' within {timeout_s:.0f} s")
                self._cond.wait(min(left, 0.5))

    def stop(self, timeout_s: float = 60.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


def _start_router(endpoint: str, logdir: Path, rt_priority: int) -> tuple[subprocess.Popen[bytes], IO[bytes]]:
    log = open(logdir / "router.log", "wb")  # noqa: SIM115 - closed by the caller
    argv = [sys.executable, "-m", "rov.cli", "router", "--listen", endpoint, "--rt-priority", str(rt_priority)]
    p = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 60.0
    while b"zenoh router listening on" not in (logdir / "router.log").read_bytes():
        if p.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"the router did not start (see {logdir / 'router.log'})")
        time.sleep(0.05)
    return p, log


def _terminate(p: subprocess.Popen[bytes], sig: int = signal.SIGTERM, timeout_s: float = 60.0) -> int | None:
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            p.send_signal(sig)
    try:
        return p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        return p.wait()


def run_measurement(a: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Router, observer, ping-pong, then the run; stop everything after --minutes of stepping; the raw data."""
    from rov.runner import free_endpoint

    logdir = work / "logs"
    logdir.mkdir(parents=True, exist_ok=True)
    if a.stamps == "publisher":  # every process started from here on stamps its own puts
        from common.session import TIMESTAMPS_ENV

        os.environ[TIMESTAMPS_ENV] = "1"
    scenario = prepare_scenario(Path(a.scenario), a.rate_hz, a.minutes, work)
    endpoint = free_endpoint()
    me = [sys.executable, str(Path(__file__).resolve()), "--connect", endpoint]
    router, router_log = _start_router(endpoint, logdir, a.rt_priority)
    helpers: list[Helper] = []
    run: subprocess.Popen[bytes] | None = None
    procs: list[Any] = []  # --launch services: the four services
    run_log = open(logdir / "run.log", "wb")  # noqa: SIM115 - closed below
    ended_early: str | None = None
    try:
        observer = Helper("observer", [*me, "--role", "observer", "--vehicle", a.vehicle,
                                       "--out", str(work / "observed.json")], logdir)  # fmt: skip
        ponger = Helper("pong", [*me, "--role", "pong"], logdir)
        helpers += [observer, ponger]
        for h in helpers:
            h.wait_for(READY, 60.0)
        pinger = Helper("ping", [*me, "--role", "ping", "--rate-hz", str(a.rate_hz),
                                 "--out", str(work / "ping.json")], logdir)  # fmt: skip
        helpers.append(pinger)
        pinger.wait_for(READY, 60.0)
        if a.launch == "rov-run":
            argv = [sys.executable, "-m", "rov.cli", "run", str(scenario), "--realtime", "1", "--connect", endpoint,
                    "--out", str(work / "run"), "--no-plot", "--vehicle", a.vehicle,
                    "--rt-priority", str(a.rt_priority), *(["--peer-links"] if a.peer_links else [])]  # fmt: skip
            run = subprocess.Popen(argv, cwd=ROOT, stdout=run_log, stderr=subprocess.STDOUT, start_new_session=True)
        else:
            from rov.runner import service_commands
            from rov.supervisor import spawn

            (work / "run").mkdir(exist_ok=True)
            cmds = service_commands(str(scenario), endpoint, a.vehicle, None, 1.0, work / "run",
                                    rt_priority=a.rt_priority, peer_links=a.peer_links)  # fmt: skip
            procs = [spawn(n, argv, logdir) for n, argv in cmds.items()]
            run = next(p.popen for p in procs if p.name == "verdandi")  # it ends the run
        print(f"latency: {Path(a.scenario).name} at {a.rate_hz:g} Hz real time, router {endpoint}, "
              f"{a.launch}; waiting for the first tick", flush=True)  # fmt: skip
        observer.wait_for(FIRST_TICK, START_TIMEOUT_S, also_alive=run)
        (work / "scheduling.json").write_text(json.dumps(scheduling(endpoint)))
        t0 = time.monotonic()
        end = t0 + 60.0 * a.minutes
        next_say = t0 + 60.0
        while time.monotonic() < end:
            if run.poll() is not None:
                ended_early = f"the run exited ({run.returncode}) after {time.monotonic() - t0:.0f} s of stepping"
                break
            time.sleep(min(0.5, max(0.0, end - time.monotonic())))
            if time.monotonic() >= next_say:
                print(f"latency: {(time.monotonic() - t0) / 60:.0f} of {a.minutes:g} min", flush=True)
                next_say += 60.0
    finally:
        if procs:
            from rov.supervisor import stop_procs

            stop_procs(procs)
        elif run is not None:
            _terminate(run, signal.SIGINT, 120.0)  # `rov run` stops its services and writes its summary
        run_log.close()
        for h in reversed(helpers):
            h.stop()
        _terminate(router)
        router_log.close()
    return load_raw(work, ended_early)


def load_raw(work: Path, ended_early: str | None = None) -> dict[str, Any]:
    """What the helpers wrote into the working directory (also for --reanalyse of a --keep'ed one)."""
    for name in ("observed.json", "ping.json"):
        if not (work / name).exists():
            raise RuntimeError(f"{work / name} is missing: see {work / 'logs'} (run with --keep)")
    summary_path = work / "run" / "summary.json"
    return {
        "observed": json.loads((work / "observed.json").read_text()),
        "pings": json.loads((work / "ping.json").read_text()),
        "summary": json.loads(summary_path.read_text()) if summary_path.exists() else None,
        "ended_early": ended_early,
        "scenario": str(next(work.glob("*hz.yaml"), work)),
        "scheduling": json.loads(sched.read_text()) if (sched := work / "scheduling.json").exists() else {},
    }


def scheduling(endpoint: str) -> dict[str, str]:
    """How the kernel schedules each process of the run (found by the endpoint on its command line), read
    once stepping has begun: 'fifo 20' or 'other', so a figure says what it was taken under."""
    from common.realtime import scheduling_of
    from rov.runner import ROUTER, SERVICE_MODULES

    names = {"rov.cli router": ROUTER, **{module: name for name, module in SERVICE_MODULES.items()}}
    out: dict[str, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            name = next((n for m, n in names.items() if f"-m {m} " in cmd and endpoint in cmd), None)
            if name is not None:
                policy, prio = scheduling_of(int(d.name))
                out[name] = f"{policy} {prio}" if prio else policy
        except (OSError, ValueError):  # a process that ended meanwhile
            continue
    return dict(sorted(out.items()))


# ---------------------------------------------------------------- the figures


def analyse(raw: dict[str, Any], vehicle: str, rate_hz: float, minutes: float) -> dict[str, Any]:
    """The figures from the raw stamps; the window is the first --minutes of steps from the first tick. Every
    figure is taken on both clocks: the router's stamps (primary, when every sample has one: free of the
    observer's own delivery delay) and the observer's arrivals."""
    from common.messages import Clock, key

    topics: dict[str, list[list[int]]] = raw["observed"]["topics"]
    period_ns = round(NS / rate_hz)
    ticks = first_arrivals((r[0], r[1]) for r in topics.get(key(Clock, vehicle), []))
    if not ticks:
        raise RuntimeError("the observer saw no tick")
    k0 = min(ticks)
    steps = range(k0, k0 + round(minutes * 60.0 * rate_hz))
    stamped = all(r[2] for rows in topics.values() for r in rows)
    stamps = stamp_clock(raw["observed"].get("stamped_by", {})) if stamped else None
    by_clock = {"observer": _figures(topics, vehicle, 1, steps, period_ns)}
    if stamps is not None:
        by_clock[stamps] = _figures(topics, vehicle, 2, steps, period_ns)
    primary = stamps if stamps in ("publisher", "router") else "observer"
    p = by_clock[primary]
    t_lo = min(ticks[k] for k in steps if k in ticks)
    t_hi = max(ticks[k] for k in steps if k in ticks)
    in_window = [(t, r) for t, r in raw["pings"] if t_lo <= t <= t_hi + period_ns]
    rtt = [r for _, r in in_window if r >= 0]
    base = summarize(rtt)
    hop50, hop99 = base["p50_ms"] / 2.0, base["p99_ms"] / 2.0
    lat = p["latency"]
    return {
        "scenario": raw["scenario"],
        "rate_hz": rate_hz,
        "minutes": minutes,
        "steps_in_window": len(steps),
        "ticks_seen": sum(1 for k in steps if k in ticks),
        "ended_early": raw["ended_early"],
        "primary_clock": primary,
        "target_p99_ms": TARGET_P99_MS,
        "pass": lat["p99_ms"] < TARGET_P99_MS,
        **{f"by_{c}": f for c, f in by_clock.items()},
        "baseline_rtt": {**base, "lost": len(in_window) - len(rtt), "payload_bytes": PING_BYTES},
        "ratio_p50_to_hop": lat["p50_ms"] / hop50 if hop50 else None,
        "ratio_p99_to_hop": lat["p99_ms"] / hop99 if hop99 else None,
        "step_costs": (raw["summary"] or {}).get("step_costs"),
        "run_end": _run_end(raw["summary"]),
        "undecodable": raw["observed"].get("undecodable", 0),
        "machine": {"cpus": os.cpu_count(), "loadavg_end": os.getloadavg()},
        "scheduling": raw.get("scheduling", {}),
    }


def _figures(topics: dict[str, list[list[int]]], vehicle: str, i: int, steps: range, period_ns: int) -> dict[str, Any]:
    """Latency, its two parts and the jitter table on one clock (column ``i`` of the observer's rows)."""
    from common.messages import LOCKSTEP_PEERS, Ack, Clock, Sensors, ThrusterCommand, key

    def col(model: type, service: str | None = None) -> dict[int, int]:
        return first_arrivals((r[0], r[i]) for r in topics.get(key(model, vehicle, service), []))

    ticks, sensors, commands = col(Clock), col(Sensors), col(ThrusterCommand)
    lat, unmatched = pair_by_step(sensors, commands, steps)
    to_tick, _ = pair_by_step(sensors, ticks, steps)
    from_tick, _ = pair_by_step(ticks, commands, steps)
    jitter = [step_jitter("verdandi", "clock", ticks, period_ns, steps, None)]
    jitter += [step_jitter(s, "ack", col(Ack, s), period_ns, steps, ticks) for s in LOCKSTEP_PEERS]
    return {
        "latency": summarize(lat),
        "sensors_to_tick": summarize(to_tick),
        "tick_to_command": summarize(from_tick),
        "negative": sum(1 for x in lat if x < 0),
        "steps_without_command": len(unmatched),
        "steps_without_sensors": sum(1 for k in steps if k in ticks and k not in sensors),
        "jitter": [asdict(j) for j in jitter],
    }


def stamp_clock(stamped_by: dict[str, list[str]]) -> str:
    """Whose clock the samples' zenoh timestamps are on: "router" (one id: the router stamped every sample on
    arrival, as it does when the publishers do not), "publisher" (one id per key, several ids: each session
    stamped its own puts, ``timestamping/enabled`` on the clients) or "mixed" (not used for the verdict). An
    empty map (a raw file from before the ids were kept) is taken as the router's, the only stamper then."""
    ids = {i for v in stamped_by.values() for i in v}
    if len(ids) <= 1:
        return "router"
    return "publisher" if all(len(v) == 1 for v in stamped_by.values()) else "mixed"


def _run_end(summary: dict[str, Any] | None) -> str | None:
    return None if summary is None else f"{summary.get('end_state')} ({summary.get('end_reason')})"


def _fmt(s: dict[str, float] | None) -> str:
    if not s or not s["n"]:
        return "no samples"
    return f"p50 {s['p50_ms']:.3f} ms, p99 {s['p99_ms']:.3f} ms, max {s['max_ms']:.3f} ms ({s['n']} steps)"


CLOCKS = {
    "publisher": "publisher-stamped (each sample's put, the publisher's zenoh HLC stamp; no delivery delay)",
    "mixed": "zenoh stamps from the router and from publishers mixed (not used for the verdict)",
    "router": "router-stamped (each sample's arrival at the router, zenoh's HLC stamp; no observer delay)",
    "observer": "observer arrivals (a client process on the same router; its delivery delay included)",
}


STAMP_CLOCKS = ("publisher", "router", "mixed")


def report(f: dict[str, Any]) -> str:
    lines = [
        f"scenario {Path(f['scenario']).name}: {f['minutes']:g} min at {f['rate_hz']:g} Hz real time; "
        f"{f['ticks_seen']} of {f['steps_in_window']} ticks seen"
        + (f"; ENDED EARLY: {f['ended_early']}" if f["ended_early"] else ""),
        "sensor-to-thruster latency: Verdandi's sensors of step k -> Njord's thruster command of step k",
    ]
    for c in (*STAMP_CLOCKS, "observer"):
        g = f.get(f"by_{c}")
        if g is None:
            continue
        lines += [
            f"  {CLOCKS[c]}{' [primary]' if c == f['primary_clock'] else ''}:",
            f"    latency          {_fmt(g['latency'])}",
            f"    sensors -> tick  {_fmt(g['sensors_to_tick'])}  (negative: the tick goes out before its data)",
            f"    tick -> command  {_fmt(g['tick_to_command'])}  (Njord: the tick's delivery, its step, its put)",
            f"    steps without a command {g['steps_without_command']}, without sensors "
            f"{g['steps_without_sensors']}, negative latencies {g['negative']}",
        ]
    b = f["baseline_rtt"]
    lines.append(
        f"baseline, same router, same time: zenoh ping-pong round trip of {b['payload_bytes']} B between two client "
        f"processes at {f['rate_hz']:g} Hz: p50 {b['p50_ms']:.3f} ms, p99 {b['p99_ms']:.3f} ms, max "
        f"{b['max_ms']:.3f} ms ({b['n']} round trips, {b['lost']} lost)"
    )
    if f["ratio_p99_to_hop"] is not None:
        lines.append(
            f"latency / one-way hop (RTT / 2): p50 {f['ratio_p50_to_hop']:.1f}x, p99 {f['ratio_p99_to_hop']:.1f}x "
            "(the path is two hops, Verdandi's rest of step and Njord's step)"
        )
    p = f[f"by_{f['primary_clock']}"]["latency"]
    verdict = "PASS" if f["pass"] else "FAIL"
    lines.append(f"{verdict}: sensor-to-thruster p99 {p['p99_ms']:.3f} ms (target < {f['target_p99_ms']:g} ms, "
                 f"{f['primary_clock']} clock)")  # fmt: skip
    for c in (*STAMP_CLOCKS, "observer"):
        g = f.get(f"by_{c}")
        if g is None:
            continue
        lines.append(f"step jitter on the {c} clock, |inter-arrival - period| (period {1000 / f['rate_hz']:g} ms); "
                     "late: more than a period after the step's tick (Verdandi: after its schedule):")  # fmt: skip
        lines.append("  | service | output | outputs | p50 ms | p99 ms | max ms | missed | late |")
        lines.append("  |---|---|---|---|---|---|---|---|")
        for j in g["jitter"]:
            lines.append(f"  | {j['service']} | {j['topic']} | {j['outputs']} | {j['p50_ms']:.3f} | "
                         f"{j['p99_ms']:.3f} | {j['max_ms']:.3f} | {j['missed']} | {j['late']} |")  # fmt: skip
    costs = f.get("step_costs") or {}
    if costs:
        parts = ", ".join(f"{s} {c.get('handle_ms', 0.0):.3f}" for s, c in sorted(costs.items()))
        lines.append(f"own step per service, mean ms (common.session.StepCosts handle): {parts}")
    if f.get("run_end"):
        lines.append(f"run ended: {f['run_end']} (stopped by the bench after the window)")
    load = f["machine"]["loadavg_end"]
    if f.get("scheduling"):
        lines.append("scheduling: " + ", ".join(f"{n} {p}" for n, p in f["scheduling"].items()))
    lines.append(f"machine: {f['machine']['cpus']} CPUs, load average at the end {load[0]:.2f} {load[1]:.2f} "
                 f"{load[2]:.2f}")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from common.realtime import DEFAULT_RT_PRIORITY, rt_priority_arg

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="stepping time measured (default 10)")
    ap.add_argument("--rate-hz", type=float, default=20.0, help="step rate (sim.step_s = 1 / rate; default 20)")
    ap.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="default: thesis_7_4_1_full_mission")
    ap.add_argument("--vehicle", default="minerva")
    ap.add_argument(
        "--launch",
        choices=("rov-run", "services"),
        default="rov-run",
        help="rov-run: `rov run --realtime 1` (with its recorder); services: the four services only",
    )
    ap.add_argument(
        "--stamps",
        choices=("publisher", "router"),
        default="publisher",
        help="whose zenoh timestamps the verdict uses: each publisher's own put (ROV_ZENOH_TIMESTAMPS for every "
        "process; default) or the router's on arrival",
    )
    ap.add_argument(
        "--rt-priority",
        type=rt_priority_arg,
        default=DEFAULT_RT_PRIORITY,
        metavar="N",
        help=f"SCHED_FIFO priority of the router, Verdandi and Njord (`rov run --rt-priority`; default "
        f"{DEFAULT_RT_PRIORITY}); 0: all at normal priority",
    )
    ap.add_argument(
        "--peer-links",
        action="store_true",
        help="the services as directly linked zenoh peers (`rov run --peer-links`): Verdandi's sensors reach "
        "Njord without the router hop; the observer and the baseline stay the router's clients",
    )
    ap.add_argument("--json", metavar="OUT", help="also write the figures to this file")
    ap.add_argument("--keep", action="store_true", help="keep the working directory (logs, raw stamps)")
    ap.add_argument("--reanalyse", metavar="DIR", help="only the figures, from a working directory kept by --keep")
    ap.add_argument("--role", choices=("observer", "ping", "pong"), help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role == "observer":
        return observe(a.connect, a.vehicle, Path(a.out))
    if a.role == "ping":
        return ping(a.connect, a.rate_hz, Path(a.out))
    if a.role == "pong":
        return pong(a.connect)
    if not (a.minutes > 0 and a.rate_hz > 0):
        ap.error("--minutes and --rate-hz must be > 0")
    if a.reanalyse:
        figures = analyse(load_raw(Path(a.reanalyse)), a.vehicle, a.rate_hz, a.minutes)
        print(report(figures))
        return 0 if figures["pass"] else 1
    work = Path(tempfile.mkdtemp(prefix="latency_"))
    try:
        raw = run_measurement(a, work)
        figures = analyse(raw, a.vehicle, a.rate_hz, a.minutes)
    finally:
        if a.keep:
            print(f"latency: working directory kept: {work}")
        else:
            import shutil

            shutil.rmtree(work, ignore_errors=True)
    print(report(figures))
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=2) + "\n")
        print(f"figures written to {a.json}")
    return 0 if figures["pass"] and not figures["ended_early"] else 1


if __name__ == "__main__":
    sys.exit(main())
