"""RealSense recordings without a camera: depth frames written through pyrealsense2's software_device and recorder
(.db3: pyrealsense2 >= 2.58 records no .bag), as a D455 would record them. For tests and for trying
``flightstack replay FILE.bag --pose fixed`` on a desk."""

from __future__ import annotations

from pathlib import Path

import numpy as np

W, H = 848, 480


def write_recording(path: str | Path, frames: list[np.ndarray], numbers: list[int] | None = None, fps: int = 30,
                    fx: float = 425.0) -> None:
    """Record z16 frames (H x W uint16, W x H = 848 x 480) through a software device: what a D455 recording
    holds, without a camera. ``numbers``: the frame counters (default 1, 2, ...)."""
    import pyrealsense2 as rs

    dev = rs.software_device()
    sensor = dev.add_sensor("Depth")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = W, H, fx, fx + 1.0, 423.5, 239.25
    intr.model, intr.coeffs = rs.distortion.brown_conrady, [0.0] * 5
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = (
        rs.stream.depth, 0, 0, W, H, fps, 2, rs.format.z16)
    vs.intrinsics = intr
    profile = sensor.add_video_stream(vs).as_video_stream_profile()
    sensor.add_read_only_option(rs.option.depth_units, 0.001)
    recorder = rs.recorder(str(path), dev)
    sink = rs.frame_queue(len(frames) + 1)
    sensor.open(profile)
    sensor.start(sink)
    numbers = numbers or list(range(1, len(frames) + 1))
    for depth, number in zip(frames, numbers):
        f = rs.software_video_frame()
        f.pixels, f.bpp, f.stride = depth, 2, 2 * W
        f.timestamp = 5000.0 + 1000.0 * (number - 1) / fps
        f.domain, f.frame_number = rs.timestamp_domain.hardware_clock, number
        f.profile = profile
        sensor.on_video_frame(f)
    sensor.stop()
    sensor.close()
    del recorder  # flushes and closes the file
