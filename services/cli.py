"""The `rov` command line: run a mission, start a router, print schemas."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _cmd_run(a: argparse.Namespace) -> int:
    from services.runner import run_mission

    out = a.out or f"runs/{Path(a.scenario).stem}"
    code, _ = run_mission(a.scenario, out, seed=a.seed, realtime=a.realtime, connect=a.connect, vehicle=a.vehicle)
    return code


def _cmd_monitor(a: argparse.Namespace) -> int:
    from services.runner import watch_mission

    out = a.out or f"runs/{Path(a.scenario).stem}"
    return watch_mission(a.scenario, out, a.connect, seed=a.seed, vehicle=a.vehicle)


def _cmd_router(a: argparse.Namespace) -> int:
    from common.session import Node, setup_logging

    log = setup_logging("router")
    a.mode, a.connect = "router", a.connect or []
    node = Node("router", a, log)
    log.info("zenoh router listening on %s", ", ".join(a.listen))
    node.wait()
    node.close()
    return 0


def _cmd_schema(a: argparse.Namespace) -> int:
    from common.messages import MODELS
    from common.scenario import scenario_schema

    if a.what == "scenario":
        print(scenario_schema())
    else:
        print(json.dumps({m.__name__: {"key": m.KEY, "schema": m.model_json_schema()} for m in MODELS}, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rov", description="rov-autonomy: mission planning, replanning and control for ROVs"
    )
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a whole mission on this machine and write DIR/summary.json")
    r.add_argument("scenario", help="scenario YAML file")
    r.add_argument("--out", metavar="DIR", help="output directory (default runs/<scenario name>)")
    r.add_argument("--seed", type=int, help="override the scenario's seed")
    r.add_argument("--realtime", type=float, metavar="FACTOR", help="real time at FACTOR instead of lockstep")
    r.add_argument("--connect", metavar="ENDPOINT", help="use this running router instead of starting one")
    r.add_argument("--vehicle", default="minerva", help="vehicle id in key expressions (default minerva)")
    r.set_defaults(func=_cmd_run)

    mo = sub.add_parser("monitor", help="follow a run on a running router and write DIR/summary.json")
    mo.add_argument("--scenario", required=True, help="the scenario the system is running")
    mo.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT", help="router endpoint")
    mo.add_argument("--out", metavar="DIR", help="output directory (default runs/<scenario name>)")
    mo.add_argument("--seed", type=int, help="the seed override the system runs with, if any")
    mo.add_argument("--vehicle", default="minerva", help="vehicle id in key expressions (default minerva)")
    mo.set_defaults(func=_cmd_monitor)

    ro = sub.add_parser("router", help="a zenoh router in a Python process (no zenohd needed)")
    ro.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447)",
    )
    ro.add_argument("--connect", action="append", metavar="ENDPOINT", help="other routers to connect to")
    ro.add_argument("--vehicle", default="minerva", help=argparse.SUPPRESS)
    ro.add_argument("--connect-timeout-s", type=float, default=30.0, help=argparse.SUPPRESS)
    ro.set_defaults(func=_cmd_router)

    s = sub.add_parser("schema", help="print a JSON schema")
    s.add_argument("what", choices=("scenario", "messages"))
    s.set_defaults(func=_cmd_schema)
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.command == "router" and not a.listen:
        a.listen = ["tcp/127.0.0.1:7447"]
    try:
        return a.func(a)
    except BrokenPipeError:  # e.g. `rov schema scenario | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
