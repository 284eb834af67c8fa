"""The learned planner end to end, tiny: collect → train a few steps → export → parity → fly → bad inputs."""

import json
import logging
import shutil

import numpy as np
import pytest

from flightstack.cli import main
from learning.dataset import decode, load_manifest, trajectory_files
from planner.dt.card import CardError, load_card


def test_collect_writes_records_and_a_manifest(model):
    _, data, _ = model
    manifest = load_manifest(data)
    assert manifest["trajectories"] == 4
    assert {f["suite"] for f in manifest["files"]} == {"grid", "random"}  # a new world every 2 trajectories
    assert set(manifest["per_expert"]) == {"ego", "medial"}
    assert len(manifest["digest"]) == 64
    rec = decode(trajectory_files(data)[0])
    assert rec.o_map(tuple(rec.meta["obs_shape"])).shape == (rec.steps, 100, 100, 10)
    assert rec.action.shape == (rec.steps, 9) and np.all(np.isfinite(rec.action))
    detour_steps = 0
    for f in trajectory_files(data):
        r = decode(f)
        assert r.perturbed.shape == (r.steps,) and r.meta["perturbed_steps"] == int(r.perturbed.sum())
        detour_steps += int(r.perturbed.sum())
    assert sum(p["detour_steps"] for p in manifest["per_expert"].values()) == detour_steps
    assert rec.done[-1] and not rec.done[:-1].any()
    assert manifest["bytes_per_step"] < 12_500  # bit-packed and compressed


def test_collect_resumes_and_refuses_other_settings(model, capsys):
    root, data, _ = model
    before = {f.name: f.stat().st_mtime_ns for f in trajectory_files(data)}
    assert main(["collect", "--suite", "grid,random", "--trajectories", "4", "--out", str(data), "--sensing",
                 "oracle", "--config", str(root / "collect.yaml"), "--no-progress"]) == 0
    assert {f.name: f.stat().st_mtime_ns for f in trajectory_files(data)} == before  # nothing re-flown
    capsys.readouterr()
    code = main(["collect", "--suite", "grid", "--trajectories", "4", "--out", str(data), "--sensing", "oracle",
                 "--config", str(root / "collect.yaml"), "--no-progress"])
    assert code == 2 and "other settings" in capsys.readouterr().err


def test_train_exports_onnx_card_curves_with_parity(model):
    _, _, out = model
    card = load_card(out)
    for key in ("obs_shape", "context_len", "action_norm", "rtg_scale", "n_step", "horizon_s", "rtg_range",
                "rtg_knob", "data_digest", "onnx_sha256"):
        assert key in card.data
    assert "rtg_default" not in card.data  # the knob's default replaces it
    assert card["context_actions"] is False and card["reward_timing"] == "next"  # what the runtime is told
    assert card["context_len"] == 4 and card["obs_shape"] == [100, 100, 10]
    for kind in ("random", "dataset"):
        assert card["parity"][kind]["encoder_max_abs_err"] <= 1e-4
        assert card["parity"][kind]["dt_max_abs_err"] <= 1e-4
    assert (out / "loss_autoencoder.png").exists() and (out / "loss_dt.png").exists()
    _assert_valid_knob(card)


def _assert_valid_knob(card):
    """The card's RTG knob: a safe end below the efficient one, the default within the trained range, each end
    what the rule in learning.export.rtg_knob gives (rounded to 0.1, or the fallback about the default)."""
    lo, hi = card.rtg_range
    knob = card.rtg_knob
    assert knob.safe < knob.efficient
    assert lo <= knob.default <= hi
    assert lo - 0.05 <= knob.safe and knob.efficient <= hi + 0.05


def test_dt_flies_an_episode_through_eval(model):
    root, _, out = model
    res = root / "eval"
    code = main(["eval", "--planners", "dt", "--model", str(out), "--rtg", "0.5,3", "--suite", "grid",
                 "--episodes", "1", "--seed", "900000", "--out", str(res), "--workers", "1", "--no-progress",
                 "--sim-config", str(_short_sim(root))])
    assert code == 0
    results = json.loads((res / "results.json").read_text())
    dt = [e for e in results["episodes"] if e["planner"] == "dt"]
    assert sorted(e["rtg"] for e in dt) == [0.5, 3.0]
    assert all(e["n_plans"] > 5 for e in dt)


def _short_sim(root):
    path = root / "short.yaml"
    path.write_text("episode: {time_limit_s: 8.0}\n")
    return path


def test_card_that_does_not_match_its_files_fails_at_load(model, tmp_path):
    _, _, out = model
    bad = tmp_path / "m"
    shutil.copytree(out, bad, ignore=shutil.ignore_patterns("checkpoints"))
    (bad / "dt.onnx").write_bytes((bad / "dt.onnx").read_bytes() + b"\0")
    with pytest.raises(CardError, match="does not match the card"):
        load_card(bad)
    shutil.copy(out / "dt.onnx", bad / "dt.onnx")
    card = json.loads((bad / "card.json").read_text())
    card["context_len"] = 7
    (bad / "card.json").write_text(json.dumps(card))
    with pytest.raises(CardError, match="declares inputs"):
        load_card(bad)
    (bad / "encoder.onnx").unlink()
    with pytest.raises(CardError, match=r"encoder file encoder\.onnx is missing"):
        load_card(bad)


