"""Njord's per-step domain computation (observer, guidance, PID, allocation, sensor health) replayed in one
process on recorded and synthetic sensor/setpoint streams: CPU time per step, per part, and a bit-for-bit
check of every output against a baseline commit run in the same invocation.

Streams (built once, cached in ``--streams``, so every run feeds the same inputs):

* ``transit_log``: a recorded run's sensors and setpoints (``--log``, a transit_demo mission.mcap).
* ``full_mission``: thesis_7_4_1_full_mission in closed loop with Verdandi's simulator, setpoint changes,
  a setpoint gap (timeout), mode switches (station keeping, waypoint, manual), sensor faults (depth frozen,
  USBL jump long enough to re-sync, NaN and out-of-range samples, DVL without lock), a repeated and a
  skipped step.
* ``bluerov2``: the same kind of stream for the bluerov2_heavy vehicle (other thruster layout).

The baseline is another commit's domain code (``git archive`` into a temporary directory), run as a
subprocess of this same script, so harness and inputs are the same; its outputs must equal the current
code's exactly (floats compared by their bits).

    python bench/njord_step.py [--baseline a9e486d] [--rounds 3] [--repeat 2] [--no-baseline]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import pickle
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(os.environ.get("NJORD_BENCH_ROOT") or Path(__file__).resolve().parent.parent)
sys.path.insert(0, str(ROOT))

from common.messages import ManualCommand, NjordModeRequest, Sensors, Setpoint  # noqa: E402
from common.scenario import Scenario, load_scenario  # noqa: E402
from common.vehicle import load_vehicle  # noqa: E402
from services.njord_control.control import Controller  # noqa: E402
from services.njord_control.observer import ObserverNoise  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
#: The commit before issue 17's Njord work (main at the branch point).
BASELINE = "a9e486d"
STREAMS = Path(tempfile.gettempdir()) / "njord_bench_streams.pkl"

#: One step of a stream: sensors, the setpoint in force, and the mode requests / joystick commands before it.
Step = tuple[Sensors, Setpoint | None, list[tuple[str, Any]]]


@dataclasses.dataclass
class Stream:
    scenario: str  # path relative to the repo
    vehicle: str | None  # None: the scenario's
    steps: list[Step]


def _controller(stream: Stream) -> Controller:
    """Njord's controller as services/njord_control/__main__.py builds it."""
    sc = load_scenario(ROOT / stream.scenario)
    v = load_vehicle(stream.vehicle or sc.vehicle.model)
    nb = v.net_buoyancy_n if sc.vehicle.net_buoyancy_n is None else sc.vehicle.net_buoyancy_n
    return Controller(v, nb, sc.sim.step_s, noise=ObserverNoise.from_sensor_noise(sc.sensors.noise),
                      vessel=sc.vessel_at(), setpoint_timeout_s=sc.faults.setpoint_timeout_s)  # fmt: skip


# ---------------------------------------------------------------------- streams


def _log_stream(path: Path) -> Stream:
    from rov.recorder import read_log

    sens: list[Sensors] = []
    sps: list[Setpoint] = []
    for topic, _t, d in read_log(path):
        if topic.endswith("/verdandi/sensors"):
            sens.append(Sensors.model_validate(d))
        elif topic.endswith("/frigg/setpoint"):
            sps.append(Setpoint.model_validate(d))
    by_step = {sp.step: sp for sp in sps}
    steps: list[Step] = []
    cur: Setpoint | None = None
    for s in sens:  # the setpoint input has offset -1: step k sees Frigg's setpoint of step k - 1
        cur = by_step.get(s.step - 1, cur)
        steps.append((s, cur, []))
    return Stream("scenarios/transit_demo.yaml", None, steps)


