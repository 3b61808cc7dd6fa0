"""Frigg: the autonomy framework and the operator side."""
