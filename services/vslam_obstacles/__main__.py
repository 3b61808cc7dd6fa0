"""VSLAM obstacle feed service: from ground truth, publish the closest scenario obstacle within range
every step (detected=false when there is none)."""

from __future__ import annotations

import argparse
import sys

from common.lockstep import Inbox
from common.messages import VSLAM, Ack, Clock, GroundTruth, ObstacleReport
from common.session import (
    StartError,
    add_scenario_args,
    add_zenoh_args,
    run_service,
    setup_logging,
    start_node,
    step_loop,
)
from services.vslam_obstacles.feed import closest_obstacle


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
    obstacles, rng_m = scenario.world.obstacles, scenario.obstacle_feed.range_m
    inbox = Inbox()
    node.subscribe(Clock, lambda m: inbox.put("clock", m.step, m))
    node.subscribe(GroundTruth, lambda m: inbox.put("truth", m.step, m))
    pub_obs = node.publisher(ObstacleReport)
    pub_ack = node.publisher(Ack, service=VSLAM)

    def handle(k: int, clock: Clock) -> None:
        truth = inbox.get("truth", k) if clock.lockstep else (inbox.latest("truth") or (None, None))[1]
        published = []
        if truth is not None:
            pub_obs(closest_obstacle(truth, obstacles, rng_m))
            published.append("obstacle")
        pub_ack(Ack(service=VSLAM, step=k, published=published, decode_errors=node.total_decode_errors))

    node.declare_alive()
    return run_service(node, lambda: step_loop(node, inbox, {"clock": 0, "truth": 0}, handle))


if __name__ == "__main__":
    sys.exit(main())
