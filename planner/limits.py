"""Time and memory allowances for one planning run, checked cooperatively by grounding and search.

Why cooperative: grounding is where a big problem spends its time and memory (every binding of an
action's parameters), before any search runs, so a limit that only the search honours does not bound a
run. The grounder calls :meth:`Budget.check` every few thousand bindings; the searches keep their own
deadline checks and read the clock through :meth:`Budget.clock`, which also watches memory. A run that
runs out reports which phase it was in and how far it got (``LimitReached``).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

try:
    import resource
except ImportError:  # not POSIX: no address-space cap, and resident memory unknown
    resource = None  # type: ignore[assignment]

PHASES = ("parsing", "grounding", "searching")
#: What the search sees as its deadline when only a memory limit is set: finite, so the searches'
#: ``clock() > deadline`` checks run, and no real clock reaches it.
NO_DEADLINE = sys.float_info.max
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096
#: Reading the resident size costs 5-50 us; the search clock is read every 128 expansions (about 100 us
#: with the C heuristics) and grounding checks at least once per pass, so both read it at most this often.
MEMORY_POLL_S = 0.005
#: How long after the time limit the CLI's alarm fires: the cooperative checks stop a run within
#: milliseconds, the alarm only interrupts what cannot check (the pddl library's parser, table builds).
ALARM_GRACE_S = 0.25
#: Address space the CLI allows over its size at the start plus the memory limit: the resident-memory
#: checks stop a run at the limit; the cap catches what jumps past them between two checks, without
#: failing allocations the checks would have allowed (see docs/planner.md, "Limits", for the figures).
ADDRESS_SPACE_SLACK_MB = 64


class LimitReached(Exception):
    """A time or memory limit ran out. ``kind`` is "time" or "memory"; ``phase`` one of ``PHASES``
    (None when raised by something that does not know it, e.g. a signal handler: the run fills it in);
    ``progress`` says how far the phase got."""

    def __init__(self, kind: str, phase: str | None = None, progress: str = "") -> None:
        self.kind, self.phase, self.progress = kind, phase, progress
        super().__init__(
            f"{kind} limit reached{f' while {phase}' if phase else ''}{f' ({progress})' if progress else ''}"
        )


def check_limit(value: float | None, what: str, unit: str) -> float | None:
    """A limit as given to the API: None or +inf is no limit; NaN and negative values are refused
    (NaN would compare false with everything and silently mean no limit)."""
    if value is None or value == math.inf:
        return None
    value = float(value)
    if math.isnan(value) or value < 0:
        raise ValueError(f"{what} must be a non-negative number of {unit} (or inf for none), got {value}")
    return value


def resident_bytes() -> int:
    """The process's resident memory now (Linux: /proc/self/statm); elsewhere its peak so far."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE
    except (OSError, IndexError, ValueError):
        if resource is None:
            return 0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak if sys.platform == "darwin" else peak * 1024


def _fmt_num(x: float) -> str:
    return f"{x:g}"


class Budget:
    """One run's allowance: a deadline (``time.perf_counter`` value) and a memory growth limit over the
    resident size at the start, plus the current phase and progress for the report."""

    def __init__(self, time_limit_s: float | None = None, memory_limit_mb: float | None = None) -> None:
        self.start = time.perf_counter()
        self.time_limit_s = check_limit(time_limit_s, "time limit", "seconds")
        self.memory_limit_mb = check_limit(memory_limit_mb, "memory limit", "MB")
        self.deadline = None if self.time_limit_s is None else self.start + self.time_limit_s
        self.memory_bytes = None if self.memory_limit_mb is None else int(self.memory_limit_mb * 2**20)
        self.base_rss = resident_bytes() if self.memory_bytes is not None else 0
        self.phase = "parsing"
        self.progress = ""
        self.tripped = ""  # "memory" once the search clock has seen the memory limit exceeded
        #: Set once the run has stopped, by a limit or by finishing: the CLI's alarm then does nothing
        #: (freeing a big half-built task after a limit can outlast the alarm's grace).
        self.stopped = False
        self._next_poll = 0.0
        self.marks: dict[str, float] = {"parsing": self.start}  # phase: when it started

    def enter(self, phase: str) -> None:
        """Start ``phase`` (one of PHASES): a limit reached from now on is reported as reached in it."""
        self.phase, self.progress = phase, ""
        self.marks[phase] = time.perf_counter()

    def phase_seconds(self, phase: str) -> float:
        """How long ``phase`` ran (0 if it never started); the current phase counts up to now."""
        if phase not in self.marks:
            return 0.0
        i = PHASES.index(phase)
        end = next((self.marks[p] for p in PHASES[i + 1 :] if p in self.marks), time.perf_counter())
        return end - self.marks[phase]

    @property
    def limited(self) -> bool:
        return self.deadline is not None or self.memory_bytes is not None

    def memory_used(self) -> int:
        """Resident growth since the run started, in bytes."""
        return resident_bytes() - self.base_rss

    def memory_left(self) -> float:
        return math.inf if self.memory_bytes is None else self.memory_bytes - self.memory_used()

    def check(self, progress: str | None = None) -> None:
        """Raise LimitReached if the deadline has passed or memory has grown past the limit.
        ``progress`` (how far the phase got) is kept for the report either way."""
        if progress is not None:
            self.progress = progress
        now = time.perf_counter()
        if self.deadline is not None and now > self.deadline:
            self.stopped = True
            raise LimitReached("time", self.phase, self.progress)
        if self.memory_bytes is not None and now >= self._next_poll:
            self._next_poll = now + MEMORY_POLL_S
            if self.memory_used() > self.memory_bytes:
                self.stopped = True
                raise LimitReached("memory", self.phase, self.progress)

    def search_deadline(self) -> float | None:
        """The deadline to hand a search: the real one, NO_DEADLINE when only memory is limited (so the
        search still calls :meth:`clock`), None when nothing is."""
        if self.deadline is not None:
            return self.deadline
        return NO_DEADLINE if self.memory_bytes is not None else None

    def clock(self) -> float:
        """``time.perf_counter`` for the searches' deadline checks; +inf (past any deadline) once memory
        has grown past the limit, so the search stops as at a deadline and keeps its counts."""
        now = time.perf_counter()
        if self.memory_bytes is not None and now >= self._next_poll:
            self._next_poll = now + MEMORY_POLL_S
            if self.memory_used() > self.memory_bytes:
                self.tripped, self.stopped = "memory", True
                return math.inf
        if self.deadline is not None and now > self.deadline:
            self.stopped = True  # the search stops on this reading
        return now

    def reason(self, kind: str, phase: str, progress: str = "") -> str:
        """E.g. "time limit 5 s reached while grounding (…)"; "out of memory while …" when no memory
        limit was set (a MemoryError from the system)."""
        if kind == "time":
            head = f"time limit {_fmt_num(self.time_limit_s or 0.0)} s reached"
        elif self.memory_limit_mb is not None:
            head = f"memory limit {_fmt_num(self.memory_limit_mb)} MB reached"
        else:
            head = "out of memory"
        return f"{head} while {phase}" + (f" ({progress})" if progress else "")


