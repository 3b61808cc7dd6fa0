"""Issue 15 through a real secured router (`rov router --config`, mutual TLS, user/password, access control)
and real service processes: who may connect, who may publish, query and serve what, and a whole mission on
identities that ends exactly as the unsecured one while the operator's identity tries to drive the thrusters.
One configuration and one router for the module."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from common import security as sec
from common.messages import GroundTruth, Setpoint, ThrusterCommand, key
from common.session import load_zenoh_file, make_config
from rov.monitor import WALL_CLOCK_FIELDS
from rov.runner import free_endpoint
from tests.conftest import ROOT, TRANSIT_DEMO, CheckedRun

pytestmark = pytest.mark.integration
V = "minerva"


class Deployment:
    def __init__(self, d: Path, endpoint: str, log: Path) -> None:
        self.dir, self.endpoint, self.log = d, endpoint, log

    def config(self, ident: str) -> zenoh.Config:
        base, _ = load_zenoh_file(str(sec.identity_config(self.dir, ident)), (ident,))
        return make_config("client", [self.endpoint], None, 3.0, base)

    def open(self, ident: str) -> zenoh.Session:
        return zenoh.open(self.config(ident))

    def router_log(self) -> str:
        return re.sub(r"\x1b\[[0-9;]*m", "", self.log.read_text(errors="replace"))


@pytest.fixture(scope="module")
def dep(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    root = tmp_path_factory.mktemp("secure")
    d = sec.init_security(root / "conf", sec.Options(mtls=True))
    ep = free_endpoint(tls=True)
    log = root / "router.log"
    with log.open("wb") as f:
        p = subprocess.Popen([sys.executable, "-m", "rov.cli", "router", "--config", str(d / sec.ROUTER_CONFIG),
                              "--listen", ep], stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)  # fmt: skip
    dep = Deployment(d, ep, log)
    deadline = time.monotonic() + 30
    while True:
        try:
            dep.open(sec.RECORDER).close()
            break
        except zenoh.ZError:
            if time.monotonic() > deadline or p.poll() is not None:
                p.kill()
                raise RuntimeError(f"secured router did not come up:\n{dep.router_log()}") from None
            time.sleep(0.2)
    yield dep
    p.terminate()
    try:
        p.wait(5)
    except subprocess.TimeoutExpired:
        p.kill()


def _client(conf: dict, endpoint: str) -> zenoh.Config:
    c = zenoh.Config.from_json5(json.dumps(conf))
    return make_config("client", [endpoint], None, 1.0, c)


def _conf(dep: Deployment, ident: str) -> dict:
    return json.loads(sec.identity_config(dep.dir, ident).read_text())


# ---------------------------------------------------------------- who may connect


def test_no_credentials_or_a_wrong_password_is_refused(dep):
    anon = _conf(dep, sec.OPERATOR)
    del anon["transport"]["auth"]
    wrong = _conf(dep, sec.OPERATOR)
    wrong["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
    for conf in (anon, wrong):
        with pytest.raises(zenoh.ZError):
            zenoh.open(_client(conf, dep.endpoint)).close()
    dep.open(sec.OPERATOR).close()  # the right one, through the same router


def test_plain_tcp_to_the_tls_endpoint_fails(dep):
    conf = _conf(dep, sec.OPERATOR)
    del conf["transport"]["link"]
    with pytest.raises(zenoh.ZError):
        zenoh.open(_client(conf, dep.endpoint.replace("tls/", "tcp/"))).close()


def test_mutual_tls_refuses_a_foreign_certificate_and_none(dep, tmp_path):
    other = sec.init_security(tmp_path / "other", sec.Options(mtls=True))  # another CA
    foreign = _conf(dep, sec.OPERATOR)  # trusts our router, presents the other CA's certificate
    foreign["transport"]["link"]["tls"].update(
        connect_certificate=str(other / "tls" / "operator.pem"),
        connect_private_key=str(other / "tls" / "operator-key.pem"),
    )
    none = _conf(dep, sec.OPERATOR)
    for k in ("connect_certificate", "connect_private_key"):
        del none["transport"]["link"]["tls"][k]
    none["transport"]["link"]["tls"]["enable_mtls"] = False
    for conf in (foreign, none):
        with pytest.raises(zenoh.ZError):
            zenoh.open(_client(conf, dep.endpoint)).close()


# ---------------------------------------------------------------- who may publish, query and serve


def _delivered(dep: Deployment, ident: str, model: type, ke: str) -> bool:
    """Does a put by ``ident`` on ``ke`` reach the recorder (who may read everything)?"""
    got = threading.Event()
    rec, src = dep.open(sec.RECORDER), dep.open(ident)
    try:
        rec.declare_subscriber(ke, lambda _s: got.set())
        pub = src.declare_publisher(ke)
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline and not got.is_set():
            pub.put(b"\x80")
            got.wait(0.1)
        return got.is_set()
    finally:
        src.close()
        rec.close()


def test_only_njord_publishes_thrusters_and_only_frigg_setpoints(dep):
    thrusters, setpoint = key(ThrusterCommand, V), key(Setpoint, V)
    assert _delivered(dep, "njord", ThrusterCommand, thrusters)
    assert not _delivered(dep, "frigg", ThrusterCommand, thrusters)
    assert not _delivered(dep, sec.OPERATOR, ThrusterCommand, thrusters)
    assert _delivered(dep, "frigg", Setpoint, setpoint)
    assert not _delivered(dep, "njord", Setpoint, setpoint)
    assert not _delivered(dep, "vslam", GroundTruth, key(GroundTruth, V))  # only Verdandi: truth


def _answers(dep: Deployment, asker: str, server: str, template: str) -> bool:
    """A query by ``asker`` to a queryable held by ``server``'s identity: answered?"""
    ke = template.format(vehicle=V)
    srv, q = dep.open(server), dep.open(asker)
    try:
        srv.declare_queryable(ke, lambda query: query.reply(query.key_expr, b"{}"))
        time.sleep(0.3)
        return any(r.ok is not None for r in q.get(ke, payload=b"{}", timeout=1.5))
    finally:
        q.close()
        srv.close()


