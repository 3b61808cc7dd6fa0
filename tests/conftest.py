"""Shared fixtures: the repository root, and a real zenoh router in its own process."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
TRANSIT_DEMO = ROOT / "scenarios" / "transit_demo.yaml"


@pytest.fixture
def router_endpoint(tmp_path: Path) -> Iterator[str]:
    """Start `rov router` on a free port; yield its endpoint; stop it."""
    from rov.runner import free_endpoint

    ep = free_endpoint()
    log = open(tmp_path / "router.log", "wb")  # noqa: SIM115
    p = subprocess.Popen([sys.executable, "-m", "rov.cli", "router", "--listen", ep], stdout=log, stderr=log)
    import zenoh

    from common.session import make_config

    deadline = time.monotonic() + 15
    while True:
        try:
            zenoh.open(make_config("client", [ep], None, 1.0)).close()
            break
        except zenoh.ZError:
            if time.monotonic() > deadline or p.poll() is not None:
                p.kill()
                raise RuntimeError("router did not come up") from None
            time.sleep(0.1)
    yield ep
    p.terminate()
    try:
        p.wait(5)
    except subprocess.TimeoutExpired:
        p.kill()
    log.close()


def query_json(session: object, key: str, payload: bytes | None, timeout: float = 5.0) -> dict:
    """A zenoh query that must get exactly one good reply; that reply's JSON payload."""
    import json

    replies = list(session.get(key, payload=payload, timeout=timeout))  # type: ignore[attr-defined]
    oks = [r.ok for r in replies if r.ok is not None]
    assert len(oks) == 1, replies
    return json.loads(oks[0].payload.to_bytes())


class CheckedRun(NamedTuple):
    """One `rov check` of a scenario: the process, its run directory and summary."""

    proc: subprocess.CompletedProcess[str]
    dir: Path
    summary: dict[str, Any]


def rov_check(path: Path, out_root: Path, timeout: float = 900) -> CheckedRun:
    """`rov check PATH` through a real router (the runner starts one) in lockstep, as a user runs it."""
    import json

    from common.scenario import load_scenario

    p = subprocess.run(
        [sys.executable, "-m", "rov.cli", "check", str(path), "--out-root", str(out_root)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
    )
    d = out_root / load_scenario(path).name
    return CheckedRun(p, d, json.loads((d / "summary.json").read_text()))


@pytest.fixture(scope="session")
def transit_demo_check(tmp_path_factory: pytest.TempPathFactory) -> CheckedRun:
    """transit_demo checked once for the whole session: the scenario library, `rov check`'s own test and the
    determinism test each judge this same run (the suite's time budget: a run is ~40 s on 2 cores)."""
    return rov_check(TRANSIT_DEMO, tmp_path_factory.mktemp("transit_demo_check"))
