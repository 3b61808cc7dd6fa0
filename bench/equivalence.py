"""Behavioural equivalence of two checkouts: run every scenario with each checkout's own code, then compare.

``record`` runs each scenario of ``DIR/scenarios`` at its own seed with DIR's code (``rov.cli`` in new
checkouts, ``services.cli`` in old ones), PYTHONPATH=DIR and cwd=DIR, so the runner and the services it
spawns (``sys.executable -m services.…``) import DIR's modules; a check prints where they come from before
the first run and refuses to go on if any is outside DIR. The deterministic outcome of each run (end state,
actions, replans, expectations, obstacles, collisions, final position) is stored with the real-time factor
and wall time, which are reported but never compared. ``compare`` prints one line per scenario (identical,
or each difference), the real-time factors side by side, and exits 0 only when every scenario is identical.

    python bench/equivalence.py record --repo /tmp/eq-before --out /tmp/eq/before.json
    python bench/equivalence.py record --repo /work/main --out /tmp/eq/after.json
    python bench/equivalence.py compare /tmp/eq/before.json /tmp/eq/after.json

An old checkout needs its planner C extension built in place first (else the pure path runs: same results,
slower); ``record`` says which path each checkout uses.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

DEFAULT_PYTHON = "/work/main/.venv/bin/python"
#: final positions (and the final error) compare to 1 mm; action and replan times to 1e-6 s
POS_TOL_M = 1e-3
TIME_TOL_S = 1e-6
#: what ``--allow-deadline-note`` forgives: a planner's wall-clock time-limit note (limits.Budget.reason),
#: e.g. "time limit 10 s reached while searching (1234 states expanded)"; its count depends on the load
DEADLINE_NOTE = re.compile(r"time limit [0-9.e+-]+ s reached while \w+( \([^()]*\))?")

Json = dict[str, Any]


# ------------------------------------------------------------------ record


def cli_module(repo: Path) -> str:
    """``rov.cli`` in a restructured checkout, ``services.cli`` in an older one."""
    if (repo / "rov" / "cli.py").is_file():
        return "rov.cli"
    if (repo / "services" / "cli.py").is_file():
        return "services.cli"
    raise SystemExit(f"error: {repo} has neither rov/cli.py nor services/cli.py")


def child_env(repo: Path) -> dict[str, str]:
    """The environment of every child: DIR first on the path, unbuffered; a planner override is dropped."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ROV_PLANNER_PURE")}
    return {**env, "PYTHONPATH": str(repo), "PYTHONUNBUFFERED": "1"}


_CHECK = """
import importlib, importlib.util, json, sys
mods = sys.argv[1:]
origins = {m: importlib.util.find_spec(m).origin for m in mods}
accel = importlib.import_module("planner.backend" if __import__("os").path.isfile("planner/backend.py")
                                else "services.frigg_autonomy.planner.accel")  # new layout, or an older checkout
print(json.dumps({"origins": origins, "planner": accel.STATUS}))
"""


def check_imports(repo: Path, python: str, cli: str) -> Json:
    """Where the CLI, the runner, ``common`` and the four service packages come from when run as the
    children are (cwd and PYTHONPATH = ``repo``); exits if any of them resolves outside ``repo``."""
    runner = cli.rsplit(".", 1)[0] + ".runner"
    mods = [cli, runner, "common.session", *(f"services.{s}" for s in SERVICES)]
    p = subprocess.run(
        [python, "-c", _CHECK, *mods], cwd=repo, env=child_env(repo), capture_output=True, text=True, check=False
    )
    if p.returncode != 0:
        raise SystemExit(f"error: import check in {repo} failed:\n{p.stderr.strip()}")
    info: Json = json.loads(p.stdout)
    outside = {m: o for m, o in info["origins"].items() if not Path(o).resolve().is_relative_to(repo)}
    for m, o in info["origins"].items():
        print(f"  import check: {m:<28} {o}")
    print(f"  planner: {info['planner']}")
    if outside:
        raise SystemExit(f"error: modules imported from outside {repo}: {outside}")
    return info


SERVICES = ("verdandi_sim", "njord_control", "frigg_autonomy", "vslam_obstacles")


def git_state(repo: Path) -> Json:
    """Commit and whether the tree has changes (read-only git: no optional index locks)."""

    def git(*args: str) -> str:
        p = subprocess.run(
            ["git", "--no-optional-locks", "-C", str(repo), *args], capture_output=True, text=True, check=False
        )
        return p.stdout.strip() if p.returncode == 0 else ""

    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": git("rev-parse", "HEAD") or None, "modified_files": status.splitlines()}


