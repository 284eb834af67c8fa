"""The model card: a JSON file beside the ONNX files that says everything the runtime needs (no torch here).

Loading a card checks it against the files it describes — presence, SHA-256, and the input shapes the ONNX
graphs declare — so a model directory that was edited or half-copied fails at load, not in flight.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CARD_FILE = "card.json"
CARD_FORMAT = "flightstack-dt-card/1"
HYPOTHESES_REJECTED = "rejected: docs/decisions.md D68, D84–D86"
"""Why a model with several hypotheses is refused, as every reader of one (card, torch weights) says it."""
REQUIRED = ("format", "files", "onnx_sha256", "obs_shape", "map_res_m", "latent_dim", "context_len", "target_dim",
            "action_dim", "action_norm", "target_norm", "rtg_scale", "rtg_norm", "n_step", "horizon_s", "rtg_range",
            "rtg_knob", "data_digest")


class CardError(ValueError):
    """The model directory is not usable; the message names the file and what to do."""


@dataclass(frozen=True)
class ModelCard:
    root: Path
    data: dict[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def path(self, which: str) -> Path:
        return self.root / self.data["files"][which]

    @property
    def rtg_range(self) -> tuple[float, float]:
        lo, hi = self.data["rtg_range"]
        return float(lo), float(hi)

    @property
    def rtg_knob(self) -> RTGKnob:
        k = self.data["rtg_knob"]
        return RTGKnob(float(k["safe"]), float(k["efficient"]), float(k["default"]))


@dataclass(frozen=True)
class RTGKnob:
    """The model's RTG knob: the safe end, the efficient end and the default, in the model's RTG units. An RC
    knob, a ground station and the runtime's RTG-dependent aids all read them from here."""

    safe: float
    efficient: float
    default: float

    def share_safe(self, rtg: float) -> float:
        """How far ``rtg`` lies toward the safe end: 1 at the safe end or beyond, 0 at the efficient end or
        beyond, linear between."""
        lo, hi = self.safe, self.efficient
        if hi <= lo:
            return 1.0
        return min(max((hi - rtg) / (hi - lo), 0.0), 1.0)


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def expected_inputs(card: dict[str, Any]) -> dict[str, dict[str, list[int]]]:
    """The input names and shapes each graph must declare (batch 1, fixed context)."""
    k = card["context_len"]
    return {"encoder": {"o_map": [1, *card["obs_shape"]]},
            "dt": {"rtg": [1, k, 1], "latent": [1, k, card["latent_dim"]], "target": [1, k, card["target_dim"]],
                   "action": [1, k, card["action_dim"]], "mask": [1, k]}}


def expected_outputs(card: dict[str, Any]) -> dict[str, dict[str, list[int]]]:
    """The output names and shapes each graph must declare."""
    return {"encoder": {"latent": [1, card["latent_dim"]]}, "dt": {"action_pred": [1, card["context_len"],
                                                                                card["action_dim"]]}}


def load_card(model_dir: Path | str, check_graphs: bool = True) -> ModelCard:
    """Read and validate ``model_dir/card.json``; raises :class:`CardError` naming the problem."""
    root = Path(model_dir)
    path = root / CARD_FILE
    if not path.exists():
        raise CardError(f"{path}: no model card (train and export a model with `flightstack train`)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CardError(f"{path}: not valid JSON ({exc})") from None
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise CardError(f"{path}: missing {', '.join(missing)}")
    if data["format"] != CARD_FORMAT:
        raise CardError(f"{path}: format {data['format']!r}, this runtime reads {CARD_FORMAT!r}")
    if int(data.get("action_modes", 1)) != 1:  # cards of older models say 1
        raise CardError(f"{path}: a model with {data['action_modes']} hypotheses ({HYPOTHESES_REJECTED}); this "
                        f"runtime flies one action per step")
    card = ModelCard(root, data)
    for which in ("encoder", "dt"):
        f = card.path(which)
        if not f.exists():
            raise CardError(f"{path}: {which} file {f.name} is missing from {root}")
        digest = sha256_of(f)
        if digest != data["onnx_sha256"][which]:
            raise CardError(f"{path}: {f.name} does not match the card (sha256 {digest[:12]}…, card says "
                            f"{data['onnx_sha256'][which][:12]}…); the file changed after export — re-export")
    if check_graphs:
        _check_graphs(card)
    return card


def _check_graphs(card: ModelCard) -> None:
    import onnxruntime as ort

    for which, inputs in expected_inputs(card.data).items():
        try:
            sess = ort.InferenceSession(str(card.path(which)), providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for corrupt graphs
            raise CardError(f"{card.path(which)}: not a loadable ONNX graph ({exc})") from None
        for kind, want, got in (("inputs", inputs, sess.get_inputs()),
                                ("outputs", expected_outputs(card.data)[which], sess.get_outputs())):
            declared = {i.name: list(i.shape) for i in got}
            if declared != want:
                raise CardError(f"{card.root / CARD_FILE}: {card.path(which).name} declares {kind} {declared}, "
                                f"the card implies {want}")
