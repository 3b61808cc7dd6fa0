"""Tests of the operator station (rov/gui)."""
