"""The recorder: every topic round-trips, logging never blocks, a disk error or the file cap stops the recording
and not the flight, and rotation keeps the folder under its cap."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import threading
import time
from datetime import datetime
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from recorder.folder import MB, new_recording_path, rotate
from recorder.reader import read_recording
from recorder.topics import DEPTH_TOPIC, TOPICS
from recorder.writer import Recorder, RecorderConfig, jsonable

TRAJ = {"stamp_s": 10.0, "planner": "ego",
        "segments": [{"duration_s": 0.5, "coeffs": np.arange(18, dtype=float).reshape(3, 6)}]}


def sample(topic: str, t: float) -> dict:
    """One plausible message of every topic (numpy where the application has numpy)."""
    v3 = np.array([1.0, -2.0, 3.5])
    return {
        "/config": {"t": t, "onboard": {"rate_hz": 50}, "perception": {}, "planners": {"dt": {"rtg": 1.0}},
                    "model": None, "version": "0.1.0"},
        "/vehicle/state": {"t": t, "pos_stamp_s": t - 0.01, "pos_ned_m": v3, "vel_ned_m_s": v3 * 0,
                           "acc_ned_m_s2": [0.0, 0.0, 0.1], "yaw_rad": np.float32(0.25), "flight_mode": "OFFBOARD",
                           "armed": np.bool_(True), "landed_state": "IN_AIR", "fix": "3D"},
        "/rc": {"t": t, "pulse_us": 1500, "valid": True, "rtg": None, "source": "rc"},
        "/gcs/command": {"t": t, "command": "goto", "params": {"ned_m": [1, 2, 3]}, "result": "accepted"},
        "/gcs/param": {"t": t, "name": "rtg", "value": 0.8},
        "/map/fused": {"t": t, "seq": np.int64(4), "stamp_s": t - 0.03, "frame_index": 4,
                       "pose": {"pos_ned_m": v3, "q_ned_frd": np.array([1.0, 0, 0, 0])}, "depth_scale_m": 0.001,
                       "intrinsics": {"width": 64, "height": 48, "fx": 40.0, "fy": 40.0, "cx": 32.0, "cy": 24.0},
                       "layout": "sampled", "shape": [12, 16], "stride_px": 4},
        "/planner/step": {"t": t, "step": 3, "frames_fused": 12, "pos_ned_m": v3, "yaw_rad": 0.1,
                          "ref_pos_ned_m": v3, "ref_vel_ned_m_s": v3, "ref_acc_ned_m_s2": v3, "goal_ned_m": v3,
                          "rtg": 0.9, "held": False, "current": None,
                          "result": {"planner": "dt", "reasons": ["ok"], "plan": TRAJ, "meta": {"retry": 0}},
                          "decision": {"flown": TRAJ, "new": True, "gated": False, "reason": None},
                          "latency_ms": 12.5},
        "/setpoint": {"t": t, "pos_ned_m": v3, "vel_ned_m_s": v3, "acc_ned_m_s2": v3, "yaw_rad": 0.0,
                      "planner": "dt"},
        "/safety/geofence": {"t": t, "home_ned_m": [0.0, 0.0, 0.0], "config": {"max_alt_m": 30.0}},
        "/safety/watchdog": {"t": t, "name": "depth", "age_s": 0.7, "max_age_s": 0.5, "action": "hold",
                             "new": True},
        "/mode": {"t": t, "t_s": t, "from": "TAKEOFF", "to": "MISSION", "cause": "altitude reached"},
        "/recorder/status": {"t": t, "text": "recording"},
    }[topic]


def quiet_cfg(**kw) -> RecorderConfig:
    return RecorderConfig(**{"flush_s": 0.05, **kw})


def test_config_is_typed_and_checked():
    cfg = RecorderConfig()
    meta = {f.name: f.metadata for f in dataclasses.fields(cfg)}
    assert meta["flush_s"] == {"min": 0.05, "max": 5.0} and meta["png_level"] == {"min": 0, "max": 9}
    assert meta["depth"]["choices"] == ("sampled", "full", "off")
    with pytest.raises(ValueError, match=r"recorder\.max_folder_mb: must be at least max_file_mb"):
        RecorderConfig(max_file_mb=100, max_folder_mb=50)


def test_every_topic_round_trips(tmp_path):
    path = tmp_path / "sub" / "flight.mcap"
    rec = Recorder(path, quiet_cfg(), wall_offset_s=1.7e9).start({"flight": {"vehicle": "x500", "n": 3}})
    t0 = 100.0
    for i, topic in enumerate(t for t in TOPICS if t != DEPTH_TOPIC):
        rec.log(topic, sample(topic, t0 + i))
    img = np.arange(48 * 64, dtype=np.uint16).reshape(48, 64)
    rec.log_depth(t0 + 20.25, 7, img, frame_id="d455")
    rec.log("/vehicle/state", {**sample("/vehicle/state", t0 + 21), "pos_ned_m": np.array([np.nan, np.inf, 1.0])})
    stats = rec.close()
    assert stats.error is None and stats.dropped == 0 and stats.messages == len(TOPICS) + 1
    assert stats.bytes == path.stat().st_size

    got = read_recording(path)
    assert not got.truncated and got.end_reason == "footer"
    assert got.metadata["flight"] == {"vehicle": "x500", "n": "3"}
    assert float(got.metadata["flightstack.recorder"]["wall_offset_s"]) == 1.7e9
    for i, topic in enumerate(t for t in TOPICS if t != DEPTH_TOPIC):
        want = json.loads(json.dumps(jsonable(sample(topic, t0 + i))))
        assert got.messages[topic][0] == want, topic
        assert next(iter(got.messages[topic][0])) == "t"
        jsonschema.validate(got.messages[topic][0], TOPICS[topic][1])  # the schemas tell the truth
    assert got.messages["/vehicle/state"][1]["pos_ned_m"] == [None, None, 1.0]  # NaN, inf: null
    assert got.messages["/planner/step"][0]["result"]["plan"]["segments"][0]["coeffs"][2] == list(range(12, 18))
    (depth,) = got.messages[DEPTH_TOPIC]
    np.testing.assert_array_equal(depth["image"], img)
    assert depth["seq"] == 7 and depth["frame_id"] == "d455" and depth["format"] == "png"
    assert depth["timestamp"] == {"sec": 1_700_000_120, "nsec": 250_000_000}
    assert depth["t"] == pytest.approx(t0 + 20.25, abs=1e-6)
    assert got.complete_until_s == t0 + 21


def test_the_file_is_what_foxglove_expects(tmp_path):
    path = tmp_path / "f.mcap"
    rec = Recorder(path, quiet_cfg(), wall_offset_s=1.7e9).start()
    rec.log("/rc", sample("/rc", 12.5))
    rec.log_depth(12.5, 0, np.zeros((4, 4), np.uint16))
    rec.close()
    with open(path, "rb") as f:  # the seeking reader: summary, footer and indexes are right
        reader = make_reader(f)
        header = reader.get_header()
        assert (header.profile, header.library) == ("", "flightstack")
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(TOPICS)
        for topic, channel in topics.items():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert schema.name == TOPICS[topic][0] and json.loads(schema.data) == TOPICS[topic][1]
        assert summary.schemas[topics[DEPTH_TOPIC].schema_id].name == "foxglove.CompressedImage"
        depth = TOPICS[DEPTH_TOPIC][1]["properties"]
        assert depth["data"]["contentEncoding"] == "base64" and set(depth) >= {"timestamp", "frame_id", "format"}
        times = [(c.topic, m.log_time, m.publish_time) for _, c, m in reader.iter_messages()]
    assert times == [("/rc", 1_700_000_012_500_000_000, 1_700_000_012_500_000_000),
                     (DEPTH_TOPIC, 1_700_000_012_500_000_000, 1_700_000_012_500_000_000)]


def test_default_wall_offset_gives_wall_time(tmp_path):
    rec = Recorder(tmp_path / "w.mcap", quiet_cfg()).start()
    rec.log("/rc", sample("/rc", time.monotonic()))
    rec.close()
    with open(tmp_path / "w.mcap", "rb") as f:
        (_, _, msg), = make_reader(f).iter_messages()
    assert abs(msg.log_time * 1e-9 - time.time()) < 5.0


def test_log_never_blocks_a_full_queue_drops_and_counts(tmp_path):
    rec = Recorder(tmp_path / "q.mcap", quiet_cfg(queue_max=8)).start()
    stalled, release = threading.Event(), threading.Event()
    write = rec._write

    def stuck_write(*item):  # a disk that stalls
        stalled.set()
        release.wait(10)
        return write(*item)

    rec._write = stuck_write
    rec.log("/rc", sample("/rc", 0.0))
    assert stalled.wait(5)  # the thread took it and hangs
    worst_s = 0.0
    for i in range(200):
        start = time.perf_counter()
        rec.log("/rc", sample("/rc", 1.0 + i))
        rec.log_depth(1.0 + i, i, np.zeros((48, 64), np.uint16))
        worst_s = max(worst_s, time.perf_counter() - start)
    assert worst_s < 0.05  # a blocking put would wait for the disk: 10 s
    assert rec.stats().dropped == 400 - 8
    release.set()
    stats = rec.close()
    assert stats.messages == 9 and stats.dropped == 392 and stats.error is None
    got = read_recording(tmp_path / "q.mcap").messages
    assert [m["t"] for m in got["/rc"]] == [0.0, 1.0, 2.0, 3.0, 4.0] and len(got[DEPTH_TOPIC]) == 4


def test_log_rejects_what_is_a_bug_not_an_io_problem(tmp_path):
    rec = Recorder(tmp_path / "b.mcap", quiet_cfg())
    with pytest.raises(ValueError, match="unknown topic '/nope'"):
        rec.log("/nope", {"t": 1.0})
    with pytest.raises(ValueError, match="needs its app-clock time 't'"):
        rec.log("/rc", {"pulse_us": 1500})
    with pytest.raises(ValueError, match="log_depth"):
        rec.log(DEPTH_TOPIC, {"t": 1.0})
    with pytest.raises(ValueError, match="2-D uint16"):
        rec.log_depth(1.0, 0, np.zeros((4, 4), np.float32))


def test_a_value_that_cannot_be_recorded_drops_that_message_only(tmp_path, caplog):
    rec = Recorder(tmp_path / "v.mcap", quiet_cfg()).start()
    rec.log("/gcs/param", {"t": 1.0, "name": "x", "value": object()})
    rec.log("/gcs/param", {"t": 2.0, "name": "y", "value": 2})
    stats = rec.close()
    assert (stats.messages, stats.dropped, stats.error) == (1, 1, None)
    assert "cannot record a object" in caplog.text
    assert [m["name"] for m in read_recording(tmp_path / "v.mcap").messages["/gcs/param"]] == ["y"]


def test_a_disk_error_stops_the_recording_not_the_flight(tmp_path, full_disk):
    full_disk(30_000)
    errors: list[str] = []
    rec = Recorder(tmp_path / "d.mcap", quiet_cfg(), on_error=errors.append).start()
    noise = np.random.default_rng(0).integers(0, 65536, (48, 64), dtype=np.uint16)  # ~6 kB a frame
    deadline = time.monotonic() + 5.0
    while rec.error is None and time.monotonic() < deadline:
        t = time.monotonic()
        rec.log("/rc", sample("/rc", t))
        rec.log_depth(t, 0, noise)
        time.sleep(0.002)
    for _ in range(50):  # after the error: no exception, only drops
        rec.log("/rc", sample("/rc", time.monotonic()))
    stats = rec.close()
    assert errors == ["recording stopped: [Errno 28] No space left on device"]
    assert stats.error == rec.error == "[Errno 28] No space left on device"
    assert stats.dropped >= 50 and 0 < stats.messages
    assert rec.close() is stats and not rec._thread.is_alive()
    got = read_recording(tmp_path / "d.mcap")  # what reached the disk still reads
    assert got.truncated and 0 < len(got.messages["/rc"]) <= stats.messages


def test_a_file_that_cannot_be_opened_is_reported_not_raised(tmp_path):
    (tmp_path / "afile").write_text("")
    errors: list[str] = []
    rec = Recorder(tmp_path / "afile" / "x.mcap", quiet_cfg(), on_error=errors.append).start()
    rec.log("/rc", sample("/rc", 1.0))
    stats = rec.close()
    assert len(errors) == 1 and errors[0].startswith("recording stopped: [Errno 17] File exists")
    assert (stats.messages, stats.dropped) == (0, 1) and stats.error


def test_on_error_set_after_the_stop_still_hears_of_it_once(tmp_path):
    (tmp_path / "afile").write_text("")
    rec = Recorder(tmp_path / "afile" / "x.mcap", quiet_cfg()).start()  # as the application does: hook later
    assert rec.on_error is None and rec.error
    errors: list[str] = []
    rec.on_error = errors.append
    rec.on_error = errors.append
    assert errors == [f"recording stopped: {rec.error}"]


def test_the_file_cap_stops_the_recording_with_a_footer(tmp_path):
    errors: list[str] = []
    path = tmp_path / "cap.mcap"
    rec = Recorder(path, quiet_cfg(max_file_mb=1, max_folder_mb=4), on_error=errors.append).start()
    rng = np.random.default_rng(1)
    for i in range(12):  # noise: ~150 kB a frame, even after zstd
        rec.log_depth(float(i), i, rng.integers(0, 65536, (240, 320), dtype=np.uint16))
        time.sleep(0.01)
    stats = rec.close()
    assert errors == ["recording stopped: file cap 1 MB reached"]
    assert stats.error == "file cap 1 MB reached" and stats.dropped > 0
    assert MB <= path.stat().st_size < 2 * MB
    got = read_recording(path)
    assert not got.truncated
    assert got.messages["/recorder/status"][-1]["text"] == "recording stopped: file cap 1 MB reached"
    assert len(got.messages[DEPTH_TOPIC]) == stats.messages - 1


def test_depth_off_records_no_frames(tmp_path):
    rec = Recorder(tmp_path / "o.mcap", quiet_cfg(depth="off")).start()
    rec.log_depth(1.0, 0, np.zeros((4, 4), np.uint16))
    assert rec.close().messages == 0


def test_close_is_idempotent_and_logging_after_it_is_harmless(tmp_path):
    rec = Recorder(tmp_path / "c.mcap", quiet_cfg()).start()
    rec.log("/rc", sample("/rc", 1.0))
    first = rec.close()
    rec.log("/rc", sample("/rc", 2.0))
    assert rec.close() is first and first.messages == 1
    assert Recorder(tmp_path / "never.mcap").close().messages == 0


def test_flushes_while_running(tmp_path):
    path = tmp_path / "live.mcap"
    rec = Recorder(path, quiet_cfg(flush_s=0.1)).start()
    rec.log("/rc", sample("/rc", 1.0))
    time.sleep(0.4)
    live = read_recording(path)  # as a crash would leave it
    assert live.truncated and [m["t"] for m in live.messages["/rc"]] == [1.0]
    rec.close()


def make_files(folder: Path, sizes_mb: list[float]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, size in enumerate(sizes_mb):
        p = folder / f"flight-2024010{i}-000000.mcap"
        p.write_bytes(b"\0" * int(size * MB))
        os.utime(p, (1000.0 + i, 1000.0 + i))
        paths.append(p)
    return paths


def test_rotation_deletes_the_oldest_until_there_is_room_for_one_more(tmp_path):
    paths = make_files(tmp_path, [0.8, 0.8, 0.8, 0.8])
    other = tmp_path / "notes.txt"
    other.write_bytes(b"\0" * 3 * MB)
    cfg = RecorderConfig(max_file_mb=1, max_folder_mb=3)
    assert rotate(tmp_path, cfg) == paths[:2]  # 3.2 MB -> 1.6 MB, under 3 - 1
    assert [p.exists() for p in paths] == [False, False, True, True] and other.exists()
    assert rotate(tmp_path, cfg) == []
    assert rotate(tmp_path / "none", cfg) == []


def test_rotation_goes_by_age_not_name(tmp_path):
    paths = make_files(tmp_path, [1.0, 1.0, 1.0])
    os.utime(paths[2], (10.0, 10.0))  # the last by name is the oldest
    assert rotate(tmp_path, RecorderConfig(max_file_mb=1, max_folder_mb=3)) == [paths[2]]


def test_new_recording_path_is_dated_and_unique(tmp_path):
    now = datetime(2024, 5, 6, 7, 8, 9)
    first = new_recording_path(tmp_path, now)
    assert first == tmp_path / "flight-20240506-070809.mcap"
    first.touch()
    second = new_recording_path(tmp_path, now)
    assert second == tmp_path / "flight-20240506-070809-1.mcap"
    second.touch()
    assert new_recording_path(tmp_path, now).name == "flight-20240506-070809-2.mcap"
    assert new_recording_path(tmp_path).name.startswith(f"flight-{datetime.now():%Y%m%d}")


def test_jsonable():
    nested = {1: (np.float64("nan"), np.int32(3), [np.inf, -np.inf, 1.5])}
    assert jsonable(nested) == {"1": [None, 3, [None, None, 1.5]]}
    assert jsonable(np.array([[1, 2]], np.uint16)) == [[1, 2]] and jsonable(np.bool_(False)) is False
    assert not math.isnan(jsonable(0.0))
    with pytest.raises(TypeError, match="cannot record a set"):
        jsonable({1, 2})
