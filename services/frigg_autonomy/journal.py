"""Frigg's mission journal (issue 13, "Frigg restarts"): what a restarted Frigg needs to go on with the
mission instead of starting it over (Launch, back to the site, the operation again).

The journal is the mission's progress, not a memory dump: the plan in force and the action running, the
actions done, which operations are done or deleted and how far Mapping got, the target estimate, the end
in force (goal changes), the scenario events already applied, the obstacles the path planner learnt, the
replans and failures, the breadcrumbs. A restarted Frigg restores it (:func:`restore`) and plans again from
where the vehicle is (a ``resumed`` plan): a finished operation is never repeated, the action in force goes
on (an interrupted Operation resumes at the site, Mapping at the setpoint it was heading for).

The format is a versioned pydantic model written as JSON, atomically at every change (:class:`JournalStore`:
a temporary file in the same directory, fsync, ``os.replace``, so a reader sees the old journal or the new
one, never half of one). A journal that does not validate, has another version, or belongs to another
scenario, seed or run is refused with a warning and Frigg starts fresh: a bad file never stops Frigg.
:func:`snapshot` and :func:`restore` are pure; only :class:`JournalStore` touches the file system.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from common.geometry import Obstacle
from common.messages import EndState, MissionState
from common.scenario import DeleteOperation, GoalChange, MappingOperation, SamplingOperation
from services.frigg_autonomy.mission import Operation
from services.frigg_autonomy.reactive import CableTension
from services.frigg_autonomy.tracking import TargetEstimate

if TYPE_CHECKING:
    from services.frigg_autonomy.supervisor import Supervisor

JOURNAL_VERSION = 1
JOURNAL_FILE = "mission-journal.json"

_Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class JournalIdentity(_Strict):
    """Whose journal it is: a journal of another scenario, seed or run is not this mission's."""

    scenario: str
    seed: int
    run_id: str | None = None


class TargetJournal(_Strict):
    north: float
    east: float
    depth: float
    sigma: float = Field(gt=0.0)
    source: str
    count: int = Field(0, ge=0)


class OperationJournal(_Strict):
    """One requested operation: its spec in force (an operator may have changed it), Mapping's progress,
    and whether it is done or deleted."""

    index: int = Field(ge=0)
    name: str
    kind: Literal["mapping", "sampling"]
    spec: MappingOperation | SamplingOperation
    progress: int = Field(0, ge=0)
    done: bool = False
    deleted: bool = False


class ObstacleJournal(_Strict):
    north: float
    east: float
    depth: float
    diameter: float = Field(ge=0.0)
    id: int | None = None


class GoalChangeJournal(_Strict):
    t_s: float
    source: str
    end: _Vec3


class MissionJournal(_Strict):
    """The mission state a restarted Frigg continues from (see the module)."""

    version: Literal[1] = JOURNAL_VERSION
    identity: JournalIdentity
    step: int = Field(ge=0, description="the step of the last change")
    t_s: float = Field(ge=0.0, description="sim time of the last change")
    state: MissionState
    end_state: EndState | None = None
    reason: str = ""
    # the plan
    history: list[str] = Field(default_factory=list, description="the actions done, in order")
    plan: list[str] = Field(
        default_factory=list, description="what the plan in force had left, from the action running"
    )
    steps: list[str] = Field(default_factory=list, description="the planner's plan in force (IPC)")
    action: str | None = Field(None, description="the global action in force")
    local_action: str | None = Field(None, description="the local action in force under Operation")
    replans: int = Field(0, ge=0)
    failures: dict[str, int] = Field(default_factory=dict, description="failures per action name")
    last_plan_t: float = 0.0
    # the mission's progress towards its goal
    started: bool = False
    operation_started: bool = False
    operation_done: bool = False
    depth_cap: float | None = None
    end: _Vec3
    goal_changes: list[GoalChangeJournal] = Field(default_factory=list)
    target: TargetJournal
    tracking: str | None = None
    battery_low: bool = False
    operations: list[OperationJournal] = Field(default_factory=list)
    obstacles: list[ObstacleJournal] = Field(default_factory=list, description="the path planner's obstacles")
    events_left: list[int] = Field(
        default_factory=list, description="indices of the scenario's mission events not yet applied"
    )
    # the reactive layer
    breadcrumbs: list[_Vec3] = Field(default_factory=list, description="oldest first")
    last_crumb_t: float | None = None

    def summary(self) -> dict[str, object]:
        """What was restored, as the scalars of the ``resumed`` event."""
        done = [o.name for o in self.operations if o.done]
        mapping = [
            f"{o.name}@{o.progress}" for o in self.operations if o.kind == "mapping" and not o.done and o.progress
        ]
        return {
            "journal_step": self.step,
            "journal_t_s": self.t_s,
            "state": self.state,
            "actions_done": ",".join(self.history),
            "action": self.action or "",
            "local_action": self.local_action or "",
            "operations_done": ",".join(done),
            "mapping_progress": ",".join(mapping),
            "replans": self.replans,
            "breadcrumbs": len(self.breadcrumbs),
            "goal_changes": len(self.goal_changes),
        }


