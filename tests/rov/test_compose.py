"""docker-compose.yml and the Dockerfile: checked against the package itself, since no Docker engine runs
here. Every service command must be `python -m <a real service module>` with arguments its own argparse
parser accepts and a scenario that loads; the router must be a pinned zenohd that matches the zenoh
Python package. The checkers are plain functions, and each is also shown to reject a broken copy."""

from __future__ import annotations

import argparse
import contextlib
import copy
import importlib
import importlib.metadata
import importlib.util
import io
import json
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from common.scenario import ScenarioError, load_scenario
from common.service import ClockOwner
from common.service_runner import parser as service_parser
from rov.runner import SERVICE_MODULES, free_endpoint

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker-compose.yml"
DOCKERFILE = REPO / "Dockerfile"
ROUTER = "router"
MONITOR = "monitor"
ROUTER_ENDPOINT = "tcp/router:7447"
ZENOH_IMAGE = "eclipse/zenoh"
MIN_PYTHON = (3, 11)


# ---------------------------------------------------------------- checkers


def load_compose(path: Path = COMPOSE) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict), f"{path}: not a mapping"
    return data


def zenoh_python_minor() -> tuple[int, int]:
    major, minor = importlib.metadata.version("eclipse-zenoh").split(".")[:2]
    return int(major), int(minor)


def command_list(cmd: Any) -> list[str]:
    if isinstance(cmd, str):
        return shlex.split(cmd)
    if isinstance(cmd, list) and all(isinstance(a, str) for a in cmd):
        return list(cmd)
    raise TypeError(f"command must be a string or a list of strings, got {cmd!r}")


def _has_main(module: str) -> bool:
    try:
        return (
            importlib.util.find_spec(module) is not None and importlib.util.find_spec(f"{module}.__main__") is not None
        )
    except (ImportError, ValueError):  # a missing parent package, or a plain module with no submodules
        return False


def check_command(name: str, cmd: Any, repo: Path = REPO, endpoint: str = ROUTER_ENDPOINT) -> tuple[list[str], Any]:
    """Problems with one service's command (it must connect to ``endpoint``, its site's router), and its parsed
    arguments (None if it does not parse)."""
    try:
        argv = command_list(cmd)
    except TypeError as exc:
        return [f"{name}: {exc}"], None
    if len(argv) < 3 or argv[0] not in ("python", "python3") or argv[1] != "-m":
        return [f"{name}: command must be `python -m <module> ...`, got {argv!r}"], None
    module, args = argv[2], argv[3:]
    problems = []
    if SERVICE_MODULES.get(name) != module:
        problems.append(f"{name}: runs {module}, but the package runs {SERVICE_MODULES.get(name)} as {name}")
    if not _has_main(module):
        return [*problems, f"{name}: {module} is not an importable package with a __main__"], None
    main = importlib.import_module(f"{module}.__main__")
    declared = [c for c in vars(main).values() if isinstance(c, type) and getattr(c, "NAME", None) == name]
    if not declared:
        return [*problems, f"{name}: {module}.__main__ declares no service named {name}"], None
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            ns = service_parser(declared[0], f"python -m {module}").parse_args(args)
            if issubclass(declared[0], ClockOwner) and not ns.scenario:  # as service_runner.run checks
                raise SystemExit(f"{module}: the following arguments are required: --scenario")
    except SystemExit as exc:
        why = err.getvalue().strip() or str(exc)
        return [*problems, f"{name}: arguments {args!r} do not parse: {why}"], None
    if endpoint not in (ns.connect or []):
        problems.append(f"{name}: does not connect to {endpoint} (--connect {ns.connect})")
    if ns.mode != "client":
        problems.append(f"{name}: zenoh mode {ns.mode}, expected client of the router")
    if ns.scenario is not None:
        path = repo / ns.scenario  # the image's WORKDIR mirrors the repository root
        if not path.is_file():
            problems.append(f"{name}: scenario {ns.scenario} does not exist in the repository")
        else:
            try:
                load_scenario(path, ns.seed)
            except ScenarioError as exc:
                problems.append(f"{name}: scenario does not load: {exc}")
    return problems, ns


