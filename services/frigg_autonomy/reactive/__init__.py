"""Frigg's reactive layer (thesis 5.3, paper section II) and control execution layer (thesis 5.1.3, 5.4).

Four behaviours share one base class (:class:`Behaviour`, in ``contract``) and are coordinated by
subsumption in a fixed priority order, Cable Tension > Feed Loss > Obstacle Avoidance > Drift of Position
(thesis 5.3, with Feed Loss of issue 13: no moving into water the obstacle feed no longer shows):
every behaviour updates every step, so breadcrumbs keep being recorded and drift keeps being measured, but
only the highest-priority active one speaks. The control execution layer then gives that reactive command
priority over the deliberative one (thesis 5.4). Every command carries ``layer="reactive"`` and the
behaviour's name, so the record shows who drove the vehicle and why.

Modules: ``contract`` (parameters, inputs, reaction, events, the base class), ``geometry`` (eqs. 5.1-5.3
and the helpers), one per behaviour (``cable_tension``, ``feed_loss``, ``obstacle_avoidance``, ``drift``) and ``layer``
(the registry ``BEHAVIOURS``, subsumption, ``control_execution``). Pure Python over plain data: no zenoh,
no clock of its own (time comes in :class:`ReactiveInputs`).
"""

from services.frigg_autonomy.reactive.cable_tension import CableTension
from services.frigg_autonomy.reactive.contract import (
    Behaviour,
    EventKind,
    Reaction,
    ReactiveEvent,
    ReactiveInputs,
    ReactiveParams,
)
from services.frigg_autonomy.reactive.drift import DriftOfPosition
from services.frigg_autonomy.reactive.feed_loss import FEED_LOST_KEY, FeedLoss
from services.frigg_autonomy.reactive.geometry import (
    AvoidancePlan,
    avoidance_waypoint,
    danger_radius,
    escape_point,
    relocate_waypoint,
)
from services.frigg_autonomy.reactive.layer import BEHAVIOURS, ReactiveLayer, build_behaviours, control_execution
from services.frigg_autonomy.reactive.obstacle_avoidance import ObstacleAvoidance

__all__ = [
    "BEHAVIOURS",
    "FEED_LOST_KEY",
    "AvoidancePlan",
    "Behaviour",
    "CableTension",
    "DriftOfPosition",
    "EventKind",
    "FeedLoss",
    "ObstacleAvoidance",
    "Reaction",
    "ReactiveEvent",
    "ReactiveInputs",
    "ReactiveLayer",
    "ReactiveParams",
    "avoidance_waypoint",
    "build_behaviours",
    "control_execution",
    "danger_radius",
    "escape_point",
    "relocate_waypoint",
]
