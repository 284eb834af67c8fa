"""The training dataset on disk: one compressed file per expert trajectory, and a manifest.

A trajectory file ``trajectories/<name>.npz`` holds, per 2 Hz step: ``o_map`` bit-packed (np.packbits over the
flattened 100 × 100 × 10 window, 12 500 bytes before compression), ``o_target`` (12, float32), ``action``
(a3..a5 per axis in SI units, (3, 3) as 9 float32, fitted to the executed reference), ``perturbed`` (the steps
an injected plan flew), ``reward`` (int32), ``done``, and the step's stamp and reference position; plus a JSON
``meta`` string (world, expert, style, start, goal, outcome). On-policy records (a DT flight, each step labelled
by an expert branch: ``learning/onpolicy.py``) add ``branch_cells`` and ``branch_pos`` and an ``on_policy``
entry in ``meta``. The manifest lists every file with its SHA-256 and carries the dataset digest and reward/RTG
statistics per expert. Files written with a ``plan_action`` array read as well; it is ignored.
No torch here: collection runs without it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learning.reward import n_step_rtg

FORMAT_VERSION = 1
TRAJ_DIR = "trajectories"


@dataclass(frozen=True, eq=False)
class TrajectoryRecord:
    """One expert flight as training data."""

    meta: dict[str, Any]
    o_map_bits: np.ndarray
    """(T, ceil(prod(shape) / 8)) uint8."""
    o_target: np.ndarray
    action: np.ndarray
    """(T, 9) a3, a4, a5 for x, then y, then z."""
    reward: np.ndarray
    done: np.ndarray
    stamp_s: np.ndarray
    pos_ned_m: np.ndarray
    perturbed: np.ndarray | None = None
    """(T,) bool: steps where an injected straight-line plan flew instead of the expert's (collection's
    ``perturb_*`` settings); None in files without a ``perturbed`` array (no step perturbed)."""
    branch_cells: np.ndarray | None = None
    """(T, B) int: on-policy records only (``learning/onpolicy.py``): the reward cell count of each window of
    the expert branch that labels the step (window 0 is the step's own); None in expert flights."""
    branch_pos: np.ndarray | None = None
    """(T, B, 3): on-policy records only: the branch's reference position at each of its steps."""

    @property
    def steps(self) -> int:
        return len(self.reward)

    def head(self, n: int) -> TrajectoryRecord:
        """The record of its first ``n`` steps (meta unchanged)."""
        per_step = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "meta"}
        return dataclasses.replace(self, **{k: None if v is None else v[:n] for k, v in per_step.items()})

    def o_map(self, shape: tuple[int, int, int]) -> np.ndarray:
        """Unpacked maps (T, *shape) uint8."""
        n = int(np.prod(shape))
        return np.unpackbits(self.o_map_bits, axis=1, count=n).reshape(len(self.o_map_bits), *shape)


def pack_maps(maps: np.ndarray) -> np.ndarray:
    """(T, *shape) 0/1 → (T, bytes) bit-packed."""
    return np.packbits(np.asarray(maps, dtype=np.uint8).reshape(len(maps), -1), axis=1)


def encode(rec: TrajectoryRecord) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(rec.meta, sort_keys=True)), o_map_bits=rec.o_map_bits,
                        o_target=rec.o_target.astype(np.float32), action=rec.action.astype(np.float32),
                        reward=rec.reward.astype(np.int32), done=rec.done.astype(bool),
                        stamp_s=rec.stamp_s.astype(np.float32), pos_ned_m=rec.pos_ned_m.astype(np.float32),
                        **({} if rec.perturbed is None else {"perturbed": rec.perturbed.astype(bool)}),
                        **({} if rec.branch_cells is None else {"branch_cells": rec.branch_cells.astype(np.int32),
                                                                "branch_pos": rec.branch_pos.astype(np.float32)}))
    return buf.getvalue()


