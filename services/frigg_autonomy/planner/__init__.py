"""The mission planner: STRIPS/PDDL parsing, grounding, searches and heuristics, and the ROV tasks."""
