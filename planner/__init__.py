"""Local planners. Experts live in :mod:`planner.experts`."""