def decode(data: bytes | Path) -> TrajectoryRecord:
    src = io.BytesIO(data) if isinstance(data, bytes) else data
    with np.load(src) as z:
        return TrajectoryRecord(json.loads(str(z["meta"])), z["o_map_bits"], z["o_target"], z["action"],
                                z["reward"], z["done"], z["stamp_s"], z["pos_ned_m"],
                                z["perturbed"] if "perturbed" in z.files else None,
                                z["branch_cells"] if "branch_cells" in z.files else None,
                                z["branch_pos"] if "branch_pos" in z.files else None)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def trajectory_files(root: Path) -> list[Path]:
    return sorted((root / TRAJ_DIR).glob("*.npz"))


def _quantiles(x: np.ndarray) -> dict[str, float]:
    if len(x) == 0:
        return {}
    q = np.percentile(x, [5, 25, 50, 75, 95])
    return {"mean": round(float(x.mean()), 3), "p5": float(q[0]), "p25": float(q[1]), "p50": float(q[2]),
            "p75": float(q[3]), "p95": float(q[4]), "max": float(x.max())}


def build_manifest(root: Path, settings: dict[str, Any], n_step: int = 2) -> dict[str, Any]:
    """Scan the trajectory files and write ``manifest.json`` (digest over file hashes, statistics per expert)."""
    files = trajectory_files(root)
    entries: list[dict[str, Any]] = []
    per: dict[str, dict[str, Any]] = {}
    rewards: dict[str, list[np.ndarray]] = {}
    rtgs: dict[str, list[np.ndarray]] = {}
    total_bytes = total_steps = 0
    for f in files:
        rec = decode(f)
        expert = rec.meta["expert"]
        entries.append({"file": f"{TRAJ_DIR}/{f.name}", "steps": rec.steps, "sha256": sha256_file(f),
                        "expert": expert, "suite": rec.meta["suite"], "world_seed": rec.meta["world_seed"],
                        "outcome": rec.meta["outcome"], **({"on_policy": True} if "on_policy" in rec.meta else {})})
        own = rec.reward if rec.branch_cells is None else rec.branch_cells[:, 0]  # on-policy: the expert's branch
        rewards.setdefault(expert, []).append(own)
        rtgs.setdefault(expert, []).append(n_step_rtg(rec.reward, n_step) if rec.branch_cells is None
                                           else rec.branch_cells[:, :n_step].sum(axis=1))
        p = per.setdefault(expert, {"trajectories": 0, "steps": 0, "successes": 0, "collisions": 0,
                                    "with_detours": 0, "detour_steps": 0, "collisions_with_detours": 0})
        detours = int(rec.meta.get("perturbed_steps", 0))
        p["with_detours"] += detours > 0
        p["detour_steps"] += detours
        p["collisions_with_detours"] += detours > 0 and rec.meta["outcome"] == "collision"
        p["trajectories"] += 1
        p["steps"] += rec.steps
        p["successes"] += rec.meta["outcome"] == "goal"
        p["collisions"] += rec.meta["outcome"] == "collision"
        total_bytes += f.stat().st_size
        total_steps += rec.steps
    for expert, p in per.items():
        p["reward"] = _quantiles(np.concatenate(rewards[expert]))
        p[f"rtg_n{n_step}"] = _quantiles(np.concatenate(rtgs[expert]))
    digest = hashlib.sha256("".join(e["sha256"] for e in entries).encode()).hexdigest()
    manifest = {"format_version": FORMAT_VERSION, "settings": settings, "trajectories": len(entries),
                "steps": total_steps, "bytes_per_step": round(total_bytes / max(total_steps, 1), 1),
                "digest": digest, "per_expert": per, "files": entries}
    write_bytes_atomic(root / "manifest.json", json.dumps(manifest, indent=1).encode())
    return manifest


def load_manifest(root: Path) -> dict[str, Any]:
    path = root / "manifest.json"
    if not path.exists():
        raise FileNotFoundError(f"{root}: no manifest.json (is this a directory made by `flightstack collect`?)")
    return json.loads(path.read_text())