def monitor_problems(
    svc: Any, verdandi: Any, repo: Path = REPO, endpoint: str = ROUTER_ENDPOINT, router: str = ROUTER
) -> list[str]:
    """The monitor runs `rov monitor` (a real subcommand) on the same scenario, and Verdandi waits for it."""
    from rov.cli import build_parser

    if not isinstance(svc, dict):
        return []
    try:
        argv = command_list(svc.get("command"))
    except TypeError as exc:
        return [f"{MONITOR}: {exc}"]
    if argv[:2] != ["rov", "monitor"]:
        return [f"{MONITOR}: command must be `rov monitor ...`, got {argv!r}"]
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            ns = build_parser().parse_args(argv[1:])
    except SystemExit:
        return [f"{MONITOR}: arguments do not parse: {err.getvalue().strip()}"]
    problems = []
    if ns.connect != endpoint:
        problems.append(f"{MONITOR}: does not connect to {endpoint}")
    if router not in (svc.get("depends_on") or []):
        problems.append(f"{MONITOR}: does not depend on {router}")
    if not (repo / ns.scenario).is_file():
        problems.append(f"{MONITOR}: scenario {ns.scenario} does not exist in the repository")
    if verdandi is not None:
        if ns.scenario != verdandi.scenario:
            problems.append(f"{MONITOR}: scenario {ns.scenario} differs from verdandi's {verdandi.scenario}")
        if MONITOR not in verdandi.also_wait:
            problems.append(
                f"verdandi does not wait for the {MONITOR} (--also-wait {MONITOR}): it could miss the start"
            )
    return problems


def restart_problems(services: dict[str, Any]) -> list[str]:
    """The router and the four services restart on failure with bounded retries (as `rov run` does); the
    monitor never restarts (a new one would judge half a run)."""
    problems = []
    for name in (ROUTER, *SERVICE_MODULES):
        svc = services.get(name)
        if not isinstance(svc, dict):
            continue
        policy = str(svc.get("restart", "no"))
        m = re.fullmatch(r"on-failure:(\d+)", policy)
        if m is None or not 1 <= int(m[1]) <= 10:
            problems.append(f"{name}: restart {policy!r}; expected on-failure with bounded retries (on-failure:N)")
    mon = services.get(MONITOR)
    if isinstance(mon, dict) and str(mon.get("restart", "no")) != "no":
        problems.append(f"{MONITOR}: restart {mon.get('restart')!r}; the monitor must not restart")
    return problems


GUI = "gui"


def gui_problems(svc: Any) -> list[str]:
    """The operator station (issue 14): `rov gui` with options its own parser accepts, connected to the
    router, serving on all interfaces inside the container (so --allow-remote) with the port published on
    the host's loopback only, restarted on failure like the services."""
    if not isinstance(svc, dict):
        return []
    from rov.gui.main import add_gui_arguments, parse_http

    cmd = svc.get("command")
    if not isinstance(cmd, list) or cmd[:2] != ["rov", "gui"]:
        return [f"{GUI}: command {cmd!r} is not `rov gui ...`"]
    p = argparse.ArgumentParser(prog="rov gui", exit_on_error=False)
    add_gui_arguments(p)
    try:
        ns = p.parse_args([str(c) for c in cmd[2:]])
    except (argparse.ArgumentError, SystemExit) as exc:
        return [f"{GUI}: bad options {cmd[2:]!r}: {exc}"]
    problems = []
    try:
        _host, port = parse_http(ns.http, ns.allow_remote)
    except ValueError as exc:
        return [f"{GUI}: {exc}"]
    if ns.connect != ["tcp/router:7447"]:
        problems.append(f"{GUI}: connects to {ns.connect}, not the router")
    if ROUTER not in (svc.get("depends_on") or []):
        problems.append(f"{GUI}: does not depend on {ROUTER}")
    ports = [str(x) for x in svc.get("ports") or []]
    if not any(re.fullmatch(rf"127\.0\.0\.1:\d+:{port}(/tcp)?", x) for x in ports):
        problems.append(f"{GUI}: port {port} is not published on the host's loopback ({ports})")
    policy = str(svc.get("restart", "no"))
    if re.fullmatch(r"on-failure:\d+", policy) is None:
        problems.append(f"{GUI}: restart {policy!r}; expected on-failure:N")
    return problems


