"""`rov run`'s process supervisor: the router and the four services as managed processes with their fixed
arguments, restarted on failure with bounded retries (scenario ``faults.restart_retries``, short
exponential backoff), and the scenario's scripted process faults (``kill_service``, ``hang_service``,
``router_restart``) applied at their ``at_s`` sim time. Every exit, restart and applied fault is logged on
the terminal and handed to ``note`` (the monitor puts them into summary.json's ``process_faults``).

Threads: :meth:`Supervisor.on_clock` runs on zenoh's callback thread (every Verdandi tick) and only sends
signals, so a fault lands within a step of its time even in lockstep; every spawn happens in
:meth:`Supervisor.poll` on the runner's main thread, because PR_SET_PDEATHSIG ties a child to the *thread*
that forked it (a child spawned from a short-lived thread would get SIGTERM when that thread ends)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from common.scenario import HangService, KillService, RouterRestart
from rov.faults import EXIT_BAD_INPUT, FaultPlan, RestartPolicy, Scheduled

ROUTER = "router"
#: Verdandi exits 0/1 right after the final clock (--exit-on-finish); give that clock this long to arrive
#: before the exit counts as a crash
END_GRACE_S = 10.0
#: how long a stopped process gets between SIGTERM and SIGKILL
STOP_GRACE_S = 3.0

PR_SET_PDEATHSIG = 1
#: libc's prctl, looked up here so the child only calls it between fork and exec (Linux only)
_PRCTL = None
if sys.platform.startswith("linux"):
    import ctypes

    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl


def _die_with_parent() -> None:
    """preexec_fn: the kernel sends the child SIGTERM when the runner dies, even by SIGKILL. Safe here: the
    child execs a fresh Python right after, long before it opens zenoh."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    log: IO[bytes]


def spawn(name: str, argv: list[str], logdir: Path) -> Proc:
    """Start one child with its output appended to ``logdir/<name>.log``."""
    from common.session import PARENT_PID_ENV

    # append mode always: a standby router writes into the same log as the router it replaces
    log = open(logdir / f"{name}.log", "ab")  # noqa: SIM115 - closed when it is stopped
    # ROV_PARENT_PID: the child's Node also stops when we are gone (common.session.watch_parent)
    env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_PID_ENV: str(os.getpid())}
    p = subprocess.Popen(
        argv,
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
        start_new_session=True,
        preexec_fn=_die_with_parent,  # only a prctl call before exec
    )
    return Proc(name, p, log)


def stop_procs(procs: list[Proc], grace_s: float = STOP_GRACE_S) -> dict[str, int | None]:
    """SIGTERM everyone (SIGCONT first: a stopped process cannot act on SIGTERM), wait up to ``grace_s``,
    then SIGKILL what is left."""
    for p in procs:
        if p.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.popen.send_signal(signal.SIGCONT)
                p.popen.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    codes: dict[str, int | None] = {}
    for p in procs:
        try:
            codes[p.name] = p.popen.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.popen.kill()
            codes[p.name] = p.popen.wait()
        p.log.close()
    return codes


def describe_exit(code: int) -> str:
    """'exit 1' or 'killed by SIGKILL'."""
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
        return f"killed by signal {-code}"
    return f"exit {code}"


@dataclass
class Managed:
    """One supervised process and its history."""

    name: str
    argv: list[str]
    proc: Proc
    #: restarts by the policy so far (scripted restarts, restart_after_s, do not count)
    restarts: int = 0
    starts: int = 1
    #: the next exit is a scripted kill (or router stop); restart after this many wall seconds (None: policy)
    expect_exit: bool = False
    scripted_after_s: float | None = None
    scripted_at: float = 0.0
    #: not running now: waiting for its restart, or given up
    down: bool = False
    restart_at: float | None = None
    restart_scripted: bool = False
    given_up: bool = False
    #: SIGCONT time of a scripted hang
    resume_at: float | None = None
    #: Verdandi exited 0/1: waiting (until then) for the final clock that makes it the run's end
    end_deadline: float | None = None
    #: instances that ended during the run (their final publish counts may be missing)
    ended: int = 0
    #: the router only: a started process waiting for SIGUSR1 to listen (`rov router --standby`), so a
    #: scripted router restart is back after down_s, not after a Python start-up that can take seconds
    standby: Proc | None = None


