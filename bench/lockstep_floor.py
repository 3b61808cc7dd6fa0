"""The floor of the lockstep: the stack's message pattern with no work in it, through a real router.

Why: the lockstep real-time factor (bench/realtime_factor.py) is bounded by two things, the services' work and
the cost of moving each step's samples between processes. This measures the second alone on this machine,
at this moment: five processes (a router and four actors named after the services) and a subscriber on
everything in this process (the runner's recorder), each step exactly the samples the stack sends in
lockstep, of the same sizes, with the same waits, and nothing else: no validation, no physics, no control.

- verdandi puts tick k (one sample carrying the step's data), then waits for the three acks of k;
- njord answers tick k once it also has frigg's ack of k-1; frigg once it has njord's and vslam's of k-1;
  vslam at once. Each answer is one sample (an ack carrying the service's outputs);
- every actor receives on zenoh's callback threads and steps on a thread of its own, as the services do;
  publishers are express, as the stack's are;
- the recorder unpacks every sample (msgpack), as the runner's recorder does before its own work.

Its ratio, simulated seconds per wall second at the stack's 0.1 s step, is the real-time factor a stack whose
services did no work would reach here. ``--peer-links``: the actors are zenoh peers linked directly (as
`rov run --peer-links` runs the services), the recorder still a client of the router.
bench/realtime_factor.py measures it beside every run and prints the stack's factor as a fraction of it.

    python bench/lockstep_floor.py [--steps N] [--step-s S] [--peer-links]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: payload bytes of each carrier, as the stack sends them (transit_demo's median msgpack sizes)
SIZES = {"verdandi": 1103, "njord": 691, "frigg": 546, "vslam": 237}
#: which acks of the previous step each peer waits for before answering a tick (the services' Inputs)
AFTER = {"njord": ("frigg",), "frigg": ("njord", "vslam"), "vslam": ()}
PREFIX = "floor"


def _open(endpoint: str, peer: bool = False) -> Any:
    """A client session with the services' settings (common.session.make_config); ``peer``: a peer session
    listening on a loopback port of its own, as `rov run --peer-links` opens the services'."""
    import zenoh

    from common.session import make_config
    from rov.runner import free_endpoint

    if peer:
        return zenoh.open(make_config("peer", [endpoint], [free_endpoint()]))
    return zenoh.open(make_config("client", [endpoint]))


