"""`flightstack replay`: bad files are one clear line and exit 2; a RealSense recording builds a map with a fixed
pose or a CSV of poses; a `flightstack sim` killed with SIGKILL mid-flight leaves a recording that replays up to
the kill."""

import copy
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flightstack.cli import main
from flightstack.replay import Replayer
from recorder.reader import read_recording

DATA = Path(__file__).resolve().parent.parent / "data"


@pytest.mark.parametrize("make, words", [
    (lambda p: p.write_bytes(b""), "is empty (0 bytes)"),
    (lambda p: p.write_text("t,north\n0,1\n"), "is not an MCAP file"),
    (lambda p: p.write_bytes((DATA / "grid-1000.mcap").read_bytes()[:3000]), "has no /config messages"),
    (None, "does not exist"),
])
def test_a_bad_recording_is_one_line_naming_what_is_missing_and_exit_2(make, words, tmp_path, capsys):
    path = tmp_path / "f.mcap"
    if make is not None:
        make(path)
    assert main(["replay", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and "Traceback" not in err


def test_a_recording_cut_in_its_middle_replays_what_it_holds(tmp_path):
    whole = (DATA / "grid-1000.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) // 2])
    assert main(["replay", str(cut), "--out", str(tmp_path / "out")]) == 0
    s = json.loads((tmp_path / "out" / "replay.json").read_text())["summary"]
    full = read_recording(DATA / "grid-1000.mcap")
    assert s["truncated"] is True and s["end_reason"].startswith("truncated after")
    assert 0 < s["steps"] < len(full.messages["/planner/step"]) and s["identical_steps"] == s["steps"]


def test_a_recording_with_settings_and_step_keys_this_runtime_lacks_replays_the_same():
    """A recording whose /config holds ``dt`` settings that no longer exist (``replay.RETIRED``) and whose step
    messages carry a ``widened`` key in their meta replays as the one without them, with a note."""
    rec = read_recording(DATA / "random-1001.mcap")
    config = copy.deepcopy(rec.messages["/config"])
    config[0]["planners"]["dt"].update(wide_clearance_m=0.6, wide_guide_weight=2.0)
    steps = copy.deepcopy(rec.messages["/planner/step"])
    for k, m in enumerate(steps):
        m["result"]["meta"]["widened"] = k % 2 == 0
    old = dataclasses.replace(rec, messages={**rec.messages, "/config": config, "/planner/step": steps})
    res = Replayer(old, "compare").run()
    assert res.steps == len(steps) and res.diffs == [] and res.identical == res.steps
    assert any("dt.wide_clearance_m, dt.wide_guide_weight" in n for n in res.notes)
    assert not any("wide_" in n for n in Replayer(rec, "compare").result.notes)


def _wall(distance_m: float, n: int = 5) -> list[np.ndarray]:
    """Frames of a flat wall ``distance_m`` ahead filling the left half of the image (mm)."""
    depth = np.zeros((480, 848), np.uint16)
    depth[:, :424] = int(distance_m * 1000)
    return [depth.copy() for _ in range(n)]


def test_a_realsense_recording_with_a_fixed_pose_builds_the_map_it_saw(tmp_path):
    pytest.importorskip("pyrealsense2")
    from perception.rs_synth import write_recording

    bag = tmp_path / "bench.db3"
    write_recording(bag, _wall(3.0))
    assert main(["replay", str(bag), "--pose", "fixed", "--out", str(tmp_path / "out")]) == 0
    s = json.loads((tmp_path / "out" / "replay.json").read_text())
    assert s["frames"] == 5 and s["fused"] == 5 and s["occupied_voxels"] > 50
    assert (tmp_path / "out" / "map.png").stat().st_size > 5000
    # the same frames with poses from a CSV that starts after them: nothing can be placed
    csv = tmp_path / "poses.csv"
    csv.write_text("t_s,north_m,east_m,down_m,yaw_rad\n10,0,0,-1,0\n11,1,0,-1,0\n")
    assert main(["replay", str(bag), "--pose", str(csv), "--out", str(tmp_path / "late")]) == 0
    late = json.loads((tmp_path / "late" / "replay.json").read_text())
    assert late["fused"] == 0 and late["without_pose"] == 5


@pytest.mark.parametrize("pose, words", [
    (None, "add --pose fixed"),
    ("nowhere.csv", "no such file"),
    ("bad.csv", "the first row must be the header t_s,north_m,east_m,down_m,yaw_rad"),
])
def test_a_realsense_recording_without_good_poses_is_a_clear_error(pose, words, tmp_path, capsys):
    pytest.importorskip("pyrealsense2")
    from perception.rs_synth import write_recording

    bag = tmp_path / "bench.db3"
    write_recording(bag, _wall(2.0, 2))
    (tmp_path / "bad.csv").write_text("time,x,y\n0,0,0\n")
    flags = [] if pose is None else ["--pose", str(tmp_path / pose)]
    assert main(["replay", str(bag), *flags, "--out", str(tmp_path / "out")]) == 2
    assert words in capsys.readouterr().err


def test_sigkill_mid_flight_leaves_a_recording_that_replays_up_to_the_kill(tmp_path):
    """The whole `flightstack sim` (and its simulated PX4) is killed with SIGKILL once planning is under way; the
    file is read to its last complete chunk: less than 1 s before the kill is lost, and it replays identically."""
    rec = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "flightstack.cli", "sim", "--suite", "random", "--seed", "1001",
                             "--record", str(rec), "--out", str(tmp_path / "sim"), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and proc.poll() is None:  # planning for a few seconds
            if rec.exists() and rec.stat().st_size > 300_000:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the flight ended before it could be killed"
        killed_at = time.time()
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    got = read_recording(rec)
    offset = float(got.metadata["flightstack.recorder"]["wall_offset_s"])
    lost_s = killed_at - (got.complete_until_s + offset)
    assert got.truncated and 0.0 <= lost_s < 1.0, lost_s
    assert main(["replay", str(rec), "--out", str(tmp_path / "replay")]) == 0
    s = json.loads((tmp_path / "replay" / "replay.json").read_text())["summary"]
    assert s["steps"] >= 3 and s["identical_steps"] == s["steps"]
