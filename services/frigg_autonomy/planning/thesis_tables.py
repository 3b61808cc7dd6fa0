"""The planning results published in the thesis (Gao, NTNU 2020, chapter 7.1), as data, so the benchmark
can print them beside ours. Times are seconds as printed; "iterations" is the thesis's own count and is not
said to be expansions or generations, so compare it with care.

The four methods of tables 7.2 and 7.4, and what the thesis says about each (sections 2.2.5-2.2.6):

- BFS, "Best-first Search". The text (in 2.2.5) describes a search that, like A*, keeps an open and a closed
  list but weights the heuristic: f(s) = g(s) + W h(s) (eq. 2.6), W above 1 and usually 2-10; the cost of
  its plan is at most W times the optimum, so a low W is advised when the optimum is wanted. In the tables,
  however, BFS takes the most iterations of the four and finds the optimum, which is how a breadth-first
  (blind) search behaves, and "bfs" is the usual short name of breadth-first search in Python planners.
- HPS, "Heuristic Planning Search", the HSP planner. A forward search guided by the cost of the relaxed
  problem that ignores delete lists (eq. 2.4), summed over goals as if they were independent (the additive
  heuristic); it may be slow, so the thesis gives a weighted evaluation f(s) = (1 - w) g(s) + w h(s) with w
  in 0.5-1 (eq. 2.5), and HSP's hill-climbing, which is not optimal.
- FFS, "Fast-forward Search", the FF planner. The heuristic is the length of a relaxed plan extracted from
  a relaxed planning graph (algorithm 1), which, unlike HSP's sum, counts an action that serves several
  goals once; the search is enforced hill-climbing (algorithm 2): breadth-first from the current state
  until a strictly better state, and failure ("dead end") when there is none.
- HFFS, "Fast-forward Search with helpful actions": FFS where each state is expanded only with the actions
  the relaxed plan uses in its first step, which cuts branches.

Recommended presets among searches breadth_first/gbfs/astar/wastar/ehc and heuristics blind/hmax/hadd/hff.
They are defined once, as the planner's ``planner.api.METHODS``; ``METHOD_PRESETS`` below is derived from it:

- bfs -> breadth_first, blind: matches the tables (most iterations, optimal) and the name. The text's
  eq. 2.6 would be wastar with a heuristic and W 2-10; that is available as wastar without a preset.
- hps -> wastar, hadd, weight 2: HSP's additive heuristic with eq. 2.5's weighting; eq. 2.5 divided by
  (1 - w) is g + W h with W = w / (1 - w) >= 1, and W = 2 is the low end the thesis advises for near-optimal
  plans (both tables have HPS optimal).
- ffs -> ehc, hff: FF's heuristic and search (ehc falls back to best-first search on a dead end, as FF does).
- hffs -> ehc, hff, helpful actions.
"""

from __future__ import annotations

from typing import Any

from planner.api import METHODS

#: Table 7.1, global navigation: the plan every method found (section 7.1.1).
TABLE_7_1_PLAN: list[str] = [
    "Launch",
    "Descent (V1, V2)",
    "Transit (H1, H2)",
    "Local Operation",
    "Transit (H2, H3)",
    "Descent (V2, V3)",
]

#: Table 7.2, global navigation: run time (s), iterations and plan length of the four methods.
TABLE_7_2: dict[str, dict[str, float | int]] = {
    "BFS": {"run_time_s": 0.000997304916381836, "iterations": 18, "plan_length": 6},
    "HPS": {"run_time_s": 0.0009975433349609375, "iterations": 12, "plan_length": 6},
    "FFS": {"run_time_s": 0.006953716278076172, "iterations": 7, "plan_length": 6},
    "HFFS": {"run_time_s": 0.002991914749145508, "iterations": 7, "plan_length": 6},
}

#: Table 7.3, local operation with the manipulator (device replacement, section 7.1.2): the 18-step
#: optimal plan, spelled as printed ("Pickup", "Approach(Tool)" at step 11).
TABLE_7_3_PLAN: list[str] = [
    "Approach(tool)",
    "PutDown(new device)",
    "Pickup(tool)",
    "Approach(valve)",
    "Switch(valve)",
    "Approach(new device)",
    "PutDown(tool)",
    "Pickup(new device)",
    "Approach(old device)",
    "Install(old device, new device)",
    "Approach(Tool)",
    "PutDown(old device)",
    "Pickup(tool)",
    "Approach(valve)",
    "Switch(valve)",
    "Approach(old device)",
    "PutDown(tool)",
    "Pickup(old device)",
]

#: Table 7.4, device replacement: run time (s), iterations and plan length of the four methods.
TABLE_7_4: dict[str, dict[str, float | int]] = {
    "BFS": {"run_time_s": 0.0050318241119384766, "iterations": 81, "plan_length": 18},
    "HPS": {"run_time_s": 0.004985809326171875, "iterations": 80, "plan_length": 18},
    "FFS": {"run_time_s": 0.1346120834350586, "iterations": 53, "plan_length": 18},
    "HFFS": {"run_time_s": 0.07579731941223145, "iterations": 43, "plan_length": 18},
}

#: The methods by their thesis abbreviation -> the preset recommended above, as ``plan_task`` keyword
#: arguments, derived from ``planner.api.METHODS`` (the one table; the weight only where the search uses it).
METHOD_PRESETS: dict[str, dict[str, Any]] = {
    name: {"search": m.search, "heuristic": m.heuristic, "helpful": m.helpful}
    | ({"weight": m.weight} if m.search == "wastar" else {})
    for name, m in METHODS.items()
}

#: Long names of the abbreviations, as in the captions of tables 7.2 and 7.4.
METHOD_NAMES: dict[str, str] = {
    "BFS": "Best-first Search",
    "HPS": "Heuristic Planning Search",
    "FFS": "Fast-forward Search",
    "HFFS": "Fast-forward Search with helpful actions",
}

#: Section 7.3.2, table 7.7: the mapping waypoints (north, east, depth in m, UTM).
TABLE_7_7_MAPPING_WAYPOINTS: list[tuple[float, float, float]] = [
    (7036912, 570143, 15),
    (7036887, 570143, 15),
    (7036887, 570138, 15),
    (7036912, 570138, 15),
    (7036912, 570133, 15),
    (7036887, 570133, 15),
]

#: Other local-operation positions the text gives. The charging station differs between section 7.3.2
#: (7036875, 570135, 27) and appendix III (7036882, 570140, 27); both are kept. The sampling region of
#: section 7.4 is a circle of 5 m radius around its centre.
CHARGING_STATION_7_3_2: tuple[float, float, float] = (7036875, 570135, 27)
CHARGING_STATION_APPENDIX: tuple[float, float, float] = (7036882, 570140, 27)
SAMPLING_CENTRE_7_4: tuple[float, float, float] = (7036920, 570112, 15)
SAMPLING_RADIUS_7_4_M: float = 5.0

#: Section 7.2.1 (and scenarios/transit_demo.yaml): the mission start and end (north, east, depth).
MISSION_START_7_2_1: tuple[float, float, float] = (7036892, 570128, 10)
MISSION_END_7_2_1: tuple[float, float, float] = (7036932, 570112, 0)
