"""Re-record the flight recordings in tests/data/ (``make fixtures``): four short simulated flights of the shipped
model over MAVLink, each recorded with ``flightstack sim --record``. Each must stay under 2 MB; the replay tests
(tests/flightstack/test_replay_fixtures.py) then check them against the model and config of the day."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
MAX_BYTES = 2_000_000
FLIGHTS = {
    "grid-1000": ["--suite", "grid", "--seed", "1000"],
    "random-1001": ["--suite", "random", "--seed", "1001"],
    "rtg-switch": ["--suite", "grid", "--seed", "1002", "--rtg-switch", "4:9.5:16.5"],
    "camera-dropout": ["--suite", "grid", "--seed", "1003", "--fault", "camera-drop@9"],
}
"""Name -> the flight's flags (the fault comes ~2 s into planning, in the open; the switch 4 s into planning)."""


def short_sim_yaml(folder: Path) -> Path:
    """config/sim.yaml with the worlds cut to 16 m (a 6 m flight through the first obstacles) and 25 s to fly."""
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["worlds"]["layout"].update(length_m=16.0, lateral_spread_m=1.0)
    data["worlds"]["grid"]["field_start_m"] = 7.0
    data.setdefault("episode", {})["time_limit_s"] = 25.0
    path = folder / "fixtures-sim.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def main() -> int:
    DATA.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        sim_yaml = short_sim_yaml(Path(tmp))
        for name, flags in FLIGHTS.items():
            out = DATA / f"{name}.mcap"
            cmd = [sys.executable, "-m", "flightstack.cli", "sim", *flags, "--sim-config", str(sim_yaml),
                   "--record", str(out), "--out", str(Path(tmp) / name), "--quiet"]
            print("$", " ".join(["flightstack", *cmd[3:]]), flush=True)
            subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
            size = out.stat().st_size
            print(f"{out.relative_to(ROOT)}: {size / 1e6:.2f} MB", flush=True)
            if size > MAX_BYTES:
                print(f"{out.name}: over {MAX_BYTES / 1e6:g} MB", file=sys.stderr)
                return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
