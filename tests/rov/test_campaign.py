"""`rov campaign`: the input checks (seeds, campaign file, grid paths) and the aggregation on their own; crash
and time-out rows from real subprocesses; then real campaigns of a short transit_demo copy: local with two
jobs, on a real Dask cluster (a scheduler and two workers, each its own process) with the same per-seed
results, and an interrupted campaign that --resume completes without rerunning what finished (one job: so
jobs 1 and 2 give the same per-seed results too)."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from rov.campaign import (
    CampaignError,
    RunSpec,
    aggregate,
    execute_run,
    parse_seeds,
    plan_campaign,
    read_rows,
)
from tests.conftest import ROOT, TRANSIT_DEMO

SEEDS = "1-2"


def rov(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rov.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout
    )


# ------------------------------------------------------------------------------------------- input
def test_seed_ranges_lists_and_their_errors():
    assert parse_seeds("1-3") == [1, 2, 3]
    assert parse_seeds("1,4,10-12") == [1, 4, 10, 11, 12]
    assert parse_seeds(7) == [7] and parse_seeds([3, 1]) == [3, 1]
    for bad, why in [("5-1", "ends before"), ("a", "not a seed"), ("", "not a seed"), ("1,2,1-3", "more than once"),
                     ("-3", "not a seed"), (True, "not a seed"), ([1.5], "not a seed")]:  # fmt: skip
        with pytest.raises(CampaignError, match=why):
            parse_seeds(bad)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_campaign_file_grid_is_applied_and_validated(tmp_path):
    sc = _write(tmp_path / "oa.yaml", (ROOT / "scenarios" / "thesis_7_2_1_obstacle_avoidance.yaml").read_text())
    cf = _write(tmp_path / "c.yaml", "scenarios: [oa.yaml]\nseeds: 1-2\ngrid:\n  world.current.north: [0, 0.1]\n"
                "  world.obstacles.1.east: [570114, 570115]\n")  # fmt: skip
    camp = plan_campaign([str(cf)], None, str(tmp_path / "out"))
    assert len(camp.runs) == 2 * 2 * 2 and camp.name == "c"
    r = camp.runs[-1]
    assert r.id == "oa/p3/seed-2" and r.params == {"world.current.north": 0.1, "world.obstacles.1.east": 570115}
    text = dict(camp.variants)[Path(r.path)]
    from common.scenario import parse_scenario

    v = parse_scenario(text)
    assert v.world.current.north == 0.1 and v.world.obstacles[1].east == 570115 and v.world.obstacles[0].east == 570120
    assert r.rerun() == f"rov run {r.path} --seed 2 --out {tmp_path / 'out' / 'runs' / 'oa' / 'p3' / 'seed-2'}"
    assert str(sc) in camp.scenarios[0]
    # --seeds overrides the file's
    assert len(plan_campaign([str(cf)], "5", str(tmp_path / "out")).runs) == 4

    def bad(text: str, match: str) -> None:
        _write(cf, text)
        with pytest.raises((CampaignError, ValueError), match=match):
            plan_campaign([str(cf)], None, str(tmp_path / "out"))

    bad("scenarios: [oa.yaml]\nseeds: 1-2\ngrid: {world.current.nort: [0.1]}\n", r"world\.current\.nort")
    bad("scenarios: [oa.yaml]\nseeds: 1-2\ngrid: {world.obstacles.9.north: [1]}\n", "has 4 items, no item 9")
    bad("scenarios: [oa.yaml]\nseeds: 1-2\ngrid: {world.current.north: [fast]}\n", r"world\.current\.north")
    bad("scenarios: [oa.yaml]\nseeds: 1-2\ngrid: {seed.x: [1]}\n", r"seed")
    bad("scenarios: [oa.yaml]\nseeds: 1-2\ngrid: {world.current.north: []}\n", "at least one value")
    bad("scenarios: [oa.yaml]\nseed: 1-2\n", "seed: Extra inputs")
    bad("scenarios: [oa.yaml]\nseeds: 2-1\n", "c.yaml: seeds: '2-1': the range ends before it starts")
    bad("scenarios: [oa.yaml]\n", "no seeds")
    bad("scenarios: [missing.yaml]\nseeds: 1\n", "missing.yaml: cannot read")


def test_bad_input_exits_2_before_any_run(tmp_path):
    cf = _write(tmp_path / "c.yaml", f"scenarios: [{TRANSIT_DEMO}]\nseeds: 1-2\ngrid: {{limits.sim_tme_s: [5]}}\n")
    p = rov("campaign", str(cf), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "limits.sim_tme_s" in p.stderr, p.stderr
    assert not (tmp_path / "out").exists()
    p = rov("campaign", str(TRANSIT_DEMO), "--seeds", "3-x", "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "--seeds: '3-x' is not a seed" in p.stderr, p.stderr
    p = rov("campaign", str(TRANSIT_DEMO), "--jobs", "0")
    assert p.returncode == 2 and "--jobs" in p.stderr


def _row(seed: int, status: str, **kw: Any) -> dict[str, Any]:
    base = {"id": f"s/seed-{seed}", "scenario": "s", "point": None, "params": {}, "seed": seed, "status": status,
            "end_state": "completed" if status == "ok" else "timed_out", "end_reason": "x", "exit_code": 0,
            "expectations_passed": status == "ok", "min_clearance_m": None, "final_position_error_m": None,
            "mission_time_s": None, "replans": None, "collisions": None, "wall_s": 10.0, "rerun": f"rov run {seed}"}
    return base | kw  # fmt: skip


def test_aggregation_per_scenario_and_grid_point():
    rows = [
        _row(1, "ok", min_clearance_m=1.0, final_position_error_m=0.2, mission_time_s=300.0, replans=2, collisions=0),
        _row(2, "ok", min_clearance_m=3.0, final_position_error_m=0.4, mission_time_s=320.0, replans=4, collisions=0),
        _row(3, "failed", min_clearance_m=0.2, final_position_error_m=5.0, mission_time_s=1200.0, replans=6,
             collisions=1),
        _row(4, "crashed", end_state="no summary", expectations_passed=None),
        _row(5, "ok", point=1, params={"a": 1}, id="s/p1/seed-5", min_clearance_m=9.0),
    ]
    a, b = aggregate(rows)
    assert (a["runs"], a["ok"], a["success_rate"]) == (4, 2, 0.5)
    assert a["statuses"] == {"ok": 2, "failed": 1, "crashed": 1}
    assert a["end_states"] == {"completed": 2, "timed_out": 1, "no summary": 1}
    assert (a["expectations_passed"], a["expectations_judged"]) == (2, 3)
    assert a["metrics"]["min_clearance_m"] == {"n": 3, "min": 0.2, "median": 1.0, "max": 3.0, "mean": 1.4}
    assert a["metrics"]["replans"]["median"] == 4 and a["metrics"]["collisions"]["max"] == 1
    assert [(f["seed"], f["status"], f["rerun"]) for f in a["failed"]] == [(3, "failed", "rov run 3"),
                                                                           (4, "crashed", "rov run 4")]  # fmt: skip
    assert (b["point"], b["params"], b["runs"], b["success_rate"], b["failed"]) == (1, {"a": 1}, 1, 1.0, [])
    assert b["metrics"]["final_position_error_m"]["n"] == 0


def _spec(tmp_path: Path, timeout_s: float = 30.0) -> RunSpec:
    return RunSpec(id="x/seed-1", scenario="x", source="x.yaml", path="x.yaml", point=None, params={}, seed=1,
                   out=str(tmp_path / "run"), timeout_s=timeout_s)  # fmt: skip


def test_a_crashed_run_is_a_row_with_its_log_tail(tmp_path):
    code = "import sys; print('lots of output'); print('the last words', file=sys.stderr); sys.exit(7)"
    row = execute_run(_spec(tmp_path), argv=[sys.executable, "-c", code])
    assert row is not None and row["status"] == "crashed" and row["exit_code"] == 7
    assert row["end_state"] == "no summary" and row["digest"] is None
    assert row["log_tail"].splitlines()[-1] == "the last words"
    assert row["rerun"] == f"rov run x.yaml --seed 1 --out {tmp_path / 'run'}"


def test_a_run_past_its_timeout_is_killed_with_its_children(tmp_path):
    # the child starts a grandchild in its group and ignores nothing: the whole group goes
    code = ("import subprocess, sys, time; q = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']);"
            " print('child', q.pid, flush=True); time.sleep(60)")  # fmt: skip
    t0 = time.monotonic()
    row = execute_run(_spec(tmp_path, timeout_s=1.5), argv=[sys.executable, "-c", code])
    assert row is not None and row["status"] == "timeout" and time.monotonic() - t0 < 10
    assert row["end_state"].startswith("killed") and "child" in row["log_tail"]
    grandchild = int(row["log_tail"].split()[-1])
    import psutil

    time.sleep(0.2)
    with contextlib.suppress(psutil.NoSuchProcess):  # gone, or a zombie (PID 1 in some containers never reaps)
        assert psutil.Process(grandchild).status() == psutil.STATUS_ZOMBIE


def test_a_torn_last_line_is_skipped(tmp_path):
    p = tmp_path / "runs.jsonl"
    p.write_text(json.dumps(_row(1, "ok")) + "\n" + '{"id": "s/seed-2", "sta')
    assert [r["seed"] for r in read_rows(p)] == [1]


# ------------------------------------------------------------------------------------------- real campaigns
@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """transit_demo cut to 15 s of sim time (~10 s a run here): every run is a timed_out row, deterministic."""
    d = tmp_path_factory.mktemp("campaign_scenario")
    return _write(d / "camp_tiny.yaml", TRANSIT_DEMO.read_text().replace("name: transit_demo", "name: camp_tiny")
                  .replace("limits: {sim_time_s: 1200}", "limits: {sim_time_s: 15}"))  # fmt: skip


def _per_seed(out: Path) -> dict[int, tuple[Any, ...]]:
    doc = json.loads((out / "campaign.json").read_text())
    return {r["seed"]: (r["status"], r["end_state"], r["digest"], r["final_position_error_m"], r["mission_time_s"])
            for r in doc["rows"]}  # fmt: skip


@pytest.fixture(scope="module")
def local_campaign(tiny: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("campaign_local") / "c"
    p = rov("campaign", str(tiny), "--seeds", SEEDS, "--jobs", "2", "--out", str(out))
    assert p.returncode == 1, p.stdout + p.stderr  # every run timed out: not completed
    return out


@pytest.mark.integration
def test_local_campaign_with_two_jobs_writes_rows_aggregates_and_report(local_campaign: Path):
    out = local_campaign
    doc = json.loads((out / "campaign.json").read_text())
    assert (doc["runs_planned"], doc["runs_finished"], doc["interrupted"]) == (2, 2, False)
    assert [r["seed"] for r in doc["rows"]] == [1, 2]
    for r in doc["rows"]:
        assert (r["status"], r["end_state"], r["exit_code"], r["mission_time_s"]) == ("failed", "timed_out", 1, 15.0)
        assert r["digest"] and r["final_position_error_m"] > 40 and r["collisions"] == 0
        assert (Path(r["out"]) / "summary.json").is_file() and (Path(r["out"]) / "mission.mcap").is_file()
    assert doc["rows"][0]["digest"] != doc["rows"][1]["digest"]  # the seed matters
    (agg,) = doc["aggregates"]
    assert (agg["runs"], agg["success_rate"], agg["end_states"]) == (2, 0.0, {"timed_out": 2})
    assert [f["seed"] for f in doc["failed"]] == [1, 2]
    assert doc["failed"][0]["rerun"].startswith("rov run ") and "--seed 1 --out " in doc["failed"][0]["rerun"]
    assert len((out / "runs.csv").read_text().splitlines()) == 3
    report = (out / "report.md").read_text()
    assert "| camp_tiny | - | 2 | 0% | timed_out 2 |" in report and "## Runs that did not complete" in report
    assert (out / "figures" / "final_position_error_m.png").read_bytes()[:4] == b"\x89PNG"
    # a second campaign into the same directory is refused (its rows would mix): --resume or another --out
    p = rov("campaign", str(Path(doc["scenarios"][0])), "--seeds", SEEDS, "--out", str(out))
    assert p.returncode == 2 and "--resume" in p.stderr


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """A real Dask scheduler and two single-threaded workers, each its own process."""
    sched_file = tmp_path / "scheduler.json"
    logs = [open(tmp_path / f"{n}.log", "wb") for n in ("scheduler", "worker1", "worker2")]  # noqa: SIM115
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=logs[0], stderr=logs[0])]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert time.monotonic() < deadline and procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for log in logs[1:]:
            procs.append(subprocess.Popen([*dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
                                          stdout=log, stderr=log, cwd=ROOT))  # fmt: skip
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        for log in logs:
            log.close()


@pytest.mark.integration
def test_dask_cluster_gives_the_same_per_seed_results(tiny: Path, local_campaign: Path, dask_cluster: str, tmp_path):
    out = tmp_path / "c"
    p = rov("campaign", str(tiny), "--seeds", SEEDS, "--scheduler", dask_cluster, "--out", str(out))
    assert p.returncode == 1, p.stdout + p.stderr
    assert f"on dask {dask_cluster}" in p.stdout
    assert _per_seed(out) == _per_seed(local_campaign)


def _rov_processes_under(d: Path) -> list[int]:
    import psutil

    pids = []
    for proc in psutil.process_iter(["cmdline"]):
        cmd = " ".join(proc.info["cmdline"] or [])
        if str(d) in cmd and "rov.cli run" in cmd:
            pids.append(proc.pid)
    return pids


@pytest.mark.integration
def test_interrupted_campaign_keeps_finished_runs_and_resumes(tiny: Path, local_campaign: Path, tmp_path):
    out = tmp_path / "c"
    argv = [sys.executable, "-m", "rov.cli", "campaign", str(tiny), "--seeds", SEEDS, "--jobs", "1", "--out", str(out)]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    deadline = time.monotonic() + 120
    while not read_rows(out / "runs.jsonl"):
        assert time.monotonic() < deadline and p.poll() is None, p.communicate()[0]
        time.sleep(0.2)
    time.sleep(1.0)  # the second run has started
    p.send_signal(signal.SIGINT)
    text = p.communicate(timeout=60)[0]
    assert p.returncode == 130, text
    assert "interrupted" in text and not _rov_processes_under(out)  # the running mission is gone with it
    (first,) = read_rows(out / "runs.jsonl")
    doc = json.loads((out / "campaign.json").read_text())
    assert (doc["runs_finished"], doc["interrupted"]) == (1, True)
    assert "--resume" in (out / "report.md").read_text()

    r = subprocess.run([*argv, "--resume"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "1 already finished, 1 to run" in r.stdout
    rows = read_rows(out / "runs.jsonl")
    assert len(rows) == 2 and rows[0] == first  # the finished run was not run again
    assert _per_seed(out) == _per_seed(local_campaign)  # jobs 1 (and a resumed campaign) = jobs 2


# ------------------------------------------------------------------------------------------- isolation
@pytest.mark.integration
def test_a_router_port_taken_after_free_endpoint_gets_another_never_the_other_router(tmp_path, monkeypatch):
    # parallel runs: another process binds the port free_endpoint found before our router does. Our router
    # must not just die while the run connects to the other listener (another run's router): it moves on.
    import socket

    import rov.runner as runner
    from rov.faults import FaultPlan, RestartPolicy
    from rov.supervisor import ROUTER, Supervisor

    squatter = socket.socket()
    squatter.bind(("127.0.0.1", 0))
    squatter.listen()
    taken = f"tcp/127.0.0.1:{squatter.getsockname()[1]}"
    said: list[str] = []
    sup = Supervisor(tmp_path, RestartPolicy(0), FaultPlan.from_events([]), lambda _e: None,
                     lambda *a: said.append(" ".join(map(str, a))), time.monotonic())  # fmt: skip
    try:
        ep = runner._start_router(sup, None, taken, tmp_path, said.append)
        assert ep != taken and sup.managed[ROUTER].proc.popen.poll() is None
        assert any(f"{taken} was taken" in s for s in said), said
        # and when every port it tries is taken, the run fails, saying so
        sup.stop()
        monkeypatch.setattr(runner, "free_endpoint", lambda tls=False: taken)
        monkeypatch.setattr(runner, "ROUTER_PORT_TRIES", 1)  # each try is a Python start: one is enough here
        sup.stopping = False
        with pytest.raises(runner.RouterStartError, match="no free port"):
            runner._start_router(sup, None, taken, tmp_path, said.append)
    finally:
        sup.stop()
        squatter.close()
