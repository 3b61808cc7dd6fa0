"""Frigg's mission journal (issue 13, "Frigg restarts"): the round trip, the atomic write, refused journals,
and a restarted Frigg that goes on with the mission without repeating what it had finished. Pure (no zenoh):
the service class is driven step by step through its contract, with a perfect vehicle."""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path
from typing import Any

import pytest

from common.lockstep import Inbox
from common.messages import BatteryState, Clock, NavEstimate, ObstacleReport, Setpoint
from common.scenario import load_scenario
from common.service import Outbox, StepInputs
from services.frigg_autonomy import journal as jn
from services.frigg_autonomy.__main__ import FriggService
from services.frigg_autonomy.journal import (
    JOURNAL_FILE,
    JournalIdentity,
    JournalRefused,
    JournalStore,
    MissionJournal,
    progress_of,
    restore,
    snapshot,
)
from services.frigg_autonomy.mission import Inputs
from services.frigg_autonomy.reactive import CableTension, ReactiveLayer, control_execution
from services.frigg_autonomy.supervisor import Frigg, Supervisor
from tests.conftest import ROOT

#: mapping (4 setpoints), then sampling round a known obstacle, then home; its low-battery event is Verdandi's
SC = load_scenario(ROOT / "scenarios" / "_frigg_smoke.yaml").model_copy(update={"events": []})
ID = JournalIdentity(scenario=SC.name, seed=SC.seed, run_id="run-1")
START = (SC.vehicle.start.north, SC.vehicle.start.east, SC.vehicle.start.depth)
BATTERY = BatteryState(step=0, t_s=0, soc=0.9, low=False, low_threshold=0.2, power_w=0.0)


def nav(p, k: int = 0) -> NavEstimate:
    return NavEstimate(step=k, t_s=k * 0.1, north=p[0], east=p[1], depth=p[2], heading=0, u=0, v=0, w=0, r=0,
                       quality=1)  # fmt: skip


def make() -> Frigg:
    sup = Supervisor(SC)
    return Frigg(sup, ReactiveLayer(), control_execution)


def fly(fr: Frigg, pos, t: float, until=lambda fr: False, n: int = 20000):
    """A perfect vehicle: where the last command asked, one step later. Stops when ``until`` holds or the
    mission ends."""
    events = []
    for _ in range(n):
        t = round(t + 0.1, 6)
        cmd, ev = fr.step(Inputs(t, nav(pos), None, True, True, BATTERY))
        events += ev
        if cmd is not None:
            pos = (cmd.north, cmd.east, cmd.depth)
        if until(fr) or fr.sup.state not in ("running", "waiting"):
            break
    return pos, t, events


def started(events) -> list[str]:
    return [e.data["action"] for e in events if e.kind == "action_started"]


def mapping_at(n: int):
    return lambda fr: fr.sup.local.records[0].progress >= n


# ---------------------------------------------------------------- the format


def test_the_journal_round_trips_through_json_and_restores_the_same_progress():
    fr = make()
    _pos, t, _ = fly(fr, START, 0.0, mapping_at(2))
    ct = next(b for b in fr.reactive.behaviours if isinstance(b, CableTension))
    assert ct.crumbs, "breadcrumbs were recorded on the way"
    j = snapshot(fr.sup, fr.reactive, ID, 123, t)
    assert j.version == 1 and j.identity == ID and j.step == 123
    assert j.history == ["Launch", "Descent", "Transit"] and j.action == "Operation" and j.local_action == "Mapping"
    assert j.started and j.operation_started and not j.operation_done
    assert [(o.name, o.progress, o.done) for o in j.operations] == [("map0", 2, False), ("sample1", 0, False)]
    back = MissionJournal.model_validate_json(j.model_dump_json())
    assert back == j
    fresh = make()
    restore(fresh.sup, fresh.reactive, back)
    assert progress_of(fresh.sup, fresh.reactive) | {"plan": None, "action": None, "local_action": None} == (
        progress_of(fr.sup, fr.reactive) | {"plan": None, "action": None, "local_action": None}
    )  # everything but the plan in force, which the restarted Frigg plans afresh from where it is
    assert list(next(b for b in fresh.reactive.behaviours if isinstance(b, CableTension)).crumbs) == list(ct.crumbs)
    assert j.summary()["mapping_progress"] == "map0@2" and j.summary()["actions_done"] == "Launch,Descent,Transit"


