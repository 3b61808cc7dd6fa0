"""The command every Frigg layer produces: shared by the deliberative actions, the reactive behaviours and
the control execution layer, so none of them imports another to speak the same language."""

from __future__ import annotations

from dataclasses import dataclass

from common.messages import Layer


@dataclass(frozen=True)
class Command:
    """A setpoint in the sense of thesis table 5.1, before it is stamped with a step."""

    action: str
    north: float
    east: float
    depth: float
    heading: float
    surge: float = 0.0
    sway: float = 0.0
    heave: float = 0.0
    layer: Layer = "deliberative"
    behaviour: str = ""