def compose_problems(compose: dict[str, Any], repo: Path = REPO) -> list[str]:
    """Everything wrong with a parsed docker-compose.yml; an empty list means it is right."""
    services = compose.get("services")
    if not isinstance(services, dict):
        return ["no services mapping"]
    problems = []
    expected = {ROUTER, MONITOR, GUI, *SERVICE_MODULES}
    if set(services) != expected:
        problems.append(
            f"services are {sorted(services)}; expected exactly {sorted(expected)}"
            f" (missing {sorted(expected - set(services))}, extra {sorted(set(services) - expected)})"
        )

    router = services.get(ROUTER) or {}
    image = str(router.get("image", ""))
    repo_name, _, tag = image.partition(":")
    if repo_name != ZENOH_IMAGE:
        problems.append(f"router image {image!r} is not {ZENOH_IMAGE}")
    elif not tag or tag == "latest" or not re.fullmatch(r"\d+\.\d+\.\d+", tag):
        problems.append(f"router image {image!r} is not pinned to a release tag")
    elif tuple(map(int, tag.split(".")[:2])) != zenoh_python_minor():
        problems.append(f"router image {image!r} does not match eclipse-zenoh {zenoh_python_minor()}")
    if "build" in router:
        problems.append("router must use the zenohd image, not build one")

    parsed = {}
    for name in SERVICE_MODULES:
        svc = services.get(name)
        if not isinstance(svc, dict):
            continue
        build = svc.get("build")
        context = build.get("context") if isinstance(build, dict) else build
        dockerfile = (build.get("dockerfile") if isinstance(build, dict) else None) or "Dockerfile"
        if context is None or (repo / context).resolve() != repo.resolve():
            problems.append(f"{name}: not built from the repository root (build {build!r})")
        elif not (repo / context / dockerfile).is_file():
            problems.append(f"{name}: {dockerfile} does not exist")
        deps = svc.get("depends_on") or []
        if ROUTER not in deps:  # a list of names or a mapping name -> condition
            problems.append(f"{name}: does not depend on {ROUTER}")
        if "entrypoint" in svc:
            problems.append(f"{name}: overrides the entrypoint; the command alone should choose the service")
        cmd_problems, ns = check_command(name, svc.get("command"), repo)
        problems += cmd_problems
        if ns is not None:
            parsed[name] = ns

    problems += restart_problems(services)
    problems += gui_problems(services.get(GUI))
    if "frigg" in parsed and getattr(parsed["frigg"], "state_dir", None) is None:
        problems.append("frigg: no --state-dir: a restarted Frigg would start the mission over")
    problems += monitor_problems(services.get(MONITOR), parsed.get("verdandi"), repo)
    images = {svc.get("image") for n, svc in services.items() if n in SERVICE_MODULES and isinstance(svc, dict)}
    if len(images) > 1:
        problems.append(f"the four services use different images {sorted(map(str, images))}; build one")
    if "verdandi" in parsed:
        v = parsed["verdandi"]
        if v.realtime is not None:
            problems.append("verdandi runs in real time; the compose run must be lockstep")
        for name, ns in parsed.items():
            if ns.scenario is not None and ns.scenario != v.scenario:
                problems.append(f"{name}: scenario {ns.scenario} differs from verdandi's {v.scenario}")
            if ns.vehicle != v.vehicle:
                problems.append(f"{name}: vehicle {ns.vehicle} differs from verdandi's {v.vehicle}")
    return problems


