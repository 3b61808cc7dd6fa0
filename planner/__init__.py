"""A general STRIPS/PDDL planner in Python: parsing (with the ``pddl`` library), grounding, forward
searches (breadth-first, greedy best-first, A*, weighted A*, enforced hill-climbing) and the
delete-relaxation heuristics (blind, hmax, hadd, hff with FF's helpful actions), with time and memory
limits, a plan validator and an optional C accelerator. It knows nothing of ROVs or zenoh: Frigg's
domains and problem builders are in ``services.frigg_autonomy.planning``.

Modules, bottom up: ``limits`` (time / memory budget), ``pddl_io`` (parsing, with the fast reader
``pddl_fast`` in front of the ``pddl`` library), ``task`` (the bit-set STRIPS task), ``grounding``,
``heuristics``, ``search``, ``backend`` (the speed backend, C or pure Python, chosen once), ``api``
(the front door), ``validate``. docs/planner.md describes them.

    from planner import plan_files
    r = plan_files("domain.pddl", "problem.pddl", "gbfs", "hff")
    print(r.solved, r.plan, r.expanded)

The names below are loaded on first use, so ``import planner.limits`` (the CLI's argument checks)
stays light: no numpy, no PDDL parser.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Exported name -> the module that defines it.
_EXPORTS = {
    "METHODS": "api",
    "Method": "api",
    "PlanResult": "api",
    "load_task": "api",
    "plan_files": "api",
    "plan_task": "api",
    "resolve": "api",
    "Budget": "limits",
    "LimitReached": "limits",
    "PlanningInputError": "pddl_io",
    "parse_domain": "pddl_io",
    "parse_problem": "pddl_io",
    "Unreachable": "grounding",
    "ground": "grounding",
    "Action": "task",
    "Operator": "task",
    "Task": "task",
    "build_task": "task",
    "HEURISTICS": "heuristics",
    "SEARCHES": "search",
    "SearchOptions": "search",
    "SearchResult": "search",
    "STATUS": "backend",
    "Backend": "backend",
    "NativeBackend": "backend",
    "PureBackend": "backend",
    "default_backend": "backend",
    "load_backend": "backend",
    "Validation": "validate",
    "parse_plan_text": "validate",
    "validate": "validate",
    "validate_files": "validate",
}

__all__ = [
    "HEURISTICS",
    "METHODS",
    "SEARCHES",
    "STATUS",
    "Action",
    "Backend",
    "Budget",
    "LimitReached",
    "Method",
    "NativeBackend",
    "Operator",
    "PlanResult",
    "PlanningInputError",
    "PureBackend",
    "SearchOptions",
    "SearchResult",
    "Task",
    "Unreachable",
    "Validation",
    "build_task",
    "default_backend",
    "ground",
    "load_backend",
    "load_task",
    "parse_domain",
    "parse_plan_text",
    "parse_problem",
    "plan_files",
    "plan_task",
    "resolve",
    "validate",
    "validate_files",
]  # the keys of _EXPORTS

if TYPE_CHECKING:
    from planner.api import METHODS, Method, PlanResult, load_task, plan_files, plan_task, resolve
    from planner.backend import STATUS, Backend, NativeBackend, PureBackend, default_backend, load_backend
    from planner.grounding import Unreachable, ground
    from planner.heuristics import HEURISTICS
    from planner.limits import Budget, LimitReached
    from planner.pddl_io import PlanningInputError, parse_domain, parse_problem
    from planner.search import SEARCHES, SearchOptions, SearchResult
    from planner.task import Action, Operator, Task, build_task
    from planner.validate import Validation, parse_plan_text, validate, validate_files


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"planner.{module}"), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