# ------------------------------------------------------------------ snapshot and restore (pure)


def _mission_events(sup: object) -> list[object]:
    sc = sup.sc  # type: ignore[attr-defined]
    return [e for e in sc.events if isinstance(e, GoalChange | DeleteOperation)]


def _cable_tension(reactive: object | None) -> CableTension | None:
    for b in getattr(reactive, "behaviours", ()):
        if isinstance(b, CableTension):
            return b
    return None


def progress_of(sup: Supervisor, reactive: object | None) -> dict[str, Any]:
    """The mission's progress in the Supervisor ``sup`` (and the reactive layer's breadcrumbs) as plain
    data, the fields of :class:`MissionJournal` but the identity, step and time. Cheap, so the service can
    build it every step and write the journal only when it changed (it runs every step: no import, no
    scan of the scenario's events while none is left)."""
    rec, local = sup.record, sup.local
    act = rec.action  # Supervisor.action
    left = sup.scenario_events
    est = sup.tracker.estimate
    ct = _cable_tension(reactive)
    done, deleted = local.done, local.deleted
    return {
        "state": rec.state,
        "end_state": rec.end_state,
        "reason": rec.reason,
        "history": list(rec.history),
        "plan": [a.name for a in rec.plan[rec.index :]],
        "steps": list(rec.steps),
        "action": act.name if act is not None else None,
        "local_action": local.action.name if isinstance(act, Operation) and local.action is not None else None,
        "replans": rec.replans,
        "failures": dict(sup.replanning.failures),
        "last_plan_t": sup.replanning.last_plan_t,
        "started": sup.started,
        "operation_started": sup.operation_started,
        "operation_done": sup.operation_done,
        "depth_cap": sup.depth_cap,
        "end": tuple(sup.end),
        "goal_changes": [dict(g) for g in sup.goal_changes] if sup.goal_changes else [],
        "target": {
            "north": est.north,
            "east": est.east,
            "depth": est.depth,
            "sigma": est.sigma,
            "source": est.source,
            "count": est.count,
        },
        "tracking": sup.tracking,
        "battery_low": sup.battery_low,
        "operations": [
            {
                "index": r.index,
                "name": r.name,
                "kind": r.kind,
                "spec": r.spec,
                "progress": r.progress,
                "done": r.name in done,
                "deleted": r.index in deleted,
            }
            for r in local.records
        ],
        "obstacles": [(o.north, o.east, o.depth, o.diameter, o.id) for o in local.obstacles],
        "events_left": _events_left(sup, left) if left else [],
        "breadcrumbs": list(map(tuple, ct.crumbs)) if ct is not None else [],
        "last_crumb_t": ct._last_crumb_t if ct is not None else None,
    }


def _events_left(sup: Supervisor, left: list[Any]) -> list[int]:
    """The indices of the scenario's mission events still in ``left`` (by identity, as restore finds them)."""
    ids = {id(e) for e in left}  # every one alive in both lists: ids are as good as ``is``
    return [i for i, e in enumerate(_mission_events(sup)) if id(e) in ids]


