"""Reading recordings back: a file cut by a crash or SIGKILL reads up to its last complete chunk, and a file
that is not a flightstack recording is a RecordingError that says why."""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer

from recorder.reader import Recording, RecordingError, read_recording
from recorder.writer import Recorder, RecorderConfig

ROOT = Path(__file__).resolve().parents[2]
FLUSH_S = 0.2


def step(t: float, i: int) -> dict:
    return {"t": t, "step": i, "frames_fused": i, "pos_ned_m": np.zeros(3), "yaw_rad": 0.0,
            "ref_pos_ned_m": [0, 0, 0], "ref_vel_ned_m_s": [0, 0, 0], "ref_acc_ned_m_s2": [0, 0, 0],
            "goal_ned_m": [5, 0, -2], "rtg": None, "held": False, "current": None,
            "result": {"planner": "dt", "reasons": [], "plan": None, "meta": {}},
            "decision": {"flown": None, "new": False, "gated": False, "reason": None}, "latency_ms": 3.0}


def record_for(path: Path, seconds: float, period_s: float = 0.01) -> tuple[Recorder, float]:
    """Log /planner/step and /rc every ``period_s`` for ``seconds``; the recorder is left open."""
    rec = Recorder(path, RecorderConfig(flush_s=FLUSH_S)).start()
    end = time.monotonic() + seconds
    i, t = 0, time.monotonic()
    while t < end:
        rec.log("/planner/step", step(t, i))
        rec.log("/rc", {"t": t, "pulse_us": 1500, "valid": True, "rtg": 0.5, "source": "rc"})
        if i % 5 == 0:
            rec.log_depth(t, i, np.full((12, 16), i, np.uint16))
        i += 1
        time.sleep(period_s)
        t = time.monotonic()
    return rec, t - period_s


def chunk_ends(path: Path) -> list[tuple[int, int, int]]:
    """(start byte, end byte, messages) of every chunk, from mcap's own reader."""
    out = []
    with open(path, "rb") as f:
        stream = StreamReader(f, emit_chunks=True)
        pos = 8
        for record in stream.records:
            end = stream._stream.count
            if isinstance(record, Chunk):
                n = sum(isinstance(r, Message) for r in breakup_chunk(record))
                out.append((pos, end, n))
            pos = end
    return out


def test_a_copy_of_a_live_file_reads_up_to_its_last_flush(tmp_path):
    path = tmp_path / "live.mcap"
    rec, last_t = record_for(path, 1.5)
    shutil.copyfile(path, tmp_path / "snapshot.mcap")  # the bytes a SIGKILL now would leave
    rec.close()
    got = read_recording(tmp_path / "snapshot.mcap", require=["/planner/step"])
    assert got.truncated and "truncated after" in got.end_reason
    assert last_t - FLUSH_S - 0.15 <= got.complete_until_s <= last_t
    steps = [m["step"] for m in got.messages["/planner/step"]]
    assert steps == list(range(len(steps))) and len(steps) > 50


