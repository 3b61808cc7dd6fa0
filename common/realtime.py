"""Real-time scheduling for the control path (issue 17): SCHED_FIFO for a process's threads.

Why: at 20 Hz every service wakes on the same tick, and on a small computer Frigg's planning and VSLAM's
step take the cores Njord needs to turn the step's sensors into thruster commands. A nice value does not
help (Linux's EEVDF scheduler shares by weight but still lets an equal-deadline task run first); a
SCHED_FIFO task preempts every normal one as soon as it wakes. bench/latency.py measured the sensor-to-
thruster latency at p50 3.6 -> 2.1 ms and p99 7.5 -> 4.0 ms with the router, Verdandi and Njord at FIFO 20
(ros2_control's controller manager does the same for its loop thread, at 50).

The policy is set on every thread of the process and inherited by every thread created afterwards (zenoh's
runtime is started by ``zenoh.open``, so apply this before opening the session). Our services block
between steps; a FIFO thread that spun would starve a core, which is why this is an explicit option
(``--rt-priority``), not a default. Linux only; elsewhere, or without the right (root or CAP_SYS_NICE;
docker: ``cap_add: [SYS_NICE]``), it says why and the process runs at normal priority."""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

#: the environment variable giving ``--rt-priority`` its default (for a deployment started by hand, per service)
RT_PRIORITY_ENV = "ROV_RT_PRIORITY"
#: SCHED_FIFO priorities Linux accepts for a user thread
RT_PRIORITY_MAX = 99
#: what `rov run --rt-priority` and bench/latency.py give the sensor-to-thruster path when asked without a number
DEFAULT_RT_PRIORITY = 20


def rt_priority_arg(text: str) -> int:
    """``--rt-priority``: 0 (normal scheduling) or a SCHED_FIFO priority 1..99."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= n <= RT_PRIORITY_MAX:
        raise argparse.ArgumentTypeError(f"must be 0 (off) or a SCHED_FIFO priority 1..{RT_PRIORITY_MAX}, got {n}")
    return n


def add_rt_priority_arg(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """The one ``--rt-priority`` option of every service and of `rov router`."""
    p.add_argument(
        "--rt-priority",
        type=rt_priority_arg,
        default=os.environ.get(RT_PRIORITY_ENV, "0"),  # a string: argparse validates it with `type`
        metavar="N",
        help=f"run every thread at SCHED_FIFO priority N (1-{RT_PRIORITY_MAX}; needs root or CAP_SYS_NICE) so "
        f"the real-time control path is never queued behind other work; 0: normal (env {RT_PRIORITY_ENV}; "
        "default 0; docs/deployment.md)",
    )


def _threads() -> list[int]:
    """This process's thread ids (Linux /proc); just the process itself where there is no /proc."""
    try:
        return sorted(int(t.name) for t in Path("/proc/self/task").iterdir())
    except (OSError, ValueError):
        return [0]


def apply_rt_priority(priority: int) -> str | None:
    """Put every thread of this process (and so every one it starts later) on SCHED_FIFO ``priority``.
    Returns None when done (or when ``priority`` is 0), else why not, for the caller to log: a refused
    request never stops a service."""
    if priority == 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this system"
    param = os.sched_param(priority)
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except PermissionError:
            return "permission denied: SCHED_FIFO needs root or CAP_SYS_NICE (docker: cap_add SYS_NICE)"
        except ProcessLookupError:  # a thread that ended meanwhile
            continue
        except OSError as exc:
            return f"SCHED_FIFO {priority} refused: {exc}"
    return None


def use_rt_priority(priority: int, log: logging.Logger) -> None:
    """``--rt-priority`` at a program's start, before zenoh's threads exist (they inherit it): logged either
    way; a refusal is a warning and the program goes on at normal priority."""
    why = apply_rt_priority(priority)
    if why:
        log.warning("--rt-priority %d not applied, normal scheduling: %s", priority, why)
    elif priority:
        log.info("SCHED_FIFO priority %d on every thread", priority)


def scheduling_of(pid: int) -> tuple[str, int]:
    """A process's (or thread's) policy name and real-time priority: ('fifo', 20), ('other', 0)...;
    bench/latency.py prints it for each process it measures, so a figure says what it was taken under."""
    names = {os.SCHED_OTHER: "other", os.SCHED_FIFO: "fifo", os.SCHED_RR: "rr"}
    for n in ("SCHED_BATCH", "SCHED_IDLE"):
        if hasattr(os, n):
            names[getattr(os, n)] = n[6:].lower()
    policy = os.sched_getscheduler(pid)
    return names.get(policy, str(policy)), os.sched_getparam(pid).sched_priority
