"""--rt-priority (common.realtime): SCHED_FIFO on every thread of a process, refused cleanly without the right,
and `rov run` giving it to the sensor-to-thruster path only."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from common.realtime import RT_PRIORITY_ENV, apply_rt_priority, rt_priority_arg, scheduling_of
from rov.runner import RT_PATH, service_commands

ROOT = Path(__file__).resolve().parents[2]
linux_root = pytest.mark.skipif(
    not hasattr(os, "sched_setscheduler") or os.geteuid() != 0, reason="SCHED_FIFO needs Linux and root"
)


def test_the_priority_is_zero_or_a_fifo_priority() -> None:
    assert rt_priority_arg("0") == 0 and rt_priority_arg("20") == 20 and rt_priority_arg("99") == 99
    for bad in ("-1", "100", "x", "2.5", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            rt_priority_arg(bad)


def test_zero_changes_nothing() -> None:
    before = scheduling_of(0)
    assert apply_rt_priority(0) is None
    assert scheduling_of(0) == before


def _child(code: str, env: dict[str, str] | None = None, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, cwd=ROOT,
                          timeout=60, env={**os.environ, **(env or {})}, **kw)  # type: ignore[call-overload]  # fmt: skip


@linux_root
def test_every_thread_is_fifo_also_those_started_after() -> None:
    """The policy reaches threads that exist already and is inherited by later ones (zenoh's runtime)."""
    r = _child("""
        import os, threading
        from common.realtime import apply_rt_priority, scheduling_of
        gate = threading.Event()
        early = threading.Thread(target=gate.wait); early.start()
        assert apply_rt_priority(7) is None
        seen = []
        late = threading.Thread(target=lambda: seen.append(scheduling_of(threading.get_native_id()))); late.start()
        late.join()
        print(scheduling_of(early.native_id), scheduling_of(0), seen[0])
        gate.set()
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["('fifo',", "7)"] * 3


@linux_root
def test_a_process_without_the_right_is_told_why_and_runs_on() -> None:
    r = _child("""
        import os
        from common.realtime import apply_rt_priority, scheduling_of  # first: nobody cannot read root's Python
        os.setuid(65534)  # nobody: no CAP_SYS_NICE, RLIMIT_RTPRIO 0
        print(apply_rt_priority(20)); print(scheduling_of(0))
    """)
    assert r.returncode == 0, r.stderr
    why, sched = r.stdout.strip().splitlines()
    assert "permission denied" in why and "CAP_SYS_NICE" in why
    assert sched == "('other', 0)"


def test_rov_run_gives_it_to_verdandi_and_njord_only(tmp_path: Path) -> None:
    assert set(RT_PATH) == {"verdandi", "njord"}
    cmds = service_commands("s.yaml", "tcp/127.0.0.1:1", "minerva", None, 1.0, tmp_path, rt_priority=20)
    for name, argv in cmds.items():
        i = argv.index("--rt-priority")
        assert argv[i + 1] == ("20" if name in RT_PATH else "0"), name
    # and normal scheduling for all when not asked: explicit, so an environment default cannot leak into Frigg
    plain = service_commands("s.yaml", "tcp/127.0.0.1:1", "minerva", None, 1.0, tmp_path)
    assert all(argv[argv.index("--rt-priority") + 1] == "0" for argv in plain.values())


def test_a_bad_priority_is_refused_at_the_command_line() -> None:
    r = _child("from services.njord_control.__main__ import Njord; from common.service_runner import run; "
               "run(Njord, ['--rt-priority', '150'])")  # fmt: skip
    assert r.returncode == 2 and "--rt-priority" in r.stderr and "1..99" in r.stderr
    r = _child("from rov.cli import main; main(['router'])", env={RT_PRIORITY_ENV: "abc"})
    assert r.returncode == 2 and "not an integer: 'abc'" in r.stderr


@linux_root
def test_the_router_runs_at_the_priority_asked() -> None:
    """A real `rov router --rt-priority 5`: its threads (zenoh's runtime among them) on SCHED_FIFO 5."""
    from rov.runner import free_endpoint

    ep = free_endpoint()
    p = subprocess.Popen([sys.executable, "-m", "rov.cli", "router", "--listen", ep, "--rt-priority", "5"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        assert p.stdout is not None
        deadline = time.monotonic() + 60
        lines = []
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            lines.append(line)
            if "listening on" in line or not line:
                break
        assert any("listening on" in ln for ln in lines), lines
        assert any("SCHED_FIFO priority 5" in ln for ln in lines), lines
        tids = [int(t) for t in os.listdir(f"/proc/{p.pid}/task")]
        assert len(tids) > 1  # zenoh's threads exist by now
        assert {scheduling_of(t) for t in tids} == {("fifo", 5)}
    finally:
        p.terminate()
        p.wait(30)
