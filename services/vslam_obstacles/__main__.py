"""VSLAM obstacle feed service: from ground truth, publish the closest scenario obstacle within range
every step (detected=false when there is none), and the drifting VSLAM pose when the scenario asks.
The domain logic is services/vslam_obstacles/feed.py; this is the zenoh adapter."""

from __future__ import annotations

import argparse
import sys

from common.lockstep import Inbox
from common.messages import VERDANDI, VSLAM, Ack, Clock, Event, GroundTruth, ObstacleReport, VslamPose
from common.session import (
    StartError,
    add_scenario_args,
    add_zenoh_args,
    run_service,
    setup_logging,
    start_node,
    step_loop,
)
from services.vslam_obstacles.feed import ObstacleFeed, obstacle_from_event


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.vslam_obstacles", description=__doc__.split("\n")[0])
    add_scenario_args(p)
    add_zenoh_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    log = setup_logging(VSLAM)
    try:
        node, scenario = start_node(VSLAM, args, log)
    except StartError as exc:
        log.error("%s", exc)
        return exc.code
    feed = ObstacleFeed.from_scenario(scenario)
    inbox = Inbox()

    def on_event(e: Event) -> None:
        """Run-time obstacles: only Verdandi sees the injection; scenario ones the feed schedules itself."""
        o = obstacle_from_event(e.data) if e.kind == "event_applied" and e.data.get("origin") == "runtime" else None
        if o is not None:
            log.info("run-time obstacle %d announced by Verdandi", o.id)
            feed.add_obstacle(o)

    node.subscribe(Clock, lambda m: inbox.put("clock", m.step, m))
    node.subscribe(GroundTruth, lambda m: inbox.put("truth", m.step, m))
    node.subscribe(Event, on_event, service=VERDANDI)
    pub_obs = node.publisher(ObstacleReport)
    pub_pose = node.publisher(VslamPose) if scenario.obstacle_feed.pose is not None else None
    pub_ack = node.publisher(Ack, service=VSLAM)

    def handle(k: int, clock: Clock) -> None:
        truth = inbox.get("truth", k) if clock.lockstep else (inbox.latest("truth") or (None, None))[1]
        published = []
        if truth is not None:
            report, pose = feed.step(truth)
            pub_obs(report)
            published.append("obstacle")
            if pose is not None and pub_pose is not None:
                pub_pose(pose)
                published.append("pose")
        pub_ack(Ack(service=VSLAM, step=k, published=published, decode_errors=node.total_decode_errors))

    node.declare_alive()
    return run_service(node, lambda: step_loop(node, inbox, {"clock": 0, "truth": 0}, handle))


if __name__ == "__main__":
    sys.exit(main())