def test_the_operator_switches_modes_but_only_the_engineer_injects_faults(dep):
    from common.messages import FRIGG_GOAL_KEY, INJECT_KEY, NJORD_MODE_KEY

    assert _answers(dep, sec.OPERATOR, "njord", NJORD_MODE_KEY)
    assert _answers(dep, sec.OPERATOR, "frigg", FRIGG_GOAL_KEY)
    assert not _answers(dep, sec.OPERATOR, "verdandi", INJECT_KEY)
    assert _answers(dep, sec.ENGINEER, "verdandi", INJECT_KEY)
    assert not _answers(dep, "vslam", "njord", NJORD_MODE_KEY)  # a service queries only what it declares
    assert not _answers(dep, sec.ENGINEER, sec.OPERATOR, NJORD_MODE_KEY)  # nobody else may serve Njord's query


# ---------------------------------------------------------------- a whole mission


def _rov_run(out: Path, *extra: str) -> tuple[int, dict]:
    p = subprocess.run([sys.executable, "-m", "rov.cli", "run", str(TRANSIT_DEMO), "--out", str(out), "--no-plot",
                        *extra], cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert (out / "summary.json").is_file(), p.stdout[-3000:] + p.stderr[-3000:]
    return p.returncode, json.loads((out / "summary.json").read_text())


def test_a_mission_on_identities_under_mtls_ends_as_unsecured_while_the_operator_forges_thrusters(
    dep, tmp_path, transit_demo_check: CheckedRun
):
    stop = threading.Event()
    forged = [0]

    def attack() -> None:
        """The operator's identity puts full thrust on Njord's topic all through the run."""
        s = dep.open(sec.OPERATOR)
        pub = s.declare_publisher(key(ThrusterCommand, V))
        from common.codec import encode

        while not stop.wait(0.02):
            k = forged[0]
            pub.put(encode(ThrusterCommand(step=k, t_s=0.1 * k, rpm=[3000.0] * 5, mode="manual")))
            forged[0] += 1
        s.close()

    t = threading.Thread(target=attack, daemon=True)
    t.start()
    try:
        code_s, secured = _rov_run(tmp_path / "secure", "--secure", str(dep.dir), "--connect", dep.endpoint)
    finally:
        stop.set()
        t.join(5)
    code_u, plain = transit_demo_check.proc.returncode, copy.deepcopy(transit_demo_check.summary)  # unsecured
    assert forged[0] > 50
    assert code_s == code_u == 0 and secured["completed"], secured
    for f in WALL_CLOCK_FIELDS:
        secured.pop(f), plain.pop(f)
    assert secured == plain  # same truth, step for step: not one forged command reached Verdandi
    log = dep.router_log()
    assert re.search(r"Username\(operator\).*unauthorized to Put \(ingress\) on rov/minerva/njord/thrusters", log)
    for svc in ("verdandi", "njord", "frigg", "vslam"):  # each service ran on its own identity
        assert f"Username({svc})" in log
