"""`rov run` under hostile conditions (issue 11): the scenario read once and served by Verdandi, an output
directory that cannot be made, a full disk, two runs on one directory, a SIGKILLed runner, and numeric
flags that float() accepts but no run survives (nan, inf, 0, negative)."""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import rov.runner as runner
from common.cli_types import finite_float, positive_float, timeout_or_forever
from common.scenario import load_scenario
from common.session import PARENT_PID_ENV, add_zenoh_args
from rov.cli import build_parser
from rov.monitor import MissionMonitor
from rov.recorder import read_attachment, read_log
from rov.runner import LOCK_NAME, OutputError, claim_output
from services.verdandi_sim.__main__ import parser as verdandi_parser
from tests.conftest import ROOT, TRANSIT_DEMO

CHILDREN = {"router", "verdandi", "njord", "frigg", "vslam"}


def short_scenario(tmp_path: Path, sim_time_s: float) -> Path:
    """transit_demo, ended by its time limit after ``sim_time_s``."""
    p = tmp_path / "transit_short.yaml"
    text = TRANSIT_DEMO.read_text()
    assert "limits: {sim_time_s: 1200}" in text
    text = text.replace("name: transit_demo", "name: transit_short")
    p.write_text(text.replace("limits: {sim_time_s: 1200}", f"limits: {{sim_time_s: {sim_time_s}}}"))
    return p


def rov(*args: str, timeout: float = 300, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rov.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        **kw,  # type: ignore[arg-type]
    )


def rov_popen(*args: str, log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "rov.cli", *args], stdout=log.open("wb"), stderr=subprocess.STDOUT, cwd=ROOT
    )


