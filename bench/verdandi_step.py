"""Verdandi's per-step CPU cost, and a bit-for-bit replay check against a baseline commit.

The service class itself (``services.verdandi_sim.__main__.Verdandi``) is driven in process, the way the
runner drives it in lockstep: ``publish_step`` then ``advance`` under a recorded thruster command stream
(a recorded run's ``njord/thrusters``, restamped to the step; a seeded synthetic stream without a log).
The same loop runs with the Verdandi package as it is at ``--base`` (extracted from git into a temporary
package, its imports rewritten), so the baseline figure is measured in the same run, and every output of
the two runs is compared exactly: the encoded bytes of each published message, the acks' topic lists,
the state after each step (pickled: bit-exact floats), the events and log records, the run's end reason
and the final state of every random generator.

Scenarios: transit_demo, thesis_7_4_1_full_mission (obstacles, dock, low battery), paper_III_B (obstacles)
and ``stress``: paper_III_B with a Gauss-Markov current, a seabed slope close under the path, an obstacle
and the seabed in the way (contacts), a short tether (taut, tension alarm), a target (detections), sensor
dropouts, a gyro faster than the step, every sim event, and a command gap that trips the ESC watchdog.

    python bench/verdandi_step.py [--steps N] [--repeat R] [--base COMMIT] [--log mission.mcap] [--parts]
"""

from __future__ import annotations

import argparse
import importlib
import io
import logging
import math
import pickle
import random
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.codec import encode  # noqa: E402
from common.messages import Clock, ThrusterCommand  # noqa: E402
from common.scenario import Scenario, load_scenario  # noqa: E402
from common.service import Outbox  # noqa: E402

#: main before issue 17's Verdandi work: the baseline the figures compare with
BASE = "a9e486d"
PACKAGE = "services.verdandi_sim"
SCENARIOS = ("transit_demo", "thesis_7_4_1_full_mission", "paper_III_B_obstacle_avoidance", "stress")


def baseline_package(commit: str, where: Path) -> str:
    """Extract ``services/verdandi_sim`` at ``commit`` as a top-level package; its name."""
    name = f"verdandi_base_{commit[:10]}"
    raw = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "services/verdandi_sim"],
                         check=True, capture_output=True).stdout  # fmt: skip
    dest = where / name
    with tarfile.open(fileobj=io.BytesIO(raw)) as tar:
        for m in tar.getmembers():
            if m.isfile() and m.name.endswith(".py"):
                text = tar.extractfile(m).read().decode()  # type: ignore[union-attr]
                out = dest / Path(m.name).name
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_text(text.replace(PACKAGE, name))
    sys.path.insert(0, str(where))
    return name


def stress_scenario() -> Scenario:
    """paper_III_B with every per-step path of the simulator live (see the module docstring)."""
    d = load_scenario(ROOT / "scenarios" / "paper_III_B_obstacle_avoidance.yaml").model_dump(mode="json")
    w = d["world"]
    gm = {"sigma_mps": 0.05, "time_constant_s": 60}
    w["current"] = {"north": 0.12, "east": -0.05, "down": 0.01, "gauss_markov": gm}
    w["seabed_depth"] = 11.3
    w["seabed_slope"] = {"north": 0.02, "east": -0.01}
    w["target"] = {"north": 7036905.0, "east": 570124.0, "depth": 15.0}
    w["obstacles"].append({"id": 9, "north": 7036896.0, "east": 570126.5, "depth": 12.0, "diameter": 2.0})
    d["tether"] = {"length_m": 11.0, "alarm_threshold_n": 300.0}
    d["sensors"] = {"dropout": {"usbl": 0.2, "dvl": 0.1}, "rate_hz": {"gyro": 20.0}}
    ev: list[dict[str, Any]] = [
        {"at_s": 20, "event": "thruster_failure", "thruster": 2, "duration_s": 10},
        {"at_s": 30, "event": "sensor_nan", "sensor": "dvl", "duration_s": 5},
        {"at_s": 40, "event": "freeze_sensor", "sensor": "compass", "duration_s": 5},
        {"at_s": 50, "event": "sensor_jump", "sensor": "usbl", "offset": 2.0, "duration_s": 5},
        {"at_s": 55, "event": "sensor_jump", "sensor": "compass", "offset": 3.0, "duration_s": 5},
        {"at_s": 60, "event": "sensor_dropout", "sensor": "depth", "duration_s": 5},
        {"at_s": 70, "event": "cable_snag", "duration_s": 10},
        {"at_s": 100, "event": "current_change", "current": {"north": -0.1, "east": 0.08}},
        {"at_s": 120, "event": "new_obstacle",
         "obstacle": {"id": 10, "north": 7036900.0, "east": 570125.0, "depth": 14.0, "diameter": 3.0}},
        {"at_s": 150, "event": "low_battery"},
        {"at_s": 160, "event": "goal_change", "end": {"north": 7036900.0, "east": 570110.0, "depth": 3.0}},
        {"at_s": 170, "event": "thruster_failure", "thruster": 4},
        {"at_s": 250, "event": "low_battery", "soc": 0.0},
    ]  # fmt: skip
    d["events"] = ev
    d["name"] = "stress"
    return Scenario.model_validate(d)


