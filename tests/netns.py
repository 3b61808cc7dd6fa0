"""Hosts for multi-site tests: Linux network namespaces joined by veth pairs (issue 16, part 2).

Three sites as in the real deployment: ``subsea`` (the vehicle's computer, or Verdandi), ``vessel``
(topside: Njord, Frigg) and ``shore`` (the log). Two point-to-point links, each its own /24 of a
private test range, both ends created straight inside the namespaces (nothing is configured in the root
namespace): the tether ``vessel <-> subsea`` and the satellite link ``vessel <-> shore``. Namespace names
carry a prefix and our pid, so parallel runs never collide; :func:`clean_stale` removes what a killed run of
ours left behind (only namespaces of our prefix whose pid is gone).

Used by the integration test (tests/rov/test_netns.py) and the link-loss bench (bench/link_loss.py).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

#: every namespace we create is named PREFIX<pid>-<site>
PREFIX = "rovnt"
SITES = ("subsea", "vessel", "shore")
#: the links: (site a, site b, /24 prefix); a gets .1, b gets .2. 10.231.x: unlikely to be anyone's.
LINKS = (("vessel", "subsea", "10.231.16"), ("vessel", "shore", "10.231.17"))
#: the routers' port on every site
PORT = 7447
#: each site's router for its own clients: its loopback
LOCAL = f"tcp/127.0.0.1:{PORT}"
#: link device names inside the namespaces (<= 15 characters): "to-<peer site>"
DEV = "to-{peer}"


class NetnsUnavailable(Exception):
    """Network namespaces cannot be created here (not root, no `ip`, no kernel support); says why."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def our_namespaces() -> list[str]:
    """Every namespace of our prefix, ours or a previous run's."""
    p = _ip("netns", "list", check=False)
    names = [ln.split()[0] for ln in p.stdout.splitlines() if ln.strip()]
    return [n for n in names if re.fullmatch(rf"{PREFIX}\d+-\w+", n)]


def delete_namespace(name: str) -> None:
    """Kill what still runs in ``name`` (only processes we started there can be in it) and delete it; its
    veth ends go with it, and so do their peers."""
    p = _ip("netns", "pids", name, check=False)
    for pid in (int(x) for x in p.stdout.split() if x.isdigit()):
        with suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    _ip("netns", "delete", name, check=False)


def clean_stale() -> list[str]:
    """Remove our prefix's namespaces whose creating process is gone (a killed earlier run); returns them."""
    gone = []
    for n in our_namespaces():
        pid = int(re.match(rf"{PREFIX}(\d+)-", n)[1])  # type: ignore[index]
        if pid != os.getpid() and not _pid_alive(pid):
            delete_namespace(n)
            gone.append(n)
    return gone


