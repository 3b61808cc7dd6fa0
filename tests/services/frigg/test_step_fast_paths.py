"""The per-step fast paths of Frigg (issue 17): each skips work only when it provably changes nothing, so a
change (a scenario event left or applied, a trigger, mail, local events, a new state) must still show.
bench/frigg_step.py checks the same on whole recorded runs; these pin the edges."""

from __future__ import annotations

import argparse
import logging
from typing import Any

from common.lockstep import Inbox
from common.messages import BatteryState, Clock, MissionStatus, NavEstimate, ObstacleReport
from common.scenario import load_scenario, parse_event
from common.service import Outbox, StepInputs
from services.frigg_autonomy.__main__ import FriggService
from services.frigg_autonomy.journal import progress_of
from services.frigg_autonomy.local_ops import LocalEvent
from services.frigg_autonomy.mission import Inputs
from services.frigg_autonomy.supervisor import Supervisor
from tests.conftest import ROOT

SC = load_scenario(ROOT / "scenarios" / "transit_demo.yaml")
S = SC.vehicle.start
BATTERY = BatteryState(step=0, t_s=0, soc=0.9, low=False, low_threshold=0.2, power_w=0.0)


def nav(k: int = 0) -> NavEstimate:
    return NavEstimate(step=k, t_s=k * 0.1, north=S.north, east=S.east, depth=S.depth, heading=0, u=0, v=0, w=0, r=0,
                       quality=1)  # fmt: skip


def goal_events(*at: float) -> list[Any]:
    end = SC.mission.end
    return [
        parse_event({"at_s": a, "event": "goal_change", "end": {"north": end.north, "east": end.east + i, "depth": 0}})
        for i, a in enumerate(at, start=1)
    ]


def test_events_left_in_the_journal_follow_the_scenario_events_as_they_apply():
    sup = Supervisor(SC.model_copy(update={"events": goal_events(0.35, 0.75)}))
    left = []
    for k in range(1, 12):
        sup.step(Inputs(round(k * 0.1, 6), nav(k), None, True, True, BATTERY))
        left.append(progress_of(sup, None)["events_left"])
    assert left[0] == [0, 1] and left[3] == [1] and left[-1] == []  # applied at 0.4 s and 0.8 s
    assert not sup.scenario_events
    assert [e.kind for e in sup.record.events] == []  # nothing more once all applied


def test_a_trigger_queued_after_quiet_steps_is_still_recorded():
    sup = Supervisor(SC)
    for k in range(1, 4):
        sup.step(Inputs(round(k * 0.1, 6), nav(k), None, True, True, BATTERY))
    sup.trigger("drift", "test drift")
    _, events = sup.step(Inputs(0.4, nav(4), None, True, True, BATTERY))
    assert [(e.kind, e.data.get("name")) for e in events if e.kind == "trigger"] == [("trigger", "drift")]
    assert not sup.replanning.pending


def test_local_events_are_taken_once_and_the_list_the_actions_hold_stays_the_same():
    sup = Supervisor(SC)
    held = sup.local.events
    assert sup.local.take_events() == []
    held.append(LocalEvent("trigger", "m", {"name": "x"}))
    assert [e.message for e in sup.local.take_events()] == ["m"]
    assert sup.local.take_events() == [] and sup.local.events is held


class _Ctx:
    vehicle = "minerva"
    log = logging.getLogger("test-frigg-fast-paths")

    def __init__(self) -> None:
        self.events: list[str] = []

    def event(self, kind: str, message: str = "", t_s: float = 0.0, step: int | None = None, **data: Any) -> None:
        self.events.append(kind)

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        return []


def test_every_step_publishes_a_status_of_the_supervisions_state_then():
    """The status reads the mission record directly: it must say what the Supervisor's properties say, at
    every step, through a state change (waiting -> running -> ended)."""
    svc = FriggService(SC, argparse.Namespace(state_dir=None, run_id=None), _Ctx())
    inputs = {i.name: i for i in FriggService.all_inputs()}
    inbox = Inbox()
    states = []
    for k in range(40):
        if k == 30:
            svc.sup._end("failed", "test end", Inputs(k * 0.1, nav(k), None, True, True, BATTERY))
        clock = Clock(step=k, t_s=round(k * 0.1, 6), dt_s=0.1, lockstep=True)
        inbox.put("clock", k, clock)
        inbox.put("nav", k, nav(k))
        inbox.put("obstacle", k, ObstacleReport(step=k, t_s=k * 0.1, detected=False, north=0, east=0, depth=0,
                                                diameter=0))  # fmt: skip
        inbox.put("battery", k, BATTERY.model_copy(update={"step": k}))
        sent: list[Any] = []
        svc.step(StepInputs(k, clock, inbox, inputs), Outbox(sent.append))
        st = [m for m in sent if isinstance(m, MissionStatus)]
        assert len(st) == 1 and st[0].step == k
        sup = svc.sup
        assert (st[0].state, st[0].plan, st[0].plan_index, st[0].replans, st[0].end_state, st[0].reason) == (
            sup.state,
            sup.plan_names,
            sup.plan_index,
            sup.replans,
            sup.end_state,
            sup.reason,
        )
        assert st[0].action == (sup.action_name if st[0].layer != "reactive" else st[0].action)
        states.append(st[0].state)
    assert states[0] == "waiting" and "running" in states and states[-1] == "failed"