def test_the_store_writes_only_when_the_progress_changed(tmp_path):
    fr = make()
    store = JournalStore(tmp_path / "state")
    pos, t = START, 0.0
    for k in range(600):  # 60 s: launch, descent, transit, into the mapping
        pos, t, _ = fly(fr, pos, t, n=1)
        store.save(ID, k, t, progress_of(fr.sup, fr.reactive))
    assert 3 <= store.writes <= 60, store.writes  # plans, actions, setpoints, breadcrumbs: not every step
    on_disk = store.load(ID)
    assert on_disk == snapshot(fr.sup, fr.reactive, ID, on_disk.step, on_disk.t_s)
    assert [p.name for p in (tmp_path / "state").iterdir()] == [JOURNAL_FILE]  # no temporary file left over


def test_an_interrupted_write_leaves_the_old_journal_intact(tmp_path, monkeypatch):
    fr = make()
    store = JournalStore(tmp_path)
    pos, t, _ = fly(fr, START, 0.0, mapping_at(1))
    store.save(ID, 100, t, progress_of(fr.sup, fr.reactive))
    before = (tmp_path / JOURNAL_FILE).read_bytes()
    pos, t, _ = fly(fr, pos, t, mapping_at(3))

    def crash(src: Any, dst: Any) -> None:  # the process dies between writing the new file and the rename
        raise OSError("killed between the write and the replace")

    monkeypatch.setattr(jn.os, "replace", crash)
    with pytest.raises(OSError, match="killed"):
        store.save(ID, 200, t, progress_of(fr.sup, fr.reactive))
    monkeypatch.undo()
    assert (tmp_path / JOURNAL_FILE).read_bytes() == before
    assert os.listdir(tmp_path) == [JOURNAL_FILE]
    assert store.load(ID).operations[0].progress == 1
    assert store.save(ID, 200, t, progress_of(fr.sup, fr.reactive))  # not taken as written: tried again
    assert store.load(ID).operations[0].progress == 3


def test_the_background_writer_coalesces_and_waits_at_milestones(tmp_path):
    fr = make()
    store = JournalStore(tmp_path, background=True)
    pos, t = START, 0.0
    for k in range(300):
        pos, t, ev = fly(fr, pos, t, n=1)
        ended = any(e.kind == "action_finished" for e in ev)
        store.save(ID, k, t, progress_of(fr.sup, fr.reactive), wait=ended)
        if ended:  # on disk before the step's outputs would go out
            assert store.load(ID).history == fr.sup.record.history
    store.close()
    assert store.load(ID) == snapshot(fr.sup, fr.reactive, ID, store.load(ID).step, store.load(ID).t_s)
    assert store.error is None and os.listdir(tmp_path) == [JOURNAL_FILE]


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b'{"version": 1, "identity": {"scen', "not JSON"),
        (b"\x00\xff\xfe", "not JSON"),
        (b"[1, 2, 3]", "does not validate"),
        (b'{"version": 2}', "journal version 2"),
        ("wrong-field", "does not validate"),
        ("other-scenario", "scenario 'thesis_7_3_2_mapping_charging'"),
        ("other-seed", "seed 4"),
        ("other-run", "run_id 'run-0'"),
    ],
)
def test_a_bad_or_foreign_journal_is_refused_with_the_reason(tmp_path, content, why):
    j = snapshot(make().sup, None, ID, 5, 0.5)
    if isinstance(content, str):
        data = json.loads(j.model_dump_json())
        if content == "wrong-field":
            data["operations"] = [{"index": -1}]
        else:
            field, value = {"other-scenario": ("scenario", "thesis_7_3_2_mapping_charging"),
                            "other-seed": ("seed", 4), "other-run": ("run_id", "run-0")}[content]  # fmt: skip
            data["identity"][field] = value
        content = json.dumps(data).encode()
    (tmp_path / JOURNAL_FILE).write_bytes(content)
    with pytest.raises(JournalRefused, match=why):
        JournalStore(tmp_path).load(ID)
    assert JournalStore(tmp_path / "none").load(ID) is None  # no journal: nothing to resume, no complaint


# ---------------------------------------------------------------- resuming


