"""The `rov` command line: run a mission, check scenarios' expectations, plot a run, start a router,
plan, print schemas."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from common.cli_types import positive_float
from common.realtime import DEFAULT_RT_PRIORITY, add_rt_priority_arg, rt_priority_arg, use_rt_priority


def _cmd_run(a: argparse.Namespace) -> int:
    if a.fleet is not None or a.vehicles is not None or len(a.scenario) != 1:
        return _cmd_run_fleet(a)
    from rov.runner import run_mission

    a.scenario = a.scenario[0]
    out = a.out or f"runs/{Path(a.scenario).stem}"
    if a.gui is not None:
        from rov.gui.main import parse_http

        try:
            parse_http(a.gui, allow_remote=False)
        except ValueError as exc:
            print(f"error: {exc} (rov run --gui serves on loopback only; run `rov gui` yourself for more)",
                  file=sys.stderr)  # fmt: skip
            return 2
    code, _ = run_mission(
        a.scenario, out, seed=a.seed, realtime=a.realtime, connect=a.connect, vehicle=a.vehicle or "minerva",
        plot=not a.no_plot, gui=a.gui, secure=a.secure, rt_priority=a.rt_priority, peer_links=a.peer_links,
    )
    return code


def _cmd_run_fleet(a: argparse.Namespace) -> int:
    """`rov run A.yaml B.yaml [--vehicles ID,ID]` or `rov run --fleet FILE`: several vehicles at once
    (rov/fleet.py). Every option that is one vehicle's is refused here, with what to use instead."""
    from rov.fleet import FleetError, load_fleet_file, parse_vehicles, plan_fleet, run_fleet

    why = None
    if a.fleet is None and not a.scenario:
        why = "rov run needs a SCENARIO (several for a fleet, or --fleet FILE)"
    elif a.fleet is not None and (a.scenario or a.vehicles is not None):
        why = "--fleet FILE names the scenarios and vehicle ids itself: give no SCENARIO and no --vehicles with it"
    elif a.vehicle is not None:
        why = "--vehicle is one vehicle's id: a fleet takes --vehicles ID,ID,... (one per scenario)"
    elif a.gui is not None or a.secure is not None or a.rt_priority or a.peer_links:
        opt = ("--gui" if a.gui is not None else "--secure" if a.secure is not None else
               "--rt-priority" if a.rt_priority else "--peer-links")  # fmt: skip
        why = f"{opt} is not supported for a fleet (several vehicles) yet"
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    try:
        if a.fleet is not None:
            members = load_fleet_file(a.fleet, a.seed)
        else:
            ids = parse_vehicles(a.vehicles) if a.vehicles is not None else None
            members = plan_fleet(a.scenario, ids, [a.seed] * len(a.scenario))  # type: ignore[arg-type]
    except FleetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = a.out or f"runs/fleet-{'-'.join(m.vehicle for m in members)}"
    code, _ = run_fleet(members, out, realtime=a.realtime, connect=a.connect, plot=not a.no_plot)
    return code


def _cmd_gui(a: argparse.Namespace) -> int:
    from rov.gui.main import main as gui_main

    return gui_main(a.args)


def _cmd_check(a: argparse.Namespace) -> int:
    from rov.runner import check_scenarios

    return check_scenarios(a.scenarios, a.out_root, seed=a.seed, plot=not a.no_plot)


def _cmd_campaign(a: argparse.Namespace) -> int:
    from rov.campaign import run_campaign

    return run_campaign(a.files, seeds=a.seeds, out=a.out, jobs=a.jobs, scheduler=a.scheduler, resume=a.resume,
                        run_timeout_s=a.run_timeout_s, quiet=a.quiet)  # fmt: skip


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return n


def _cmd_plot(a: argparse.Namespace) -> int:
    from rov.plot import PlotError, load_run, plot_run
    from rov.report import write_report

    try:
        log = load_run(Path(a.dir))
        figures = plot_run(Path(a.dir), log)
        report = write_report(Path(a.dir), figures, log)
    except PlotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for f in [*figures, report]:
        print(f)
    return 0