class Supervisor:
    """The run's processes. Create it, :meth:`start` each process, call :meth:`on_clock` from the clock
    subscriber and :meth:`poll` from the main loop; :meth:`stop` at the end."""

    def __init__(
        self,
        logdir: Path,
        policy: RestartPolicy,
        plan: FaultPlan,
        note: Callable[[dict[str, Any]], None],
        say: Callable[..., None],
        wall0: float,
    ) -> None:
        self.logdir, self.policy, self.plan = logdir, policy, plan
        self._note, self._say, self.wall0 = note, say, wall0
        self.lock = threading.RLock()
        self.managed: dict[str, Managed] = {}
        self.sim_t: float = 0.0
        self.stopping = False
        #: the restart policy gave up on a process (the run's exit code says so)
        self.gave_up = False
        #: Verdandi's final tick arrived (seen on the clock topic directly, not through the recorder)
        self.final_seen = False

    # ------------------------------------------------------------ records
    def record(self, kind: str, service: str | None, message: str, **data: Any) -> None:
        now = time.monotonic()
        entry: dict[str, Any] = {
            "t_s": round(self.sim_t, 6),
            "wall_s": round(now - self.wall0, 3),
            "kind": kind,
            "service": service,
            "message": message,
            **data,
            "_wall": now,
            "_wall_unix": time.time(),  # the same clock as the services' alarm stamps (common.alarms.RAISED_WALL)
        }
        self._say(f"rov run: {kind}: {message} (t={self.sim_t:.1f} s, wall {now - self.wall0:.1f} s)")
        self._note(entry)

    # ------------------------------------------------------------ lifecycle
    def start(self, name: str, argv: list[str]) -> Proc:
        proc = spawn(name, argv, self.logdir)
        with self.lock:
            m = self.managed[name] = Managed(name, list(argv), proc)
            if name == ROUTER and self._router_restarts_left():
                m.standby = spawn(name, [*argv, "--standby"], self.logdir)
        return proc

    def _router_restarts_left(self) -> bool:
        return any(isinstance(s.spec, RouterRestart) for s in self.plan.pending)

    def procs(self, names: set[str] | None = None) -> list[Proc]:
        with self.lock:
            return [m.proc for m in self.managed.values() if names is None or m.name in names]

    def stop(self, names: set[str] | None = None) -> dict[str, int | None]:
        """Stop the processes (all, or ``names``); no restart happens afterwards."""
        with self.lock:
            self.stopping = True
            chosen = [m for m in self.managed.values() if names is None or m.name in names]
            for m in chosen:
                m.restart_at = None
            procs = [m.proc for m in chosen if not m.proc.log.closed]
            procs += [m.standby for m in chosen if m.standby is not None and not m.standby.log.closed]
        return stop_procs(procs)

    def restarted(self) -> dict[str, int]:
        """Service -> instances that ended during the run (0 for none): their topics' published counts
        cover the last instance only."""
        with self.lock:
            return {n: m.ended for n, m in self.managed.items() if m.ended}

    # ------------------------------------------------------------ scripted faults (zenoh's thread)
    def on_clock(self, t_s: float) -> None:
        """A Verdandi tick at sim time ``t_s``: apply the process faults now due. Signals only."""
        with self.lock:
            self.sim_t = t_s
            if self.stopping:
                return
            for s in self.plan.due(t_s):
                self._apply(s)

    def on_final_clock(self) -> None:
        """Verdandi's final tick arrived: its exit is the run's end, however long the monitor, which reads
        through the recorder's queue, takes to see that tick too."""
        with self.lock:
            self.final_seen = True

    def _apply(self, s: Scheduled) -> None:
        spec = s.spec
        base = {"at_s": s.at_s, "index": s.index}
        if isinstance(spec, RouterRestart):
            m = self.managed.get(ROUTER)
            if m is None:
                self.record("skipped", ROUTER, "router_restart: no embedded router (--connect)", event=spec.event,
                            **base)  # fmt: skip
                return
            if not self._signal(m, signal.SIGKILL, spec.event, base):
                return
            m.expect_exit, m.scripted_after_s, m.scripted_at = True, spec.down_s, time.monotonic()
            self.record(spec.event, ROUTER, f"router stopped for {spec.down_s:g} s", down_s=spec.down_s, **base)
        elif isinstance(spec, KillService):
            m = self.managed.get(spec.service)
            if m is None or not self._signal(m, signal.SIGKILL, spec.event, base):
                return
            m.expect_exit, m.scripted_after_s, m.scripted_at = True, spec.restart_after_s, time.monotonic()
            after = "by the restart policy" if spec.restart_after_s is None else f"in {spec.restart_after_s:g} s"
            self.record(spec.event, spec.service, f"{spec.service} killed (SIGKILL); restart {after}",
                        restart_after_s=spec.restart_after_s, **base)  # fmt: skip
        elif isinstance(spec, HangService):
            m = self.managed.get(spec.service)
            if m is None or not self._signal(m, signal.SIGSTOP, spec.event, base):
                return
            m.resume_at = time.monotonic() + spec.duration_s
            self.record(spec.event, spec.service, f"{spec.service} stopped (SIGSTOP) for {spec.duration_s:g} s",
                        duration_s=spec.duration_s, **base)  # fmt: skip

    def _signal(self, m: Managed, sig: signal.Signals, event: str, base: dict[str, Any]) -> bool:
        if m.down or m.proc.popen.poll() is not None:
            self.record("skipped", m.name, f"{event}: {m.name} is not running", event=event, **base)
            return False
        try:
            m.proc.popen.send_signal(sig)
        except ProcessLookupError:
            self.record("skipped", m.name, f"{event}: {m.name} is gone", event=event, **base)
            return False
        return True

    # ------------------------------------------------------------ the main loop's part
    def poll(self, finished: bool = False) -> str | None:
        """Resume hangs, notice exits, restart what is due. Returns why the run must stop (a process that
        exhausted its retries, or cannot be restarted), else None. ``finished``: the run has ended, so an
        exit is no longer a failure."""
        now = time.monotonic()
        with self.lock:
            if self.stopping or finished:
                return None
            for m in self.managed.values():
                if m.resume_at is not None and now >= m.resume_at:
                    m.resume_at = None
                    if m.proc.popen.poll() is None:
                        with contextlib.suppress(ProcessLookupError):
                            m.proc.popen.send_signal(signal.SIGCONT)
                        self.record("resumed", m.name, f"{m.name} continued (SIGCONT)")
            for m in self.managed.values():
                why = self._check_exit(m, now)
                if why:
                    return why
            for m in self.managed.values():
                if m.down and m.restart_at is not None and now >= m.restart_at:
                    self._restart(m)
        return None

    def _check_exit(self, m: Managed, now: float) -> str | None:
        if m.down:
            return None
        rc = m.proc.popen.poll()
        if rc is None:
            return None
        if m.name == "verdandi" and rc in (0, 1) and not m.expect_exit:
            # --exit-on-finish: Verdandi has ended the run (0 completed, 1 not) and the final clock follows
            # (the runner then stops polling). Never restarted: a new Verdandi would start the mission over.
            if m.end_deadline is None:
                m.end_deadline = now + END_GRACE_S
            if now < m.end_deadline or self.final_seen:
                return None
            m.down = True
            m.proc.log.close()
            self.record("exit", m.name, f"{m.name} ended: {describe_exit(rc)}, but its final clock never arrived")
            return f"verdandi ({describe_exit(rc)}) ended the run, but its final clock never arrived"
        m.down, m.end_deadline, m.resume_at = True, None, None
        m.ended += 1
        m.proc.log.close()
        scripted = m.expect_exit
        self.record("exit", m.name, f"{m.name} ended: {describe_exit(rc)}" + (" (scripted)" if scripted else ""),
                    returncode=rc, scripted=scripted)  # fmt: skip
        if scripted:
            m.expect_exit = False
            if m.scripted_after_s is not None:
                m.restart_at, m.restart_scripted = m.scripted_at + m.scripted_after_s, True
                return None
        if rc == EXIT_BAD_INPUT and not scripted:
            m.given_up = self.gave_up = True
            self.record("gave_up", m.name, f"{m.name} exited with code 2 (bad input): not restarted")
            return f"{m.name} exited with code 2 (bad input); not restarted"
        if not self.policy.allows(m.restarts):
            m.given_up = self.gave_up = True
            why = (
                f"{m.name} keeps failing: {describe_exit(rc)} after {m.restarts} restart"
                f"{'s' if m.restarts != 1 else ''} (faults.restart_retries {self.policy.retries}); gave up"
            )
            self.record("gave_up", m.name, why)
            return why
        m.restarts += 1
        m.restart_at, m.restart_scripted = now + self.policy.backoff_s(m.restarts), False
        return None

    def _restart(self, m: Managed) -> None:
        with open(self.logdir / f"{m.name}.log", "ab") as f:
            f.write(f"\n--- rov run: restart {m.starts} of {m.name} ---\n".encode())
        how = "scripted" if m.restart_scripted else f"restart {m.restarts} of {self.policy.retries}"
        if m.standby is not None and m.standby.popen.poll() is None:
            m.proc, m.standby = m.standby, None  # imported and waiting: listening within milliseconds
            m.proc.popen.send_signal(signal.SIGUSR1)
            how += ", the standby router"
            if self._router_restarts_left():
                m.standby = spawn(m.name, [*m.argv, "--standby"], self.logdir)
        else:
            m.proc = spawn(m.name, m.argv, self.logdir)
        m.starts += 1
        m.down, m.restart_at = False, None
        self.record("restart", m.name, f"{m.name} started again ({how}), pid {m.proc.popen.pid}",
                    attempt=m.restarts, scripted=m.restart_scripted, pid=m.proc.popen.pid)  # fmt: skip