def scenario(name: str) -> Scenario:
    return stress_scenario() if name == "stress" else load_scenario(ROOT / "scenarios" / f"{name}.yaml")


def rpm_stream(log: Path | None, n_channels: int, steps: int) -> list[list[float] | None]:
    """One command (rpm per channel) per step: the log's, cycled; a seeded smooth stream without one."""
    cmds: list[list[float]] = []
    if log is not None and log.exists():
        from rov.recorder import read_log

        for _topic, _t, d in read_log(log, {"njord/thrusters"}):
            if len(d["rpm"]) == n_channels:
                cmds.append(list(ThrusterCommand.model_validate(d).rpm))
    if not cmds:
        rng = random.Random("verdandi-step-bench")
        phase = [rng.uniform(0.0, 6.3) for _ in range(n_channels)]
        cmds = [[900.0 * math.sin(0.01 * k + ph) + rng.gauss(0.0, 30.0) for ph in phase] for k in range(2500)]
    return [cmds[k % len(cmds)] for k in range(steps)]


class Ctx:
    """The runner's context, keeping the events instead of publishing them."""

    vehicle = "minerva"

    def __init__(self) -> None:
        self.log = logging.getLogger("bench.verdandi_step")
        self.log.disabled = True
        self.events: list[tuple[Any, ...]] = []

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        self.events.append((kind, message, t_s, step, data))

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        return []


class Inputs:
    """Step k's inputs as the service sees them in lockstep."""

    def __init__(self, k: int, clock: Clock, cmd: ThrusterCommand | None) -> None:
        self.k, self.clock, self.cmd = k, clock, cmd

    def get(self, name: str) -> Any | None:
        return self.cmd if name == "thrusters" else None


def make_inputs(sc: Scenario, rpm: list[list[float] | None]) -> list[Inputs]:
    dt = sc.sim.step_s
    out = []
    for k, r in enumerate(rpm):
        t = round(k * dt, 9)
        cmd = None if r is None else ThrusterCommand(step=k, t_s=t, rpm=r)
        out.append(Inputs(k, Clock(step=k, t_s=t, dt_s=dt, lockstep=True), cmd))
    return out


def run(pkg: str, sc: Scenario, inputs: list[Inputs], record: bool) -> tuple[float, list[bytes], dict[str, float]]:
    """Drive package ``pkg``'s Verdandi over ``inputs``: (CPU s, per-step records, CPU s per part)."""
    main = importlib.import_module(f"{pkg}.__main__")
    ctx = Ctx()
    svc = main.Verdandi(sc, argparse.Namespace(realtime=None), ctx)
    sent: list[Any] = []
    records: list[bytes] = []
    t0 = time.process_time()
    for x in inputs:
        out = Outbox(sent.append)
        svc.publish_step(out)
        reason = svc.advance(x)
        if record:
            records.append(pickle.dumps(([type(m).__name__ for m in sent], [encode(m) for m in sent], out.published,
                                         tuple(svc.sim.state), svc.rpm, reason, ctx.events)))  # fmt: skip
            ctx.events = []
        sent.clear()
        if reason:
            break
    cpu = time.process_time() - t0
    if record:
        sim = svc.sim
        gens = [ch.rng.getstate() for ch in sim.sensors.channels.values()]
        gens += [g.rng.getstate() for g in (sim.sonar, sim.camera, sim.current, sim.tether)]
        battery = tuple(vars(sim.battery).items())
        records.append(pickle.dumps((gens, battery, sim.contacts_active, sim.failed, sim.obstacles)))
    return cpu, records, {}


