"""Verdandi: the HIL-style simulator. Owns the simulation clock."""
