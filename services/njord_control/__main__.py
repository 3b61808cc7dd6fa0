"""Njord service: each step turns Verdandi's sensors and Frigg's setpoint in force into a navigation
estimate and thruster rpm (autonomy mode)."""

from __future__ import annotations

import argparse
import sys

from common.lockstep import Inbox
from common.messages import FRIGG, NJORD, Ack, Clock, NavEstimate, Sensors, Setpoint, ThrusterCommand
from common.session import (
    StartError,
    add_scenario_args,
    add_zenoh_args,
    run_service,
    setup_logging,
    start_node,
    step_loop,
)
from common.vehicle import load_vehicle
from services.njord_control.control import Controller


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.njord_control", description=__doc__.split("\n")[0])
    add_scenario_args(p)
    add_zenoh_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    log = setup_logging(NJORD)
    try:
        node, scenario = start_node(NJORD, args, log)
    except StartError as exc:
        log.error("%s", exc)
        return exc.code
    vehicle = load_vehicle(scenario.vehicle.model)  # the scenario validated that it loads
    buoyancy = vehicle.net_buoyancy_n if scenario.vehicle.net_buoyancy_n is None else scenario.vehicle.net_buoyancy_n
    ctl = Controller(vehicle, buoyancy, scenario.sim.step_s)

    inbox = Inbox()
    node.subscribe(Clock, lambda m: inbox.put("clock", m.step, m))
    node.subscribe(Sensors, lambda m: inbox.put("sensors", m.step, m))
    node.subscribe(Setpoint, lambda m: inbox.put("setpoint", m.step, m))
    node.subscribe(Ack, lambda m: inbox.put(f"ack/{m.service}", m.step, m), service=FRIGG)
    pub_nav = node.publisher(NavEstimate)
    pub_thr = node.publisher(ThrusterCommand)
    pub_ack = node.publisher(Ack, service=NJORD)
    setpoint: list[Setpoint | None] = [None]

    def handle(k: int, clock: Clock) -> None:
        if clock.lockstep:
            sensors = inbox.get("sensors", k)
            sp = inbox.get("setpoint", k - 1)
        else:
            got, spg = inbox.latest("sensors"), inbox.latest("setpoint")
            sensors, sp = (got[1] if got else None), (spg[1] if spg else None)
        if sp is not None:
            setpoint[0] = sp  # a setpoint stays in force until the next one
        if sensors is None:
            log.warning("step %d: no sensor data", k)
            pub_ack(Ack(service=NJORD, step=k, decode_errors=node.total_decode_errors))
            return
        published = ["thrusters"]
        nav, rpm, saturated = ctl.step(sensors, setpoint[0])
        if nav is not None:
            pub_nav(
                NavEstimate(
                    step=k,
                    t_s=clock.t_s,
                    north=nav.north,
                    east=nav.east,
                    depth=nav.depth,
                    heading=nav.psi,
                    u=nav.u,
                    v=nav.v,
                    w=nav.w,
                    r=nav.r,
                    altitude=nav.altitude,
                    quality=nav.quality,
                    rejected=nav.rejected,
                )
            )
            published.append("nav")
        pub_thr(ThrusterCommand(step=k, t_s=clock.t_s, rpm=rpm, saturated=saturated))
        pub_ack(Ack(service=NJORD, step=k, published=published, decode_errors=node.total_decode_errors))

    node.declare_alive()
    needs = {"clock": 0, "sensors": 0, f"ack/{FRIGG}": -1}
    companions = {f"ack/{FRIGG}": ("setpoint",)}
    return run_service(node, lambda: step_loop(node, inbox, needs, handle, companions))


if __name__ == "__main__":
    sys.exit(main())