def extract(summary: Json) -> Json:
    """The compared outcome of one run (plus the wall-clock figures, which are not compared)."""
    pos = summary.get("final_position")
    return {
        "end_state": summary.get("end_state"),
        "completed": summary.get("completed"),
        "end_reason": summary.get("end_reason"),
        "sim_time_s": summary.get("sim_time_s"),
        "actions": [
            {
                "name": a.get("name"),
                "layer": a.get("layer"),
                "start_s": a.get("start_s"),
                "end_s": a.get("end_s"),
                "failed": bool(a.get("failed", False)),
            }
            for a in summary.get("actions") or []
        ],
        "replans": [{"t_s": r.get("t_s"), "reason": r.get("reason")} for r in summary.get("replans") or []],
        "expectations": [
            {"name": e.get("name"), "passed": e.get("passed"), "actual": e.get("actual")}
            for e in summary.get("expectations") or []
        ],
        "obstacles_detected": summary.get("obstacles_detected"),
        "collisions": summary.get("collisions"),
        "final_position": {k: pos[k] for k in ("north", "east", "depth")} if pos else None,
        "final_position_error_m": summary.get("final_position_error_m"),
        "real_time_factor": summary.get("real_time_factor"),
        "wall_time_s": summary.get("wall_time_s"),
    }


def run_scenario(repo: Path, python: str, cli: str, scenario: Path, work: Path) -> Json:
    """One ``run SCENARIO --out TMP --no-plot`` in ``repo``; its extracted summary, or an error entry."""
    out = work / scenario.stem
    argv = [python, "-m", cli, "run", str(scenario), "--out", str(out), "--no-plot"]
    t0 = time.monotonic()
    p = subprocess.run(argv, cwd=repo, env=child_env(repo), capture_output=True, text=True, check=False)
    wall = round(time.monotonic() - t0, 3)
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        tail = "\n".join((p.stdout + p.stderr).strip().splitlines()[-5:])
        return {"error": f"exit {p.returncode}, no summary.json: {tail}", "exit_code": p.returncode, "wall_s": wall}
    entry = extract(json.loads(summary_path.read_text()))
    entry.update(exit_code=p.returncode, wall_s=wall)
    return entry


def write_json(path: Path, data: Json) -> None:
    """Atomically (a half-written record never replaces a whole one)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def infra_failure(entry: Json) -> str | None:
    """Why a run says nothing about the code, if it does not: no summary (e.g. the router did not come up in
    time on a loaded machine) or an abort by the runner (a child died, the wall-clock limit)."""
    if "error" in entry:
        return str(entry["error"])
    reason = entry.get("end_reason")
    return reason if isinstance(reason, str) and reason.startswith("aborted:") else None


def run_with_retries(repo: Path, python: str, cli: str, scenario: Path, work: Path, retries: int) -> Json:
    """:func:`run_scenario`, run again (up to ``retries`` times) while it fails for reasons outside the
    code; the failed attempts' reasons are kept in ``retried``."""
    failed: list[str] = []
    while True:
        entry = run_scenario(repo, python, cli, scenario, work)
        why = infra_failure(entry)
        if why is None or len(failed) >= retries:
            if failed:
                entry["retried"] = failed
            return entry
        failed.append(why)
        print(f"    retrying {scenario.name}: {why.splitlines()[-1][:160]}", flush=True)


