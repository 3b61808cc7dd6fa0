"""Frigg's planning problems for the general planner (the top-level ``planner`` package): the ROV PDDL
domains and shipped problems (``domains/``), the problem builders and plan readers of the thesis's
algorithms 5-8 (``rov_tasks``) and the thesis's published planning results (``thesis_tables``)."""
