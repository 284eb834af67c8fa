"""The rerun view: what each ``log_*`` writes, read back from the .rrd file with rerun's own reader."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest

from viz import rerun_view
from viz.rerun_view import MAX_CLOUD, PATH_EVERY_S, TIMELINE, RerunView

rr_chunk = pytest.importorskip("rerun.chunk", reason="reading an .rrd back needs rerun-sdk >= 0.46 (rerun.chunk)")


@pytest.fixture(autouse=True)
def _no_analytics(monkeypatch):
    monkeypatch.setenv("RERUN_ANALYTICS", "0")


def entities(path) -> set[str]:
    return set(rr_chunk.RrdReader(path).store().schema().entity_paths())


def logged(path) -> set[str]:
    """Entities with data on the flight timeline (each drawn one also has a static style, logged at the start)."""
    return {c.entity_path for c in rr_chunk.RrdReader(path).stream() if TIMELINE in c.timeline_names}


def timelines(path) -> set[str]:
    return {c.name for c in rr_chunk.RrdReader(path).store().schema().index_columns()}


def column(path, entity: str, component: str) -> list[tuple[float, object]]:
    """Every logged row of ``entity``'s ``component`` (e.g. ``Points3D:positions``) as (flight_time_s, value)."""
    rows = []
    for chunk in rr_chunk.RrdReader(path).stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        times = batch.column(TIMELINE).to_pylist() if TIMELINE in batch.schema.names else [None] * batch.num_rows
        rows += [(t.total_seconds() if isinstance(t, timedelta) else t, v)
                 for t, v in zip(times, batch.column(component).to_pylist()) if v is not None]
    return sorted(rows, key=lambda r: (r[0] is not None, r[0]))


def log_everything(view: RerunView, rng: np.random.Generator) -> None:
    view.log_cloud(0.5, rng.uniform(-5, 5, (30_000, 3)))
    view.log_map(0.5, rng.uniform(-5, 5, (200, 3)), res_m=0.2)
    view.log_plan(0.5, np.linspace([0.0, 0.0, -1.5], [3.0, 0.0, -1.5], 20))
    for k in range(11):
        view.log_pose(0.1 * k, np.array([0.2 * k, 0.0, -1.5]))
    view.log_setpoint(0.6, np.array([1.0, 0.0, -1.5]), np.array([3.0, 4.0, 0.0]))
    view.log_rtg(0.5, 0.8)
    view.log_mode(0.0, "IDLE", "OFFBOARD", "mission received")
    view.log_gate(0.7, "clearance 0.2 m < 0.35 m")
    view.log_gate(0.8, None)  # a pass is not an event


def test_a_view_logs_every_kind_on_the_flight_time_timeline(tmp_path):
    path = tmp_path / "flight.rrd"
    with RerunView(path) as view:
        log_everything(view, np.random.default_rng(0))
    assert path.stat().st_size > 0
    assert {"/world", "/world/cloud", "/world/map", "/world/plan", "/world/path", "/world/vehicle", "/world/setpoint",
            "/setpoint/speed_m_s", "/planner/rtg", "/events/mode", "/events/gate", "/state/mode"} <= entities(path)
    assert TIMELINE in timelines(path)
    assert logged(path) == entities(path) - {"/world"}
    [(t, cloud)] = column(path, "/world/cloud", "Points3D:positions")
    assert t == pytest.approx(0.5) and len(cloud) == MAX_CLOUD
    [(_, halves)] = column(path, "/world/map", "Boxes3D:half_sizes")
    assert np.allclose(halves, 0.1)
    assert column(path, "/setpoint/speed_m_s", "Scalars:scalars") == [(pytest.approx(0.6), [pytest.approx(5.0)])]
    assert column(path, "/planner/rtg", "Scalars:scalars") == [(pytest.approx(0.5), [pytest.approx(0.8)])]
    [(_, text)] = column(path, "/events/mode", "TextLog:text")
    assert text == ["IDLE -> OFFBOARD: mission received"]
    assert len(column(path, "/events/gate", "TextLog:text")) == 1
    [(_, vehicle)] = column(path, "/world/vehicle", "Points3D:positions")[-1:]
    assert np.allclose(vehicle, [[2.0, 0.0, -1.5]])


