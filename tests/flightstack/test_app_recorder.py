"""The flight recorder in the application (rig: conftest.py): a full disk stops the recording with a status text
to the ground station while the flight goes on to its goal; what was written before reads back."""

import gc

from pymavlink.dialects.v20 import common as M

from flightstack.app import Mode
from recorder.reader import read_recording
from recorder.writer import Recorder, RecorderConfig


def test_a_full_disk_stops_the_recording_with_a_status_text_and_the_flight_goes_on(app_rig, tmp_path, full_disk):
    # What an earlier application test froze is thawed: this flight relies on its own application's freeze
    # (core.heap; unfrozen, a full collection held every thread 124-157 ms on a loaded machine, D74).
    gc.unfreeze()
    full_disk(40_000)
    rec = Recorder(tmp_path / "f.mcap", RecorderConfig(flush_s=0.1))
    rig = app_rig(recorders=(rec.start(),), mission={"autostart": True})
    mark = rig.mark()
    text = rig.text("recording stopped", mark, timeout_s=30.0)
    assert "No space left" in text.text or "recording stopped" in text.text
    assert text.severity <= M.MAV_SEVERITY_WARNING
    rig.wait_mode(Mode.LANDING, 75.0)  # the flight went on to its goal (GOAL_NORTH_M at 0.8 m/s: ~40 s)
    report = rig.app.report
    assert report.heap_frozen > 0 and report.watchdog == {}
    assert any(t.cause.startswith("goal reached") for t in report.transitions)
    assert any("No space left" in e for e in report.recorder_errors)
    got = read_recording(tmp_path / "f.mcap")  # up to the last chunk that fitted
    assert got.truncated and got.messages["/mode"][0]["to"] == "CONNECTED"
