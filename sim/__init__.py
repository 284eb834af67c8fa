"""Simulated worlds, dynamics and sensors for hardware-free runs (offline only)."""