def test_rtg_outside_range_is_clamped_with_one_warning(model, caplog):
    from planner.dt.policy import DTPlanner

    _, _, out = model
    p = DTPlanner(out)
    lo, hi = p.card.rtg_range
    with caplog.at_level(logging.WARNING, logger="planner.dt.policy"):
        assert p.set_rtg(hi + 100.0) == hi
        assert p.set_rtg(hi + 100.0) == hi
        assert p.set_rtg(lo - 5.0) == lo
    assert len([r for r in caplog.records if "outside" in r.message]) == 2  # one per new out-of-range request


def test_bench_planner_reports_onnxruntime_and_torch_step_times(model, capsys):
    _, _, out = model
    assert main(["bench", "planner", "--model", str(out), "--steps", "10"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["dt_step_ms"] > 0 and figures["dt_step_torch_ms"] > 0
    assert 0 < figures["encoder_ms"] < figures["dt_step_ms"]  # the networks: the encoder, then the DT
    assert figures["plan_step_ms"] > figures["encoder_ms"]  # the whole step runs the encoder and more
    assert figures["withheld_step_ms"] > 0
    assert figures["steps"] == 10


def test_bench_planner_without_a_model_is_one_line(tmp_path, capsys):
    assert main(["bench", "planner", "--model", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no model card" in err[0]


def test_collect_over_a_local_ray_instance_matches_local_workers(model, tmp_path):
    pytest.importorskip("ray")
    root, data, _ = model
    out = tmp_path / "ray"
    assert main(["collect", "--suite", "grid,random", "--trajectories", "2", "--out", str(out), "--sensing",
                 "oracle", "--config", str(root / "collect.yaml"), "--ray", "local", "--no-progress"]) == 0
    local = {f.name: decode(f) for f in trajectory_files(data)}
    for f in trajectory_files(out):  # the same trajectory, flown by a Ray worker, is the same data
        a, b = decode(f), local[f.name]
        np.testing.assert_array_equal(a.o_map_bits, b.o_map_bits)
        np.testing.assert_array_equal(a.action, b.action)


def test_records_without_detours_recorded_load_with_every_step_labelled(model, tmp_path):
    import dataclasses

    from learning.dataset import build_manifest, encode
    from learning.train_data import load_steps

    _, data, _ = model
    old = tmp_path / "old"
    (old / "trajectories").mkdir(parents=True)
    for f in trajectory_files(data):  # as collected before detours were recorded
        (old / "trajectories" / f.name).write_bytes(encode(dataclasses.replace(decode(f), perturbed=None)))
    build_manifest(old, json.loads((data / "collect.json").read_text()))
    assert load_steps(old, 2).action.shape == load_steps(data, 2).action.shape
    assert load_steps(old, 2).label_ok.all()


def test_training_reads_only_the_expert_flights_that_reached_the_goal(model, tmp_path):
    import dataclasses

    from learning.dataset import build_manifest, encode
    from learning.train_data import load_steps

    _, data, _ = model
    files = trajectory_files(data)
    mixed = tmp_path / "mixed"
    (mixed / "trajectories").mkdir(parents=True)
    for i, f in enumerate(files):  # every other flight marked as one that collided or timed out at its end
        rec = decode(f)
        if i % 2:
            rec = dataclasses.replace(rec, meta={**rec.meta, "outcome": ("collision", "timeout")[i // 2 % 2]})
        (mixed / "trajectories" / f.name).write_bytes(encode(rec))
    build_manifest(mixed, json.loads((data / "collect.json").read_text()))
    goal_steps = sum(r.steps for i, r in enumerate(map(decode, files)) if i % 2 == 0 and r.meta["outcome"] == "goal")
    assert load_steps(mixed, 2).n_steps == goal_steps


def test_progress_reward_adds_its_n_step_sum_to_the_rtg(model):
    from learning.reward import n_step_rtg, progress_m
    from learning.train_data import load_steps

    _, data, _ = model
    plain, paid = load_steps(data, 2), load_steps(data, 2, progress_per_m=500.0)
    assert plain.n_steps == paid.n_steps
    want = []
    for f in trajectory_files(data):
        rec = decode(f)
        if rec.meta["outcome"] == "goal":
            want.append(n_step_rtg(500.0 * progress_m(rec.pos_ned_m, rec.meta["goal_ned_m"]), 2))
    np.testing.assert_allclose(paid.rtg_raw - plain.rtg_raw, np.concatenate(want), atol=1e-2)
    assert float(np.mean(paid.rtg_raw - plain.rtg_raw)) > 100.0  # flights that reach the goal make progress


def test_fine_tune_on_another_reward_refits_the_rtg_units(model):
    root, data, out = model
    cfg = root / "train_progress.yaml"
    # twice the default progress weight (1000 cells per metre, what the source model trained with)
    cfg.write_text((root / "train.yaml").read_text() + "reward_progress_per_m: 2000.0\n")
    ft = root / "model_progress"
    (root / "a_file").write_text("x")
    assert main(["train", "--data", str(data), "--out", str(ft), "--config", str(cfg), "--init-from", str(out),
                 "--latent-cache", str(root / "a_file"), "--no-progress"]) == 2  # refused before any training
    assert not ft.exists() and (root / "a_file").read_text() == "x"
    assert main(["train", "--data", str(data), "--out", str(ft), "--config", str(cfg), "--init-from", str(out),
                 "--latent-cache", str(root / "latents"), "--no-progress"]) == 0
    counts = json.loads((ft / "train_log.json").read_text())["summary"]["latents"]
    assert counts["cached"] == 0 and 0 < counts["encoded"] <= counts["steps"]  # a fresh cache: each map once
    assert len(list((root / "latents").glob("*/*.keys.npy"))) == 1
    card, src = load_card(ft), load_card(out)
    assert src["reward_progress_per_m"] == 1000.0  # the default
    assert card["reward_progress_per_m"] == 2000.0 and "per metre" in card["rtg_units"]
    assert card["rtg_norm"] > src["rtg_norm"] and card["rtg_range"][1] > src["rtg_range"][1]
    assert card["rtg_knob"] != src["rtg_knob"]  # the source's knob is in other units: refitted
    _assert_valid_knob(card)
    assert card["target_norm"] == src["target_norm"]


def test_on_policy_collection_labels_the_dts_flight_and_trains_beside_expert_data(model, capsys):
    import argparse

    from flightstack.learn_cmds import _on_policy
    from learning.onpolicy_data import OnPolicyTrainConfig
    from learning.train_data import load_many, load_steps

    root, data, out = model
    onp = root / "on_policy"
    sim = root / "on_policy_sim.yaml"
    sim.write_text("episode: {time_limit_s: 4.0}\n")
    args = ["collect", "--suite", "random", "--trajectories", "2", "--out", str(onp), "--workers", "1", "--sensing",
            "oracle", "--seed", "600000", "--config", str(root / "collect.yaml"), "--sim-config", str(sim),
            "--on-policy", str(out), "--on-policy-rtg", "5,6", "--no-progress"]
    assert main(args) == 0
    capsys.readouterr()
    manifest = load_manifest(onp)
    assert manifest["trajectories"] == 2 and all(f["on_policy"] for f in manifest["files"])
    assert manifest["settings"]["on_policy"]["onnx_sha256"] == load_card(out)["onnx_sha256"]
    for f in trajectory_files(onp):
        rec = decode(f)
        assert 5.0 <= rec.meta["on_policy"]["rtg"] <= 6.0
        assert rec.steps == 8 and rec.meta["outcome"] == "timeout"  # 4 s at 2 Hz: kept although it timed out
        assert rec.branch_cells.shape == (8, 4) and rec.branch_pos.shape == (8, 4, 3)
        assert np.array_equal(rec.branch_cells[:, 0], rec.reward)
        assert rec.meta["on_policy"]["labelled_steps"] == int(np.isfinite(rec.action).all(axis=1).sum())
    one, two = load_steps(data, 2), load_steps(onp, 2)
    both = load_many([data, onp], 2)
    assert both.n_steps == one.n_steps + two.n_steps and both.expert == one.expert + two.expert
    assert np.array_equal(both.traj_start[one.n_steps:], two.traj_start + one.n_steps)
    assert both.digest not in (one.digest, two.digest) and load_many(data, 2).digest == one.digest
    assert not both.on_policy[:one.n_steps].any() and both.on_policy[one.n_steps:].all()
    assert both.style[len(one.expert):] == [None] * len(two.expert)  # a DT flight has no expert style
    # Without --on-policy-rtg the DT flies between the ends of its card's knob.
    knob = load_card(out).rtg_knob
    settings = _on_policy(argparse.Namespace(on_policy=str(out), on_policy_rtg=None), 4)
    assert settings["rtg"] == [knob.safe, knob.efficient]
    with pytest.raises(ValueError, match="no trajectories"):  # its DT flights timed out
        load_steps(onp, 2, on_policy=OnPolicyTrainConfig(outcomes=("goal",)))
    tuned = root / "tuned"
    assert main(["train", "--data", str(data), "--data", str(onp), "--out", str(tuned), "--config",
                 str(root / "train.yaml"), "--init-from", str(out), "--no-progress"]) == 0
    assert load_card(tuned)["data_digest"] == both.digest
    capsys.readouterr()
    # Another model does not resume this collection; a missing one is named.
    assert main([*args[:-5], "--on-policy", str(tuned), "--on-policy-rtg", "5,6", "--no-progress"]) == 2
    assert "other settings (on_policy differ)" in capsys.readouterr().err
    assert main([*args[:-5], "--on-policy", str(root / "nothing"), "--no-progress"]) == 2
    assert "--on-policy" in capsys.readouterr().err
