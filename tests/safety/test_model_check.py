"""The model's pre-arm check on a copy of the shipped model: intact it passes; a missing or edited file, a card
that disagrees with the runtime, or a file changed since boot each refuse, naming what is wrong."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from planner.observation import ObservationConfig
from safety.model_check import check_model, model_hashes

SHIPPED = Path(__file__).resolve().parents[2] / "models" / "dt-default"


@pytest.fixture
def model(tmp_path) -> Path:
    out = tmp_path / "model"
    out.mkdir()
    for name in ("card.json", "encoder.onnx", "dt.onnx"):
        shutil.copy(SHIPPED / name, out / name)
    return out


def edit_card(model: Path, **changes) -> None:
    card = json.loads((model / "card.json").read_text())
    card.update(changes)
    (model / "card.json").write_text(json.dumps(card))


def test_the_shipped_model_passes_with_the_default_runtime(model):
    assert check_model(model, ObservationConfig(), 2.0) is None
    hashes = model_hashes(model)
    assert set(hashes) == {"card", "encoder", "dt"}
    card = json.loads((model / "card.json").read_text())
    assert hashes["dt"] == card["onnx_sha256"]["dt"]
    assert check_model(model, ObservationConfig(), 2.0, expected=hashes) is None


def test_a_missing_or_edited_file_refuses(model):
    with (model / "dt.onnx").open("ab") as f:
        f.write(b"\0")
    assert check_model(model, ObservationConfig(), 2.0) == "model dt.onnx sha256 mismatch: re-export"
    (model / "encoder.onnx").unlink()
    assert check_model(model, ObservationConfig(), 2.0) == "model file encoder.onnx missing"
    (model / "card.json").unlink()
    assert check_model(model, ObservationConfig(), 2.0).startswith("model: no model card in")


def test_a_card_that_disagrees_with_the_runtime_refuses(model):
    obs = ObservationConfig()
    assert check_model(model, ObservationConfig(shape=(80, 80, 10)), 2.0) == \
        "model obs (100, 100, 10) != config (80, 80, 10)"
    assert check_model(model, ObservationConfig(res_m=0.2), 2.0) == "model map res 0.1 m != config 0.2 m"
    assert check_model(model, obs, 0.4) == "model horizon 2.0 s < replan period 2.5 s"
    edit_card(model, target_dim=10)
    assert check_model(model, obs, 2.0) == "model target_dim 10 != 12"
    edit_card(model, target_dim=12, horizon_s=3.0)
    assert check_model(model, obs, 2.0) == "model horizon 3.0 s != action_norm 2.0 s"
    edit_card(model, format="something/2")
    assert "model card format" in check_model(model, obs, 2.0)
    card = json.loads((model / "card.json").read_text())
    del card["onnx_sha256"]
    (model / "card.json").write_text(json.dumps(card))
    assert check_model(model, obs, 2.0) == "model card lacks onnx_sha256"


def test_a_model_changed_since_boot_refuses(model):
    at_boot = model_hashes(model)
    edit_card(model, evaluation={"note": "edited after boot"})  # still consistent, but not what was loaded
    assert check_model(model, ObservationConfig(), 2.0) is None
    assert check_model(model, ObservationConfig(), 2.0, expected=at_boot) == "model changed since boot: card"


def test_the_application_refuses_to_arm_with_an_edited_model(flight_rig, model):
    with (model / "dt.onnx").open("ab") as f:
        f.write(b"\0")
    rig = flight_rig(planner={"planner": "dt", "model": str(model)})  # the rig's own planner flies; the card is
    report = rig.join(15.0)  # checked as the DT's would be
    fs = report.transitions[-1]
    assert (fs.src, fs.dst) == ("ARMING", "FAILSAFE"), report.transitions
    assert fs.cause == "pre-arm: model dt.onnx sha256 mismatch: re-export"
    assert report.outcome == "refused" and report.prearm_refusals == 1
    assert not rig.px4.armed
    assert not any(t.new == "TAKEOFF" for t in rig.px4.transitions())
