"""Njord service: each step turns Verdandi's sensors and Frigg's setpoint in force into a navigation
estimate, thruster rpm and a status; modes switch through a zenoh query."""

from __future__ import annotations

import argparse
import sys
import threading

from common.lockstep import Inbox
from common.messages import (
    FRIGG,
    NJORD,
    NJORD_MODE_KEY,
    Ack,
    Clock,
    ManualCommand,
    NavEstimate,
    NjordModeReply,
    NjordStatus,
    Sensors,
    Setpoint,
    ThrusterCommand,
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
from common.vehicle import load_vehicle
from services.njord_control.control import Controller, ControlOutput, parse_mode_request
from services.njord_control.observer import ObserverNoise


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.njord_control", description=__doc__.split("\n")[0])
    add_scenario_args(p)
    add_zenoh_args(p)
    p.add_argument(
        "--turn-first",
        choices=("on", "off", "vehicle"),
        default="vehicle",
        help="turn to the course before moving off to a new waypoint (thesis 8.3); default: the vehicle file's",
    )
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
    ctl = Controller(
        vehicle,
        buoyancy,
        scenario.sim.step_s,
        noise=ObserverNoise.from_sensor_noise(scenario.sensors.noise),
        vessel=scenario.vessel_at(),
        turn_first={"on": True, "off": False}.get(args.turn_first),
    )
    lock = threading.Lock()  # the controller is touched by the step worker and the mode queryable

    inbox = Inbox()
    manual: list[ManualCommand | None] = [None]
    node.subscribe(Clock, lambda m: inbox.put("clock", m.step, m))
    node.subscribe(Sensors, lambda m: inbox.put("sensors", m.step, m))
    node.subscribe(Setpoint, lambda m: inbox.put("setpoint", m.step, m))
    node.subscribe(Ack, lambda m: inbox.put(f"ack/{m.service}", m.step, m), service=FRIGG)
    node.subscribe(ManualCommand, lambda m: manual.__setitem__(0, m))
    pub_nav = node.publisher(NavEstimate)
    pub_thr = node.publisher(ThrusterCommand)
    pub_status = node.publisher(NjordStatus)
    pub_ack = node.publisher(Ack, service=NJORD)

    def on_mode(q: object) -> None:
        """Validate, queue for the next step, answer at once; never raises into zenoh."""
        try:
            payload = q.payload.to_bytes() if q.payload is not None else None  # type: ignore[attr-defined]
            req, error = parse_mode_request(payload)
            with lock:
                if req is not None:
                    reply = ctl.request_mode(req)
                else:
                    reply = NjordModeReply(ok=not error, mode=ctl.mode, message=error or f"mode {ctl.mode}")
            (log.info if reply.ok else log.warning)("mode query: %s", reply.message)
            q.reply(q.key_expr, reply.model_dump_json().encode())  # type: ignore[attr-defined]
        except Exception:
            log.exception("mode query failed")

    node._decl.append(node.session.declare_queryable(NJORD_MODE_KEY.format(vehicle=node.vehicle), on_mode))
    setpoint: list[Setpoint | None] = [None]
    shown = {"mode": "", "alarm": ""}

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
        with lock:
            if manual[0] is not None:
                ctl.set_manual(manual[0], clock.t_s)
                manual[0] = None
            try:
                out = ctl.step(sensors, setpoint[0])
            except Exception as exc:  # a bug must cost one step's command, not the service
                log.exception("step %d: control failed", k)
                n = ctl.alloc.n
                out = ControlOutput(None, [0.0] * n, False, [False] * n, ctl.mode, f"control failed: {exc}")
            rejected = dict(ctl.observer.rejected)
        published = ["thrusters", "status"]
        nav = out.nav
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
        pub_thr(ThrusterCommand(step=k, t_s=clock.t_s, rpm=out.rpm, saturated=out.saturated, mode=out.mode))
        pub_status(
            NjordStatus(
                step=k,
                t_s=clock.t_s,
                mode=out.mode,
                alarm=out.alarm,
                saturated=out.saturated,
                thruster_saturated=out.thruster_saturated,
                rejected=rejected,
                quality=nav.quality if nav is not None else 0.0,
                pos_std_m=nav.pos_std_m if nav is not None else 0.0,
                waypoint_index=out.waypoint_index,
            )
        )
        if out.mode != shown["mode"]:
            node.event("mode", f"control mode {out.mode}", t_s=clock.t_s, step=k, mode=out.mode)
        if out.alarm != shown["alarm"]:
            kind = "alarm" if out.alarm else "alarm_cleared"
            node.event(kind, out.alarm or f"cleared: {shown['alarm']}", t_s=clock.t_s, step=k)
            (log.warning if out.alarm else log.info)("t=%.1f s %s", clock.t_s, out.alarm or "alarm cleared")
        shown["mode"], shown["alarm"] = out.mode, out.alarm
        pub_ack(Ack(service=NJORD, step=k, published=published, decode_errors=node.total_decode_errors))

    node.declare_alive()
    needs = {"clock": 0, "sensors": 0, f"ack/{FRIGG}": -1}
    companions = {f"ack/{FRIGG}": ("setpoint",)}
    return run_service(node, lambda: step_loop(node, inbox, needs, handle, companions))


if __name__ == "__main__":
    sys.exit(main())
