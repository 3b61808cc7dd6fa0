"""Tests of the general planner (the top-level planner package); the IPC tasks are in tests/data/pddl."""
