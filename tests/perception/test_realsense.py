"""The RealSense source against recordings synthesised with pyrealsense2's software_device and recorder."""

import sqlite3

import numpy as np
import pytest

rs = pytest.importorskip("pyrealsense2")

from perception.realsense import (  # noqa: E402
    CameraNotFoundError,
    CameraTimeoutError,
    ClockMapper,
    RawDepth,
    RealSenseConfig,
    RealSenseSource,
    RecordingError,
)
from perception.rs_synth import write_recording  # noqa: E402
from perception.types import CameraIntrinsics  # noqa: E402

W, H = 848, 480
NO_FILTERS = RealSenseConfig(threshold=False)


def _frames(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 65535, (H, W), dtype=np.uint16) for _ in range(n)]


def _read_all(src):
    out = []
    with src:
        while (f := src.read()) is not None:
            out.append(f)
    return out


def test_recording_plays_back_bit_exact(tmp_path):
    frames = _frames(40)
    write_recording(tmp_path / "rec.db3", frames)
    got = _read_all(RealSenseSource(NO_FILTERS, path=tmp_path / "rec.db3"))
    assert len(got) == len(frames)
    for k, (f, ref) in enumerate(zip(got, frames)):
        np.testing.assert_array_equal(f.depth, ref)
        assert f.frame_index == k + 1 and f.stamp_s == pytest.approx(5.0 + k / 30.0, abs=1e-6)
    assert got[0].intrinsics == CameraIntrinsics(W, H, 425.0, 426.0, 423.5, 239.25)
    assert got[0].depth_scale_m == pytest.approx(0.001) and got[0].source == "playback:rec.db3"


def test_filters_apply_to_playback(tmp_path):
    frames = _frames(3, seed=1)
    write_recording(tmp_path / "rec.db3", frames)
    got = _read_all(RealSenseSource(RealSenseConfig(threshold=True, threshold_min_m=0.5, threshold_max_m=10.0),
                                    path=tmp_path / "rec.db3"))
    ref = frames[0].astype(float) * 0.001
    keep = (ref >= 0.5) & (ref <= 10.0)
    assert 0.05 < keep.mean() < 0.5  # the filter has work to do
    np.testing.assert_array_equal(got[0].depth[keep], frames[0][keep])
    assert not got[0].depth[~keep].any()
    dec = _read_all(RealSenseSource(RealSenseConfig(threshold=False, decimation=True), path=tmp_path / "rec.db3"))
    assert dec[0].depth.shape == (H // 2, W // 2) and dec[0].intrinsics.width == W // 2


def test_dropped_frames_are_counted(tmp_path):
    write_recording(tmp_path / "gaps.db3", _frames(6, seed=2), numbers=[1, 2, 5, 6, 7, 10])
    src = RealSenseSource(NO_FILTERS, path=tmp_path / "gaps.db3")
    assert len(_read_all(src)) == 6 and src.dropped_frames == 4


def test_corrupt_recording_names_the_frame(tmp_path):
    path = tmp_path / "bad.db3"
    write_recording(path, _frames(30, seed=3))
    con = sqlite3.connect(path)
    ids = [r[0] for r in con.execute(
        "SELECT m.id FROM messages m JOIN topics t ON m.topic_id = t.id "
        "WHERE t.name LIKE '%image/data%' ORDER BY m.timestamp")]
    assert len(ids) == 30
    blob = con.execute("SELECT data FROM messages WHERE id = ?", (ids[12],)).fetchone()[0]
    con.execute("UPDATE messages SET data = ? WHERE id = ?", (blob[: len(blob) // 2], ids[12]))
    con.commit()
    con.close()
    src = RealSenseSource(NO_FILTERS, path=path)
    read = 0
    with pytest.raises(RecordingError, match="frame index 12"):
        with src:
            while src.read() is not None:
                read += 1
    assert read == 12


def test_unreadable_recordings_are_clear_errors(tmp_path):
    with pytest.raises(RecordingError, match="no such recording"):
        RealSenseSource(NO_FILTERS, path=tmp_path / "missing.db3").read()
    junk = tmp_path / "junk.db3"
    junk.write_bytes(b"not a database" * 100)
    with pytest.raises(RecordingError, match="cannot open"):
        RealSenseSource(NO_FILTERS, path=junk).read()


def test_no_camera_is_a_clear_error():
    if len(rs.context().query_devices()) > 0:
        pytest.skip("a RealSense camera is connected")
    with pytest.raises(CameraNotFoundError, match=r"No RealSense camera found.*USB 3"):
        RealSenseSource(RealSenseConfig()).read()


class FakeBackend:
    """Times out ``stalls`` times, then delivers frames; counts resets."""

    live = True
    name = "fake"

    def __init__(self, stalls):
        self.stalls = stalls
        self.resets = 0
        self.number = 0

    def start(self):
        pass

    def wait(self, timeout_ms, clock):
        if self.stalls > 0:
            self.stalls -= 1
            raise TimeoutError("frame didn't arrive")
        self.number += 1
        intr = CameraIntrinsics(8, 4, 4.0, 4.0, 3.5, 1.5)
        return RawDepth(np.full((4, 8), 1000, np.uint16), self.number, 1000.0 * self.number / 30, intr, 0.001,
                        clock())

    def reset(self):
        self.resets += 1

    def stop(self):
        pass


def test_timeouts_reconnect_a_bounded_number_of_times():
    cfg = RealSenseConfig(max_reconnects=3)
    recovering = FakeBackend(stalls=2)
    src = RealSenseSource(cfg, clock=lambda: 100.0, backend=recovering)
    assert src.read() is not None and recovering.resets == 2 and src.reconnects == 2 and src.timeouts == 2
    dead = FakeBackend(stalls=10**6)
    src = RealSenseSource(cfg, clock=lambda: 100.0, backend=dead)
    with pytest.raises(CameraTimeoutError, match=r"3 reconnects.*USB 3"):
        src.read()
    assert dead.resets == 3 and src.timeouts == 4


def test_clock_mapper_follows_the_least_delayed_frame():
    rng = np.random.default_rng(4)
    m = ClockMapper(window=50)
    offset = 1234.5  # stack clock = device clock + offset
    out = []
    for k in range(200):
        device = k / 30.0
        out.append(m.map(device, device + offset + 0.008 + rng.exponential(0.005)))  # 8 ms + jitter latency
    err = np.array(out[20:]) - (np.arange(20, 200) / 30.0 + offset)
    assert np.all(err >= 0.008) and np.all(err < 0.0095)
    # A device clock that jumps back (a reset) restarts the estimate instead of using stale offsets.
    assert m.map(0.0, 5000.0) == pytest.approx(5000.0)


def test_source_maps_live_stamps_with_the_injected_clock():
    now = [50.0]
    src = RealSenseSource(RealSenseConfig(), clock=lambda: now[0], backend=FakeBackend(stalls=0))
    a = src.read()
    now[0] += 1.0 / 30 + 0.002
    b = src.read()
    assert a.stamp_s == pytest.approx(50.0) and b.stamp_s - a.stamp_s == pytest.approx(1.0 / 30)
    src.close()
    src.close()  # idempotent