def journal_of(identity: JournalIdentity, k: int, t: float, progress: dict[str, Any]) -> MissionJournal:
    """The validated journal of ``progress`` (:func:`progress_of`) at step ``k``, sim time ``t``."""
    data = dict(progress)
    data["obstacles"] = [
        dict(zip(("north", "east", "depth", "diameter", "id"), o, strict=True)) for o in data["obstacles"]
    ]
    return MissionJournal.model_validate({"identity": identity, "step": max(0, k), "t_s": max(0.0, t), **data})


def snapshot(sup: Supervisor, reactive: object | None, identity: JournalIdentity, k: int, t: float) -> MissionJournal:
    """The journal of the Supervisor ``sup`` (and the reactive layer's breadcrumbs) at step ``k``."""
    return journal_of(identity, k, t, progress_of(sup, reactive))


def restore(sup: object, reactive: object | None, j: MissionJournal) -> None:
    """Put the journal's mission state into a fresh Supervisor (and the breadcrumbs into the reactive
    layer). The mission goes on with a ``resumed`` plan from where the vehicle is at the next step;
    ValueError when the journal does not fit this mission (operations that do not match the scenario's)."""
    from services.frigg_autonomy.supervisor import Supervisor

    assert isinstance(sup, Supervisor)
    local = sup.local
    if [(o.index, o.name, o.kind) for o in j.operations] != [(r.index, r.name, r.kind) for r in local.records]:
        raise ValueError("the journal's operations are not this scenario's")
    events = _mission_events(sup)
    if any(not 0 <= i < len(events) for i in j.events_left):
        raise ValueError("the journal's scenario events are not this scenario's")
    rec = sup.record
    rec.state, rec.end_state, rec.reason = j.state, j.end_state, j.reason
    rec.history, rec.steps, rec.replans = list(j.history), list(j.steps), j.replans
    sup.replanning.failures = dict(j.failures)
    sup.replanning.last_plan_t = j.last_plan_t
    sup.started, sup.operation_started, sup.operation_done = j.started, j.operation_started, j.operation_done
    sup.depth_cap, sup.end, sup.tracking, sup.battery_low = j.depth_cap, j.end, j.tracking, j.battery_low
    sup.goal_changes = [g.model_dump() for g in j.goal_changes]
    t = j.target
    sup.tracker.estimate = TargetEstimate(t.north, t.east, t.depth, t.sigma, t.source, t.count)
    sup.tracker.mark_planned()
    for o, r in zip(j.operations, local.records, strict=True):
        r.spec, r.progress = o.spec, o.progress
    local.done = {o.name for o in j.operations if o.done}
    local.deleted = {o.index for o in j.operations if o.deleted}
    local.battery_low = j.battery_low
    local.obstacles = [Obstacle(o.north, o.east, o.depth, o.diameter, o.id) for o in j.obstacles]
    sup.scenario_events = [events[i] for i in j.events_left]  # type: ignore[misc]
    ct = _cable_tension(reactive)
    if ct is not None:
        ct.crumbs.clear()
        ct.crumbs.extend(j.breadcrumbs)
        ct._last_crumb_t = j.last_crumb_t
    if rec.ended or j.state == "waiting":
        return  # nothing to go on with: an ended mission keeps station; a waiting one plans as usual
    sup.resume_pending = True
    sup.resume_at_site = j.action == "Operation" and j.operation_started and not j.operation_done
    sup.resumed_actions = {n for n in (j.action, j.local_action) if n}


# ------------------------------------------------------------------ the file


class JournalRefused(Exception):
    """A journal that cannot be used: the message says why (Frigg starts fresh)."""


