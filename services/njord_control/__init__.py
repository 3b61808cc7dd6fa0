"""Njord: low-level control (observer, guidance, PID, thrust allocation)."""
