"""The perception bench returns every figure issue 3 names (the CLI prints it as JSON)."""

import json

from perception.bench import bench_perception

FIGURES = ("backproject_o3d_ms", "backproject_numpy_ms", "frame_to_map_ms", "frame_to_map_full_res_ms",
           "o3d_voxelgrid_ms", "local_window_ms", "distance_query_ms", "sim_camera_ms")


def test_bench_reports_every_figure():
    out = bench_perception(frames=1)  # raised to the minimum of 50 frames
    json.dumps(out)
    assert out["frames"] == 50 and out["source"] == "analytic" and out["points_per_frame"] > 10000
    for key in FIGURES:
        assert key in out
        assert key == "sim_camera_ms" or out[key] > 0.0
    assert out["sim_camera_ms"] is None  # only with a renderer passed in (sim.camera.bench_renderer)
