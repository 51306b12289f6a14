"""Tracking: the associator that links per-frame object tokens into trajectories, and the trackers."""