def dockerfile_problems(text: str) -> list[str]:
    """Everything wrong with the Dockerfile's text: a python >= 3.11 base, pip install of the project,
    WORKDIR /app, scenarios in the image, no entrypoint."""
    lines = [
        ln.strip() for ln in text.replace("\\\n", " ").splitlines() if ln.strip() and not ln.lstrip().startswith("#")
    ]
    instr = [(ln.split(None, 1)[0].upper(), ln.split(None, 1)[1] if " " in ln else "") for ln in lines]
    problems = []
    froms = [a.split()[0] for i, a in instr if i == "FROM"]
    if not froms:
        return ["no FROM"]
    m = re.fullmatch(
        r"(?:docker\.io/)?(?:library/)?python:(\d+)\.(\d+)(?:\.\d+)?(?:-[\w.-]+)?(?:@sha256:[0-9a-f]+)?",
        froms[-1],
    )
    if m is None:
        problems.append(f"base image {froms[-1]} is not a pinned python:X.Y image")
    elif (int(m[1]), int(m[2])) < MIN_PYTHON:
        problems.append(f"base image {froms[-1]} is older than python {'.'.join(map(str, MIN_PYTHON))}")
    workdirs = [a for i, a in instr if i == "WORKDIR"]
    if not workdirs or workdirs[-1] != "/app":
        problems.append(f"working directory is {workdirs[-1] if workdirs else None}, not /app")
    if not any(i == "RUN" and re.search(r"pip install\b.*\s\.(\s|$)", a) for i, a in instr):
        problems.append("the project is not pip-installed (`pip install .`)")
    copies = [a.split() for i, a in instr if i in ("COPY", "ADD")]
    if not any(src.rstrip("/") in (".", "scenarios") for c in copies for src in c[:-1]):
        problems.append("scenarios/ is not copied into the image")
    sources = {src.rstrip("/") for c in copies for src in c[:-1]}
    for pkg in sorted(p.parent.name for p in REPO.glob("*/__init__.py")):  # every top-level package
        if pkg != "tests" and not sources & {".", pkg}:
            problems.append(f"the package {pkg}/ is not copied into the image")
    for build_file in ("pyproject.toml", "setup.py"):  # setup.py builds the planner's C accelerator
        if (REPO / build_file).is_file() and not sources & {".", build_file}:
            problems.append(f"{build_file} is not copied into the image")
    if any(i == "ENTRYPOINT" for i, _ in instr):
        problems.append("the image sets an ENTRYPOINT; compose's command should choose the service")
    return problems


# ---------------------------------------------------------------- the real files


def test_compose_file_is_right() -> None:
    assert compose_problems(load_compose()) == []


def test_compose_commands_are_the_package_modules() -> None:
    services = load_compose()["services"]
    for name, module in SERVICE_MODULES.items():
        assert command_list(services[name]["command"])[:3] == ["python", "-m", module]


def test_dockerfile_is_right() -> None:
    assert DOCKERFILE.is_file()
    assert dockerfile_problems(DOCKERFILE.read_text()) == []


# ---------------------------------------------------------------- the checkers reject broken copies


def _mutated(edit: Any) -> dict[str, Any]:
    c = copy.deepcopy(load_compose())
    edit(c["services"])
    return c


def _set_arg(svc: dict[str, Any], flag: str, value: str) -> None:
    cmd = command_list(svc["command"])
    cmd[cmd.index(flag) + 1] = value
    svc["command"] = cmd


def _replace(svc: dict[str, Any], old: str, new: str) -> None:
    svc["command"] = [new if a == old else a for a in command_list(svc["command"])]


