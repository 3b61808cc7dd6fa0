"""The service contract (common.service): every service is a declaration run by the one runner. Its
``--interface`` is generated from that declaration, and the adapters stay thin (issue 12)."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest

from common.messages import SERVICES
from common.service import ClockOwner, Service, interface
from services.frigg_autonomy.__main__ import FriggService
from services.njord_control.__main__ import Njord
from services.verdandi_sim.__main__ import Verdandi
from services.vslam_obstacles.__main__ import VslamFeed
from tests.conftest import ROOT

CLASSES = {"verdandi": Verdandi, "njord": Njord, "frigg": FriggService, "vslam": VslamFeed}
MODULES = {
    "verdandi": "services.verdandi_sim",
    "njord": "services.njord_control",
    "frigg": "services.frigg_autonomy",
    "vslam": "services.vslam_obstacles",
}


def test_every_service_is_declared():
    assert set(CLASSES) == set(SERVICES)
    for name, cls in CLASSES.items():
        assert name == cls.NAME
        assert issubclass(cls, ClockOwner if name == "verdandi" else Service)
        for q in cls.QUERIES:  # each query names methods the class really has
            assert callable(getattr(cls, q.answer)) and callable(getattr(cls, q.refuse))


@pytest.mark.parametrize("name", sorted(MODULES))
def test_interface_is_printed_from_the_declaration(name):
    cls = CLASSES[name]
    r = subprocess.run([sys.executable, "-m", MODULES[name], "--interface", "--vehicle", "r7"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == interface(cls, "r7")
    for i in cls.all_inputs():
        assert i.key("r7") in r.stdout
    for o in cls.OUTPUTS:
        assert o.key("r7") in r.stdout
    assert f"rov/r7/{name}/events" in r.stdout and f"rov/r7/{name}/alive" in r.stdout
    for q in cls.QUERIES:
        assert q.concrete("r7") in r.stdout


def test_peers_wait_for_what_verdandi_and_each_other_announce():
    """Lockstep pairing is part of the declaration: each peer waits for the clock, and for every peer
    whose answer to step k-1 it reads."""
    assert {i.name for i in Njord.all_inputs() if i.wait} == {"clock", "sensors", "ack/frigg"}
    assert {i.name for i in FriggService.all_inputs() if i.wait} == {"clock", "ack/njord", "ack/vslam"}
    assert {i.name: i.announced_by for i in FriggService.INPUTS if i.announced_by} == {
        "nav": "ack/njord", "status": "ack/njord", "obstacle": "ack/vslam", "tether": "clock", "battery": "clock",
        "detection": "clock",
    }  # fmt: skip
    assert {i.name for i in Verdandi.all_inputs() if i.wait} == {"ack/njord", "ack/frigg", "ack/vslam"}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_the_adapters_are_thin(name):
    """No function over 60 lines, no state in list cells, no private member of common touched."""
    path = ROOT / MODULES[name].replace(".", "/") / "__main__.py"
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            assert node.end_lineno - node.lineno + 1 <= 60, (path.name, node.name)
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.List) and len(node.value.elts) == 1:
            elt = node.value.elts[0]
            assert not (isinstance(elt, ast.Constant) and elt.value in (None, False)), (path, node.lineno)
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            assert not (isinstance(node.value, ast.Name) and node.value.id in ("node", "ctx")), (path, node.lineno)


def test_step_costs_report_per_step_milliseconds_of_each_part():
    from common.session import StepCosts

    c = StepCosts()
    c.steps, c.samples_out = 200, 800
    c.encode, c.put, c.handle = 0.02, 0.1, 0.5  # seconds over the run
    r = c.report()
    assert r["steps"] == 200 and r["samples_out"] == 800
    assert r["encode_ms"] == 0.1 and r["put_ms"] == 0.5 and r["handle_ms"] == 2.5 and r["idle_ms"] == 0.0
    assert StepCosts().report()["handle_ms"] == 0.0  # no steps: no division by zero
    busy = StepCosts()
    busy.steps = 10
    sum(i * i for i in range(300_000))  # some CPU in this process
    r = busy.report()
    assert r["cpu_s"] > 0.0  # the process's CPU since the account opened, spread over its steps
    assert abs(r["cpu_ms"] - 1000.0 * r["cpu_s"] / 10) < 0.1