def run_parts(pkg: str, sc: Scenario, inputs: list[Inputs]) -> dict[str, float]:
    """CPU s per part, from timers wrapped round the parts (indicative: the wrappers cost a little)."""
    main = importlib.import_module(f"{pkg}.__main__")
    simmod = importlib.import_module(f"{pkg}.sim")
    parts: dict[str, float] = {}
    clock = time.process_time

    def timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*a: Any, **k: Any) -> Any:
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                parts[name] = parts.get(name, 0.0) + clock() - t0

        return wrapper

    saved = {n: getattr(simmod, n) for n in ("step", "resolve_contacts")}
    try:
        for n, f in saved.items():
            setattr(simmod, n, timed(n, f))
        svc = main.Verdandi(sc, argparse.Namespace(realtime=None), Ctx())
        sim = svc.sim
        sim.advance = timed("sim.advance", sim.advance)
        sim.outputs = timed("sim.outputs", sim.outputs)
        sim.sensors.measure = timed("sensors.measure", sim.sensors.measure)
        svc.advance = timed("Verdandi.advance", svc.advance)
        svc.publish_step = timed("Verdandi.publish_step", svc.publish_step)
        for x in inputs:
            out = Outbox(lambda m: None)
            svc.publish_step(out)
            if svc.advance(x):
                break
    finally:
        for n, f in saved.items():
            setattr(simmod, n, f)
    return parts


def first_difference(a: list[bytes], b: list[bytes]) -> str:
    for k, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"step {k}: {pickle.loads(x)!r:.600}\n    vs {pickle.loads(y)!r:.600}"
    return f"lengths {len(a)} vs {len(b)}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per variant (the best is reported)")
    ap.add_argument("--base", default=BASE, help="the baseline commit")
    ap.add_argument(
        "--log",
        type=Path,
        help="a recorded run (MCAP) whose thruster commands to replay (default: "
        "bench/recorded.py's transit_demo, made once)",
    )
    ap.add_argument("--scenario", action="append", choices=SCENARIOS, help="default: all")
    ap.add_argument("--parts", action="store_true", help="also time dynamics, contacts, sensors, outputs, publish")
    a = ap.parse_args()
    if a.log is None:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from recorded import recorded_log

        a.log = recorded_log("transit_demo")
    with tempfile.TemporaryDirectory() as tmp:
        base = baseline_package(a.base, Path(tmp))
        ok = True
        for name in a.scenario or SCENARIOS:
            sc = scenario(name)
            rpm: list[list[float] | None] = list(rpm_stream(a.log, 5, a.steps))
            if name == "stress" and a.steps > 1030:  # a command gap of 3 s: the ESC watchdog trips and the brake runs
                rpm[1000:1030] = [None] * 30
            inputs = make_inputs(sc, rpm)
            _, ref, _ = run(base, sc, inputs, record=True)
            _, new, _ = run(PACKAGE, sc, inputs, record=True)
            same = ref == new
            ok &= same
            n = len(ref) - 1
            cpu: dict[str, float] = {base: math.inf, PACKAGE: math.inf}
            for _ in range(a.repeat):
                for pkg in (base, PACKAGE):
                    cpu[pkg] = min(cpu[pkg], run(pkg, sc, inputs, record=False)[0])
            b_us, n_us = cpu[base] / n * 1e6, cpu[PACKAGE] / n * 1e6
            verdict = "identical" if same else "DIFFERENT: " + first_difference(ref, new)
            print(f"{name:32s} {n:5d} steps  baseline {b_us:7.1f} us/step  now {n_us:7.1f} us/step  "
                  f"x{b_us / n_us:4.2f}  outputs {verdict}")  # fmt: skip
            if a.parts:  # the best of ``repeat`` runs per part, interleaved like the totals
                best: dict[str, dict[str, float]] = {base: {}, PACKAGE: {}}
                for _ in range(a.repeat):
                    for pkg in (base, PACKAGE):
                        for k, v in run_parts(pkg, sc, inputs).items():
                            best[pkg][k] = min(best[pkg].get(k, math.inf), v)
                for pkg, label in ((base, "baseline"), (PACKAGE, "now")):
                    parts = best[pkg]
                    print(f"    {label:9s}" + "  ".join(f"{k} {v / n * 1e6:.1f}" for k, v in sorted(parts.items())))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
