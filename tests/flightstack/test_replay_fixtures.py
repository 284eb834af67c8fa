"""The recorded flights in tests/data/ (tests/data/README.md; `make fixtures` records them again) replay to the
plans they recorded: a grid world, a random world, an RTG switch and a camera dropout."""

from pathlib import Path

import pytest

from flightstack.replay import replay_file
from recorder.reader import read_recording

DATA = Path(__file__).resolve().parent.parent / "data"
FIXTURES = ("grid-1000", "random-1001", "rtg-switch", "camera-dropout")
MAX_BYTES = 2_000_000


@pytest.mark.parametrize("name", FIXTURES)
def test_each_recorded_flight_replays_to_the_same_plans(name):
    path = DATA / f"{name}.mcap"
    assert path.stat().st_size <= MAX_BYTES
    res = replay_file(path, "compare")
    assert res.steps >= 10 and res.diffs == [] and res.identical == res.steps
    assert res.frames > 20 and not res.truncated


def test_the_camera_dropout_holds_the_vehicle_and_the_replay_sees_the_hold():
    rec = read_recording(DATA / "camera-dropout.mcap")
    holds = [m for m in rec.messages["/mode"] if m["to"] == "HOLD" and "depth" in m["cause"]]
    assert holds, [m["cause"] for m in rec.messages["/mode"]]
    dropped_at = holds[0]["t"]
    assert any(w["name"] == "depth" and w["new"] for w in rec.messages["/safety/watchdog"])
    assert all(f["t"] < dropped_at for f in rec.messages["/map/fused"])  # no frame came after the dropout
    steps = rec.messages["/planner/step"]
    assert all(s["held"] for s in steps if s["t"] > dropped_at + 0.01)
    res = replay_file(DATA / "camera-dropout.mcap", "compare")
    assert res.held_steps == sum(s["held"] for s in steps) > 0 and res.diffs == []


def test_the_rtg_switch_changes_the_plans_from_the_switch_on():
    path = DATA / "rtg-switch.mcap"
    steps = read_recording(path).messages["/planner/step"]
    rtgs = [s["rtg"] for s in steps]
    first = rtgs[0]
    switch = next(i for i, r in enumerate(rtgs) if r != first)
    assert rtgs[switch] > first and all(r == rtgs[switch] for r in rtgs[switch:])
    pinned = replay_file(path, "compare", rtg=first)  # the same flight, the RTG never switched
    changed = sorted(d.step for d in pinned.diffs)
    assert changed and changed[0] >= steps[switch]["step"]  # before the switch: the same plans
    assert any("plan" in d.what for d in pinned.diffs)  # the model flew otherwise on the new RTG