def _cmd_monitor(a: argparse.Namespace) -> int:
    from rov.runner import watch_mission

    out = a.out or f"runs/{Path(a.scenario).stem}"
    return watch_mission(a.scenario, out, a.connect, seed=a.seed, vehicle=a.vehicle, plot=not a.no_plot,
                         zenoh_config=a.zenoh_config)  # fmt: skip


def _wait_for_go(log: object) -> bool:
    """--standby: everything imported, wait for SIGUSR1 before opening the session (so `rov run` can bring a
    router back at an exact moment; a Python start takes seconds on a loaded machine). False on SIGTERM/SIGINT
    or when the parent is gone."""
    import signal
    import threading

    from common.session import on_signals, watch_parent

    go, stop = threading.Event(), threading.Event()
    on_signals(lambda s: (go if s == signal.SIGUSR1 else stop).set(), (signal.SIGUSR1, signal.SIGTERM, signal.SIGINT))
    watch_parent(stop, log)  # type: ignore[arg-type]
    while not go.wait(0.05):
        if stop.is_set():
            return False
    return True


#: zenoh's own log in a secured router: warnings, and the access-control decisions, where a refusal shows as
#: "... Username(<identity>) ... is unauthorized to Put (ingress) on <key>" (traced once per key a session
#: declares; RUST_LOG overrides it)
SECURE_ROUTER_LOG = "warn,zenoh::net::routing::interceptor::access_control=trace"


def _cmd_router(a: argparse.Namespace) -> int:
    import zenoh

    from common.security import SecurityError
    from common.session import Node, setup_logging

    log = setup_logging("router")
    a.mode, a.connect, a.zenoh_config = "router", a.connect or [], a.config
    if a.config:  # validated before anything else: a bad file is an error now, never an open router
        from common.session import load_zenoh_file

        try:
            load_zenoh_file(a.config, router=True)
        except SecurityError as exc:
            log.error("security configuration: %s", exc)
            return 2
        zenoh.init_log_from_env_or(SECURE_ROUTER_LOG)
    else:
        zenoh.init_log_from_env_or("error")
    use_rt_priority(a.rt_priority, log)
    if a.standby:
        log.info("standby: waiting for SIGUSR1 to open the router on %s", ", ".join(a.listen or ["its config's"]))
        if not _wait_for_go(log):
            return 0
    try:
        node = Node("router", a, log)
    except zenoh.ZError as exc:
        log.error("cannot open the router: %s", exc)
        return 1
    log.info("zenoh router listening on %s", ", ".join(a.listen or ["its config's endpoints"]))
    node.wait()
    node.close()
    return 0


