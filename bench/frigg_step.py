"""Frigg's per-step CPU cost, replayed in process from a recorded run, and the check that an optimisation
changed no result (issue 17).

The service is built as the runner builds it (``FriggService(scenario, args, ctx)``, with a journal in a
temporary state directory) and stepped in lockstep with the recorded inputs of a real run (Njord's nav and
status, the obstacle feed, Verdandi's tether, battery, detections and clock), each validated into its model
as the runner's decoder does. What it produces is captured: every published message (its model's dump and
its msgpack encoding, as it goes on the wire), every event, every log line and every journal write (the
bytes the journal store would put on disk). ``--save`` pickles that stream; ``--check`` compares a run's
stream with a saved one, step by step, and names the first difference.

The figure is CPU microseconds per ``FriggService.step`` (process time, the step calls only: feeding the
inbox and capturing are outside; ``--repeat N`` prints the best of N replays). ``--parts`` also times the
sub-parts (Frigg.step with the supervision and the reactive layer inside it, the journal, the status)
through thin wrappers, which add a little to the total. On a machine shared with other benchmarks CPU time
per step varies by +-30 % from run to run; ``--callgrind`` (under ``valgrind --tool=callgrind
--instr-atstart=no``) counts instructions over the steps' loop instead, which does not vary: the loop with
the steps minus the loop without them (``--callgrind dry``), over the number of steps.

Baseline, named: main at a9e486d, before issue 17's changes (recorded runs of transit_demo, 2,455 steps,
and thesis_7_4_1_full_mission, 15,175 steps; 2 shared cores):

    transit_demo                 392.0 k instructions/step   155.1 us CPU/step (best of 10)
    thesis_7_4_1_full_mission    469.7 k instructions/step   201.2 us CPU/step (best of 10)

After issue 17 (branch issue-17-frigg), same harness:

    transit_demo                 323.1 k instructions/step   131.8 us CPU/step (best of 10)
    thesis_7_4_1_full_mission    395.9 k instructions/step   154.9 us CPU/step (best of 10)

The recorded runs come from ``rov run`` (its mission.mcap, and summary.json beside it for the seed); by
default bench/recorded.py records them once and keeps them in its cache.

    python bench/frigg_step.py [--run SCENARIO.yaml=LOG.mcap ...] [--save F.pkl | --check F.pkl] [--parts]
        [--repeat N] [--callgrind on|dry]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import pickle
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.codec import encode  # noqa: E402
from common.lockstep import Inbox  # noqa: E402
from common.messages import Clock, Message  # noqa: E402
from common.scenario import load_scenario  # noqa: E402
from common.service import Outbox, StepInputs  # noqa: E402
from rov.recorder import read_log  # noqa: E402
from services.frigg_autonomy.__main__ import FriggService  # noqa: E402

#: the sub-parts ``--parts`` times (the indented ones are inside Frigg.step)
PARTS = ("Frigg.step", "  Supervisor.step", "  ReactiveLayer.update", "FriggService._journal", "FriggService._status")
#: the runs replayed by default: their logs are bench/recorded.py's (each recorded once, then cached)
DEFAULT_SCENARIOS = ("transit_demo", "thesis_7_4_1_full_mission")


def default_runs() -> list[str]:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from recorded import recorded_log

    return [f"{ROOT}/scenarios/{name}.yaml={recorded_log(name)}" for name in DEFAULT_SCENARIOS]


class Capture(logging.Handler):
    """The fake runner's side: events, log lines and journal writes, in the order they happen."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.items: list[tuple[str, Any]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.items.append(("log", (record.levelname, record.getMessage())))


class FakeContext:
    """:class:`common.service.Context` recording what the service asks of the runner."""

    def __init__(self, cap: Capture) -> None:
        self.vehicle = "minerva"
        self.log = logging.getLogger("frigg-bench")
        self.log.setLevel(logging.INFO)
        self.log.propagate = False
        self.log.handlers = [cap]
        self._cap = cap

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        self._cap.items.append(("event", repr((kind, message, t_s, step, data))))

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        return []


def load_inputs(log: str) -> tuple[dict[int, list[tuple[str, Message]]], list[Clock]]:
    """The recorded inputs Frigg reads, validated into their models, by the step they are stamped with."""
    inputs = {i.name: i for i in FriggService.all_inputs()}
    by_topic = {"/".join(i.key("minerva").split("/")[-2:]): i for i in inputs.values()}
    by_step: dict[int, list[tuple[str, Message]]] = defaultdict(list)
    clocks: list[Clock] = []
    for topic, _t, data in read_log(log):
        tail = "/".join(topic.split("/")[-2:])
        i = by_topic.get(tail)
        if i is None:
            continue
        msg = i.model.model_validate(data)
        if isinstance(msg, Clock):
            if not msg.final:
                clocks.append(msg)
            continue
        by_step[msg.step].append((i.name, msg))  # type: ignore[attr-defined]
    return by_step, clocks