def test_a_restored_mission_never_repeats_a_finished_operation():
    fr = make()
    pos, t, before = fly(fr, START, 0.0, lambda fr: "map0" in fr.sup.local.done and fr.sup.local.action is not None)
    assert fr.sup.local.action.name == "Sampling"
    j = MissionJournal.model_validate_json(snapshot(fr.sup, fr.reactive, ID, 1, t).model_dump_json())
    again = make()  # the restarted Frigg
    restore(again.sup, again.reactive, j)
    pos, t, after = fly(again, pos, t + 3.0)
    assert again.sup.state == "completed", again.sup.reason
    assert started(after) == ["Operation", "Sampling", "Transit", "Descent"][: len(started(after))]
    assert "Launch" not in started(after) and "Mapping" not in started(after)
    assert [e.data.get("resumed") for e in after if e.kind == "action_started"][:2] == [True, True]
    plans = [e.data["reason"] for e in after if e.kind == "plan" and e.data.get("layer") == "global"]
    assert plans[0] == "resumed"
    done = [e.data["action"] for e in before + after if e.kind == "action_finished" and not e.message]
    assert done.count("Mapping") == 1 and done.count("Sampling") == 1 and done.count("Launch") == 1


def test_an_interrupted_mapping_resumes_at_its_setpoint_from_the_site():
    fr = make()
    pos, t, _ = fly(fr, START, 0.0, mapping_at(2))
    j = snapshot(fr.sup, fr.reactive, ID, 1, t)
    wps = SC.mission.operations[0].mapping.waypoints
    pos = tuple((a + b) / 2 for a, b in zip(wps[1], wps[2], strict=True))  # killed half way to setpoint 2
    again = make()
    restore(again.sup, again.reactive, j)
    cmd, ev = again.step(Inputs(t + 2.0, nav(pos), None, True, True, BATTERY))
    assert started(ev) == ["Operation", "Mapping"]  # straight on with the operation: no Transit back to the site
    assert (cmd.north, cmd.east, cmd.depth) == tuple(wps[2])  # the setpoint it was heading for
    pos, t, _after = fly(again, pos, t + 2.0)
    assert again.sup.state == "completed"
    assert again.sup.plan_names[:3] == ["Launch", "Descent", "Transit"]  # the record goes on, not over


def test_an_ended_mission_stays_ended_after_a_restart():
    fr = make()
    fr.sup.record.end("failed", "no path", 3.0)
    j = snapshot(fr.sup, fr.reactive, ID, 30, 3.0)
    again = make()
    restore(again.sup, again.reactive, j)
    cmd, ev = again.step(Inputs(4.0, nav(START), None, True, True, BATTERY))
    assert again.sup.state == "failed" and again.sup.reason == "no path" and cmd.action == "StationKeeping"
    assert not [e for e in ev if e.kind == "plan"]


# ---------------------------------------------------------------- the service, through its contract


class _Ctx:
    """The runner's side of the service contract, recording the events."""

    vehicle = "minerva"

    def __init__(self) -> None:
        self.log = logging.getLogger("test.frigg")
        self.events: list[tuple[str, str, dict[str, Any]]] = []

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        self.events.append((kind, message, data))

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        return []


def service(state_dir: Path | None, run_id: str | None = "run-1") -> tuple[FriggService, _Ctx]:
    ctx = _Ctx()
    args = argparse.Namespace(state_dir=str(state_dir) if state_dir else None, run_id=run_id)
    return FriggService(SC, args, ctx), ctx


def drive(svc: FriggService, pos, k0: int, n: int, until=lambda svc: False):
    """Lockstep steps k0.. with a perfect vehicle: Njord's estimate of step k-1 is where the setpoint of
    step k-2 asked."""
    inputs = {i.name: i for i in svc.all_inputs()}
    inbox = Inbox()
    k = k0
    for k in range(k0, k0 + n):
        inbox.put("nav", k - 1, nav(pos, k - 1))
        inbox.put("obstacle", k - 1, ObstacleReport(step=k - 1, t_s=(k - 1) * 0.1, detected=False))
        inbox.put("battery", k, BATTERY.model_copy(update={"step": k}))
        sent: list[Any] = []
        svc.step(StepInputs(k, Clock(step=k, t_s=k * 0.1, dt_s=0.1, lockstep=True), inbox, inputs), Outbox(sent.append))
        sp = [m for m in sent if isinstance(m, Setpoint)]
        if sp:
            pos = (sp[0].north, sp[0].east, sp[0].depth)
        if until(svc) or svc.sup.state not in ("running", "waiting"):
            break
    return pos, k