@dataclass
class Sites:
    """The namespaces of one run: ``ns[site]`` its name, ``addr[(site, peer)]`` the site's address on the
    link to ``peer``, ``dev[(site, peer)]`` that link's device in ``site``."""

    tag: str
    ns: dict[str, str] = field(default_factory=dict)
    addr: dict[tuple[str, str], str] = field(default_factory=dict)
    dev: dict[tuple[str, str], str] = field(default_factory=dict)
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def endpoint(self, site: str, peer: str) -> str:
        """The router endpoint of ``site`` as reached from ``peer`` (over their link)."""
        return f"tcp/{self.addr[(site, peer)]}:{PORT}"

    def popen(self, site: str, argv: Sequence[str], log: Path, **kw: object) -> subprocess.Popen[bytes]:
        """Start ``argv`` in ``site``'s namespace (``ip netns exec`` execs it: the pid is the program's)."""
        with open(log, "wb") as f:
            p = subprocess.Popen(["ip", "netns", "exec", self.ns[site], *argv], stdout=f,
                                 stderr=subprocess.STDOUT, **kw)  # type: ignore[call-overload]  # fmt: skip
        self.procs.append(p)
        return p

    def run(self, site: str, *argv: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(["ip", "netns", "exec", self.ns[site], *argv], capture_output=True, text=True,
                              check=True, timeout=20)  # fmt: skip

    def link(self, site: str, peer: str, up: bool) -> None:
        """Take the link between ``site`` and ``peer`` down or up, on ``site``'s side (the peer sees no carrier)."""
        _ip("-n", self.ns[site], "link", "set", self.dev[(site, peer)], "up" if up else "down")

    def stop_all(self, grace_s: float = 5.0) -> None:
        """SIGTERM every process started here, then SIGKILL what is left after ``grace_s``."""
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def check_available() -> None:
    """Raise NetnsUnavailable, saying why, when this machine cannot give us namespaces."""
    if sys.platform != "linux":
        raise NetnsUnavailable(f"network namespaces are Linux only (this is {sys.platform})")
    if shutil.which("ip") is None:
        raise NetnsUnavailable("the `ip` command (iproute2) is not installed")
    if os.geteuid() != 0:
        raise NetnsUnavailable("creating network namespaces needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN)")


@contextmanager
def sites() -> Iterator[Sites]:
    """Build the three sites and their two links; remove them afterwards, whatever happened (processes
    first, then the namespaces, which takes the veth pairs with them). NetnsUnavailable when that fails."""
    check_available()
    clean_stale()
    s = Sites(tag=f"{PREFIX}{os.getpid()}")
    try:
        for site in SITES:
            name = f"{s.tag}-{site}"
            try:
                _ip("netns", "add", name)
            except subprocess.CalledProcessError as exc:
                raise NetnsUnavailable(f"`ip netns add {name}` failed: {exc.stderr.strip()}") from None
            s.ns[site] = name
            _ip("-n", name, "link", "set", "lo", "up")
        for a, b, net in LINKS:
            da, db = DEV.format(peer=b), DEV.format(peer=a)
            try:  # both ends are born inside their namespaces
                _ip("link", "add", da, "netns", s.ns[a], "type", "veth", "peer", "name", db, "netns", s.ns[b])
            except subprocess.CalledProcessError as exc:
                raise NetnsUnavailable(f"cannot create a veth pair: {exc.stderr.strip()}") from None
            for site, peer, dev, host in ((a, b, da, 1), (b, a, db, 2)):
                _ip("-n", s.ns[site], "addr", "add", f"{net}.{host}/24", "dev", dev)
                _ip("-n", s.ns[site], "link", "set", dev, "up")
                s.addr[(site, peer)] = f"{net}.{host}"
                s.dev[(site, peer)] = dev
        yield s
    finally:
        s.stop_all()
        for name in s.ns.values():
            delete_namespace(name)


def router_argv(listen: Sequence[str], connect: Sequence[str] = ()) -> list[str]:
    """`rov router` listening on ``listen`` and linked to the routers at ``connect``."""
    argv = [sys.executable, "-m", "rov.cli", "router"]
    for ep in listen:
        argv += ["--listen", ep]
    for ep in connect:
        argv += ["--connect", ep]
    return argv


#: where each service runs, and why (docs/deployment.md): the vehicle's side of the tether holds the simulator
#: (or the vehicle's own computer) and the VSLAM feed, which works on the camera's images; the vessel holds
#: the control loop and the autonomy, as in the NTNU lab
PLACEMENT = {"verdandi": "subsea", "vslam": "subsea", "njord": "vessel", "frigg": "vessel"}


def start_mission(s: Sites, scenario: Path, logs: Path, out: Path, realtime: float | None = None,
                  monitors: Sequence[str] = ("shore",)) -> dict[str, subprocess.Popen[bytes]]:  # fmt: skip
    """Router A on the vessel (listening on both links and its loopback), router B subsea (linked to A over
    the tether), each service on its site as a client of that site's router, and a `rov monitor` on each of
    ``monitors`` writing ``out/<site>/summary.json`` (a shore monitor reaches the vessel's router over the
    shore link). Only Verdandi reads the scenario file; the others fetch it from Verdandi. Returns the
    processes by name; they stop with :func:`sites`."""
    py = sys.executable
    root = Path(__file__).resolve().parents[1]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    a_listen = [s.endpoint("vessel", "subsea"), s.endpoint("vessel", "shore"), LOCAL]
    procs["router_vessel"] = s.popen("vessel", router_argv(a_listen), logs / "router_vessel.log", cwd=root)
    b_argv = router_argv([s.endpoint("subsea", "vessel"), LOCAL], [s.endpoint("vessel", "subsea")])
    procs["router_subsea"] = s.popen("subsea", b_argv, logs / "router_subsea.log", cwd=root)
    extra = {
        "verdandi": ["--scenario", str(scenario), "--exit-on-finish"]
        + (["--also-wait", "monitor"] if monitors else [])  # every monitor declares the same token
        + (["--realtime", repr(realtime)] if realtime else []),
        "frigg": ["--state-dir", str(out / "frigg-state")],
    }
    from rov.runner import SERVICE_MODULES

    for name, site in PLACEMENT.items():
        argv = [py, "-m", SERVICE_MODULES[name], *extra.get(name, []), "--connect", LOCAL, "--connect-timeout-s", "-1"]
        procs[name] = s.popen(site, argv, logs / f"{name}.log", cwd=root)
    for site in monitors:
        ep = LOCAL if site in ("vessel", "subsea") else s.endpoint("vessel", site)
        argv = [py, "-m", "rov.cli", "monitor", "--scenario", str(scenario), "--connect", ep,
                "--out", str(out / site), "--no-plot"]  # fmt: skip
        procs[f"monitor_{site}"] = s.popen(site, argv, logs / f"monitor_{site}.log", cwd=root)
    return procs
