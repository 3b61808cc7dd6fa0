"""Frigg service: mission supervision. Each step it reads Njord's navigation estimate and the obstacle
feed of the previous step and publishes the setpoint in force, the mission status and its events."""

from __future__ import annotations

import argparse
import sys

from common.lockstep import Inbox
from common.messages import (
    FRIGG,
    NJORD,
    VSLAM,
    Ack,
    Clock,
    MissionStatus,
    NavEstimate,
    ObstacleReport,
    Setpoint,
)
from common.session import (
    StartError,
    add_scenario_args,
    add_zenoh_args,
    run_service,
    setup_logging,
    start_node,
    step_loop,
)
from services.frigg_autonomy.mission import Inputs, Mission, PlanningFailed, global_plan

REALTIME_FRESH_S = 1.0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.frigg_autonomy", description=__doc__.split("\n")[0])
    add_scenario_args(p)
    add_zenoh_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    log = setup_logging(FRIGG)
    try:
        node, scenario = start_node(FRIGG, args, log)
    except StartError as exc:
        log.error("%s", exc)
        return exc.code
    try:
        gp = global_plan(scenario)
        mission = Mission(gp.actions)
        log.info("plan (%s, %d expanded): %s", gp.method, gp.expanded, " ".join(gp.steps))
    except PlanningFailed as exc:  # no plan: the vehicle keeps station and the mission ends failed
        gp = None
        mission = Mission([], state="failed", end_state="failed", reason=str(exc))
        log.error("%s", exc)

    inbox = Inbox()
    node.subscribe(Clock, lambda m: inbox.put("clock", m.step, m))
    node.subscribe(NavEstimate, lambda m: inbox.put("nav", m.step, m))
    node.subscribe(ObstacleReport, lambda m: inbox.put("obstacle", m.step, m))
    node.subscribe(Ack, lambda m: inbox.put(f"ack/{m.service}", m.step, m), service=NJORD)
    node.subscribe(Ack, lambda m: inbox.put(f"ack/{m.service}", m.step, m), service=VSLAM)
    pub_sp = node.publisher(Setpoint)
    pub_status = node.publisher(MissionStatus)
    pub_ack = node.publisher(Ack, service=FRIGG)

    def newest(name: str, k: int, lockstep: bool) -> tuple[object | None, bool]:
        if lockstep:
            m = inbox.get(name, k - 1)
            return m, m is not None
        got = inbox.latest(name)
        if got is None:
            return None, False
        return got[1], (k - got[0]) * scenario.sim.step_s <= REALTIME_FRESH_S

    def handle(k: int, clock: Clock) -> None:
        nav, nav_fresh = newest("nav", k, clock.lockstep)
        obs, feed_fresh = newest("obstacle", k, clock.lockstep)
        if clock.lockstep and k > 0 and nav is None:
            log.warning("step %d: no navigation estimate for step %d", k, k - 1)
        x = Inputs(t=clock.t_s, nav=nav, obstacle=obs, nav_fresh=nav_fresh, feed_fresh=feed_fresh)  # type: ignore[arg-type]
        cmd, events = mission.step(x)
        if not plan_reported[0]:  # the first plan goes on the record with the planner's statistics
            plan_reported[0] = True
            if gp is not None:
                node.event(
                    "plan",
                    " ".join(gp.steps),
                    t_s=clock.t_s,
                    step=k,
                    reason="initial",
                    method=gp.method,
                    expanded=gp.expanded,
                    generated=gp.generated,
                    length=len(gp.steps),
                )
            else:
                node.event("plan_failed", mission.reason, t_s=clock.t_s, step=k)
        published = ["status"]
        if cmd is not None:
            pub_sp(Setpoint(step=k, t_s=clock.t_s, **cmd.__dict__))
            published.append("setpoint")
        for ev in events:
            log.info("t=%.1f s %s %s", ev.t, ev.kind, ev.action)
            node.event(ev.kind, ev.message, t_s=ev.t, step=k, action=ev.action, layer=ev.layer)
        pos = (nav.north, nav.east, nav.depth) if nav is not None else (0.0, 0.0, 0.0)  # type: ignore[union-attr]
        pub_status(
            MissionStatus(
                step=k,
                t_s=clock.t_s,
                state=mission.state,
                action=mission.action,
                layer=cmd.layer if cmd else "none",
                plan=mission.plan_names,
                plan_index=mission.index,
                north=pos[0],
                east=pos[1],
                depth=pos[2],
                end_state=mission.end_state,
                reason=mission.reason,
            )
        )
        pub_ack(Ack(service=FRIGG, step=k, published=published, decode_errors=node.total_decode_errors))

    node.declare_alive()
    plan_reported = [False]
    needs = {"clock": 0, f"ack/{NJORD}": -1, f"ack/{VSLAM}": -1}
    companions = {f"ack/{NJORD}": ("nav",), f"ack/{VSLAM}": ("obstacle",)}
    return run_service(node, lambda: step_loop(node, inbox, needs, handle, companions))


if __name__ == "__main__":
    sys.exit(main())