def cmd_record(a: argparse.Namespace) -> int:
    repo = Path(a.repo).resolve()
    cli = cli_module(repo)
    scenarios = sorted(repo.glob(a.scenarios))
    if not scenarios:
        print(f"error: no scenario matches {repo / a.scenarios}", file=sys.stderr)
        return 2
    print(f"record: {repo} ({cli}), {len(scenarios)} scenarios -> {a.out}", flush=True)
    info = check_imports(repo, a.python, cli)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta: Json = {
        "repo": str(repo),
        **git_state(repo),
        "cli": cli,
        "python": a.python,
        "planner": info["planner"],
        "imports": info["origins"],
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "load_avg_start": os.getloadavg()[0],
    }
    record: Json = {"meta": meta, "scenarios": {}}
    if a.resume and out.is_file():
        old: Json = json.loads(out.read_text())
        if old["meta"].get("repo") != str(repo) or old["meta"].get("commit") != meta["commit"]:
            print(f"error: --resume: {out} was recorded from another checkout or commit", file=sys.stderr)
            return 2
        kept = {n: e for n, e in old["scenarios"].items() if infra_failure(e) is None}
        record = {"meta": {**old["meta"], "resumed": meta["started"]}, "scenarios": kept}
        print(f"  resume: keeping {len(kept)} finished scenarios of {out}", flush=True)
    with tempfile.TemporaryDirectory(prefix="eq-runs-", dir=a.work) as work:
        for i, sc in enumerate(scenarios, 1):
            name = str(sc.relative_to(repo))
            if name in record["scenarios"]:
                continue
            entry = run_with_retries(repo, a.python, cli, sc, Path(work), a.retries)
            record["scenarios"][name] = entry
            record["scenarios"] = dict(sorted(record["scenarios"].items()))
            write_json(out, record)  # after every run: progress survives and can be watched
            what = entry.get("error") or (
                f"{entry['end_state']}, sim {entry['sim_time_s']} s, {len(entry['actions'])} actions, "
                f"{len(entry['replans'])} replans, RT {entry['real_time_factor']}x, wall {entry['wall_s']} s"
            )
            print(f"  [{i}/{len(scenarios)}] {name}: {what}", flush=True)
    record["meta"]["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    record["meta"]["load_avg_end"] = os.getloadavg()[0]
    write_json(out, record)
    bad = [n for n, e in record["scenarios"].items() if infra_failure(e) is not None]
    print(f"record: wrote {out}" + (f"; no valid run of {', '.join(bad)} (rerun with --resume)" if bad else ""))
    return 1 if bad else 0


# ------------------------------------------------------------------ compare


def _num_close(x: Any, y: Any, tol: float) -> bool:
    if isinstance(x, bool) or isinstance(y, bool) or not isinstance(x, int | float) or not isinstance(y, int | float):
        return x == y
    return math.isclose(x, y, rel_tol=0.0, abs_tol=tol) or (math.isnan(x) and math.isnan(y))


def _same(x: Any, y: Any, tol: float) -> bool:
    """Structural equality, numbers within ``tol``."""
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k], tol) for k in x)
    if isinstance(x, list) and isinstance(y, list):
        return len(x) == len(y) and all(_same(u, v, tol) for u, v in zip(x, y, strict=True))
    return _num_close(x, y, tol)


def _text_same(x: Any, y: Any, allow_note: bool, notes: list[str], what: str) -> bool:
    """Equal strings; with ``allow_note``, strings equal up to a planner deadline note pass (and are noted)."""
    if x == y:
        return True
    if not (allow_note and isinstance(x, str) and isinstance(y, str) and DEADLINE_NOTE.search(x)):
        return False
    if DEADLINE_NOTE.sub("<deadline>", x) != DEADLINE_NOTE.sub("<deadline>", y):
        return False
    notes.append(f"{what}: deadline note differs")
    return True


def _show(x: Any) -> str:
    """A value for a difference line (floats to 10 significant digits, so 38.4 + 1e-3 does not print noise)."""
    return f"{x:.10g}" if isinstance(x, float) else repr(x)


def _seq_diffs(kind: str, xs: list[Json], ys: list[Json], fields: dict[str, float | None], allow: bool) -> list[str]:
    """Differences between two lists of records; ``fields`` maps a field to its tolerance (None: text)."""
    out: list[str] = []
    notes: list[str] = []
    if len(xs) != len(ys):
        out.append(f"{kind}: {len(xs)} before, {len(ys)} after")
    for i, (x, y) in enumerate(zip(xs, ys, strict=False)):
        bad = []
        for f, tol in fields.items():
            if tol is None:
                ok = _text_same(x.get(f), y.get(f), allow, notes, f"{kind}[{i}].{f}")
            else:
                ok = _same(x.get(f), y.get(f), tol)
            if not ok:
                bad.append(f"{f} {_show(x.get(f))} -> {_show(y.get(f))}")
        if bad:
            out.append(f"{kind}[{i}] ({x.get('name', x.get('t_s'))}): " + "; ".join(bad))
    if len(xs) != len(ys):  # the first extra entries, to show where the lists part
        extra, side = (xs[len(ys) :], "before only") if len(xs) > len(ys) else (ys[len(xs) :], "after only")
        out.extend(f"{kind} {side}: {e}" for e in extra[:3])
    return out + [f"(allowed) {n}" for n in notes]


