"""README's rerun picture (docs/img/rerun-view.png) from a flight recording, headless:

    python scripts/rerun_screenshot.py runs/f.mcap docs/img/rerun-view.png

The recording is replayed into a rerun view (``flightstack replay --rerun``), a blueprint frames the flown path and
plays the timeline to its end, and the rerun viewer renders it in software (Vulkan on llvmpipe) under Xvfb and
saves a screenshot. Needs ``xvfb-run``, Mesa's Vulkan drivers and ImageMagick's ``convert`` (Debian: xvfb
mesa-vulkan-drivers imagemagick); not part of ``make``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import rerun.blueprint as rrb

from recorder.reader import read_recording
from viz.rerun_view import TIMELINE, default_blueprint

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path, help="a flightstack recording (.mcap)")
    ap.add_argument("out", type=Path, help="the screenshot (.png)")
    args = ap.parse_args(argv)
    missing = [tool for tool in ("xvfb-run", "convert") if shutil.which(tool) is None]
    if missing:
        print(f"needs {', '.join(missing)} (Debian: apt-get install xvfb mesa-vulkan-drivers imagemagick)",
              file=sys.stderr)
        return 2
    pos = np.array([m["pos_ned_m"] for m in read_recording(args.recording, topics=("/vehicle/state",))
                    .messages["/vehicle/state"]], float)
    lo, hi = np.nanmin(pos, axis=0), np.nanmax(pos, axis=0)
    mid = (lo + hi) / 2
    span = float(np.max(hi - lo))
    # from behind the start, above it and to the west, looking at the middle of the flight; NED: up is -z
    eye = rrb.EyeControls3D(position=(lo[0] - 0.35 * span, mid[1] - 0.45 * span, mid[2] - 0.4 * span),
                            look_target=tuple(mid), eye_up=(0.0, 0.0, -1.0))
    panel = rrb.TimePanel(state="collapsed", timeline=TIMELINE, playback_speed=50.0, loop_mode="off")
    with tempfile.TemporaryDirectory() as tmp:
        rrd, rbl, shot = Path(tmp) / "view.rrd", Path(tmp) / "view.rbl", Path(tmp) / "shot.png"
        subprocess.run([sys.executable, "-m", "flightstack.cli", "replay", str(args.recording), "--mode",
                        "open-loop", "--rerun", str(rrd), "--out", str(Path(tmp) / "replay")], check=True,
                       cwd=ROOT, stdout=subprocess.DEVNULL)
        default_blueprint(panel, eye).save("flightstack", rbl)
        env = dict(os.environ, RERUN_ANALYTICS="0", RUST_LOG="error", WGPU_BACKEND="vulkan", XDG_RUNTIME_DIR=tmp)
        rerun = Path(sys.executable).parent / "rerun"
        # a screen larger than the window keeps the pointer off it (no hover tooltip in the picture)
        subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 4000x3000x24", str(rerun), str(rrd), str(rbl),
                        "--window-size", "1600x900", "--screenshot-to", str(shot)], check=True, env=env,
                       timeout=300)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["convert", str(shot), "-resize", "50%", "-strip", f"PNG24:{args.out}"], check=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
