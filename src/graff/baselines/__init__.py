"""Baselines: a scripted expert with privileged state (the simulation's physics check)."""
