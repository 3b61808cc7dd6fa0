"""The planner's speed backend: who generates successors, evaluates the relaxed heuristics and runs
breadth-first search. Chosen once, here, and handed to the searches (``SearchOptions.backend``) and to
:func:`planner.api.plan_task` (``backend=``), after pyperplan's successor generator: the task and the
searches never decide native-or-pure themselves.

- :class:`NativeBackend` wraps the optional C extension ``planner._accel`` (built by setup.py when a C
  compiler is there): successors, hmax / hadd / hff and the FIFO breadth-first search run in C over the
  task's flat tables, built on first use and cached on the task.
- :class:`PureBackend` is pure Python: :meth:`Task.successors`, the heuristics of
  :mod:`planner.heuristics` and :func:`planner.search.breadth_first_layered`.

Both give identical heuristic values, helpful actions, plans and expanded / generated / evaluated counts
(the tests compare them), so the choice only changes speed. :func:`load_backend` is the factory;
:func:`default_backend` is the one it chose at import: native when the extension imports, else pure;
``ROV_PLANNER_PURE=1`` forces pure Python, e.g. to run the tests on both; a missing or broken build
falls back to it silently. :data:`STATUS` says which is in use and why.

Dependencies point one way: task <- heuristics <- search <- backend <- api. The searches only call the
backend object they are given (typed under TYPE_CHECKING), so nothing imports back.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import TYPE_CHECKING, Any, Protocol

from planner.heuristics import HEURISTICS
from planner.search import SearchOptions, SearchResult, breadth_first_layered

if TYPE_CHECKING:
    from planner.heuristics import Heuristic
    from planner.task import Operator, Task

PURE_ENV = "ROV_PLANNER_PURE"


class Backend(Protocol):
    #: "native" or "pure".
    name: str
    #: What is in use and why, one line (e.g. "pure Python (ROV_PLANNER_PURE is set)").
    status: str
    #: The heuristic classes by name: the same names on every backend (those of heuristics.HEURISTICS).
    heuristics: Mapping[str, type]

    def successors(self, task: Task) -> Callable[[int], list[tuple[Operator, int]]]:
        """The successor function of ``task``: state -> [(operator, successor)] in :meth:`Task.successors`
        order. Searches fetch it once per run."""
        ...

    def heuristic(self, name: str, task: Task) -> Heuristic:
        """A heuristic of :data:`heuristics` set up for ``task``."""
        ...

    def breadth_first(self, task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
        """Blind breadth-first search, equal to ``search.breadth_first_fifo`` in plan and counts."""
        ...


class PureBackend:
    """Pure Python: always available, the reference the native backend is tested against."""

    name = "pure"

    def __init__(self, status: str = "pure Python") -> None:
        self.status = status
        self.heuristics: Mapping[str, type] = HEURISTICS

    def successors(self, task: Task) -> Callable[[int], list[tuple[Operator, int]]]:
        return task.successors

    def heuristic(self, name: str, task: Task) -> Heuristic:
        return self.heuristics[name](task)

    def breadth_first(self, task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
        return breadth_first_layered(task, h, opt)

    def __repr__(self) -> str:
        return f"PureBackend({self.status!r})"


class NativeBackend:
    """The C extension ``planner._accel`` (or another module with its ``Tables`` and ``Evaluator``)."""

    name = "native"

    def __init__(self, ext: ModuleType, status: str = "C accelerator") -> None:
        self.ext = ext
        self.status = status
        #: blind stays the pure class (nothing to speed up); hmax, hadd and hff are evaluated in C.
        self.heuristics: Mapping[str, type] = {**HEURISTICS, **_native_heuristics(ext, self.tables)}

    def tables(self, task: Task) -> Any:
        """The task as the extension's flat arrays, built on first use and cached on the task (a task is
        not changed after it is built; copies and pickles leave the cache out)."""
        t = task._native
        if t is None:
            t = task._native = self.ext.Tables(len(task.facts), task.operators, task.goal, task.goal_neg)
        return t

    def successors(self, task: Task) -> Callable[[int], list[tuple[Operator, int]]]:
        return self.tables(task).successors  # same order as Task.successors, no index to build

    def heuristic(self, name: str, task: Task) -> Heuristic:
        return self.heuristics[name](task)

    def breadth_first(self, task: Task, h: Heuristic, opt: SearchOptions) -> SearchResult:
        """The FIFO search run in C over uint64 word states with a C hash set."""
        solved, via, expanded, generated, reason = self.tables(task).breadth_first(task.init, opt.deadline, opt.clock)
        ops = task.operators
        return SearchResult(solved, [ops[o].name for o in via], expanded, generated, 0, reason)

    def __repr__(self) -> str:
        return f"NativeBackend({self.status!r})"


def _native_heuristics(ext: ModuleType, tables: Callable[[Task], Any]) -> dict[str, type]:
    """hmax, hadd and hff as subclasses of the extension's ``Evaluator``: calling one runs C directly (no
    Python frame); identical values and helpful actions to the pure classes."""

    class _Native(ext.Evaluator):  # type: ignore[name-defined,misc]
        name = "native"
        admissible = False
        kind = 0

        def __init__(self, task: Task) -> None:
            super().__init__(tables(task), self.kind)
            self.task = task

        def helpful(self, state: int) -> list[Operator] | None:
            return None

    class NativeHMax(_Native):
        name = "hmax"
        admissible = True
        kind = 1

    class NativeHAdd(_Native):
        name = "hadd"
        kind = 2

    class NativeHFF(_Native):
        name = "hff"
        kind = 3

        def helpful(self, state: int) -> list[Operator] | None:
            ops = self.task.operators
            return [ops[o] for o in self.helpful_indices(state)]

    return {"hmax": NativeHMax, "hadd": NativeHAdd, "hff": NativeHFF}


def load_backend(pure: bool | None = None) -> Backend:
    """The factory: :class:`NativeBackend` when the C extension imports, else :class:`PureBackend` whose
    status says why. ``pure=None`` reads ``ROV_PLANNER_PURE``; True forces pure Python."""
    if pure is None and os.environ.get(PURE_ENV, "").strip() not in ("", "0"):
        return PureBackend(f"pure Python ({PURE_ENV} is set)")
    if pure:
        return PureBackend("pure Python (forced)")
    try:
        from planner import _accel  # type: ignore[attr-defined]
    except ImportError as exc:
        return PureBackend(f"pure Python (C accelerator not available: {exc})")
    return NativeBackend(_accel)


_DEFAULT: Backend = load_backend()  # chosen once, at import
#: Which backend :func:`default_backend` is and why.
STATUS: str = _DEFAULT.status


def default_backend() -> Backend:
    """The backend chosen at import (what ``plan_task`` and ``plan_files`` use unless given one)."""
    return _DEFAULT


__all__ = ["PURE_ENV", "STATUS", "Backend", "NativeBackend", "PureBackend", "default_backend", "load_backend"]
