"""Chooses, once at import, between the optional C accelerator (``_accel``, built by setup.py when a C
compiler is there) and the pure-Python planner.

Both paths give identical heuristic values, helpful actions, plans and counts (tests compare them), so
the choice only changes speed. ``ROV_PLANNER_PURE=1`` forces the pure-Python path, e.g. to run the
tests on both; a missing or broken build falls back to it silently (``STATUS`` says which is in use).
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from services.frigg_autonomy.planner.task import Task

PURE_ENV = "ROV_PLANNER_PURE"


def _load() -> tuple[ModuleType | None, str]:
    if os.environ.get(PURE_ENV, "").strip() not in ("", "0"):
        return None, f"pure Python ({PURE_ENV} is set)"
    try:
        from services.frigg_autonomy.planner import _accel  # type: ignore[attr-defined]
    except ImportError as exc:
        return None, f"pure Python (C accelerator not available: {exc})"
    return _accel, "C accelerator"


native, STATUS = _load()
AVAILABLE = native is not None


def tables(task: Task) -> Any:
    """The task as the accelerator's flat arrays, built on first use and cached on the task (a task is
    not changed after it is built). Only call when :data:`AVAILABLE`."""
    t = task._native
    if t is None:
        assert native is not None, "the C accelerator is not available"
        t = task._native = native.Tables(len(task.facts), task.operators, task.goal, task.goal_neg)
    return t
