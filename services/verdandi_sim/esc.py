"""The ESC watchdog (issue 13): a thruster's speed controller stops the motor on its own when its command
stream stops, so the vehicle never runs on a stale command when Njord dies, hangs or loses the router.

Freshness is judged in vehicle time from the command's own step stamp, not from its arrival: Verdandi
owns the clock, and a command for step j is ``(k - j) * dt`` old at step k whether the run is lockstep
or real time. A command that stays the newest for ever therefore goes stale. Before the first command
the thrusters are at rest already, so the watchdog is armed only by the first fresh command: waiting for
Njord at start-up is not a fault.

In real time the caller also passes a wall reading scaled to vehicle time (wall seconds x the real-time
factor), and the watchdog trips only when both clocks agree that the stream has been silent for the
timeout. They differ only while Verdandi runs faster than real time, catching up after a stall of its
own (the runner then ticks back to back): the step stamps age then although Njord had no time to answer,
and tripping would stop the thrusters for Verdandi's fault, not Njord's. In lockstep there is no wall
reading and the step stamps decide alone (deterministic). Pure: no zenoh, no clock of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Slack on time comparisons: ages are whole steps times dt, compared with a configured float.
_EPS = 1e-9


@dataclass(frozen=True)
class EscVerdict:
    """What the ESCs do at one step: ``apply`` the newest command (it is fresh), keep the one in force
    (``hold``: neither apply nor zero), or run at zero rpm (``tripped``). ``stale_s`` is how long before
    step k the last fresh command was stamped (0 before the first)."""

    apply: bool
    tripped: bool
    stale_s: float

    @property
    def hold(self) -> bool:
        return not self.apply and not self.tripped


@dataclass
class EscWatchdog:
    """Trips when no fresh command has come for ``timeout_s`` of vehicle time; clears on the next fresh
    one. A command is fresh when it is for a step less than ``timeout_s`` behind the current one and not
    from the future (a step Verdandi has not ticked yet cannot have been answered)."""

    timeout_s: float
    dt: float
    last_fresh_step: int | None = None  # the step of the newest fresh command seen; None: not armed yet
    last_fresh_wall: float | None = None  # scaled wall reading when it was first seen, minus its age then
    tripped: bool = False

    def fresh(self, k: int, cmd_step: int | None) -> bool:
        if cmd_step is None or cmd_step > k:
            return False
        return (k - cmd_step) * self.dt + _EPS < self.timeout_s

    def update(self, k: int, cmd_step: int | None, wall_s: float | None = None) -> EscVerdict:
        """Step ``k``'s verdict. ``cmd_step``: the step stamp of the newest command at hand (None: none);
        ``wall_s``: in real time, a monotonic wall reading times the real-time factor (None in lockstep)."""
        if self.fresh(k, cmd_step):
            assert cmd_step is not None
            if self.last_fresh_step is None or cmd_step >= self.last_fresh_step:
                if wall_s is not None and (self.last_fresh_step is None or cmd_step > self.last_fresh_step):
                    self.last_fresh_wall = wall_s - (k - cmd_step) * self.dt  # back-dated to its stamp
                self.last_fresh_step = cmd_step
                self.tripped = False
                return EscVerdict(apply=True, tripped=False, stale_s=round((k - cmd_step) * self.dt, 9))
        if self.last_fresh_step is None:  # start-up: nothing commanded yet, the rotors are at rest
            return EscVerdict(apply=False, tripped=False, stale_s=0.0)
        stale_s = round((k - self.last_fresh_step) * self.dt, 9)
        quiet_s = stale_s if wall_s is None or self.last_fresh_wall is None else wall_s - self.last_fresh_wall
        # the wall reading jitters by a few ms around the step boundaries: half a step of slack, so that in a
        # run keeping real time the step stamps alone decide when it trips
        if stale_s + _EPS >= self.timeout_s and quiet_s + self.dt / 2 >= self.timeout_s:
            self.tripped = True
        return EscVerdict(apply=False, tripped=self.tripped, stale_s=stale_s)
