"""flightstack: onboard DT local planner for PX4 and the tooling that makes it."""

__version__ = "0.1.0"