def wait_for(cond: object, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():  # type: ignore[operator]
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def log_has(path: Path, text: str) -> bool:
    return path.exists() and text in path.read_text(errors="replace")


def children(pid: int) -> list[int]:
    """Direct children of ``pid``, from /proc."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with open(task / "children") as f:
            out += [int(x) for x in f.read().split()]
    return out


def alive(pid: int) -> bool:
    """Running, i.e. neither gone nor a zombie (an orphan's zombie may wait for an init that never reaps)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def kill_quietly(pids: list[int]) -> None:
    for pid in pids:
        if alive(pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


# ------------------------------------------------------------------ item 4: the scenario is parsed once


@pytest.mark.integration
def test_only_verdandi_reads_the_scenario_the_others_fetch_it(tmp_path):
    out = tmp_path / "run"
    p = rov("run", str(short_scenario(tmp_path, 20)), "--out", str(out), "--seed", "7", "--no-plot")
    for name in ("njord", "frigg", "vslam"):
        log = (out / "logs" / f"{name}.log").read_text()
        assert "no --scenario: asking Verdandi" in log, (name, log)
    assert "no --scenario" not in (out / "logs" / "verdandi.log").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["seed"] == 7 and s["end_state"] == "timed_out", p.stdout + p.stderr  # the seed reached everyone
    assert s["recording"]["all_match"] and s["recording"]["error"] is None


# ------------------------------------------------------------------ item 7: --out that cannot be created


@pytest.mark.parametrize("where", ["under_a_file", "is_a_file"])
def test_out_that_cannot_be_created_is_exit_2_naming_it(tmp_path, where):
    blocker = tmp_path / "plain_file"
    blocker.write_text("not a directory\n")
    out = blocker / "run" if where == "under_a_file" else blocker
    p = rov("run", str(TRANSIT_DEMO), "--out", str(out), timeout=60)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    assert f"cannot create the output directory {out}" in p.stderr


def test_read_only_out_is_exit_2(tmp_path):
    """A read-only mount (chmod would not stop root)."""
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(mnt)]).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        p = rov("run", str(TRANSIT_DEMO), "--out", str(mnt / "run"), timeout=60)
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert f"cannot create the output directory {mnt / 'run'}: Read-only file system" in p.stderr
        p = rov("run", str(TRANSIT_DEMO), "--out", str(mnt), timeout=60)  # exists, but nothing can be written
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert str(mnt) in p.stderr and "Read-only file system" in p.stderr
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_check_with_an_out_root_that_cannot_be_created_is_exit_2(tmp_path, capsys):
    blocker = tmp_path / "plain_file"
    blocker.write_text("x")
    assert runner.check_scenarios([str(TRANSIT_DEMO)], str(blocker / "runs"), quiet=True) == 2
    assert f"cannot create the output directory {blocker / 'runs'}" in capsys.readouterr().err


# ------------------------------------------------------------------ item 8: disk full

RECORD_UNDER_LIMIT = r"""
import json, random, resource, sys
from common.codec import encode
from common.messages import Measurement, Sensors
from rov.recorder import Recorder

resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), resource.RLIM_INFINITY))
errors, seen = [], []
rec = Recorder(sys.argv[2], lambda k, m, w: seen.append(m is not None), errors.append)
rec.attach("scenario.json", "application/json", b'{"name": "x"}')
rng = random.Random(1)  # incompressible enough that a few chunks reach the limit
for k in range(int(sys.argv[3])):
    vals = {f: Measurement(value=rng.random(), t_s=k * 0.1)
            for f in ("altitude", "heading", "yaw_rate", "north", "east", "surge", "sway", "depth")}
    rec.submit("rov/minerva/verdandi/sensors", encode(Sensors(step=k, t_s=k * 0.1, **vals)))
stats = rec.close()
print(json.dumps({"errors": errors, "seen": sum(seen), "stats": stats}))
"""


def test_recorder_write_failure_is_loud_and_the_log_stays_readable(tmp_path):
    """A file-size limit (SIGXFSZ is ignored by Python, so writes fail with EFBIG): the error is reported
    once, the consumer still gets every sample, and the file reads back with exactly the samples it claims."""
    path, n = tmp_path / "log.mcap", 20000
    p = subprocess.run(
        [sys.executable, "-c", RECORD_UNDER_LIMIT, "600000", str(path), str(n)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    (err,) = r["errors"]
    assert "File too large (EFBIG)" in err and str(path) in err and "is readable" in err
    assert r["seen"] == n  # the writer thread kept feeding the consumer
    stats = r["stats"]
    assert stats["error"] == err
    kept = stats["recorded"].get("rov/minerva/verdandi/sensors", 0)
    assert 0 < kept < n and kept + stats["lost"]["rov/minerva/verdandi/sensors"] == n
    assert path.stat().st_size <= 600000
    steps = [x["step"] for _t, _ns, x in read_log(path)]
    assert steps == list(range(kept))  # a prefix, nothing torn
    assert read_attachment(path, "scenario.json") == b'{"name": "x"}'


def _limit_file_size(limit: int) -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))


@pytest.mark.integration
def test_run_with_a_full_disk_says_so_writes_the_summary_and_exits_3(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run(
        [sys.executable, "-m", "rov.cli", "run", str(short_scenario(tmp_path, 60)), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        # the runner and every child: no file over 400 kB. A 60 s run logs ~630 kB, in chunks of at most
        # CHUNK_BYTES (1 MB) of JSON, ~210 kB zstd-compressed: the first full chunk fits, the run does not.
        # (At 100 kB a fast run's first chunk of data did not fit: nothing was kept, by design.)
        preexec_fn=lambda: _limit_file_size(400_000),
    )
    assert "Traceback" not in p.stderr, p.stderr
    assert p.returncode == 3 == runner.EXIT_OUTPUT_FAILED, p.stdout + p.stderr
    assert "rov run: RECORDING FAILED: cannot write" in p.stderr and "File too large (EFBIG)" in p.stderr
    assert "error: rov run: the recording failed" in p.stderr
    assert "[NOT RECORDING]" in p.stdout or "RECORDING FAILED" in p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["end_state"] == "timed_out" and s["sim_time_s"] == pytest.approx(60.0, abs=0.2)  # the run went on
    rec = s["recording"]
    assert "File too large" in rec["error"] and rec["lost"] > 0 and rec["all_match"] is False
    got = sum(1 for _ in read_log(out / "mission.mcap"))
    assert got == rec["samples"] > 0
    assert json.loads(read_attachment(out / "mission.mcap", "scenario.json") or b"{}")["name"] == "transit_short"
    assert not (out / "report.md").exists()


def test_summary_that_cannot_be_written_is_said_and_reported(tmp_path, capsys):
    blocker = tmp_path / "plain_file"
    blocker.write_text("x")
    monitor = MissionMonitor(load_scenario(TRANSIT_DEMO))
    summary, written = runner._finish(monitor, blocker / "run", time.monotonic(), None, lambda *_a: None)
    assert not written and summary["end_state"]
    assert f"cannot write {blocker / 'run' / 'summary.json'}" in capsys.readouterr().err
    rec = {"error": None}
    assert runner._outcome_code(summary, written, rec, "rov run") == runner.EXIT_OUTPUT_FAILED
    assert "summary.json could not be written" in capsys.readouterr().err


# ------------------------------------------------------------------ item 9: one run per output directory


def test_a_directory_another_run_holds_is_refused(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    with open(out / LOCK_NAME, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        held.write("pid 12345, since then\n")
        held.flush()
        (out / "summary.json").write_text('{"theirs": true}\n')
        p = rov("run", str(TRANSIT_DEMO), "--out", str(out), timeout=60)
        assert p.returncode == 2, p.stdout + p.stderr
        assert f"the output directory {out} is in use by another run (pid 12345, since then)" in p.stderr
        assert json.loads((out / "summary.json").read_text()) == {"theirs": True}  # untouched
        assert not (out / "logs").exists()


@pytest.mark.integration
def test_a_second_run_on_a_running_runs_directory_is_refused(tmp_path):
    out = tmp_path / "run"
    first = rov_popen("run", str(short_scenario(tmp_path, 60)), "--out", str(out), "--no-plot", log=tmp_path / "a")
    try:
        wait_for(lambda: (out / "logs" / "verdandi.log").exists(), 60, "the first run to start")
        p = rov("run", str(TRANSIT_DEMO), "--out", str(out), timeout=60)
        assert p.returncode == 2, p.stdout + p.stderr
        assert f"is in use by another run (pid {first.pid}, since" in p.stderr
        assert first.wait(300) == 1, (tmp_path / "a").read_text()  # the time limit ends it: not completed
    finally:
        if first.poll() is None:
            first.kill()
    s = json.loads((out / "summary.json").read_text())
    assert s["end_state"] == "timed_out" and s["recording"]["all_match"]


def test_a_finished_runs_directory_is_reused_without_its_stale_outputs(tmp_path):
    out = tmp_path / "run"
    (out / "logs").mkdir(parents=True)
    for f in ("summary.json", "report.md", "mission.mcap", "states.png", "logs/router.log"):
        (out / f).write_text("old")
    (out / "mine.txt").write_text("not ours")
    lock = claim_output(out, stale=("logs/router.log",))
    try:
        assert sorted(p.name for p in out.iterdir()) == ["logs", "mine.txt", LOCK_NAME]
        assert (out / LOCK_NAME).read_text().startswith(f"pid {os.getpid()}, since ")
        with pytest.raises(OutputError, match="in use by another run"):
            claim_output(out)  # a second open file description: flock refuses it, even in this process
    finally:
        lock.close()
    claim_output(out).close()  # released


# ------------------------------------------------------------------ item 10: children die with the runner


@pytest.mark.integration
def test_sigkill_of_rov_run_leaves_no_child_running(tmp_path):
    out = tmp_path / "run"
    p = rov_popen("run", str(short_scenario(tmp_path, 3600)), "--out", str(out), "--no-plot", log=tmp_path / "log")
    kids: list[int] = []
    try:
        wait_for(lambda: log_has(out / "logs" / "verdandi.log", "all services up"), 90, "the services")
        kids = children(p.pid)
        names = {cmdline(k).split(" -m ")[-1].split()[0] for k in kids}
        assert len(kids) == 5 and names == {"rov.cli", *runner.SERVICE_MODULES.values()}, names
        p.kill()
        p.wait()
        deadline = time.monotonic() + 5
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [cmdline(k) for k in kids if alive(k)]
    finally:
        if p.poll() is None:
            p.kill()
        kill_quietly(kids)


PARENT_THEN_ROUTER = r"""
import os, subprocess, sys, time
env = {**os.environ, "ROV_PARENT_PID": str(os.getpid())}
child = subprocess.Popen([sys.executable, "-m", "rov.cli", "router", "--listen", sys.argv[1]], env=env)
print(child.pid, flush=True)
time.sleep(600)
"""


@pytest.mark.integration
def test_a_node_stops_when_its_parent_is_gone_without_pdeathsig(tmp_path):
    """The pid watch alone (no PR_SET_PDEATHSIG here): a SIGKILLed parent's router stops within a second."""
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT_THEN_ROUTER, runner.free_endpoint()], stdout=subprocess.PIPE, cwd=ROOT
    )
    child = -1
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        wait_for(lambda: alive(child) and "rov.cli router" in cmdline(child), 30, "the router")
        time.sleep(1.0)  # well into its zenoh session
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 5
        while alive(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not alive(child)
    finally:
        if parent.poll() is None:
            parent.kill()
        kill_quietly([child] if child > 0 else [])


#: PR_GET_PDEATHSIG = 2: the child's parent-death signal, from the kernel
PRINT_PDEATHSIG = (
    "import ctypes; v = ctypes.c_int(); ctypes.CDLL(None).prctl(2, ctypes.byref(v), 0, 0, 0); print(v.value)"
)


def test_the_runner_tells_its_children_its_pid_and_asks_for_pdeathsig(tmp_path):
    proc = runner._spawn(
        "probe",
        [sys.executable, "-c", f"import os; print(os.environ['{PARENT_PID_ENV}'], open('/proc/self/status').read())"],
        tmp_path,
    )
    proc.popen.wait(30)
    proc.log.close()
    text = (tmp_path / "probe.log").read_text()
    assert text.split()[0] == str(os.getpid())
    if sys.platform.startswith("linux"):  # the parent-death signal shows in no /proc file; ask the kernel
        probe = runner._spawn(
            "pdeathsig",
            [
                sys.executable,
                "-c",
                PRINT_PDEATHSIG,
            ],
            tmp_path,
        )
        probe.popen.wait(30)
        probe.log.close()
        assert (tmp_path / "pdeathsig.log").read_text().strip() == str(int(signal.SIGTERM))


# ------------------------------------------------------------------ item 11: numeric flags


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-2", "abc"])
def test_rov_run_rejects_a_realtime_factor_no_run_survives(value, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["run", str(TRANSIT_DEMO), f"--realtime={value}"])
    assert exc.value.code == 2
    assert "argument --realtime:" in capsys.readouterr().err


@pytest.mark.parametrize(
    "flag",
    [["--realtime=nan"], ["--realtime=inf"], ["--realtime=0"], ["--peer-timeout-s=nan"], ["--step-timeout-s=-1"]],
)
def test_verdandi_rejects_non_finite_or_non_positive_numbers(flag, capsys):
    with pytest.raises(SystemExit) as exc:
        verdandi_parser().parse_args(["--scenario", str(TRANSIT_DEMO), *flag])
    assert exc.value.code == 2 and f"argument {flag[0].split('=')[0]}:" in capsys.readouterr().err


def test_connect_timeout_accepts_seconds_or_forever_only(monkeypatch, capsys):
    def parse(*argv: str) -> argparse.Namespace:
        p = argparse.ArgumentParser()
        add_zenoh_args(p)
        return p.parse_args(argv)

    assert parse().connect_timeout_s == 30.0
    assert parse("--connect-timeout-s", "-1").connect_timeout_s == -1.0
    assert parse("--connect-timeout-s", "2.5").connect_timeout_s == 2.5
    for bad in ("nan", "inf", "-0.5"):
        with pytest.raises(SystemExit):
            parse("--connect-timeout-s", bad)
        assert "argument --connect-timeout-s:" in capsys.readouterr().err
    monkeypatch.setenv("ROV_CONNECT_TIMEOUT_S", "nan")  # the environment's default is validated too
    with pytest.raises(SystemExit):
        parse()
    assert "argument --connect-timeout-s:" in capsys.readouterr().err


def test_cli_types():
    assert finite_float("-3.5") == -3.5 and positive_float("1e-3") == 0.001 and timeout_or_forever("0") == 0.0
    for f, bad in [(finite_float, "nan"), (positive_float, "0"), (positive_float, "inf"), (timeout_or_forever, "-2")]:
        with pytest.raises(argparse.ArgumentTypeError):
            f(bad)


def test_run_mission_rejects_a_non_finite_realtime_too(tmp_path, capsys):
    code, summary = runner.run_mission(str(TRANSIT_DEMO), str(tmp_path / "run"), realtime=float("inf"), quiet=True)
    assert (code, summary) == (2, None) and "--realtime must be a finite factor > 0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
