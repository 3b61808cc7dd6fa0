"""Frigg service: mission supervision. Each step it reads Njord's navigation estimate and the obstacle
feed of the previous step, and Verdandi's tether, battery and detections of this step, and publishes the
setpoint in force, the mission status and its events. Operators change goals through the queryable
rov/<vehicle>/frigg/goal (one JSON request, see supervisor.parse_goal_request). The domain logic is the
supervisor, the reactive layer and the actions; this declares what the service consumes, produces and
serves, and common.service_runner runs it.

Fault tolerance (issue 13): with ``--state-dir`` the mission is journalled at every change (journal.py) and a
restarted Frigg resumes it; a silent obstacle feed makes the vehicle keep station (reactive/feed_loss.py,
with its alarm); an action that needs a sensor Njord dropped stops (NjordStatus, action.py); a restarted
Verdandi is a new run (everything re-initialised)."""

from __future__ import annotations

import argparse
import atexit
import json
import os
import sys
import threading
from collections import defaultdict
from pathlib import Path
from typing import Any

from common.codec import parse_json
from common.messages import (
    FRIGG,
    FRIGG_GOAL_KEY,
    NJORD,
    NJORD_MODE_KEY,
    VSLAM,
    Ack,
    BatteryState,
    FriggGoalReply,
    Message,
    MissionStatus,
    NavEstimate,
    NjordStatus,
    ObstacleReport,
    Setpoint,
    TargetDetection,
    TetherTension,
)
from common.service import Context, Input, Outbox, Output, Query, Service, StepInputs
from common.service_runner import run
from services.frigg_autonomy.journal import (
    JournalIdentity,
    JournalRefused,
    JournalStore,
    MissionJournal,
    progress_of,
    restore,
)
from services.frigg_autonomy.mission import Inputs, warm_up
from services.frigg_autonomy.reactive import ReactiveLayer, ReactiveParams, control_execution
from services.frigg_autonomy.supervisor import Frigg, GoalRequest, Supervisor, apply_goal_request, parse_goal_request

#: real time: an input older than this is not fresh (Frigg then holds instead of acting on it)
REALTIME_FRESH_S = 1.0
#: Events after which the journal is on disk before the step's outputs go out (never redo what ended).
MILESTONES = frozenset({"action_finished", "action_failed", "mission_completed", "mission_failed", "manual_control"})