def _cmd_secure(a: argparse.Namespace) -> int:
    from common import security as sec

    try:
        if a.action == "init":
            o = sec.Options(tls=a.tls or a.mtls, mtls=a.mtls, listen=a.listen or [], connect=a.connect or [],
                            days=a.days, mount=a.mount)  # fmt: skip
            if a.host:
                o.hosts = tuple(a.host)
            d = sec.init_security(a.dir, o)
            print(f"security configuration in {d}: router {d / sec.ROUTER_CONFIG}, clients {d / sec.CLIENTS}/"
                  f"<identity>.json5 ({', '.join(sec.IDENTITIES)})" + (", mutual TLS" if o.mtls else ", TLS" if o.tls
                  else ", plain TCP (add --tls)"))  # fmt: skip
            return 0
        if a.action == "rotate":
            sec.rotate_credential(a.dir, a.identity)
            print(f"new password for {a.identity}; restart the router and {a.identity} to apply it")
            return 0
        if a.action == "rules":
            print(sec.rules_table())
            return 0
        from common.session import load_zenoh_file

        for line in sec.check_security(a.dir):
            print(line)
        # and each file as zenoh itself loads it (JSON5), exactly as the programs will
        load_zenoh_file(str(Path(a.dir) / sec.ROUTER_CONFIG), router=True)
        for ident in sec.IDENTITIES:
            load_zenoh_file(str(sec.identity_config(a.dir, ident)), (ident,))
        print("ok")
        return 0
    except sec.SecurityError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _cmd_plan(a: argparse.Namespace) -> int:
    from planner.api import METHODS, PlanningInputError, plan_files, resolve
    from planner.heuristics import HEURISTICS
    from planner.search import SEARCHES

    if a.list:
        print("searches:   " + " ".join(SEARCHES))
        print("heuristics: " + " ".join(HEURISTICS))
        print("methods (thesis presets):")
        for name, m in METHODS.items():
            extra = (" --helpful" if m.helpful else "") + (f" --weight {m.weight:g}" if m.search == "wastar" else "")
            print(f"  {name:<5} = --search {m.search} --heuristic {m.heuristic}{extra}   {m.about}")
        return 0
    if not a.domain or not a.problem:
        print("error: rov plan needs DOMAIN and PROBLEM (or --list)", file=sys.stderr)
        return 2
    from planner.limits import Budget, LimitReached, process_limits

    try:
        search, heuristic, helpful, weight = resolve(a.search, a.heuristic, a.method, a.helpful, a.weight)
        budget = Budget(a.time_limit, a.memory_limit)  # one run's limits, from here on
        with process_limits(a.time_limit, a.memory_limit, budget):  # backstops behind the planner's checks
            r = plan_files(a.domain, a.problem, search, heuristic, helpful, weight, budget=budget)
    except (ValueError, PlanningInputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except LimitReached as exc:  # the alarm, in the instant between plan_files returning and its cancelling
        print(f"no plan: {exc}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(r.to_dict(), indent=2))
    elif r.solved:
        print("\n".join(r.plan))
        print(
            f"; {r.length} steps, {r.expanded} expanded, {r.generated} generated, {r.evaluated} evaluated; "
            f"parse {r.parse_time_s * 1000:.1f} ms, ground {r.ground_time_s * 1000:.1f} ms, "
            f"search {r.search_time_s * 1000:.1f} ms ({search}/{heuristic}{'/helpful' if helpful else ''})",
            file=sys.stderr,
        )
    if not r.solved:
        print(f"no plan: {r.reason}", file=sys.stderr)
        return 1
    return 0


def _cmd_validate(a: argparse.Namespace) -> int:
    from planner.pddl_io import PlanningInputError
    from planner.validate import validate_files

    try:
        v = validate_files(a.domain, a.problem, a.plan)
    except (ValueError, PlanningInputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(v.message, file=sys.stdout if v.valid else sys.stderr)
    return 0 if v.valid else 1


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
    r.add_argument("scenario", nargs="*", metavar="SCENARIO",
                   help="scenario YAML file; several: a fleet, one vehicle each, at once (docs/fleet.md)")  # fmt: skip
    r.add_argument("--vehicles", metavar="ID,ID", help="a fleet's vehicle ids, one per scenario (default: each "
                   "scenario's vehicle model, made unique: minerva, minerva-2)")  # fmt: skip
    r.add_argument("--fleet", metavar="FILE", help="a fleet file (YAML: vehicles: [{scenario, vehicle, seed}]) "
                   "instead of SCENARIO... (docs/fleet.md)")  # fmt: skip
    r.add_argument(
        "--out",
        metavar="DIR",
        help="output directory (default runs/<scenario name>); refused (exit 2) while another run uses it; "
        "a finished run's outputs there are replaced",
    )
    r.add_argument("--seed", type=int, help="override the scenario's seed")
    r.add_argument(
        "--realtime", type=positive_float, metavar="FACTOR", help="real time at FACTOR (> 0) instead of lockstep"
    )
    r.add_argument("--connect", metavar="ENDPOINT", help="use this running router instead of starting one")
    r.add_argument("--vehicle", help="vehicle id in key expressions (default minerva); one scenario only")
    r.add_argument("--no-plot", action="store_true", help="skip the figures and report.md")
    r.add_argument(
        "--peer-links",
        action="store_true",
        help="the four services as zenoh peers linked directly on loopback, their samples to each other skipping "
        "the router hop (a router on this machine only, not with --secure: peers bypass its access rules)",
    )
    r.add_argument(
        "--gui",
        nargs="?",
        const="127.0.0.1:8080",
        metavar="HOST:PORT",
        help="also start the operator station (rov gui) on HOST:PORT (default 127.0.0.1:8080) and print its URL",
    )
    r.add_argument(
        "--secure",
        nargs="?",
        const="",
        metavar="DIR",
        help="every process on its own identity, access rules enforced by the router: a new configuration with "
        "TLS in OUT/security, or the one in DIR (rov secure init; docs/security.md)",
    )
    r.add_argument(
        "--rt-priority",
        nargs="?",
        type=rt_priority_arg,
        const=DEFAULT_RT_PRIORITY,
        default=0,
        metavar="N",
        help=f"real time: the router, Verdandi and Njord at SCHED_FIFO priority N (default {DEFAULT_RT_PRIORITY}; "
        "needs root or CAP_SYS_NICE), so Frigg's and VSLAM's work never delays a thruster command (docs/deployment.md)",
    )
    r.set_defaults(func=_cmd_run)

    c = sub.add_parser("check", help="run scenarios; exit 0 only if every expectation of every one holds")
    c.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario YAML files")
    c.add_argument(
        "--out-root",
        default="runs/check",
        metavar="DIR",
        help="runs go to DIR/<name> (default runs/check); each is refused while another run uses it",
    )
    c.add_argument("--seed", type=int, help="override every scenario's seed")
    c.add_argument("--no-plot", action="store_true", help="skip the figures and report.md")
    c.set_defaults(func=_cmd_check)

    ca = sub.add_parser("campaign", help="run scenarios over many seeds (and a parameter grid) and report the "
                        "statistics (docs/campaigns.md)")  # fmt: skip
    ca.add_argument("files", nargs="+", metavar="FILE", help="scenario files, or one campaign file (scenarios:, "
                    "seeds:, grid:)")  # fmt: skip
    ca.add_argument("--seeds", metavar="SEEDS", help='seeds: "1-50", "1,4,10-12" (overrides the campaign file\'s)')
    ca.add_argument("--out", metavar="DIR", help="campaign directory (default runs/campaign/<name>)")
    ca.add_argument("--jobs", type=_positive_int, metavar="N", help="runs at once on this machine (default: the "
                    "number of cores)")  # fmt: skip
    ca.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster, e.g. "
                    "tcp://HOST:8786 (its workers need this project and a shared DIR)")  # fmt: skip
    ca.add_argument("--resume", action="store_true", help="continue the campaign in DIR: run only what has not "
                    "finished")  # fmt: skip
    ca.add_argument("--run-timeout-s", type=positive_float, metavar="S", help="kill a run after S wall seconds "
                    "(default: rov run's own wall limit + 120 s)")  # fmt: skip
    ca.add_argument("--quiet", action="store_true", help="no progress bar or summary lines")
    ca.set_defaults(func=_cmd_campaign)

    pt = sub.add_parser("plot", help="figures (PNG) and report.md of a run, from DIR/mission.mcap")
    pt.add_argument("dir", metavar="DIR", help="a run's output directory")
    pt.set_defaults(func=_cmd_plot)

    mo = sub.add_parser("monitor", help="follow a run on a running router and write DIR/summary.json")
    mo.add_argument("--scenario", required=True, help="the scenario the system is running")
    mo.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT", help="router endpoint")
    mo.add_argument(
        "--out",
        metavar="DIR",
        help="output directory (default runs/<scenario name>); refused (exit 2) while another run uses it; "
        "a finished run's outputs there are replaced",
    )
    mo.add_argument("--seed", type=int, help="the seed override the system runs with, if any")
    mo.add_argument("--vehicle", default="minerva", help="vehicle id in key expressions (default minerva)")
    mo.add_argument("--no-plot", action="store_true", help="skip the figures and report.md")
    mo.add_argument("--zenoh-config", metavar="FILE", default=os.environ.get("ROV_ZENOH_CONFIG") or None,
                    help="the recorder identity's client configuration (env ROV_ZENOH_CONFIG)")  # fmt: skip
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
    ro.add_argument("--standby", action="store_true", help="start, then wait for SIGUSR1 before listening")
    ro.add_argument("--config", metavar="FILE", help="a router configuration from `rov secure init` (JSON5); "
                    "--listen overrides its endpoints")  # fmt: skip
    add_rt_priority_arg(ro)
    ro.add_argument("--vehicle", default="minerva", help=argparse.SUPPRESS)
    ro.add_argument("--connect-timeout-s", type=float, default=30.0, help=argparse.SUPPRESS)
    ro.set_defaults(func=_cmd_router)

    se = sub.add_parser("secure", help="security configuration: identities, rules, TLS (docs/security.md)")
    ssub = se.add_subparsers(dest="action", required=True)
    si = ssub.add_parser("init", help="write a new configuration into DIR (router, credentials, client configs)")
    si.add_argument("dir", metavar="DIR")
    si.add_argument("--tls", action="store_true", help="TLS on the router's listeners (a CA and certificates)")
    si.add_argument("--mtls", action="store_true", help="mutual TLS: clients present certificates too (implies --tls)")
    si.add_argument("--listen", action="append", metavar="ENDPOINT", help="router endpoint(s) (default tcp or tls "
                    "127.0.0.1:7447)")  # fmt: skip
    si.add_argument("--connect", action="append", metavar="ENDPOINT", help="the clients' router endpoint(s)")
    si.add_argument("--host", action="append", metavar="NAME", help="names the router is reached by, for its "
                    "certificate (repeatable; default localhost, 127.0.0.1, router)")  # fmt: skip
    si.add_argument("--days", type=int, default=365, help="certificate validity (default 365)")
    si.add_argument("--mount", metavar="PATH", help="write paths as DIR is seen by the processes (e.g. in a container)")
    sc = ssub.add_parser("check", help="validate DIR: every file, certificate, credential and rule; exit 2 if not")
    sc.add_argument("dir", metavar="DIR")
    sr = ssub.add_parser("rotate", help="a new password for one identity (restart the router and it)")
    sr.add_argument("dir", metavar="DIR")
    sr.add_argument("identity")
    ssub.add_parser("rules", help="print the access rules table (Markdown)")
    se.set_defaults(func=_cmd_secure)

    pl = sub.add_parser("plan", help="plan a STRIPS/PDDL problem and print the plan in IPC format")
    pl.add_argument("domain", nargs="?", help="PDDL domain file")
    pl.add_argument("problem", nargs="?", help="PDDL problem file")
    pl.add_argument("--search", help="search algorithm (see --list)")
    pl.add_argument("--heuristic", help="heuristic (see --list)")
    pl.add_argument("--method", help="a thesis preset: bfs, hps, ffs or hffs (explicit options override it)")
    pl.add_argument("--helpful", action="store_true", help="restrict successors to FF's helpful actions")
    from planner.limits import megabytes_arg, seconds_arg, weight_arg  # light: no numpy

    pl.add_argument("--weight", type=weight_arg, help="wastar weight W in f = g + W h, finite, >= 1 (default 5)")
    pl.add_argument("--time-limit", type=seconds_arg, metavar="SECONDS",
                    help="give up after this long, parsing and grounding included (inf: no limit)")  # fmt: skip
    pl.add_argument("--memory-limit", type=megabytes_arg, metavar="MB",
                    help="give up when the planner's memory has grown by this much (inf: no limit)")  # fmt: skip
    pl.add_argument("--json", action="store_true", help="print statistics and plan as one JSON object")
    pl.add_argument("--list", action="store_true", help="list searches, heuristics and presets")
    pl.set_defaults(func=_cmd_plan)

    va = sub.add_parser("validate", help="check a plan step by step against a PDDL domain and problem")
    va.add_argument("domain")
    va.add_argument("problem")
    va.add_argument("plan", help="plan file, one (action arg ...) a line")
    va.set_defaults(func=_cmd_validate)

    # its options (zenoh's among them) are parsed by rov.gui.main, so other commands do not import zenoh
    g = sub.add_parser(
        "gui",
        help="the operator station: a web page to watch and command a mission, or replay one (rov gui --help)",
        add_help=False,
    )
    g.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    g.set_defaults(func=_cmd_gui)

    s = sub.add_parser("schema", help="print a JSON schema")
    s.add_argument("what", choices=("scenario", "messages"))
    s.set_defaults(func=_cmd_schema)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["gui"]:  # every option is the operator station's (see build_parser)
        return _cmd_gui(argparse.Namespace(args=argv[1:]))
    a = build_parser().parse_args(argv)
    if a.command == "router" and not a.listen and not a.config:
        a.listen = ["tcp/127.0.0.1:7447"]
    try:
        return a.func(a)
    except BrokenPipeError:  # e.g. `rov schema scenario | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
