"""Plan validation on the lifted PDDL, independent of grounding: a planner bug that grounded or pruned
wrongly cannot hide behind its own checker. Each step's action is instantiated, its parameter types,
(in)equalities and preconditions are checked in the current state, and its effects applied (delete
first, then add, as STRIPS does)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from planner.pddl_io import Domain, Problem, parse_domain, parse_problem, read_text_file

Fact = tuple[str, tuple[str, ...]]


@dataclass
class Validation:
    valid: bool
    message: str
    failed_step: int | None = None  # 1-based


def parse_plan_text(text: str) -> list[tuple[str, list[str]]]:
    """IPC plan format: one ``(action arg ...)`` a line; ``;`` comments and blank lines ignored."""
    steps = []
    for ln, raw in enumerate(text.splitlines(), 1):
        line = raw.split(";", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"(?:\d+\s*:\s*)?\(\s*([^()\s]+)((?:\s+[^()\s]+)*)\s*\)(?:\s*\[\d+\])?", line)
        if m is None:
            raise ValueError(f"line {ln}: not a plan step '(action arg ...)': {raw.strip()!r}")
        steps.append((m.group(1).lower(), m.group(2).lower().split()))
    return steps


def validate(domain: Domain, problem: Problem, steps: list[tuple[str, list[str]]]) -> Validation:
    schemas = {a.name: a for a in domain.actions}
    state: set[Fact] = {(a.predicate, a.args) for a in problem.init}
    obj_types = {o: set(domain.ancestors(t)) for o, t in problem.objects.items()}

    def show(f: Fact) -> str:
        return f"({' '.join((f[0], *f[1]))})"

    for k, (name, args) in enumerate(steps, 1):
        label = f"step {k} ({' '.join((name, *args))})"
        a = schemas.get(name)
        if a is None:
            return Validation(False, f"{label}: no action {name} in domain {domain.name}", k)
        if len(args) != len(a.params):
            return Validation(False, f"{label}: {name} takes {len(a.params)} arguments, got {len(args)}", k)
        env: dict[str, str] = {}
        for (var, typ), obj in zip(a.params, args, strict=True):
            if obj not in obj_types:
                return Validation(False, f"{label}: unknown object {obj}", k)
            if typ not in obj_types[obj]:
                return Validation(False, f"{label}: {obj} is not of type {typ} (parameter {var})", k)
            env[var] = obj

        def val(x: str, env: dict[str, str] = env) -> str:
            return env[x] if x.startswith("?") else x

        for e in a.eqs:
            if (val(e.left) == val(e.right)) != e.positive:
                rel = "=" if e.positive else "!="
                return Validation(False, f"{label}: requires {val(e.left)} {rel} {val(e.right)}", k)
        for lit in a.pre:
            f = (lit.atom.predicate, tuple(val(x) for x in lit.atom.args))
            if (f in state) != lit.positive:
                cond = show(f) if lit.positive else f"(not {show(f)})"
                return Validation(False, f"{label}: precondition {cond} does not hold", k)
        for atom in a.delete:
            state.discard((atom.predicate, tuple(val(x) for x in atom.args)))
        for atom in a.add:
            state.add((atom.predicate, tuple(val(x) for x in atom.args)))
    for e in problem.goal_eqs:
        if (e.left == e.right) != e.positive:
            return Validation(False, f"goal equality ({e.left} = {e.right}) cannot hold")
    missing = [
        ("" if lit.positive else "not ") + show((lit.atom.predicate, lit.atom.args))
        for lit in problem.goal
        if ((lit.atom.predicate, lit.atom.args) in state) != lit.positive
    ]
    if missing:
        return Validation(False, f"after {len(steps)} steps the goal does not hold: {', '.join(missing)}")
    return Validation(True, f"plan valid: {len(steps)} steps reach the goal")


def validate_files(domain_path: str | Path, problem_path: str | Path, plan_path: str | Path) -> Validation:
    d = parse_domain(domain_path)
    p = parse_problem(problem_path, d)
    text = read_text_file(plan_path, "plan")  # PlanningInputError (a ValueError) naming the file
    try:
        steps = parse_plan_text(text)
    except ValueError as exc:
        raise ValueError(f"{plan_path}: {exc}") from None
    return validate(d, p, steps)
