"""Map latents for phase 2: every step's map through the frozen encoder, under each symmetry, and a disk cache.

A fine-tune (``flightstack train --init-from``) keeps the source model's encoder, so the same expert maps give the
same latents run after run; encoding them is most of its wall time (D48). The cache stores what was computed
once and hands it back bit for bit. It is keyed by what fixes a latent: the encoder's weights and the symmetry
matrices (one folder per pair) and each map's bytes (one entry per distinct map, so it does not depend on which
data directories, filters or order a run uses). Training only: imports torch.
"""

from __future__ import annotations

import hashlib
import os
import sys
import uuid
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from learning.dt_model import MapEncoder
from learning.train_data import StepData
from planner.dt.normalization import symmetries, transform_maps

KEY_BYTES = 16
"""Each map's key: a BLAKE2b digest of its packed bits (2^-64 collision odds at 10^10 maps)."""


@torch.no_grad()
def encode_all(enc: MapEncoder, data: StepData, mats: np.ndarray | None = None, batch: int = 256,
               progress: bool = False, idx: np.ndarray | None = None) -> np.ndarray:
    """Latents (n_sym, S, L) float32 of the steps ``idx`` (default: every step) under each symmetry in ``mats``
    (default: the identity only)."""
    mats = symmetries()[:1] if mats is None else mats
    idx = np.arange(data.n_steps) if idx is None else np.asarray(idx)
    out = np.empty((len(mats), len(idx), enc.fc.out_features), np.float32)
    starts = range(0, len(idx), batch)
    for a in tqdm(starts, desc="latents", unit="batch", disable=not progress, file=sys.stderr):
        rows = slice(a, min(a + batch, len(idx)))
        maps = data.maps(idx[rows])
        for v, m in enumerate(mats):
            out[v, rows] = enc(torch.from_numpy(transform_maps(maps, m))).numpy()
    return out


def encoder_key(enc: MapEncoder, mats: np.ndarray) -> str:
    """Hex SHA-256 over the encoder's weights (name, dtype, shape, bytes) and the symmetry matrices."""
    h = hashlib.sha256()
    for name, t in sorted(enc.state_dict().items()):
        a = t.detach().cpu().contiguous().numpy()
        h.update(f"{name}:{a.dtype}:{a.shape};".encode())
        h.update(a.tobytes())
    h.update(np.ascontiguousarray(mats, dtype=np.int64).tobytes())
    return h.hexdigest()


def map_keys(maps_bits: np.ndarray) -> np.ndarray:
    """(S, KEY_BYTES) uint8: one digest per packed map row."""
    rows = np.ascontiguousarray(maps_bits)
    keys = b"".join(hashlib.blake2b(r.tobytes(), digest_size=KEY_BYTES).digest() for r in rows)
    return np.frombuffer(keys, np.uint8).reshape(len(rows), KEY_BYTES)


class LatentCache:
    """One folder per encoder key under ``root``; each run that computes new latents adds one shard: a pair
    ``<id>.keys.npy`` (n, KEY_BYTES) and ``<id>.lat.npy`` (n_sym, n, L), written to a temporary name and renamed
    (keys last), so a run killed mid-write leaves no shard half there."""

    def __init__(self, root: Path, key: str) -> None:
        self.dir = Path(root) / key[:32]

    def _shards(self) -> list[tuple[np.ndarray, Path]]:
        if not self.dir.is_dir():
            return []
        out = []
        for kp in sorted(self.dir.glob("*.keys.npy")):
            lp = kp.with_name(kp.name.replace(".keys.npy", ".lat.npy"))
            if lp.exists():
                out.append((np.load(kp), lp))
        return out

    def lookup(self, keys: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Fill ``out[:, i]`` for every key found; returns the (S,) bool mask of the keys found."""
        found = np.zeros(len(keys), bool)
        uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        slot = {k.tobytes(): u for u, k in enumerate(uniq)}  # distinct map -> its row in ``uniq``
        got = np.zeros(len(uniq), bool)  # already read from an earlier shard
        for skeys, lp in self._shards():
            rows, at = [], []
            for r, k in enumerate(skeys):
                u = slot.get(k.tobytes())
                if u is not None and not got[u]:
                    got[u] = True
                    rows.append(r)
                    at.append(u)
            if not rows:
                continue
            row_of = np.full(len(uniq), -1)  # distinct map -> its row in this shard
            row_of[at] = rows
            steps = np.flatnonzero(row_of[inverse] >= 0)  # every step whose map this shard holds
            out[:, steps] = np.load(lp, mmap_mode="r")[:, row_of[inverse[steps]]]
            found[steps] = True
        return found

    def add(self, keys: np.ndarray, latents: np.ndarray) -> None:
        """Store ``latents`` (n_sym, n, L) under ``keys`` (n, KEY_BYTES) as one new shard."""
        if len(keys) == 0:
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        name = uuid.uuid4().hex[:12]
        for suffix, arr in ((".lat.npy", latents), (".keys.npy", keys)):
            tmp = self.dir / f".{name}{suffix}.tmp"
            with open(tmp, "wb") as f:
                np.save(f, np.ascontiguousarray(arr))
            os.replace(tmp, self.dir / f"{name}{suffix}")


def encode_cached(enc: MapEncoder, data: StepData, mats: np.ndarray, cache_root: Path | None,
                  progress: bool = False) -> tuple[np.ndarray, dict[str, int]]:
    """:func:`encode_all` of every step, reading what ``cache_root`` holds for this encoder and adding what it
    lacks (once per distinct map). Returns the latents and counts: ``steps``, ``cached`` (read), ``encoded``."""
    if cache_root is None:
        return encode_all(enc, data, mats, progress=progress), {"steps": data.n_steps, "cached": 0,
                                                                 "encoded": data.n_steps}
    cache = LatentCache(cache_root, encoder_key(enc, mats))
    keys = map_keys(data.maps_bits)
    out = np.empty((len(mats), data.n_steps, enc.fc.out_features), np.float32)
    found = cache.lookup(keys, out)
    missing = np.flatnonzero(~found)
    _, first, inverse = np.unique(keys[missing], axis=0, return_index=True, return_inverse=True)
    new = missing[first]  # one step per distinct map not in the cache
    if len(new):
        lat = encode_all(enc, data, mats, progress=progress, idx=new)
        out[:, missing] = lat[:, inverse.reshape(-1)]
        cache.add(keys[new], lat)
    return out, {"steps": data.n_steps, "cached": int(found.sum()), "encoded": len(new)}