def test_the_path_holds_every_pose_and_is_relogged_at_most_every_0_2_s(tmp_path):
    path = tmp_path / "path.rrd"
    with RerunView(path) as view:
        for k in range(100):  # 1 s at 100 Hz, 0.1 m a step
            view.log_pose(0.01 * k, np.array([0.1 * k, 0.0, -1.5]))
    strips = column(path, "/world/path", "LineStrips3D:strips")
    times = np.array([t for t, _ in strips])
    assert np.all(np.diff(times[:-1]) >= PATH_EVERY_S - 1e-9)  # the last one is close() logging the rest
    assert len(strips) <= 1.0 / PATH_EVERY_S + 2
    last = np.array(strips[-1][1][0])
    assert times[-1] == pytest.approx(0.99) and len(last) == 100 and np.allclose(last[-1], [9.9, 0.0, -1.5])


def test_a_long_path_is_thinned_to_a_bounded_strip_that_ends_at_the_newest_pose(tmp_path, monkeypatch):
    monkeypatch.setattr(rerun_view, "MAX_PATH", 8)
    path = tmp_path / "long.rrd"
    with RerunView(path) as view:
        for k in range(300):
            view.log_pose(0.5 * k, np.array([float(k), 0.0, -1.5]))  # every pose kept, every pose re-logged
    strips = [np.array(s[0]) for _, s in column(path, "/world/path", "LineStrips3D:strips")]
    assert max(len(s) for s in strips) <= 8
    assert np.allclose(strips[-1][-1], [299.0, 0.0, -1.5])
    assert np.all(np.diff(strips[-1][:, 0]) > 0)  # still in flight order


def test_close_is_idempotent_and_nothing_is_logged_after_it(tmp_path):
    path = tmp_path / "closed.rrd"
    view = RerunView(path)
    view.log_rtg(0.0, 1.0)
    view.close()
    size = path.stat().st_size
    view.close()
    assert view.closed
    log_everything(view, np.random.default_rng(1))
    view.close()
    assert path.stat().st_size == size
    assert logged(path) == {"/planner/rtg"}
    assert column(path, "/planner/rtg", "Scalars:scalars") == [(0.0, [1.0])]


def test_nan_rows_are_dropped_and_empty_arrays_log_nothing(tmp_path):
    path = tmp_path / "nan.rrd"
    with RerunView(path) as view:
        view.log_cloud(0.0, np.full((50, 3), np.nan))
        view.log_cloud(0.1, np.zeros((0, 3)))
        view.log_map(0.1, np.array([[0.05, 0.05, -0.05], [np.nan, 0.0, 0.0], [0.15, 0.05, -0.05]]))
        view.log_plan(0.1, np.array([]))
        view.log_pose(0.1, np.array([np.nan, 0.0, 0.0]))
        view.log_setpoint(0.1, np.array([np.inf, 0.0, 0.0]), np.array([np.nan, 0.0, 0.0]))
        view.log_rtg(0.1, float("nan"))
    assert logged(path).isdisjoint({"/world/cloud", "/world/plan", "/world/vehicle", "/world/path", "/world/setpoint",
                             "/setpoint/speed_m_s", "/planner/rtg"})
    [(_, centres)] = column(path, "/world/map", "Boxes3D:centers")
    assert np.allclose(centres, [[0.05, 0.05, -0.05], [0.15, 0.05, -0.05]])


def test_a_bad_shape_names_the_argument(tmp_path):
    with RerunView(tmp_path / "bad.rrd") as view, pytest.raises(ValueError, match="points_ned_m must be"):
        view.log_cloud(0.0, np.zeros((4, 2)))


def test_two_views_in_one_process_write_two_files(tmp_path):
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    with RerunView(a) as va, RerunView(b, app_id="other") as vb:
        va.log_rtg(0.0, 0.3)
        vb.log_mode(0.0, "IDLE", "HOLD", "")
        va.log_cloud(0.1, np.ones((5, 3)))
    assert logged(a) == {"/planner/rtg", "/world/cloud"}
    assert logged(b) == {"/events/mode", "/state/mode"}
    [ra], [rb] = rr_chunk.RrdReader(a).recordings(), rr_chunk.RrdReader(b).recordings()
    assert (ra.application_id, rb.application_id) == ("flightstack", "other")
    assert ra.recording_id != rb.recording_id
    assert column(b, "/events/mode", "TextLog:text") == [(0.0, ["IDLE -> HOLD"])]