class FriggService(Service):
    NAME = FRIGG
    DESCRIPTION = "mission supervision and replanning, deliberative actions, the reactive layer"
    INPUTS = (
        Input(f"ack/{NJORD}", Ack, offset=-1, service=NJORD, wait=True),
        Input(f"ack/{VSLAM}", Ack, offset=-1, service=VSLAM, wait=True),
        Input("nav", NavEstimate, offset=-1, announced_by=f"ack/{NJORD}"),
        Input("obstacle", ObstacleReport, offset=-1, announced_by=f"ack/{VSLAM}"),
        Input("status", NjordStatus, offset=-1, announced_by=f"ack/{NJORD}"),
        Input("tether", TetherTension, announced_by="clock"),
        Input("battery", BatteryState, announced_by="clock"),
        Input("detection", TargetDetection, announced_by="clock", mail=True),
    )
    OUTPUTS = (Output(Setpoint), Output(MissionStatus))
    QUERIES = (Query(FRIGG_GOAL_KEY, FriggGoalReply, "answer_goal", "refuse_goal", "goal request JSON"),)
    ASKS = (NJORD_MODE_KEY,)  # _ask_njord_manual

    @classmethod
    def add_arguments(cls, p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--state-dir",
            default=os.environ.get("ROV_STATE_DIR") or None,
            metavar="DIR",
            help="journal the mission state here at every change and resume from it after a restart "
            "(env ROV_STATE_DIR; default: no journal)",
        )
        p.add_argument(
            "--run-id",
            default=os.environ.get("ROV_RUN_ID") or None,
            metavar="ID",
            help="the run this Frigg belongs to: a journal of another run is refused (env ROV_RUN_ID)",
        )

    def __init__(self, scenario: object, args: argparse.Namespace, ctx: Context) -> None:
        super().__init__(scenario, args, ctx)
        warm_up()  # before the liveliness token: the first step must not build the planner's parsers
        self.lock = threading.Lock()  # detections, goal requests and runner hooks arrive on other threads
        self.peers_lost: set[str] = set()
        self.clock_restarted = False
        state_dir = getattr(args, "state_dir", None)
        self.store = JournalStore(state_dir, background=True) if state_dir else None
        if self.store is not None:
            atexit.register(self.store.close)
        self.identity = JournalIdentity(scenario=scenario.name, seed=scenario.seed,  # type: ignore[attr-defined]
                                        run_id=getattr(args, "run_id", None))  # fmt: skip
        self.journal: MissionJournal | None = None  # loaded, applied at the first step
        self.journal_warning = ""
        if self.store is not None:
            try:
                self.journal = self.store.load(self.identity)
            except JournalRefused as exc:
                self._refuse(str(exc))
        self._fresh()

    def _fresh(self) -> None:
        """The mission from the start: supervision, reactive layer and inputs (also for a new run)."""
        sc = self.scenario
        params = ReactiveParams(feed_timeout_s=sc.faults.feed_timeout_s, feed_loss_speed=sc.faults.feed_loss_speed)
        self.sup = Supervisor(sc, lockstep=True)
        self.frigg = Frigg(self.sup, ReactiveLayer(params=params), control_execution)
        self.detections: dict[int, list[TargetDetection]] = defaultdict(list)
        self.goal_requests: list[GoalRequest] = []
        self.manual_asked = False
        self.first_k: int | None = None  # the first step this Frigg handled (the feed's age counts from it)
        self.journal_failed = False

    def _refuse(self, why: str) -> None:
        """A journal that is not this mission's: say so, keep the file aside, start fresh."""
        self.journal, self.journal_warning = None, why
        self.ctx.log.warning("journal refused, starting the mission fresh: %s", why)
        if self.store is not None and self.store.path.exists():
            try:
                os.replace(self.store.path, Path(f"{self.store.path}.refused"))
            except OSError as exc:
                self.ctx.log.warning("could not set the refused journal aside: %s", exc)

    # ------------------------------------------------------------------ runner hooks (runner threads)
    def on_peer(self, service: str, alive: bool) -> None:
        """A peer's liveliness came or went: a lost feed makes the vehicle keep station at once (real time)."""
        with self.lock:
            (self.peers_lost.discard if alive else self.peers_lost.add)(service)

    def on_clock_lost(self) -> None:
        """No tick from Verdandi: nothing to step (the runner raises SENSORS_LOST); Njord holds the vehicle."""
        self.ctx.log.warning("no clock from Verdandi: nothing to step until it is back")

    def on_clock_back(self, restarted: bool) -> None:
        """Ticks are back; a restarted Verdandi is a new run: re-initialise at the next step."""
        if restarted:
            with self.lock:
                self.clock_restarted = True

    # ------------------------------------------------------------------ mail and queries
    def on_mail(self, name: str, msg: Message) -> None:
        if isinstance(msg, TargetDetection):
            with self.lock:
                same_step = self.detections[msg.step]
                if msg not in same_step:  # a re-sent step (a peer rejoined) repeats its samples
                    same_step.append(msg)

    def answer_goal(self, raw: bytes | None) -> FriggGoalReply:
        """Operator goal changes: validated now, applied at the next step boundary (deterministic)."""
        req = parse_goal_request(parse_json(raw, FRIGG_GOAL_KEY.format(vehicle=self.ctx.vehicle)))
        with self.lock:
            self.goal_requests.append(req)
        self.ctx.log.info("goal query: %s queued for the next step", req.kind)
        return FriggGoalReply(accepted=True, request=req.kind, message="queued for the next step")

    def refuse_goal(self, message: str) -> FriggGoalReply:
        self.ctx.log.warning("goal query refused: %s", message)
        return FriggGoalReply(accepted=False, message=message)

    # ------------------------------------------------------------------ the step
    def step(self, x: StepInputs, out: Outbox) -> None:
        k, t = x.k, x.clock.t_s
        self._begin(x)
        nav, nav_fresh = self._newest(x, "nav")
        obs, feed_fresh = self._newest(x, "obstacle")
        battery, tether = x.get("battery"), x.get("tether")
        if x.clock.lockstep and k > 0 and nav is None:
            self.ctx.log.warning("step %d: no navigation estimate for step %d", k, k - 1)
        dets, reqs = self._take_mail(k, x.clock.lockstep)
        for req in reqs:
            try:
                msg = apply_goal_request(self.sup, req, t)
                self.ctx.event("goal_request", msg, t_s=t, step=k, request=req.kind)
            except ValueError as exc:
                self.ctx.event("goal_request_rejected", str(exc), t_s=t, step=k, request=req.kind)
        with self.lock:
            feed_gone = VSLAM in self.peers_lost and not x.clock.lockstep  # lockstep cannot step without it
        inputs = Inputs(t, nav, obs, nav_fresh, feed_fresh, battery, dropped_sensors(x.get("status")),
                        self._feed_age(x), feed_gone)  # fmt: skip
        cmd, events = self.frigg.step(inputs, dets, bool(tether.alarm) if tether is not None else False)
        self._journal(k, t, events)  # before anything is published: what is reported done is journalled
        if cmd is not None:
            out.publish(Setpoint(step=k, t_s=t, **cmd.__dict__))
        for ev in events:
            self.ctx.log.info("t=%.1f s %s %s %s", ev.t, ev.kind, ev.data.get("action", ev.data.get("name", "")),
                              ev.message)  # fmt: skip
            data = {key: v for key, v in ev.data.items() if isinstance(v, int | float | str | bool) or v is None}
            self.ctx.event(ev.kind, ev.message, t_s=ev.t, step=k, **data)
        if self.sup.state == "manual_control" and not self.manual_asked:
            self.manual_asked = True
            threading.Thread(target=self._ask_njord_manual, daemon=True).start()
        out.publish(self._status(k, t, nav, cmd))

    # ------------------------------------------------------------------ restarts and the journal
    def _begin(self, x: StepInputs) -> None:
        """Before the step: a new run after a Verdandi restart; the journal applied at the first step."""
        with self.lock:
            restarted, self.clock_restarted = self.clock_restarted, False
        if restarted:
            self.ctx.log.warning("Verdandi restarted: a new run, the mission starts afresh")
            self._fresh()
            self.journal = None
            if self.store is not None:
                self.store.discard()
            self.ctx.event("reinitialised", "Verdandi restarted: a new run, the mission starts afresh", t_s=x.clock.t_s,
                           step=x.k)  # fmt: skip
        if self.first_k is None:
            self.first_k = x.k
            if self.journal_warning:
                self.ctx.event("journal_refused", self.journal_warning, t_s=x.clock.t_s, step=x.k)
                self.journal_warning = ""
            if self.journal is not None:
                self._resume(self.journal, x)
                self.journal = None

    def _resume(self, j: MissionJournal, x: StepInputs) -> None:
        if j.step > x.k:
            self._refuse(f"the journal is of step {j.step}, the clock at step {x.k}: an earlier run's")
            self.ctx.event("journal_refused", self.journal_warning, t_s=x.clock.t_s, step=x.k)
            self.journal_warning = ""
            return
        try:
            restore(self.sup, self.frigg.reactive, j)
        except Exception as exc:  # a journal that does not fit this mission never stops Frigg: start fresh
            self._fresh()
            self.first_k = x.k
            self._refuse(str(exc) if isinstance(exc, ValueError) else f"cannot restore it: {type(exc).__name__}: {exc}")
            self.ctx.event("journal_refused", self.journal_warning, t_s=x.clock.t_s, step=x.k)
            self.journal_warning = ""
            return
        data = j.summary()
        msg = (f"resumed from the journal of t={j.t_s:.1f} s: {j.state}, done {data['actions_done'] or 'nothing'}, "
               f"in force {j.local_action or j.action or 'nothing'}")  # fmt: skip
        self.ctx.log.warning("%s", msg)
        self.ctx.event("resumed", msg, t_s=x.clock.t_s, step=x.k, **data)  # type: ignore[arg-type]

    def _journal(self, k: int, t: float, events: list[Any]) -> None:
        """Journal the step's changes; at a milestone (an action ended, the mission ended: what must never
        be redone) wait until it is on disk, else let the writer thread catch up."""
        if self.store is None:
            return
        milestone = bool(events) and any(e.kind in MILESTONES for e in events)
        error: Exception | None = None
        try:
            self.store.save(self.identity, k, t, progress_of(self.sup, self.frigg.reactive), wait=milestone)
        except (OSError, ValueError) as exc:  # a full disk must not stop the mission
            error = exc
        error = error or self.store.error
        if error is not None and not self.journal_failed:
            self.journal_failed = True
            self.ctx.log.error("cannot write the journal: %s", error)
            self.ctx.event("journal_error", f"cannot write the journal: {error}", t_s=t, step=k)

    def _feed_age(self, x: StepInputs) -> float:
        """Vehicle seconds since the feed's newest report (0 in lockstep, where it cannot be late); before
        any report, since this Frigg's first step."""
        if x.clock.lockstep:
            return 0.0
        msg, age = x.get_with_age("obstacle")
        if msg is None:
            age = x.k - (self.first_k if self.first_k is not None else x.k)
        return age * x.clock.dt_s

    def _newest(self, x: StepInputs, name: str) -> tuple[Any | None, bool]:
        msg, age = x.get_with_age(name)
        if x.clock.lockstep:
            return msg, msg is not None
        return msg, msg is not None and age * self.scenario.sim.step_s <= REALTIME_FRESH_S

    def _take_mail(self, k: int, lockstep: bool) -> tuple[list[TargetDetection], list[GoalRequest]]:
        with self.lock:
            if lockstep:
                dets = self.detections.pop(k, [])
            else:
                dets = [d for s in sorted(self.detections) for d in self.detections[s]]
                self.detections.clear()
            if self.detections:  # none kept (most steps): nothing to forget
                for s in [s for s in self.detections if s < k - 10]:
                    del self.detections[s]
            reqs, self.goal_requests = self.goal_requests, []
        return dets, reqs

    def _status(self, k: int, t: float, nav: NavEstimate | None, cmd: Any) -> MissionStatus:
        sup = self.sup
        rec = sup.record  # what Supervisor.state, .plan_names, ... forward to: read once, every step
        if nav is not None:
            north, east, depth = nav.north, nav.east, nav.depth
        else:
            north = east = depth = 0.0
        return MissionStatus(
            step=k,
            t_s=t,
            state=rec.state,
            action=cmd.action if cmd is not None and cmd.layer == "reactive" else sup.action_name,
            layer=cmd.layer if cmd else "none",
            plan=rec.plan_names,
            plan_index=rec.plan_index,
            north=north,
            east=east,
            depth=depth,
            end_state=rec.end_state,
            reason=rec.reason,
            behaviour=cmd.behaviour if cmd is not None else "",
            replans=rec.replans,
        )

    def _ask_njord_manual(self) -> None:
        """Nice to have: ask Njord to switch to manual control; tolerate it missing."""
        try:
            key = NJORD_MODE_KEY.format(vehicle=self.ctx.vehicle)
            for reply in self.ctx.ask(key, json.dumps({"mode": "manual"}).encode(), 2.0):
                self.ctx.log.info("njord mode reply: %s", reply.decode(errors="replace"))
        except Exception as exc:
            self.ctx.log.warning("could not ask Njord for manual mode: %s", exc)


def dropped_sensors(status: NjordStatus | None) -> frozenset[str]:
    """The sensors Njord's observer has dropped (frozen or jumping), from its status."""
    return frozenset() if status is None else frozenset(status.dropped_sensors)


if __name__ == "__main__":
    sys.exit(run(FriggService))
