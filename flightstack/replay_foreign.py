"""``flightstack replay cam.bag --pose fixed|poses.csv|flight.mcap``: a RealSense recording (.bag, or .db3 from
pyrealsense2 >= 2.58) through the onboard perception (``config/perception.yaml``: filters, point cloud) into the
rolling voxel map, with the camera's poses from a bench (``fixed``), a CSV file, or a flightstack recording's
vehicle state. It writes the map the recording builds (``map.png``: a top view and a side view) and
``replay.json``.

Poses are matched to frames on one time axis that starts at zero at the first frame (RealSense) and at the first
pose (CSV, MCAP): a CSV's ``t_s`` is seconds after the first frame.

CSV columns (a header row, then one pose per row, ``t_s`` increasing): ``t_s,north_m,east_m,down_m,yaw_rad`` —
the vehicle (body) position in local NED and its heading; the camera sits on the body as ``config/perception.yaml``'s
``mount`` says.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.stages import MapStage, level_pose
from flightstack.usage import UsageError, check_out_file
from perception.types import Pose

CSV_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "yaw_rad")
FIXED_DOWN_M = -1.0
"""A bench recording's camera: 1 m above the origin, facing north."""


def load_poses(spec: str) -> np.ndarray | None:
    """(n, 5) rows of t_s, north, east, down, yaw (t from 0), or None for ``fixed``."""
    if spec == "fixed":
        return None
    p = Path(spec)
    if not p.is_file():
        raise UsageError(f"--pose {spec}: no such file (give fixed, a CSV of poses or a flightstack .mcap)")
    if p.suffix == ".csv":
        return _csv_poses(p)
    if p.suffix == ".mcap":
        from recorder.reader import RecordingError, read_recording

        try:
            rec = read_recording(p, topics=("/vehicle/state",), require=("/vehicle/state",))
        except RecordingError as exc:
            raise UsageError(f"--pose: {exc}") from None
        rows = [(m["t"], *m["pos_ned_m"], m["yaw_rad"]) for m in rec.messages["/vehicle/state"]]
        arr = np.asarray([r for r in rows if all(v is not None for v in r)], float)
        if len(arr) == 0:
            raise UsageError(f"--pose {spec}: its /vehicle/state has no position with a heading")
        arr[:, 0] -= arr[0, 0]
        return arr
    raise UsageError(f"--pose {spec}: give fixed, a .csv or a .mcap")


def _csv_poses(p: Path) -> np.ndarray:
    with p.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(h.strip() for h in header) != CSV_COLUMNS:
            raise UsageError(f"--pose {p}: the first row must be the header {','.join(CSV_COLUMNS)} "
                             f"(got {','.join(header) if header else 'an empty file'})")
        rows = []
        for i, row in enumerate(reader, start=2):
            try:
                vals = [float(v) for v in row]
            except ValueError:
                raise UsageError(f"--pose {p}: line {i}: not five numbers: {','.join(row)}") from None
            if len(vals) != 5 or not all(math.isfinite(v) for v in vals):
                raise UsageError(f"--pose {p}: line {i}: want five finite numbers ({','.join(CSV_COLUMNS)})")
            rows.append(vals)
    arr = np.asarray(rows, float)
    if len(arr) == 0:
        raise UsageError(f"--pose {p}: no poses after the header")
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise UsageError(f"--pose {p}: t_s must increase from row to row")
    return arr


def pose_at(poses: np.ndarray | None, t_s: float, stamp_s: float) -> Pose | None:
    """The pose at ``t_s`` on the common axis (linear between rows; None outside the poses' span)."""
    if poses is None:
        return level_pose(stamp_s, np.array([0.0, 0.0, FIXED_DOWN_M]), 0.0)
    if t_s < poses[0, 0] - 1e-9 or t_s > poses[-1, 0] + 1e-9:
        return None
    pos = np.array([np.interp(t_s, poses[:, 0], poses[:, k]) for k in (1, 2, 3)])
    yaw = float(np.interp(t_s, poses[:, 0], np.unwrap(poses[:, 4])))
    return level_pose(stamp_s, pos, yaw)