class JournalStore:
    """The journal file in ``state_dir``: :meth:`load` it once at the start, :meth:`save` it every step
    (written only when the mission's progress changed: nothing is written while only the step moves on).

    An fsync costs ~10-20 ms on a VM disk, so with ``background`` a writer thread does the writing and
    :meth:`save` returns at once (a lockstep run is not slowed down); writes then coalesce when changes come
    faster than the disk takes them (the file always holds one whole, recent journal). ``wait=True`` makes
    :meth:`save` return only once its journal is on disk: the service asks for that at milestones (an action
    or operation finished), so what it reports as done is never redone after a kill."""

    def __init__(self, state_dir: str | os.PathLike[str], background: bool = False) -> None:
        self.dir = Path(state_dir)
        self.path = self.dir / JOURNAL_FILE
        self._last: dict[str, Any] | None = None
        self.writes = 0
        #: The last write that failed (background mode), for the service to report.
        self.error: OSError | None = None
        self._cond = threading.Condition()
        self._pending: bytes | None = None
        self._queued = self._written = 0
        self._closing = False
        self._thread: threading.Thread | None = None
        if background:
            self._thread = threading.Thread(target=self._run, name="frigg-journal", daemon=True)
            self._thread.start()

    def load(self, identity: JournalIdentity) -> MissionJournal | None:
        """The journal of this mission; None when there is none; JournalRefused when the file is not a
        valid journal of this scenario, seed and run."""
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise JournalRefused(f"{self.path}: cannot read it: {exc}") from None
        try:
            data = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise JournalRefused(f"{self.path}: not JSON ({exc}): a torn or foreign file") from None
        if isinstance(data, dict) and data.get("version") != JOURNAL_VERSION:
            raise JournalRefused(
                f"{self.path}: journal version {data.get('version')!r}, this Frigg reads {JOURNAL_VERSION}"
            )
        try:
            j = MissionJournal.model_validate(data)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(map(str, first["loc"])) or "journal"
            raise JournalRefused(
                f"{self.path}: does not validate ({exc.error_count()} errors; {where}: {first['msg']})"
            ) from None
        if j.identity != identity:
            mine, theirs = identity.model_dump(), j.identity.model_dump()
            diff = ", ".join(f"{k} {theirs[k]!r} (this run: {mine[k]!r})" for k in mine if mine[k] != theirs[k])
            raise JournalRefused(f"{self.path}: another mission's journal: {diff}")
        return j

    def save(self, identity: JournalIdentity, k: int, t: float, progress: dict[str, Any], wait: bool = False) -> bool:
        """Write the journal of ``progress`` when it changed since the last save; True when it was written
        (background: handed to the writer; with ``wait``, once it is on disk)."""
        if progress == self._last:
            return False
        data = journal_of(identity, k, t, progress).model_dump_json(indent=1).encode()
        if self._thread is None:
            self._write(data)
            self._last = progress
            return True
        self._last = progress
        with self._cond:
            self._queued += 1
            self._pending, seq = data, self._queued
            self._cond.notify_all()
            while wait and self._written < seq and self._thread.is_alive():
                self._cond.wait(1.0)
        return True

    def write(self, j: MissionJournal) -> None:
        """Write ``j`` atomically now (:func:`atomic_write`)."""
        self._write(j.model_dump_json(indent=1).encode())

    def _write(self, data: bytes) -> None:
        atomic_write(self.path, data)
        self.writes += 1

    def _run(self) -> None:
        """The writer thread: the newest pending journal, one at a time."""
        while True:
            with self._cond:
                while self._pending is None and not self._closing:
                    self._cond.wait()
                if self._pending is None:
                    return
                data, seq, self._pending = self._pending, self._queued, None
            try:
                self._write(data)
            except OSError as exc:
                self.error = exc
                self._last = None  # the next save writes again, changed or not
            with self._cond:
                self._written = seq
                self._cond.notify_all()

    def close(self) -> None:
        """Write what is pending and stop the writer (at exit)."""
        if self._thread is None:
            return
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(5.0)

    def discard(self) -> None:
        """Forget the journal (a new run: Verdandi restarted): the next write starts it afresh."""
        with self._cond:
            self._pending = None
        self._last = None
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


def atomic_write(path: Path, data: bytes) -> None:
    """Replace ``path`` by ``data`` so that a crash at any moment leaves the old file or the new one:
    a temporary file in the same directory (same file system), fsync, ``os.replace``, fsync of the
    directory. The temporary file is removed when anything fails."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # the rename itself durable (not possible on every platform)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