def test_a_restarted_frigg_service_resumes_from_its_state_dir_and_says_so(tmp_path):
    state = tmp_path / "frigg-state"
    first, ctx1 = service(state)
    pos, k = drive(first, START, 1, 20000, lambda s: s.sup.local.records[0].progress >= 2)
    first.store.close()  # what the writer thread had not written yet (a SIGKILL may lose the last ~20 ms)
    assert first.store.writes < k / 10  # written at every change, not every step
    second, ctx2 = service(state)  # the same Frigg after a SIGKILL and a restart
    pos, k = drive(second, pos, k + 30, 20000)
    assert second.sup.state == "completed"
    resumed = [(m, d) for kind, m, d in ctx2.events if kind == "resumed"]
    assert len(resumed) == 1 and resumed[0][1]["actions_done"] == "Launch,Descent,Transit", resumed
    assert resumed[0][1]["local_action"] == "Mapping" and resumed[0][1]["mapping_progress"] == "map0@2"
    s2 = [d["action"] for kind, _, d in ctx2.events if kind == "action_started"]
    assert "Launch" not in s2 and s2.count("Mapping") == 1 and s2.count("Sampling") == 1
    assert not [e for e in ctx1.events + ctx2.events if e[0] == "journal_refused"]


def test_a_corrupt_journal_is_refused_and_frigg_starts_fresh(tmp_path):
    (tmp_path / JOURNAL_FILE).write_bytes(b'{"version": 1, "identity": ')  # torn by hand
    svc, ctx = service(tmp_path)
    drive(svc, START, 1, 50)
    svc.store.close()
    refused = [m for kind, m, _ in ctx.events if kind == "journal_refused"]
    assert len(refused) == 1 and "not JSON" in refused[0]
    assert not [e for e in ctx.events if e[0] == "resumed"]
    assert (tmp_path / f"{JOURNAL_FILE}.refused").exists()  # kept aside for whoever wants to look
    assert svc.sup.plan_names[0] == "Launch" and JournalStore(tmp_path).load(ID) is not None  # fresh, journalled


def test_a_journal_of_another_run_or_ahead_of_the_clock_is_refused(tmp_path):
    svc, _ = service(tmp_path, run_id="run-0")
    drive(svc, START, 1, 300)
    svc.store.close()
    other, ctx = service(tmp_path, run_id="run-1")
    drive(other, START, 1, 5)
    assert next(m for kind, m, _ in ctx.events if kind == "journal_refused").endswith(
        "another mission's journal: run_id 'run-0' (this run: 'run-1')"
    )
    svc, _ = service(tmp_path / "b")
    drive(svc, START, 1, 300)
    svc.store.close()
    early, ctx = service(tmp_path / "b")
    drive(early, START, 10, 5)  # a clock behind the journal's last change: not the run that wrote it
    assert "an earlier run's" in next(m for kind, m, _ in ctx.events if kind == "journal_refused")
    assert early.sup.plan_names[0] == "Launch"


def test_without_a_state_dir_there_is_no_journal(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    svc, _ctx = service(None)
    drive(svc, START, 1, 100)
    assert svc.store is None and list(tmp_path.iterdir()) == []
    p = argparse.ArgumentParser()
    monkeypatch.setenv("ROV_STATE_DIR", str(tmp_path / "env"))
    FriggService.add_arguments(p)
    assert p.parse_args([]).state_dir == str(tmp_path / "env")
    assert p.parse_args(["--state-dir", "x"]).state_dir == "x"


def test_a_journal_that_does_not_fit_the_scenario_is_refused_at_the_first_step(tmp_path):
    j = snapshot(make().sup, None, ID, 0, 0.0).model_copy(update={"operations": []})  # same name, other mission
    JournalStore(tmp_path).write(j)
    svc, ctx = service(tmp_path)
    drive(svc, START, 1, 20)
    svc.store.close()
    refused = [m for kind, m, _ in ctx.events if kind == "journal_refused"]
    assert refused == ["the journal's operations are not this scenario's"]
    assert svc.sup.plan_names[0] == "Launch" and not [e for e in ctx.events if e[0] == "resumed"]