MUTATIONS = {
    "unknown module": (
        lambda s: _replace(s["njord"], "services.njord_control", "services.njord_controll"),
        "not an importable package",
    ),
    "missing package": (
        lambda s: _replace(s["vslam"], "services.vslam_obstacles", "nosuchpkg.feed"),
        "not an importable package",
    ),
    "module without __main__": (
        lambda s: _replace(s["frigg"], "services.frigg_autonomy", "rov.monitor"),
        "not an importable package",
    ),
    "swapped modules": (
        lambda s: _replace(s["frigg"], "services.frigg_autonomy", "services.njord_control"),
        "but the package runs services.frigg_autonomy",
    ),
    "not python -m": (
        lambda s: s["njord"].update(command=["python", "services/njord_control/__main__.py"]),
        "python -m",
    ),
    "unknown flag": (
        lambda s: s["vslam"].update(command=[*command_list(s["vslam"]["command"]), "--rang", "5"]),
        "do not parse",
    ),
    "bad flag value": (lambda s: _set_arg(s["verdandi"], "--connect-timeout-s", "forever"), "do not parse"),
    "verdandi without scenario": (
        lambda s: s["verdandi"].update(command=command_list(s["verdandi"]["command"])[:3]),
        "do not parse",
    ),
    "missing scenario": (
        lambda s: _set_arg(s["verdandi"], "--scenario", "scenarios/nope.yaml"),
        "does not exist",
    ),
    "scenario not a scenario": (
        lambda s: _set_arg(s["njord"], "--scenario", "pyproject.toml"),
        "does not load",
    ),
    "wrong endpoint": (lambda s: _set_arg(s["frigg"], "--connect", "tcp/127.0.0.1:7447"), "does not connect"),
    "real time": (
        lambda s: s["verdandi"].update(command=[*command_list(s["verdandi"]["command"]), "--realtime", "1"]),
        "lockstep",
    ),
    "no depends_on": (lambda s: s["njord"].pop("depends_on"), "does not depend on router"),
    "other build context": (
        lambda s: s["vslam"].update(build="services"),
        "not built from the repository root",
    ),
    "no build": (lambda s: s["vslam"].pop("build"), "not built from the repository root"),
    "missing service": (lambda s: s.pop("njord"), "missing ['njord']"),
    "extra service": (lambda s: s.update(recorder=copy.deepcopy(s["frigg"])), "extra ['recorder']"),
    "monitor not rov monitor": (
        lambda s: s["monitor"].update(command=["rov", "monitr", "--scenario", "scenarios/transit_demo.yaml"]),
        "command must be `rov monitor",
    ),
    "monitor bad flag": (
        lambda s: s["monitor"].update(command=[*command_list(s["monitor"]["command"]), "--sed", "3"]),
        "monitor: arguments do not parse",
    ),
    "monitor other endpoint": (lambda s: _set_arg(s["monitor"], "--connect", "tcp/x:1"), "monitor: does not connect"),
    "verdandi does not wait for the monitor": (
        lambda s: s["verdandi"].update(
            command=[a for a in command_list(s["verdandi"]["command"]) if a not in ("--also-wait", "monitor")]
        ),
        "does not wait for the monitor",
    ),
    "no restart policy": (lambda s: s["njord"].pop("restart"), "njord: restart 'no'"),
    "unbounded restarts": (lambda s: s["vslam"].update(restart="on-failure"), "vslam: restart 'on-failure'"),
    "always restart": (lambda s: s["verdandi"].update(restart="always"), "verdandi: restart 'always'"),
    "router never restarts": (lambda s: s["router"].update(restart="no"), "router: restart 'no'"),
    "monitor restarts": (lambda s: s["monitor"].update(restart="on-failure:3"), "the monitor must not restart"),
    "frigg without state dir": (
        lambda s: s["frigg"].update(
            command=[a for a in command_list(s["frigg"]["command"]) if a not in ("--state-dir", "/tmp/frigg-state")]
        ),
        "frigg: no --state-dir",
    ),
    "router latest": (lambda s: s["router"].update(image="eclipse/zenoh:latest"), "not pinned"),
    "router untagged": (lambda s: s["router"].update(image="eclipse/zenoh"), "not pinned"),
    "router other minor": (lambda s: s["router"].update(image="eclipse/zenoh:0.11.0"), "does not match"),
    "router other image": (lambda s: s["router"].update(image="rov-autonomy:local"), "is not eclipse/zenoh"),
    "two images": (lambda s: s["frigg"].update(image="rov-frigg:local"), "different images"),
    "gui without --allow-remote": (
        lambda s: s["gui"]["command"].remove("--allow-remote"),
        "gui: --http '0.0.0.0:8080' is not a loopback address",
    ),
    "gui port open to the network": (lambda s: s["gui"].update(ports=["8080:8080/tcp"]), "gui: port 8080 is not"),
    "gui elsewhere": (lambda s: _replace(s["gui"], "tcp/router:7447", "tcp/other:7447"), "gui: connects to"),
    "gui bad option": (lambda s: s["gui"]["command"].append("--colour"), "gui: bad options"),
    "no gui": (lambda s: s.pop("gui"), "missing ['gui']"),
}


@pytest.mark.parametrize("mutation", MUTATIONS)
def test_compose_checker_rejects(mutation: str) -> None:
    edit, expect = MUTATIONS[mutation]
    problems = compose_problems(_mutated(edit))
    assert problems, f"{mutation}: accepted"
    assert any(expect in p for p in problems), problems


def test_compose_checker_rejects_invalid_scenario(tmp_path: Path) -> None:
    text = (REPO / "scenarios" / "transit_demo.yaml").read_text().replace("seabed_depth: 40", "seabed_depth: 12")
    bad = tmp_path / "shallow.yaml"
    bad.write_text(text)
    problems = compose_problems(_mutated(lambda s: _set_arg(s["vslam"], "--scenario", str(bad))))
    assert any("does not load" in p and "at or below the seabed" in p for p in problems), problems