def replay(
    scenario: str,
    log: str,
    parts: bool = False,
    loaded: tuple[dict[int, list[tuple[str, Message]]], list[Clock]] | None = None,
    callgrind: str = "",
) -> tuple[list[list[Any]], dict[str, float], int]:
    """Step a fresh FriggService through the recorded run (``loaded``: its :func:`load_inputs`, read once
    for several replays): the captured outputs per step, CPU seconds (``step`` and, with ``parts``, the
    sub-parts) and the number of steps. ``callgrind`` "on" (under valgrind --tool=callgrind
    --instr-atstart=no): instructions are counted over the steps' loop only, nothing captured; "dry": the
    same loop without the steps (its cost, to subtract)."""
    by_step, clocks = loaded if loaded is not None else load_inputs(log)
    summary = Path(log).with_name("summary.json")
    seed = json.loads(summary.read_text())["seed"] if summary.exists() else None
    sc = load_scenario(scenario, seed=seed)
    cap = Capture()
    ctx = FakeContext(cap)
    with tempfile.TemporaryDirectory() as state:
        svc = FriggService(sc, argparse.Namespace(state_dir=state, run_id=None), ctx)
        assert svc.store is not None
        svc.store.close()  # one synchronous store: its writes are captured in order, not by a thread
        from services.frigg_autonomy.journal import JournalStore

        svc.store = JournalStore(state, background=False)
        svc.store._write = lambda data: cap.items.append(("journal", data))  # type: ignore[method-assign]
        cpu: dict[str, float] = defaultdict(float)
        if parts:
            _time_parts(svc, cpu)
        inputs = {i.name: i for i in FriggService.all_inputs()}
        inbox = Inbox()
        sent: list[Message] = []
        out = Outbox(sent.append)
        stream: list[list[Any]] = []
        fed = -1
        if callgrind:
            subprocess.run(["callgrind_control", "-i", "on", str(os.getpid())], check=True, capture_output=True)
        for clock in clocks:
            k = clock.step
            for s in range(fed + 1, k + 1):
                for name, msg in by_step.get(s, ()):
                    inbox.put(name, s, msg)
                    if inputs[name].mail:
                        svc.on_mail(name, msg)
            fed = k
            inbox.put("clock", k, clock)
            cap.items, sent[:], out.published = [], [], []
            x = StepInputs(k, clock, inbox, inputs)
            if callgrind:
                if callgrind == "on":
                    svc.step(x, out)
                continue
            t0 = time.process_time()
            svc.step(x, out)
            cpu["step"] += time.process_time() - t0
            msgs = [(type(m).__name__, repr(m.model_dump()), encode(m)) for m in sent]
            stream.append([k, msgs, list(out.published), cap.items])
        if callgrind:
            subprocess.run(["callgrind_control", "-i", "off", str(os.getpid())], check=True, capture_output=True)
            cpu["step"] = 1.0
        return stream, dict(cpu), len(clocks)


def _time_parts(svc: FriggService, cpu: dict[str, float]) -> None:
    """Wrap the sub-parts of the step in CPU timers (instance attributes: the classes stay untouched)."""

    def timed(name: str, f: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*a: Any, **kw: Any) -> Any:
            t0 = time.process_time()
            try:
                return f(*a, **kw)
            finally:
                cpu[name] += time.process_time() - t0

        return wrapper

    svc.frigg.step = timed(PARTS[0], svc.frigg.step)  # type: ignore[method-assign]
    svc.sup.step = timed(PARTS[1], svc.sup.step)  # type: ignore[method-assign]
    svc.frigg.reactive.update = timed(PARTS[2], svc.frigg.reactive.update)  # type: ignore[union-attr]
    svc._journal = timed(PARTS[3], svc._journal)  # type: ignore[method-assign]
    svc._status = timed(PARTS[4], svc._status)  # type: ignore[method-assign]


def first_difference(a: list[list[Any]], b: list[list[Any]]) -> str:
    """'' when the streams are equal, else where they first differ."""
    for sa, sb in zip(a, b, strict=False):
        if sa != sb:
            for what, x, y in zip(("step", "messages", "published", "events/logs/journal"), sa, sb, strict=True):
                if x != y:
                    return f"step {sa[0]}: {what} differ:\n  saved: {y!r}\n  now:   {x!r}"[:4000]
    if len(a) != len(b):
        return f"{len(a)} steps now, {len(b)} saved"
    return ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", action="append", help="SCENARIO.yaml=LOG.mcap (default: transit_demo, 7.4.1)")
    ap.add_argument("--save", help="pickle the captured output stream here")
    ap.add_argument("--check", help="compare the captured output stream with this pickle")
    ap.add_argument("--parts", action="store_true", help="also time the sub-parts of the step")
    ap.add_argument(
        "--callgrind",
        choices=("on", "dry"),
        help="under valgrind --tool=callgrind --instr-atstart=no: count the steps' loop only (dry: without them)",
    )
    ap.add_argument("--repeat", type=int, default=1, help="replays per run (the best CPU figure is printed)")
    a = ap.parse_args()
    runs = a.run or default_runs()
    saved: dict[str, list[list[Any]]] = {}
    if a.check:
        with open(a.check, "rb") as f:
            saved = pickle.load(f)
    result: dict[str, list[list[Any]]] = {}
    ok = True
    for spec in runs:
        scenario, log = spec.split("=", 1)
        name = Path(scenario).stem
        best: dict[str, float] | None = None
        loaded = load_inputs(log)
        for _ in range(a.repeat):
            stream, cpu, n = replay(scenario, log, a.parts, loaded, a.callgrind or "")
            if best is None or cpu["step"] < best["step"]:
                best = cpu
        assert best is not None
        result[name] = stream
        print(f"{name}: {n} steps, {best['step'] / n * 1e6:.1f} us CPU per step")
        for part in PARTS:
            if part in best:
                print(f"  {part:<22} {best[part] / n * 1e6:8.1f} us")
        if a.check:
            if name not in saved:
                print(f"  {name}: not in {a.check}")
                ok = False
                continue
            diff = first_difference(stream, saved[name])
            if diff:
                print(f"  DIFFERENT from {a.check}: {diff}")
                ok = False
            else:
                items = sum(len(s[1]) + len(s[3]) for s in stream)
                print(f"  identical to {a.check}: {len(stream)} steps, {items} messages/events/logs/journal writes")
    if a.save:
        with open(a.save, "wb") as f:
            pickle.dump(result, f)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
