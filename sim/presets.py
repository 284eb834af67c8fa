"""Named simulated vehicles: ``config/dynamics/<name>.yaml``, each a ``dynamics:`` section as in ``sim.yaml`` and
a ``setpoints:`` section, what the setpoint stage feeds forward for that vehicle (``episode.setpoints`` there).

``ideal`` is the project's default vehicle written out (it tracks 5-8x more tightly than PX4); ``px4_sih`` is
calibrated to PX4's SIH tracking the same setpoint streams (``sim/references.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from control.setpoints import SetpointConfig
from core.config import CONFIG_DIR, ConfigError, load
from sim.dynamics import DynamicsConfig

PRESET_DIR = CONFIG_DIR / "dynamics"


@dataclass(frozen=True)
class DynamicsPreset:
    """A preset file (keys it leaves out keep the code's defaults)."""

    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    setpoints: SetpointConfig = field(default_factory=SetpointConfig)
    """What the companion feeds forward for this vehicle (its drag, from ``flightstack fit-dynamics``)."""


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def preset_path(name_or_path: str | Path) -> Path:
    """A bare name (no directory, no ``.yaml``) is a file of ``config/dynamics``; anything else is a path."""
    text = str(name_or_path)
    if "/" not in text and "\\" not in text and not text.endswith((".yaml", ".yml")):
        path = PRESET_DIR / f"{text}.yaml"
        if not path.is_file():
            raise ConfigError(f"dynamics preset {text!r}: no such preset (known: {', '.join(preset_names())})")
        return path
    return Path(name_or_path)


def load_preset(name_or_path: str | Path) -> DynamicsPreset:
    """A preset by name (``ideal``, ``px4_sih``) or from a YAML file."""
    return load(DynamicsPreset, preset_path(name_or_path))


def load_dynamics_preset(name_or_path: str | Path) -> DynamicsConfig:
    """The vehicle of a preset name or file (its ``dynamics:`` section)."""
    return load_preset(name_or_path).dynamics