def diff_entry(b: Json, a: Json, allow_note: bool) -> list[str]:
    """Every difference between one scenario's two entries (lines starting '(allowed)' do not count)."""
    failed = [(side, why) for side, e in (("before", b), ("after", a)) if (why := infra_failure(e)) is not None]
    if failed:  # such a run shows nothing about the code: never "identical"
        return [f"run {side} failed outside the code: {why.splitlines()[-1][:200]}" for side, why in failed]
    out: list[str] = []
    notes: list[str] = []
    outcome: dict[str, float | None] = {
        "end_state": None,
        "completed": 0.0,
        "end_reason": None,
        "sim_time_s": TIME_TOL_S,
        "obstacles_detected": 0.0,
        "collisions": 0.0,
        "final_position": POS_TOL_M,
        "final_position_error_m": POS_TOL_M,
        "exit_code": 0.0,
    }
    for f, tol in outcome.items():
        ok = _text_same(b.get(f), a.get(f), allow_note, notes, f) if tol is None else _same(b.get(f), a.get(f), tol)
        if not ok:
            out.append(f"outcome.{f}: {_show(b.get(f))} -> {_show(a.get(f))}")
    out += [f"(allowed) {n}" for n in notes]
    t = TIME_TOL_S
    out += _seq_diffs(
        "actions", b["actions"], a["actions"], {"name": None, "layer": None, "start_s": t, "end_s": t, "failed": 0.0},
        allow_note,
    )  # fmt: skip
    out += _seq_diffs("replans", b["replans"], a["replans"], {"t_s": t, "reason": None}, allow_note)
    out += _seq_diffs(
        "expectations", b["expectations"], a["expectations"], {"name": None, "passed": 0.0, "actual": t}, allow_note
    )
    return out


def _ratio(b: Any, a: Any) -> str:
    ok = isinstance(b, int | float) and isinstance(a, int | float) and b > 0
    return f"{a / b:.2f}" if ok else "-"


def cmd_compare(a: argparse.Namespace) -> int:
    before: Json = json.loads(Path(a.before).read_text())
    after: Json = json.loads(Path(a.after).read_text())
    bs, as_ = before["scenarios"], after["scenarios"]
    for side, rec in (("before", before), ("after", after)):
        m = rec["meta"]
        print(f"{side}: {m['repo']} @ {(m.get('commit') or '?')[:10]} ({m['cli']}; planner {m['planner']})")
    names = sorted(set(bs) | set(as_))
    differing = 0
    for name in names:
        if name not in bs or name not in as_:
            differing += 1
            print(f"DIFF  {name}: only in {'before' if name in bs else 'after'}")
            continue
        lines = diff_entry(bs[name], as_[name], a.allow_deadline_note)
        real = [x for x in lines if not x.startswith("(allowed)")]
        if real:
            differing += 1
            print(f"DIFF  {name}:")
        else:
            print(f"SAME  {name}: identical" + (" (up to allowed notes)" if lines else ""))
        for x in lines:
            print(f"        {x}")
    print("\nreal-time factor (not compared)      before    after   after/before")
    for name in names:
        rb = bs.get(name, {}).get("real_time_factor")
        ra = as_.get(name, {}).get("real_time_factor")
        print(f"  {Path(name).stem:<34} {rb if rb is not None else '-':>7}  {ra if ra is not None else '-':>7}  "
              f"{_ratio(rb, ra):>8}")  # fmt: skip
    same = len(names) - differing
    verdict = "all identical" if not differing else f"{differing} differ"
    print(f"\nsummary: {same} of {len(names)} scenarios identical; {verdict}")
    return 0 if not differing else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record", help="run every scenario with one checkout's code and store the outcomes")
    r.add_argument("--repo", required=True, metavar="DIR", help="the checkout to run (its code and scenarios)")
    r.add_argument("--out", required=True, metavar="FILE.json", help="where to write the record")
    r.add_argument("--scenarios", default="scenarios/*.yaml", metavar="GLOB", help="relative to DIR")
    r.add_argument("--python", default=DEFAULT_PYTHON, help=f"interpreter (default {DEFAULT_PYTHON})")
    r.add_argument("--work", default=None, metavar="DIR", help="parent of the temporary run directories")
    r.add_argument(
        "--retries", type=int, default=2, metavar="N", help="rerun a run that failed outside the code (default 2)"
    )
    r.add_argument("--resume", action="store_true", help="keep the valid entries already in FILE.json")
    r.set_defaults(func=cmd_record)
    c = sub.add_parser("compare", help="compare two records; exit 0 only if every scenario is identical")
    c.add_argument("before", metavar="BEFORE.json")
    c.add_argument("after", metavar="AFTER.json")
    c.add_argument(
        "--allow-deadline-note",
        action="store_true",
        help="text equal up to a planner time-limit note (wall-clock dependent) counts as identical",
    )
    c.set_defaults(func=cmd_compare)
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    return int(a.func(a))


if __name__ == "__main__":
    sys.exit(main())