def test_compose_checker_accepts_equivalent_forms() -> None:
    def edit(s: dict[str, Any]) -> None:
        s["njord"]["command"] = shlex.join(command_list(s["njord"]["command"]))
        s["njord"]["depends_on"] = {"router": {"condition": "service_started"}}
        s["frigg"]["build"] = "."

    assert compose_problems(_mutated(edit)) == []


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda t: re.sub(r"(?m)^FROM .*$", "FROM python:3.10-slim", t), "older than python 3.11"),
        (lambda t: re.sub(r"(?m)^FROM .*$", "FROM python:latest", t), "not a pinned python"),
        (lambda t: re.sub(r"(?m)^FROM .*$", "FROM ubuntu:24.04", t), "not a pinned python"),
        (lambda t: re.sub(r"(?m)^WORKDIR .*$", "WORKDIR /src", t), "not /app"),
        (lambda t: re.sub(r"(?m)^COPY scenarios.*$", "", t), "scenarios/ is not copied"),
        (lambda t: t.replace(" setup.py", ""), "setup.py is not copied into the image"),
        (
            lambda t: re.sub(r"pip install --no-cache-dir -e \.", "pip install --no-cache-dir numpy", t),
            "pip-installed",
        ),
        (lambda t: t + '\nENTRYPOINT ["python", "-m"]\n', "ENTRYPOINT"),
    ],
)
def test_dockerfile_checker_rejects(edit: Any, expect: str) -> None:
    text = DOCKERFILE.read_text()
    bad = edit(text)
    assert bad != text
    problems = dockerfile_problems(bad)
    assert any(expect in p for p in problems), problems


def test_dockerfile_checker_accepts_newer_python() -> None:
    text = re.sub(r"(?m)^FROM .*$", "FROM python:3.12.4-slim-bookworm", DOCKERFILE.read_text())
    assert dockerfile_problems(text) == []


# ---------------------------------------------------------------- the compose commands, run for real


@pytest.mark.integration
def test_compose_commands_complete_transit_demo(tmp_path: Path) -> None:
    """Run the four compose commands as written (python -> this interpreter, router:7447 -> a local
    router), services first and the router last, as compose may: the run must complete in lockstep."""
    endpoint = free_endpoint()
    services = load_compose()["services"]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {}

    def spawn(name: str, argv: list[str]) -> None:
        logs[name] = tmp_path / f"{name}.log"
        with open(logs[name], "wb") as log:
            procs[name] = subprocess.Popen(argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)

    try:
        for name in ("verdandi", "njord", "frigg", "vslam"):
            argv = [endpoint if a == ROUTER_ENDPOINT else a for a in command_list(services[name]["command"])]
            if "--state-dir" in argv:  # the container's own directory; here, this test's
                argv[argv.index("--state-dir") + 1] = str(tmp_path / "frigg-state")
            spawn(name, [sys.executable, *argv[1:]])
        margv = [endpoint if a == ROUTER_ENDPOINT else a for a in command_list(services[MONITOR]["command"])]
        margv[margv.index("--out") + 1] = str(tmp_path / "monitor-out")
        spawn(MONITOR, [sys.executable, "-m", "rov.cli", *margv[1:]])
        time.sleep(1.0)
        spawn(ROUTER, [sys.executable, "-m", "rov.cli", "router", "--listen", endpoint])
        code = procs["verdandi"].wait(timeout=180)
        out = logs["verdandi"].read_text()
        assert code == 0, out
        assert procs[MONITOR].wait(timeout=30) == 0, logs[MONITOR].read_text()
        summary = json.loads((tmp_path / "monitor-out" / "summary.json").read_text())
        assert summary["completed"] and summary["final_position_error_m"] <= 1.0, summary
        assert summary["messages"]["rov/minerva/verdandi/clock"] == summary["messages"]["rov/minerva/njord/ack"] + 1
        assert "all services up; lockstep" in out, out
        assert "run finished" in out and "mission completed" in out, out
        for name in ("njord", "frigg", "vslam"):
            assert procs[name].poll() is None, logs[name].read_text()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for name, p in procs.items():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                pytest.fail(f"{name} did not stop on SIGTERM")
