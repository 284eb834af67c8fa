"""The model's pre-arm check: the files the card names are there and are the files it was exported with, and the
card agrees with the runtime that will feed it (observation shape and resolution, target size, horizon against
the replanning period). A vehicle whose model fails this is not armed.

The card already records each ONNX file's SHA-256 (``onnx_sha256``, written at export and checked again when
planner/dt/card.py loads it); this check reads the files again just before arming, so a model directory edited or
half-copied after boot refuses the arming instead of flying the old graph with a different card beside it. A card
cannot carry its own hash: :func:`model_hashes` also hashes ``card.json``, for a boot-time record to compare with.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from planner.dt.card import CARD_FILE, CARD_FORMAT, REQUIRED
from planner.observation import ObservationConfig

TARGET_DIM = 12
"""o_target's length (planner.observation.Observation.o_target)."""
ACTION_DIM = 9
"""a3, a4, a5 per axis."""


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _card(model_dir: Path) -> dict[str, Any]:
    path = model_dir / CARD_FILE
    if not path.is_file():
        raise ValueError(f"no model card in {model_dir}")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"model card unreadable ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError("model card is not a JSON object")
    return data


def model_hashes(model_dir: Path | str) -> dict[str, str]:
    """SHA-256 of every file the card names (by its role: ``encoder``, ``dt``) and of ``card.json`` itself
    (``card``); a missing file is left out. Raises ValueError without a readable card."""
    root = Path(model_dir)
    data = _card(root)
    out = {"card": sha256_of(root / CARD_FILE)}
    for which, name in dict(data.get("files", {})).items():
        f = root / str(name)
        if f.is_file():
            out[which] = sha256_of(f)
    return out


def check_model(model_dir: Path | str, observation: ObservationConfig, rate_hz: float,
                expected: Mapping[str, str] | None = None) -> str | None:
    """Why the model in ``model_dir`` must not fly with this runtime (short: it becomes a status text), or None.

    ``rate_hz``: the planner's replanning rate (each plan must last at least one period). ``expected``: hashes
    from :func:`model_hashes` at boot; any file that differs now was changed under the running planner."""
    root = Path(model_dir)
    try:
        data = _card(root)
    except ValueError as exc:
        return f"model: {exc}"
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        return f"model card lacks {', '.join(missing)}"
    if data["format"] != CARD_FORMAT:
        return f"model card format {data['format']!r}, runtime reads {CARD_FORMAT!r}"
    now = model_hashes(root)
    recorded = dict(data["onnx_sha256"])
    for which, name in dict(data["files"]).items():
        if which not in now:
            return f"model file {name} missing"
        if which not in recorded:
            return f"model card has no sha256 of {name}"
        if now[which] != recorded[which]:
            return f"model {name} sha256 mismatch: re-export"
    if expected is not None:
        changed = [k for k, v in expected.items() if now.get(k) != v]
        if changed:
            return f"model changed since boot: {', '.join(changed)}"
    return _consistency(data, observation, rate_hz)


def _consistency(card: Mapping[str, Any], obs: ObservationConfig, rate_hz: float) -> str | None:
    if tuple(card["obs_shape"]) != tuple(obs.shape):
        return f"model obs {tuple(card['obs_shape'])} != config {tuple(obs.shape)}"
    if not math.isclose(float(card["map_res_m"]), obs.res_m, rel_tol=1e-6):
        return f"model map res {card['map_res_m']} m != config {obs.res_m} m"
    if int(card["target_dim"]) != TARGET_DIM:
        return f"model target_dim {card['target_dim']} != {TARGET_DIM}"
    if int(card["action_dim"]) != ACTION_DIM:
        return f"model action_dim {card['action_dim']} != {ACTION_DIM}"
    horizon = float(card["horizon_s"])
    norm_h = card["action_norm"].get("horizon_s") if isinstance(card["action_norm"], Mapping) else None
    if norm_h is not None and not math.isclose(float(norm_h), horizon, rel_tol=1e-6):
        return f"model horizon {horizon} s != action_norm {norm_h} s"
    if horizon < 1.0 / rate_hz:
        return f"model horizon {horizon} s < replan period {1.0 / rate_hz:g} s"
    if int(card["context_len"]) < 1:
        return f"model context_len {card['context_len']} < 1"
    lo, hi = (float(x) for x in card["rtg_range"])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        return f"model rtg_range {card['rtg_range']} invalid"
    return None
