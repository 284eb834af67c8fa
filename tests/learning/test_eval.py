"""`flightstack eval` end to end on a small run; every figure is recomputed from the episode files."""

import json

import numpy as np
import pytest

from flightstack.cli import main
from sim import metrics
from sim.world import World, WorldSpec
from sim.worlds import make_world


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "e"
    code = main(["eval", "--planners", "ego,medial", "--suite", "both", "--episodes", "1", "--seed", "1000",
                 "--out", str(out), "--workers", "2", "--no-progress"])
    assert code == 0
    return out, json.loads((out / "results.json").read_text())


def test_writes_results_table_episodes_and_plots(run):
    out, res = run
    assert {(e["planner"], e["suite"]) for e in res["episodes"]} == {
        ("ego", "grid"), ("medial", "grid"), ("ego", "random"), ("medial", "random")}
    table = (out / "table.md").read_text()
    assert "DTW" in table and "Obs Count" in table and "Medial-based" in table and "EGO-style" in table
    for suite in ("grid", "random"):
        assert (out / "plots" / f"{suite}-1000.png").stat().st_size > 10_000
    assert set(res["summary"]) == {"ego", "medial"}
    for key in ("planner", "suite", "seed", "success", "collided", "flight_dist_m", "avg_vel_m_s", "flight_time_s",
                "dtw_error_m", "obs_count", "min_clearance_m", "plan_ms_mean", "realtime_factor"):
        assert all(key in e for e in res["episodes"]), key


def test_figures_recompute_from_episode_files(run):
    out, res = run
    for e in res["episodes"]:
        doc = json.loads((out / e["episode_file"]).read_text())
        world = World(WorldSpec.from_json(doc["world"]))
        assert doc["world"] == make_world(e["suite"], e["seed"]).to_json()
        t, pos = np.array(doc["t"]), np.array(doc["pos"])
        assert np.all(np.diff(t) <= 0.1 + 1e-9)  # sampled at >= 10 Hz
        assert e["flight_time_s"] == pytest.approx(metrics.flight_time(t), abs=1e-3)
        assert e["flight_dist_m"] == pytest.approx(metrics.flight_distance(pos), abs=1e-3)
        assert e["obs_count"] == metrics.obstacle_count(world, pos)
        assert e["min_clearance_m"] == pytest.approx(metrics.min_clearance(world, pos), abs=1e-3)
        assert e["near_time_frac"] == pytest.approx(metrics.near_time_frac(world, t, pos), abs=1e-4)
        assert e["mean_clearance_m"] == pytest.approx(metrics.mean_clearance(world, pos), abs=1e-3)
        assert e["mean_clearance_time_m"] == pytest.approx(float(world.distance(pos).mean()), abs=1e-3)
        assert doc["events"][-1]["kind"] == e["outcome"]


def test_dtw_is_zero_for_medial_and_positive_for_others_on_grid(run):
    _, res = run
    grid = {e["planner"]: e for e in res["episodes"] if e["suite"] == "grid"}
    assert grid["medial"]["dtw_error_m"] == 0.0
    assert grid["ego"]["dtw_error_m"] > 0.0
    assert all(e["dtw_error_m"] is None for e in res["episodes"] if e["suite"] == "random")


def test_summary_means_match_the_episodes(run):
    _, res = run
    for e in res["episodes"]:
        s = res["summary"][e["planner"]][e["suite"]]
        assert s["episodes"] == 1
        assert s["near_time_frac_all"] == pytest.approx(e["near_time_frac"])
        if e["success"]:
            assert s["flight_time_s"] == pytest.approx(e["flight_time_s"])


def test_straight_speeds_fly_one_baseline_row_per_speed(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["eval", "--planners", "straight", "--straight-speeds", "0.6,1.2", "--suite", "grid", "--episodes",
                 "1", "--seed", "1000", "--sensing", "oracle", "--out", str(out), "--workers", "2",
                 "--no-progress"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert set(res["summary"]) == {"straight@0.6", "straight@1.2"}  # medial flew only as the DTW reference
    rows = {e["label"]: e for e in res["episodes"] if e["planner"] == "straight"}
    assert rows["straight@0.6"]["speed_m_s"] == 0.6 and rows["straight@1.2"]["speed_m_s"] == 1.2
    top = {lab: np.linalg.norm(np.array(json.loads((out / e["episode_file"]).read_text())["vel"])[:, :2], axis=1).max()
           for lab, e in rows.items()}
    assert rows["straight@1.2"]["episode_file"].endswith("straight-speed1.2.json")
    assert top["straight@0.6"] == pytest.approx(0.6, abs=0.05) and top["straight@1.2"] == pytest.approx(1.2, abs=0.1)
    table = (out / "table.md").read_text()
    assert table.index("Straight (0.6 m/s)") < table.index("Straight (1.2 m/s)")
    capsys.readouterr()
    assert main(["eval", "--planners", "ego", "--straight-speeds", "0.6", "--out", str(tmp_path / "x")]) == 2
    assert "add straight to --planners" in capsys.readouterr().err
    assert main(["eval", "--planners", "straight", "--straight-speeds", "0.6,9", "--out", str(tmp_path / "x")]) == 2
    assert "9 m/s is outside" in capsys.readouterr().err


def test_resume_reads_back_the_episodes_flown_with_the_same_settings_and_flies_the_rest(tmp_path, monkeypatch):
    import learning.evaluation as evaluation

    out = tmp_path / "r"
    base = ["eval", "--planners", "straight", "--suite", "grid", "--episodes", "1", "--seed", "1000", "--sensing",
            "oracle", "--out", str(out), "--workers", "1", "--no-progress"]
    assert main([*base, "--straight-speeds", "0.6,1.2"]) == 0
    first = json.loads((out / "results.json").read_text())
    flown = []
    real = evaluation.run_job
    monkeypatch.setattr(evaluation, "run_job", lambda job: flown.append(job.label) or real(job))
    assert main([*base, "--straight-speeds", "0.6,1.2", "--resume"]) == 0
    assert flown == []  # all three (two rows and medial, the DTW reference) read back
    again = json.loads((out / "results.json").read_text())
    assert again["summary"] == first["summary"] and again["episodes"] == first["episodes"]
    assert main([*base, "--straight-speeds", "0.6,1.0", "--resume"]) == 0
    assert flown == ["straight@1"]  # a new row flies; the others are read back
    other = tmp_path / "sim.yaml"
    other.write_text("episode:\n  time_limit_s: 200.0\n")
    assert main([*base, "--straight-speeds", "0.6", "--resume", "--sim-config", str(other)]) == 0
    assert sorted(flown[1:]) == ["medial", "straight@0.6"]  # other sim settings: flown again
