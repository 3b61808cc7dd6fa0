"""docker-compose.two-sites.yml (issue 16, part 2): two routers linked over a `tether` network, each site's
services on its own network, checked against the package since no Docker engine runs here. The commands
are those of tests/rov/test_compose.py's checker (real modules, arguments their parsers accept, a scenario
that loads); on top, each service must be a client of its own site's router and unable to reach the other
site's, so everything between the sites goes router to router. The run itself, with these flags, is
tests/rov/test_netns.py. Each rule is also shown to reject a broken copy."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from rov.runner import SERVICE_MODULES
from tests.rov.test_compose import (
    MONITOR,
    ZENOH_IMAGE,
    check_command,
    command_list,
    load_compose,
    monitor_problems,
    zenoh_python_minor,
)

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker-compose.two-sites.yml"
#: site -> (its router's service name, its network)
SITES = {"subsea": ("router-subsea", "subsea"), "vessel": ("router-vessel", "vessel")}
#: where each program runs (tests/netns.py's PLACEMENT, plus the monitor on the vessel)
PLACE = {"verdandi": "subsea", "vslam": "subsea", "njord": "vessel", "frigg": "vessel", MONITOR: "vessel"}
TETHER = "tether"
PORT = 7447


def _nets(svc: dict[str, Any]) -> set[str]:
    n = svc.get("networks") or []
    return set(n) if isinstance(n, list) else set(n or {})


def _router_problems(services: dict[str, Any]) -> list[str]:
    problems = []
    for name, net in SITES.values():
        r = services.get(name)
        if not isinstance(r, dict):
            problems.append(f"no {name} service")
            continue
        image = str(r.get("image", ""))
        repo_name, _, tag = image.partition(":")
        if repo_name != ZENOH_IMAGE or tuple(map(int, (tag or "0.0").split(".")[:2])) != zenoh_python_minor():
            problems.append(f"{name}: image {image!r} is not {ZENOH_IMAGE} matching eclipse-zenoh")
        argv = command_list(r.get("command") or [])
        if "--no-multicast-scouting" not in argv:
            problems.append(f"{name}: multicast scouting is on (explicit endpoints only)")
        if f"tcp/0.0.0.0:{PORT}" not in [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--listen"]:
            problems.append(f"{name}: does not listen on tcp/0.0.0.0:{PORT}")
        if _nets(r) != {net, TETHER}:
            problems.append(f"{name}: networks {sorted(_nets(r))}; expected its site's ({net}) and {TETHER}")
    sub = services.get("router-subsea") or {}
    argv = command_list(sub.get("command") or [])
    connects = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--connect"]
    if connects != [f"tcp/router-vessel:{PORT}"]:
        problems.append(f"router-subsea: connects to {connects}, not the vessel's router (tcp/router-vessel:{PORT})")
    return problems


def two_sites_problems(compose: dict[str, Any], repo: Path = REPO) -> list[str]:
    """Everything wrong with a parsed docker-compose.two-sites.yml; an empty list means it is right."""
    services = compose.get("services")
    if not isinstance(services, dict):
        return ["no services mapping"]
    expected = {*PLACE, *(r for r, _ in SITES.values())}
    problems = []
    if set(services) != expected:
        problems.append(f"services are {sorted(services)}; expected exactly {sorted(expected)}")
    problems += _router_problems(services)
    parsed = {}
    for name, site in PLACE.items():
        svc = services.get(name)
        if not isinstance(svc, dict):
            continue
        router, net = SITES[site]
        other_router, _ = next(v for k, v in SITES.items() if k != site)
        endpoint = f"tcp/{router}:{PORT}"
        if _nets(svc) != {net}:
            problems.append(f"{name}: networks {sorted(_nets(svc))}; expected only {net} (its site)")
        if _nets(svc) & _nets(services.get(other_router) or {}):
            problems.append(f"{name}: can reach {other_router} directly; the sites must meet only router to router")
        if router not in (svc.get("depends_on") or []):
            problems.append(f"{name}: does not depend on {router}")
        if name == MONITOR:
            continue
        cmd_problems, ns = check_command(name, svc.get("command"), repo, endpoint)
        problems += cmd_problems
        if ns is not None:
            parsed[name] = ns
    vessel_router = SITES["vessel"][0]
    problems += monitor_problems(
        services.get(MONITOR), parsed.get("verdandi"), repo, f"tcp/{vessel_router}:{PORT}", vessel_router
    )
    v = parsed.get("verdandi")
    if v is not None and v.realtime is not None:
        problems.append("verdandi runs in real time; the compose run must be lockstep")
    if set(compose.get("networks") or {}) != {*(n for _, n in SITES.values()), TETHER}:
        problems.append(f"networks are {sorted(compose.get('networks') or {})}")
    return problems


def test_two_sites_compose_file_is_right() -> None:
    assert two_sites_problems(load_compose(COMPOSE)) == []


def test_two_sites_uses_the_same_service_modules() -> None:
    services = load_compose(COMPOSE)["services"]
    for name, module in SERVICE_MODULES.items():
        assert command_list(services[name]["command"])[:3] == ["python", "-m", module]


def _swap(svc: dict[str, Any], old: str, new: str) -> None:
    svc["command"] = [new if a == old else a for a in svc["command"]]


def _drop(svc: dict[str, Any], *args: str) -> None:
    svc["command"] = [a for a in svc["command"] if a not in args]


V, S = "tcp/router-vessel:7447", "tcp/router-subsea:7447"
MUTATIONS = {
    "njord on the subsea router": (lambda s: _swap(s["njord"], V, S), f"njord: does not connect to {V}"),
    "verdandi on the vessel network": (lambda s: s["verdandi"].update(networks=["vessel"]), "verdandi: networks"),
    "frigg reaches both routers": (
        lambda s: s["frigg"].update(networks=["vessel", "tether"]),
        "frigg: can reach router-subsea directly",
    ),
    "routers not linked": (lambda s: _drop(s["router-subsea"], "--connect", V), "router-subsea: connects to []"),
    "subsea router off the tether": (lambda s: s["router-subsea"].update(networks=["subsea"]), "router-subsea: net"),
    "scouting on": (lambda s: _drop(s["router-vessel"], "--no-multicast-scouting"), "multicast"),
    "monitor on the subsea router": (lambda s: _swap(s["monitor"], V, S), f"monitor: does not connect to {V}"),
    "verdandi does not wait for the monitor": (
        lambda s: _drop(s["verdandi"], "--also-wait", "monitor"),
        "verdandi does not wait for the monitor",
    ),
    "bad flag": (lambda s: s["vslam"]["command"].append("--colour"), "vslam: arguments"),
    "old router image": (lambda s: s["router-vessel"].update(image="eclipse/zenoh:0.11.0"), "router-vessel: image"),
}


@pytest.mark.parametrize("mutation", MUTATIONS)
def test_two_sites_checker_rejects(mutation: str) -> None:
    edit, expect = MUTATIONS[mutation]
    compose = copy.deepcopy(load_compose(COMPOSE))
    edit(compose["services"])
    problems = two_sites_problems(compose)
    assert any(expect in p for p in problems), problems