class _Box:
    """(name, step) arrivals, and a wait for several of them: the services' Inbox, reduced to its job."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.got: dict[str, int] = {}

    def put(self, name: str, step: int) -> None:
        with self.cond:
            if step > self.got.get(name, -1):
                self.got[name] = step
            self.cond.notify_all()

    def wait(self, needs: dict[str, int], timeout_s: float = 30.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: all(self.got.get(n, -1) >= k for n, k in needs.items()), timeout_s)


def actor(name: str, endpoint: str, steps: int, watch_acks: bool = False, peer: bool = False) -> int:
    """One process of the pattern; verdandi prints the steps' wall time as JSON."""
    import msgpack
    import zenoh

    session = _open(endpoint, peer)
    box = _Box()
    peers = [p for p in SIZES if p != "verdandi"]

    def on(sample: zenoh.Sample) -> None:
        obj = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        box.put(str(sample.key_expr).rsplit("/", 1)[1], obj["step"])

    inputs = peers if name == "verdandi" else ["verdandi", *AFTER[name]]
    if watch_acks:  # also every other peer's ack, as the stack's watcher subscribes to them
        inputs += [p for p in peers if p not in inputs and p != name]
    subs = [session.declare_subscriber(f"{PREFIX}/{i}", on) for i in inputs]
    pub = session.declare_publisher(f"{PREFIX}/{name}", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    token = session.liveliness().declare_token(f"{PREFIX}/alive/{name}")
    data = bytes(SIZES[name])
    try:
        if name == "verdandi":
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:  # every peer subscribed before the first tick
                if len(list(session.liveliness().get(f"{PREFIX}/alive/*"))) >= len(SIZES):
                    break
                time.sleep(0.05)
            # step 0 is re-sent until answered: a token can reach the router before a subscription does
            for _ in range(60):
                pub.put(msgpack.packb({"step": 0, "data": data}))
                if box.wait({p: 0 for p in peers}, 0.5):
                    break
            t0 = time.perf_counter()  # steps 1 .. steps-1 are timed
            for k in range(1, steps):
                pub.put(msgpack.packb({"step": k, "data": data}))
                if not box.wait({p: k for p in peers}):
                    print(json.dumps({"error": f"no acks for step {k}"}), flush=True)
                    return 1
            wall = time.perf_counter() - t0
            pub.put(msgpack.packb({"step": -1, "data": b""}))  # the end
            print(json.dumps({"steps": steps - 1, "wall_s": wall}), flush=True)
        else:
            k = 0
            while True:
                if not box.wait({"verdandi": k, **{p: k - 1 for p in AFTER[name]}}):
                    return 1
                pub.put(msgpack.packb({"step": k, "data": data}))
                k += 1
                if k >= steps:
                    return 0
    finally:
        token.undeclare()
        for s in subs:
            s.undeclare()
        session.close()
    return 0


def measure(steps: int = 3000, step_s: float = 0.1, watch_acks: bool = False, peer: bool = False) -> dict[str, float]:
    """Run the pattern once: the real-time factor (``rtf``), ``ms_per_step``, and the CPU ms per step of the
    actors, the router and the recorder, with the samples the recorder got per step."""
    import msgpack
    import zenoh

    from rov.runner import free_endpoint

    endpoint = free_endpoint()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    router = subprocess.Popen(
        [sys.executable, "-m", "rov.cli", "router", "--listen", endpoint],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    procs: list[subprocess.Popen[bytes]] = []
    try:
        assert router.stdout is not None
        for line in router.stdout:  # until it listens
            if b"listening" in line:
                break
        threading.Thread(target=router.stdout.read, daemon=True).start()
        session = _open(endpoint)
        seen = [0]

        def record(sample: zenoh.Sample) -> None:
            msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            seen[0] += 1

        sub = session.declare_subscriber(f"{PREFIX}/*", record)
        me0, kids0 = time.process_time(), _children_cpu()
        for name in ("vslam", "frigg", "njord", "verdandi"):
            procs.append(subprocess.Popen(
                [sys.executable, __file__, "--actor", name, "--connect", endpoint, "--steps", str(steps),
                 *(["--watch-acks"] if watch_acks else []), *(["--peer-links"] if peer else [])],
                cwd=ROOT, env=env, stdout=subprocess.PIPE,
            ))  # fmt: skip
        out, _ = procs[-1].communicate(timeout=600)
        for p in procs[:-1]:
            p.wait(timeout=60)
        me = time.process_time() - me0
        sub.undeclare()
        session.close()
        r = json.loads(out.decode().strip().splitlines()[-1])
        if "error" in r:
            raise RuntimeError(f"the lockstep floor did not finish: {r['error']}")
        children = _children_cpu() - kids0
        routed = _proc_cpu(router.pid)
        per_step = r["wall_s"] / r["steps"]
        return {
            "rtf": step_s / per_step,
            "ms_per_step": per_step * 1e3,
            "actors_cpu_ms_per_step": children / r["steps"] * 1e3,
            "recorder_cpu_ms_per_step": me / r["steps"] * 1e3,
            "router_cpu_ms_per_step": routed / r["steps"] * 1e3,
            "recorded_per_step": seen[0] / r["steps"],
        }
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        router.terminate()
        router.wait(timeout=30)


def _children_cpu() -> float:
    """CPU seconds of this process's reaped children."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _proc_cpu(pid: int) -> float:
    """CPU seconds of a running process so far (Linux /proc), start-up included."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--step-s", type=float, default=0.1)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--watch-acks", action="store_true", help="each peer also receives every other peer's ack")
    ap.add_argument("--peer-links", action="store_true", help="the actors as directly linked zenoh peers")
    ap.add_argument("--actor", choices=sorted(SIZES), help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.actor:
        return actor(a.actor, a.connect, a.steps, a.watch_acks, a.peer_links)
    for _ in range(a.runs):
        f = measure(a.steps, a.step_s, a.watch_acks, a.peer_links)
        print(
            f"lockstep floor (the stack's samples, no work): {f['rtf']:.1f}x at {a.step_s:g} s a step, "
            f"{f['ms_per_step']:.3f} ms per step; CPU per step: actors {f['actors_cpu_ms_per_step']:.3f} ms, "
            f"router {f['router_cpu_ms_per_step']:.3f} ms, "
            f"recorder {f['recorder_cpu_ms_per_step']:.3f} ms ({f['recorded_per_step']:.1f} samples)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