# ------------------------------------------------------------------ command line


def _number(text: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if math.isnan(x):
        raise argparse.ArgumentTypeError(f"{what}, got {text!r}")
    return x


def seconds_arg(text: str) -> float:
    """argparse type for --time-limit: a positive number of seconds; inf means no limit."""
    x = _number(text, "must be a positive number of seconds (inf: no limit)")
    if x <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds (inf: no limit), got {text!r}")
    return x


def megabytes_arg(text: str) -> float:
    """argparse type for --memory-limit: a positive number of MB (2**20 bytes); inf means no limit."""
    x = _number(text, "must be a positive number of MB (inf: no limit)")
    if x <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of MB (inf: no limit), got {text!r}")
    return x


def weight_arg(text: str) -> float:
    """argparse type for --weight: finite and at least 1 (W < 1 is not weighted A*; inf makes f = inf * 0
    = NaN on goal states)."""
    x = _number(text, "must be a finite number of at least 1")
    if not (math.isfinite(x) and x >= 1.0):
        raise argparse.ArgumentTypeError(f"must be a finite number of at least 1, got {text!r}")
    return x


def address_space_bytes() -> int | None:
    """The process's virtual size now (Linux), None where /proc is not there."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[0]) * _PAGE
    except (OSError, IndexError, ValueError):
        return None


@contextmanager
def process_limits(
    time_limit_s: float | None, memory_limit_mb: float | None, budget: Budget | None = None
) -> Iterator[None]:
    """For a process that only plans (``rov plan``): backstops behind the cooperative checks.

    - memory: RLIMIT_AS at the current address space + the limit + ADDRESS_SPACE_SLACK_MB, so an
      allocation past it fails with MemoryError (which the planner reports as the memory limit) instead
      of the machine swapping or the OOM killer ending the process. Relative to the current size
      because numpy's thread pool alone reserves over 100 MB of address space it never touches.
    - time: a SIGALRM ALARM_GRACE_S after the limit raises LimitReached("time") in the main thread,
      which interrupts Python code the cooperative checks do not reach (the pddl library's parser);
      not once ``budget`` (the run's) has stopped, so a run that is already winding down finishes.

    Both are restored on exit. Not for a process with other work (zenoh's allocator aborts on a failed
    allocation, and signals go to the main thread only): there, Budget's cooperative checks are all."""
    old_as = None
    if memory_limit_mb is not None and math.isfinite(memory_limit_mb) and resource is not None:
        now = address_space_bytes()
        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if now is not None:
            cap = now + int((memory_limit_mb + ADDRESS_SPACE_SLACK_MB) * 2**20)
            if hard != resource.RLIM_INFINITY:
                cap = min(cap, hard)
            if soft == resource.RLIM_INFINITY or cap < soft:
                resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
                old_as = (soft, hard)
    alarm = (
        time_limit_s is not None
        and math.isfinite(time_limit_s)
        and hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
    )
    old_handler = None
    if alarm:

        def on_alarm(signum: int, frame: object) -> None:
            if budget is None or not budget.stopped:
                raise LimitReached("time")

        old_handler = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, time_limit_s + ALARM_GRACE_S)  # type: ignore[operator]
    try:
        yield
    finally:
        if alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old_handler)
        if old_as is not None:
            resource.setrlimit(resource.RLIMIT_AS, old_as)
