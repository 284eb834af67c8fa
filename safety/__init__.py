"""Watchdog, trajectory shield, geofence and failsafe decisions."""
