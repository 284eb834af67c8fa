"""`flightstack probe`: what the map latent says about the obstacles (D71). The targets are read off the map
correctly, the ridge scores what is linear in its features and not what is not, and the command reports every
feature set."""

import json

import numpy as np

from flightstack.cli import main
from learning.probe import N_RAYS, mlp_r2, obstacle_targets, pooled, ridge_r2


def test_the_targets_are_the_free_distance_along_each_ray_and_the_clearance():
    occ = np.zeros((1, 100, 100), bool)
    occ[0, 60:62, 45:56] = True  # a wall 1.0-1.2 m ahead (+x) of the window centre, 1.1 m wide
    y = obstacle_targets(occ, 0.1, reach_m=4.5, clear_cap_m=2.0)[0]
    assert y.shape == (N_RAYS + 1,)
    assert 0.95 <= y[0] <= 1.05  # straight ahead: the wall
    assert y[N_RAYS // 2] == 4.5 and y[N_RAYS // 4] == 4.5  # behind and to the side: nothing within reach
    assert 1.0 <= y[N_RAYS] <= 1.06  # clearance: the nearest occupied cell centre
    assert obstacle_targets(np.zeros((1, 100, 100), bool), 0.1, 4.5, 2.0)[0, N_RAYS] == 2.0


def test_pooling_counts_the_occupied_share_of_each_block():
    occ = np.zeros((1, 20, 20), bool)
    occ[0, :5, :5] = True
    p = pooled(occ, 10)
    assert p.shape == (1, 4) and p[0, 0] == 0.25 and p[0, 1:].sum() == 0
    assert pooled(np.zeros((2, 25, 25), bool), 10).shape == (2, 4)  # the remainder is left out


def test_the_ridge_scores_a_linear_target_high_and_noise_near_zero():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 20))
    w = rng.normal(size=(20, 2))
    y = x @ w + 0.05 * rng.normal(size=(2000, 2))
    r2, _ = ridge_r2(x[:1500], y[:1500], x[1500:], y[1500:])
    assert (r2 > 0.99).all()
    noise = rng.normal(size=(2000, 3))
    r2, lam = ridge_r2(x[:1500], noise[:1500], x[1500:], noise[1500:])
    assert (r2 < 0.05).all() and lam > 0


def test_the_command_reports_each_feature_set(model, tmp_path, capsys):
    _, data, out = model
    report_file = tmp_path / "probe.json"
    capsys.readouterr()
    assert main(["probe", "--model", str(out), "--data", str(data), "--steps", "200",
                 "--out", str(report_file)]) == 0
    report = json.loads(report_file.read_text())
    assert json.loads(capsys.readouterr().out) == report
    assert set(report["rows"]) == {"latent (the model's encoder)", "latent (an untrained encoder)",
                                   "map pooled 1 m", "map pooled 0.5 m"}
    assert report["rows"]["latent (the model's encoder)"]["features"] == 16  # the tiny model's latent
    assert report["steps_fit"] > 0 and report["steps_test"] > 0
    assert report["command"].startswith("flightstack probe --model")
    for row in report["rows"].values():
        assert all(np.isfinite(row[k]) for k in ("r2_rays", "r2_clearance", "mlp_r2_rays", "mlp_r2_clearance"))
    assert main(["probe", "--model", str(tmp_path), "--data", str(data)]) == 2
    assert "no torch_weights.pt" in capsys.readouterr().err


def test_the_mlp_reads_what_is_there_but_not_linear():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3000, 8))
    y = np.abs(x[:, :1]) + 0.02 * rng.normal(size=(3000, 1))  # no linear part at all
    lin, _ = ridge_r2(x[:2400], y[:2400], x[2400:], y[2400:])
    mlp = mlp_r2(x[:2400], y[:2400], x[2400:], y[2400:], steps=1500)
    assert lin[0] < 0.05 and mlp[0] > 0.8
    noise = rng.normal(size=(3000, 1))
    assert mlp_r2(x[:2400], noise[:2400], x[2400:], noise[2400:], steps=300)[0] < 0.1