def _faulty(sc: Scenario) -> Callable[[Sensors], Sensors]:
    """Sensor faults by time: every branch of the observer's rejection and health logic."""
    frozen: dict[str, Any] = {}

    def f(s: Sensors) -> Sensors:
        t = s.t_s
        upd: dict[str, Any] = {}
        if 40.0 <= t < 52.0:  # depth frozen: fresh stamps, the old value
            frozen.setdefault("depth", s.depth.value)
            upd["depth"] = s.depth.model_copy(update={"value": frozen["depth"]})
        if 70.0 <= t < 115.0:  # USBL offset: gated, jumped, dropped, re-synchronised after RESYNC_S
            upd["north"] = s.north.model_copy(update={"value": s.north.value + 8.0})
        if 130.0 <= t < 131.0:
            upd["heading"] = s.heading.model_copy(update={"value": math.nan})
        if 140.0 <= t < 141.0:
            upd["altitude"] = s.altitude.model_copy(update={"value": -3.0})
        if 150.0 <= t < 158.0:
            upd["surge"] = s.surge.model_copy(update={"valid": False})
        if 160.0 <= t < 160.5:
            upd["yaw_rate"] = s.yaw_rate.model_copy(update={"value": 50.0})
        return s.model_copy(update=upd) if upd else s

    return f


