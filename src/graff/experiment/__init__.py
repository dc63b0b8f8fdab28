"""Experiments over the lower layers: grids of methods x seeds x conditions, reports, and
the policies a run names (``expert``, ``random`` or a trained run)."""
