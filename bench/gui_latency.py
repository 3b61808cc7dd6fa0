"""Operator station latency: from a sample put on zenoh to the state that carries it arriving over the page's
WebSocket, at 10 Hz (issue 14's target: p95 under 200 ms). A real router (`rov router`) and a real `rov gui`
process; this script publishes ``verdandi/clock`` with the wall time in ``t_s`` and reads the page's
WebSocket as the browser does (the ``websockets`` client). The latency includes the station's design
delays: its 20 Hz pump and the 10 Hz push to the page.

With ``--rtf``, also the real-time factor of a lockstep `rov run transit_demo` without and with ``--gui``
(the GUI must add no measurable slow-down: it declares no acks, so Verdandi never waits for it).

    python bench/gui_latency.py [--seconds 20] [--rate-hz 10] [--rtf]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def free_port() -> int:
    from rov.runner import free_endpoint

    return int(free_endpoint().rsplit(":", 1)[1])


def wait_http(url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            urllib.request.urlopen(url, timeout=1).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


async def measure(ws_url: str, seconds: float, publish) -> list[float]:
    import websockets

    lat: list[float] = []
    seen: set[float] = set()
    async with websockets.connect(ws_url, max_size=None) as ws:
        await ws.recv()  # hello
        stop = time.monotonic() + seconds
        task = asyncio.create_task(publish(stop))
        while time.monotonic() < stop:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                continue
            now = time.time()
            st = json.loads(raw)
            t = (st.get("sim") or {}).get("t_s")
            if isinstance(t, float) and t not in seen and t > 1e9:
                seen.add(t)
                lat.append(now - t)
        await task
    return lat


def latency(seconds: float, rate_hz: float) -> dict[str, float]:
    import zenoh

    from common.codec import encode
    from common.messages import Clock
    from common.session import make_config

    ep = f"tcp/127.0.0.1:{free_port()}"
    http = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="gui_latency_"))
    router_log, gui_log = open(tmp / "router.log", "wb"), open(tmp / "gui.log", "wb")  # noqa: SIM115 - closed below
    router = subprocess.Popen(
        [sys.executable, "-m", "rov.cli", "router", "--listen", ep],
        cwd=ROOT,
        stdout=router_log,
        stderr=subprocess.STDOUT,
    )
    gui = None
    try:
        session = None
        deadline = time.monotonic() + 30
        while session is None:
            try:
                session = zenoh.open(make_config("client", [ep], None, 1.0))
            except zenoh.ZError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        gui = subprocess.Popen(
            [sys.executable, "-m", "rov.gui", "--connect", ep, "--http", f"127.0.0.1:{http}"],
            cwd=ROOT,
            stdout=gui_log,
            stderr=subprocess.STDOUT,
        )
        wait_http(f"http://127.0.0.1:{http}/api/state", 30)
        pub = session.declare_publisher("rov/minerva/verdandi/clock", congestion_control=zenoh.CongestionControl.BLOCK)

        async def publish(stop: float) -> None:
            k = 0
            while time.monotonic() < stop:
                pub.put(encode(Clock(step=k, t_s=time.time(), dt_s=0.1, lockstep=False)))
                k += 1
                await asyncio.sleep(1.0 / rate_hz)

        lat = asyncio.run(measure(f"ws://127.0.0.1:{http}/ws", seconds, publish))
        session.close()
    finally:
        for p in (gui, router):
            if p is not None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
        router_log.close()
        gui_log.close()
    if not lat:
        raise SystemExit("no sample reached the page")
    q = statistics.quantiles(lat, n=100)
    return {
        "samples": len(lat),
        "p50_ms": 1000 * statistics.median(lat),
        "p95_ms": 1000 * q[94],
        "max_ms": 1000 * max(lat),
    }


def rtf(gui: bool) -> float:
    out = Path(tempfile.mkdtemp(prefix="gui_rtf_"))
    argv = [sys.executable, "-m", "rov.cli", "run", "scenarios/transit_demo.yaml", "--no-plot", "--out", str(out)]
    if gui:
        argv += ["--gui", f"127.0.0.1:{free_port()}"]
    subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900, check=False)
    return float(json.loads((out / "summary.json").read_text())["real_time_factor"])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--rate-hz", type=float, default=10.0, help="sample rate on zenoh (default 10)")
    p.add_argument("--rtf", action="store_true", help="also a lockstep transit_demo without and with --gui")
    a = p.parse_args()
    r = latency(a.seconds, a.rate_hz)
    ok = r["p95_ms"] < 200.0
    print(
        f"zenoh -> page latency at {a.rate_hz:g} Hz, {r['samples']} samples: p50 {r['p50_ms']:.0f} ms, "
        f"p95 {r['p95_ms']:.0f} ms, max {r['max_ms']:.0f} ms (target p95 < 200 ms: {'met' if ok else 'MISSED'})"
    )
    if a.rtf:
        without, with_gui = rtf(False), rtf(True)
        print(
            f"transit_demo lockstep real-time factor: without the GUI {without:.2f}x, with it {with_gui:.2f}x "
            f"({100 * (with_gui - without) / without:+.1f} %)"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