def _synthetic(scenario: str, vehicle: str | None, seconds: float) -> Stream:
    """Closed loop with Verdandi's simulator: setpoints, a gap, mode switches and sensor faults."""
    from services.verdandi_sim.sim import Simulator

    stream = Stream(scenario, vehicle, [])
    sc = load_scenario(ROOT / scenario)
    v = load_vehicle(vehicle or sc.vehicle.model)
    sim = Simulator(sc, v)
    ctl = _controller(stream)
    dt = sc.sim.step_s
    n0, e0 = sc.vehicle.start.north, sc.vehicle.start.east
    d0 = sc.vehicle.start.depth
    targets = [(n0 + 15, e0 + 5, d0 + 3, 0.3), (n0 + 5, e0 + 20, d0 - 2, 2.0), (n0 - 10, e0 + 5, d0 + 1, -2.5),
               (n0, e0, d0, 3.1)]  # fmt: skip
    faults = _faulty(sc)
    wps = [[n0 + 3, e0 + 3, d0 + 1], [n0 + 3.5, e0 + 3, d0 + 1]]
    pending: dict[int, list[tuple[str, Any]]] = {
        round(175 / dt): [("mode", NjordModeRequest(mode="station_keeping"))],
        round(185 / dt): [("mode", NjordModeRequest(mode="waypoint", waypoints=wps, speed=0.4))],
        round(230 / dt): [("mode", NjordModeRequest(mode="manual"))],
        round(231 / dt): [("manual", ManualCommand(surge=0.4, sway=-0.2, heave=0.1, yaw_rate=0.1))],
        round(236 / dt): [("manual", ManualCommand(surge=-2.0, yaw_rate=-1.0))],
        round(245 / dt): [("mode", NjordModeRequest(mode="autonomy"))],
    }
    last_sens: Sensors | None = None
    rpm: tuple[float, ...] = ()
    for k in range(round(seconds / dt)):
        t = round(k * dt, 9)
        sens = faults(sim.outputs().sensors)
        if 60.0 <= t < 62.0 or 250.0 <= t < 250.5:  # Frigg silent: the setpoint ages, then times out
            sp = stream.steps[-1][1] if stream.steps else None
        else:
            tg = targets[int(t // 45) % len(targets)]
            sp = Setpoint(step=k, t_s=t, action="Transit", north=tg[0], east=tg[1], depth=tg[2], heading=tg[3],
                          surge=0.3 if int(t // 45) % 2 else 0.0, heave=0.2 if int(t // 90) % 2 else 0.0)  # fmt: skip
        acts = pending.get(k, [])
        if k == round(120 / dt) and last_sens is not None:  # the same sensors again (elapsed 0)
            stream.steps.append((last_sens, sp, []))
            ctl.step(last_sens, sp)
        if k == round(121 / dt):  # a skipped step (elapsed 2 dt)
            sim.advance(rpm)
            continue
        _apply(ctl, acts, sens.t_s)
        out = ctl.step(sens, sp)
        stream.steps.append((sens, sp, acts))
        last_sens, rpm = sens, tuple(out.rpm)
        sim.advance(rpm)
    return stream


def _apply(ctl: Any, acts: list[Any], t_s: float) -> None:
    """The operator's actions of one step (mode requests, manual commands), as Njord's service applies them."""
    for kind, a in acts:
        if kind == "mode":
            ctl.request_mode(a)
        else:
            ctl.set_manual(a, t_s)


def build_streams(log: Path, path: Path) -> dict[str, Stream]:
    if path.exists():
        with path.open("rb") as f:  # plain tuples: the script runs as __main__ and as a module
            return {name: Stream(*t) for name, t in pickle.load(f).items()}
    streams = {}
    if log.exists():
        streams["transit_log"] = _log_stream(log)
    streams["full_mission"] = _synthetic("scenarios/thesis_7_4_1_full_mission.yaml", None, 280.0)
    streams["bluerov2"] = _synthetic("scenarios/transit_demo.yaml", "bluerov2_heavy", 280.0)
    with path.open("wb") as f:
        pickle.dump({name: (s.scenario, s.vehicle, s.steps) for name, s in streams.items()}, f)
    return streams


# ---------------------------------------------------------------------- replay


def _bits(o: Any) -> Any:
    """Every output as comparable primitives, floats (and arrays) by their bits."""
    import numpy as np

    if isinstance(o, float):
        return struct.pack("<d", o)
    if isinstance(o, np.ndarray):
        return (o.dtype.str, o.shape, o.tobytes())
    if isinstance(o, np.generic):
        return _bits(o.item())
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return (type(o).__name__, tuple(_bits(getattr(o, f.name)) for f in dataclasses.fields(o)))
    if isinstance(o, dict):
        return tuple((k, _bits(v)) for k, v in o.items())
    if isinstance(o, (list, tuple)):
        return tuple(_bits(x) for x in o)
    return o


def replay(stream: Stream, record: bool) -> tuple[float, list[Any]]:
    """Feed the stream to a fresh controller: (CPU seconds in the loop, per-step outputs if ``record``)."""
    ctl = _controller(stream)
    rec: list[Any] = []
    clock = time.process_time
    total = 0.0
    for sens, sp, acts in stream.steps:
        t0 = clock()
        _apply(ctl, acts, sens.t_s)
        out = ctl.step(sens, sp)
        total += clock() - t0
        if record:
            ob, m = ctl.observer, ctl.model
            rec.append(_bits((out, ob.x, ob.p, ob.t, dict(ob.rejected), ob.altitude, ctl.pid.integral,
                              (m.x, m.v, m.a, m.aligning, m.h_target, m.last_sp) if m is not None else None,
                              ctl.mode, ctl.hold, ctl.waypoints, ctl.last_tau)))  # fmt: skip
    return total, rec


def parts(stream: Stream) -> dict[str, float]:
    """CPU seconds per part over one replay (each part's calls wrapped in a clock)."""
    ctl = _controller(stream)
    acc = dict.fromkeys(("observer", "guidance", "pid", "allocation"), 0.0)
    clock = time.process_time

    def timed(obj: Any, name: str, part: str) -> None:
        fn = getattr(obj, name)

        def w(*a: Any, **k: Any) -> Any:
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                acc[part] += clock() - t0

        setattr(obj, name, w)

    def wrap() -> None:
        timed(ctl.observer, "update", "observer")
        timed(ctl.pid, "force", "pid")
        timed(ctl.pid, "integrate", "pid")

    timed(ctl.alloc, "allocate", "allocation")
    wrap()
    wrapped_model = None
    for sens, sp, acts in stream.steps:
        for kind, a in acts:
            if kind == "mode":
                ctl.request_mode(a)
            else:
                ctl.set_manual(a, sens.t_s)
        if ctl.model is not None and ctl.model is not wrapped_model:
            timed(ctl.model, "step", "guidance")
            timed(ctl.model, "step_velocity", "guidance")
            wrapped_model = ctl.model
        ctl.step(sens, sp)
    return acc


def worker(streams: dict[str, Stream], repeat: int, out: Path, record: bool) -> None:
    """Time (and with ``record`` record) every stream with the code under ROOT; results pickled to ``out``."""
    import services

    assert Path(services.__file__).resolve().is_relative_to(ROOT.resolve()), services.__file__
    res: dict[str, Any] = {}
    for name, st in streams.items():
        rec = replay(st, record=True)[1] if record else None
        cpu = min(replay(st, record=False)[0] for _ in range(repeat))
        runs = [parts(st) for _ in range(repeat)]
        part = {p: min(r[p] for r in runs) for p in runs[0]}
        res[name] = {"steps": len(st.steps), "cpu": cpu, "parts": part, "rec": rec}
    with out.open("wb") as f:
        pickle.dump(res, f)


def _merge(a: dict[str, Any] | None, b: dict[str, Any]) -> dict[str, Any]:
    """The fastest of two rounds' figures, per stream and part; the records of the round that has them."""
    if a is None:
        return b
    for name, r in b.items():
        m = a[name]
        m["cpu"] = min(m["cpu"], r["cpu"])
        m["parts"] = {p: min(m["parts"][p], r["parts"][p]) for p in m["parts"]}
        m["rec"] = m["rec"] if m["rec"] is not None else r["rec"]
    return a


def _run_worker(root: Path | None, streams: Path, repeat: int, record: bool) -> dict[str, Any]:
    with tempfile.NamedTemporaryFile(suffix=".pkl", delete=False) as tf:
        out = Path(tf.name)
    env = dict(os.environ)
    if root is not None:
        env["NJORD_BENCH_ROOT"] = str(root)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(out), "--streams", str(streams),
           "--repeat", str(repeat)] + (["--record"] if record else [])  # fmt: skip
    subprocess.run(cmd, check=True, env=env, cwd=str(root or REPO))
    with out.open("rb") as f:
        res = pickle.load(f)
    out.unlink()
    return res


def _first_diff(a: list[Any], b: list[Any]) -> int:
    return next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), min(len(a), len(b)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default=BASELINE, help="commit whose domain code is the baseline")
    ap.add_argument("--no-baseline", action="store_true", help="time the current code only")
    ap.add_argument("--repeat", type=int, default=2, help="replays per stream and round, the fastest counts")
    ap.add_argument("--rounds", type=int, default=3, help="rounds, current and baseline alternating")
    ap.add_argument("--log", type=Path, help="a transit_demo mission.mcap (default: bench/recorded.py's, made once)")
    ap.add_argument("--streams", type=Path, default=STREAMS, help="stream cache (built when missing)")
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--record", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    log = a.log
    if log is None and not a.streams.exists():
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from recorded import recorded_log

        log = recorded_log("transit_demo")
    streams = build_streams(log or Path("/nonexistent"), a.streams)
    if a.worker:
        worker(streams, a.repeat, a.worker, a.record)
        return 0
    cur: dict[str, Any] | None = None
    base: dict[str, Any] | None = None
    with tempfile.TemporaryDirectory() as tmp:
        if not a.no_baseline:
            arch = subprocess.run(["git", "-C", str(REPO), "archive", a.baseline], check=True, capture_output=True)
            subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        for k in range(max(1, a.rounds)):  # alternating, so a busy machine slows both alike
            cur = _merge(cur, _run_worker(None, a.streams, a.repeat, record=k == 0))
            if not a.no_baseline:
                base = _merge(base, _run_worker(Path(tmp), a.streams, a.repeat, record=k == 0))
    assert cur is not None
    ok = True
    for name, r in cur.items():
        us = 1e6 * r["cpu"] / r["steps"]
        line = f"{name:13s} {r['steps']:5d} steps  current {us:7.1f} us/step"
        if base is not None:
            b = base[name]
            bus = 1e6 * b["cpu"] / b["steps"]
            same = b["rec"] == r["rec"]
            ok &= same
            diff = "" if same else f" first diff at step {_first_diff(b['rec'], r['rec'])}"
            line += (
                f"  baseline {bus:7.1f} us/step  x{bus / us:4.2f}  outputs {'identical' if same else 'DIFFER'}{diff}"
            )
        print(line)
        for p, s in r["parts"].items():
            pl = f"    {p:10s} current {1e6 * s / r['steps']:7.1f}"
            if base is not None:
                pl += f"  baseline {1e6 * base[name]['parts'][p] / r['steps']:7.1f}"
            print(pl + " us/step")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