def test_a_file_cut_inside_its_last_chunk_reads_the_chunks_before(tmp_path):
    path = tmp_path / "full.mcap"
    rec, _ = record_for(path, 0.8)
    rec.close()
    whole = read_recording(path)
    assert not whole.truncated and whole.end_reason == "footer"
    chunks = chunk_ends(path)
    assert len(chunks) >= 3
    start, end, _ = chunks[-1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:(start + end) // 2])
    got = read_recording(cut)
    assert got.truncated and got.end_reason == f"truncated after {start} bytes of {(start + end) // 2}"
    kept = sum(n for *_, n in chunks[:-1])
    assert sum(map(len, got.messages.values())) == kept
    for topic, msgs in got.messages.items():  # a prefix of the whole file's, in order
        full = whole.messages[topic][:len(msgs)]
        assert [m.get("t") for m in msgs] == [m.get("t") for m in full], topic
    assert got.complete_until_s < whole.complete_until_s


def test_sigkill_loses_at_most_a_flush(tmp_path):
    path = tmp_path / "killed.mcap"
    child = (
        "import sys, time\n"
        "from recorder.writer import Recorder, RecorderConfig\n"
        f"rec = Recorder({str(path)!r}, RecorderConfig(flush_s={FLUSH_S})).start()\n"
        "print('ready', flush=True)\n"
        "i = 0\n"
        "while True:\n"
        "    t = time.monotonic()\n"
        "    rec.log('/planner/step', {'t': t, 'step': i})\n"
        "    i += 1\n"
        "    time.sleep(0.005)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, env=env, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 20)
        assert ready and proc.stdout.readline() == b"ready\n", "the recording process did not start"
        time.sleep(1.0)
        proc.send_signal(signal.SIGKILL)
        killed_t = time.monotonic()  # CLOCK_MONOTONIC is the machine's: the child's t are on it too
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    got = read_recording(path, topics=["/planner/step"], require=["/planner/step"])
    assert got.truncated
    assert 0 <= killed_t - got.complete_until_s <= 1.0
    steps = [m["step"] for m in got.messages["/planner/step"]]
    assert steps == list(range(len(steps))) and len(steps) > 20


def test_every_cut_and_any_damage_is_a_recording_or_a_recording_error(tmp_path):
    path = tmp_path / "small.mcap"
    rec = Recorder(path, RecorderConfig(flush_s=0.05)).start()
    for i in range(3):
        rec.log("/planner/step", step(float(i), i))
        rec.log_depth(float(i), i, np.full((3, 4), i, np.uint16))
        time.sleep(0.08)  # a chunk each
    rec.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    counts = []
    for n in range(0, len(data), max(1, len(data) // 300)):
        cut.write_bytes(data[:n])
        try:
            got = read_recording(cut)
        except RecordingError:
            continue
        assert isinstance(got, Recording) and (got.truncated or got.end_reason == "footer (its closing magic is cut)")
        counts.append(len(got.messages.get("/planner/step", [])))
    assert counts == sorted(counts) and counts[-1] == 3  # more bytes, never fewer messages
    rng = np.random.default_rng(3)
    for _ in range(60):
        damaged = bytearray(data)
        for at in rng.integers(8, len(data), 3):
            damaged[at] ^= int(rng.integers(1, 256))
        cut.write_bytes(bytes(damaged))
        try:
            read_recording(cut)
        except RecordingError:
            pass


def test_topics_filter_and_metadata(tmp_path):
    path = tmp_path / "f.mcap"
    rec = Recorder(path, RecorderConfig(flush_s=0.05)).start({"flight": {"id": "7"}})
    rec.log("/rc", {"t": 1.0, "pulse_us": None, "valid": False, "rtg": None, "source": "none"})
    rec.log("/planner/step", step(2.0, 0))
    rec.close()
    got = read_recording(path, topics=["/rc"], require=["/planner/step"])
    assert set(got.messages) == {"/rc", "/planner/step"}
    assert got.messages["/rc"][0]["pulse_us"] is None and got.metadata["flight"] == {"id": "7"}
    assert read_recording(path, topics=["/mode"]).messages == {"/mode": []}


def test_missing_empty_and_foreign_files_say_what_they_are(tmp_path):
    with pytest.raises(RecordingError, match="does not exist"):
        read_recording(tmp_path / "nope.mcap")
    with pytest.raises(RecordingError, match="is a directory"):
        read_recording(tmp_path)
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RecordingError, match=r"is empty \(0 bytes\): not an MCAP recording"):
        read_recording(tmp_path / "empty.mcap")
    (tmp_path / "old.bag").write_bytes(b"#ROSBAG V2.0\nE\x00\x00\x00")
    with pytest.raises(RecordingError, match=r"is not an MCAP file \(starts with b'#ROSBAG '\)"):
        read_recording(tmp_path / "old.bag")
    (tmp_path / "notes.txt").write_text("flight notes\n")
    with pytest.raises(RecordingError, match=r"is not an MCAP file \(starts with b'flight n'\)"):
        read_recording(tmp_path / "notes.txt")
    (tmp_path / "stub.mcap").write_bytes(b"\x89MCA")
    with pytest.raises(RecordingError, match="inside the MCAP magic"):
        read_recording(tmp_path / "stub.mcap")


def foreign(path: Path, topic: str, encoding: str, payloads: list[bytes]) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone-else")
        channel = w.register_channel(topic, encoding, w.register_schema("X", "jsonschema", b"{}"))
        for i, data in enumerate(payloads):
            w.add_message(channel, log_time=i, data=data, publish_time=i)
        w.finish()


def test_a_recording_without_a_required_topic(tmp_path):
    path = tmp_path / "rc_only.mcap"
    rec = Recorder(path).start()
    rec.log("/rc", {"t": 1.0, "pulse_us": 1500, "valid": True, "rtg": None, "source": "rc"})
    rec.close()
    with pytest.raises(RecordingError, match="has no /planner/step messages: recorded by something other than "
                                             "flightstack, or before planning began"):
        read_recording(path, require=["/planner/step"])
    other = tmp_path / "other.mcap"
    foreign(other, "/chatter", "cdr", [b"\x00\x01"])
    with pytest.raises(RecordingError, match=r"has no /planner/step messages.*its writer: 'someone-else'"):
        read_recording(other, require=["/planner/step"])
    assert read_recording(other).messages == {}  # a foreign encoding is skipped unless asked for
    with pytest.raises(RecordingError, match="/chatter is encoded as 'cdr', not JSON"):
        read_recording(other, topics=["/chatter"])


def test_a_bad_payload_names_its_topic_and_index(tmp_path):
    path = tmp_path / "bad.mcap"
    foreign(path, "/rc", "json", [b'{"t": 1.0}', b"{not json"])
    with pytest.raises(RecordingError, match="/rc message 1 is not valid JSON"):
        read_recording(path)
    foreign(path, "/rc", "json", [b"[1, 2]"])
    with pytest.raises(RecordingError, match="/rc message 0 is a JSON list, not an object"):
        read_recording(path)
    image = {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "c", "format": "png", "seq": 0}
    foreign(path, "/camera/depth", "json", [json.dumps({**image, "data": "iVBORw0KGgo="}).encode()])
    with pytest.raises(RecordingError, match="/camera/depth message 0: its image does not decode"):
        read_recording(path)
    foreign(path, "/camera/depth", "json", [json.dumps({**image, "format": "jpeg", "data": ""}).encode()])
    with pytest.raises(RecordingError, match="/camera/depth message 0 is not a base64 PNG"):
        read_recording(path)