def replay_foreign(path: Path, pose_spec: str, view: Any = None) -> tuple[dict[str, Any], MapStage, Pose | None]:
    from flightstack.onboard_config import load_onboard_config, load_onboard_perception, repo_path
    from perception.pointcloud import DepthToCloud
    from perception.realsense import RealSenseSource, RecordingError

    poses = load_poses(pose_spec)
    cfg = load_onboard_config()
    perc = load_onboard_perception(repo_path(cfg.camera.perception_config))
    obs = cfg.observation
    vmap = dataclasses.replace(perc.voxel_map, shape=tuple(obs.shape), res_m=obs.res_m)
    stage = MapStage(DepthToCloud(perc.pointcloud, perc.mount), vmap, tuple(obs.shape), obs.res_m,
                     cfg.camera.swept_radius_m)
    frames = unplaced = 0
    first: float | None = None
    last_stamp = math.nan
    last_pose = None
    try:
        with RealSenseSource(perc.realsense, path=path) as src:
            while (frame := src.read()) is not None:
                frames += 1
                first = frame.stamp_s if first is None else first
                last_stamp = frame.stamp_s
                pose = pose_at(poses, frame.stamp_s - first, frame.stamp_s)
                if pose is None:
                    unplaced += 1
                    continue
                cloud = stage.to_cloud(frame, pose)
                stage.fuse(cloud, pose)
                last_pose = pose
                if view is not None:
                    view.cloud(frame.stamp_s - first, cloud.points_ned_m)
                    view.pose(frame.stamp_s - first, pose.pos_ned_m)
    except RecordingError as exc:
        raise UsageError(f"{path}: {exc}") from None
    except RuntimeError as exc:  # librealsense's own errors: not a recording it can open
        raise UsageError(f"{path}: librealsense cannot play it: {exc}") from None
    if frames == 0:
        raise UsageError(f"{path}: no depth frame in the recording")
    occupied = int(np.count_nonzero(stage.map.window(last_pose.pos_ned_m, stage.shape, stage.res_m)[0])) \
        if last_pose is not None else 0
    summary = {"recording": str(path), "pose": pose_spec, "frames": frames, "fused": stage.frames,
               "without_pose": unplaced, "occupied_voxels": occupied,
               "span_s": round(last_stamp - first, 3)}
    return summary, stage, last_pose


def draw_map(stage: MapStage, pose: Pose | None, out: Path, title: str) -> None:
    """Top view (north up) and side view of the occupied voxels about the last pose."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    centre = pose.pos_ned_m if pose is not None else np.zeros(3)
    occ, origin = stage.map.window(centre, stage.shape, stage.res_m)
    res = stage.res_m
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1, 1]})
    nx, ny, nz = occ.shape
    top.imshow(occ.any(axis=2), origin="lower", cmap="Greys", extent=(origin[1], origin[1] + ny * res,
                                                                        origin[0], origin[0] + nx * res))
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_title("occupied, top view")
    side.imshow(occ.any(axis=1).T, origin="upper", cmap="Greys", aspect="auto",
                extent=(origin[0], origin[0] + nx * res, -(origin[2] + nz * res), -origin[2]))
    side.set_xlabel("north (m)")
    side.set_ylabel("up (m)")
    side.set_title("occupied, side view")
    if pose is not None:
        top.plot(pose.pos_ned_m[1], pose.pos_ned_m[0], "r^", label="camera")
        side.plot(pose.pos_ned_m[0], -pose.pos_ned_m[2], "r>")
        top.legend(loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def cmd_replay_foreign(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if args.pose is None:
        raise UsageError(f"{path.name}: a RealSense recording has no poses; add --pose fixed (a bench recording), "
                         "--pose poses.csv or --pose flight.mcap")
    if "compare" in getattr(args, "argv", []):
        raise UsageError("--mode compare: a RealSense recording holds no plans to compare; it builds the map")
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    out = Path(args.out)
    view = None
    if args.rerun is not None:
        from viz.rerun_sink import RerunSink

        view = RerunSink(check_out_file(args.rerun, ".rrd", "--rerun"))
    try:
        summary, stage, pose = replay_foreign(path, args.pose, view)
        if view is not None and pose is not None:
            occ, origin = stage.map.window(pose.pos_ned_m, stage.shape, stage.res_m)
            view.map_window(0.0, occ, origin, stage.res_m)
    finally:
        if view is not None:
            view.close()
    out.mkdir(parents=True, exist_ok=True)
    draw_map(stage, pose, out / "map.png", f"{path.name}, pose {args.pose}: {summary['fused']} frames fused")
    summary["files"] = {"map": str(out / "map.png"), "summary": str(out / "replay.json")}
    (out / "replay.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0
