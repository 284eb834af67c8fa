import numpy as np
import pytest
import torch

from learning.dt_model import AEConfig, MapEncoder
from learning.latents import LatentCache, encode_all, encode_cached, encoder_key, map_keys
from learning.train_data import StepData
from planner.dt.normalization import symmetries

SHAPE = (8, 8, 2)


def _data(maps: np.ndarray) -> StepData:
    s = len(maps)
    bits = np.packbits(maps.reshape(s, -1).astype(np.uint8), axis=1)
    return StepData(bits, np.zeros((s, 12), np.float32), np.zeros((s, 9), np.float32), np.zeros(s, np.float32),
                    np.zeros(s, np.float32), np.zeros(s, int), np.zeros(s, int), ["grid-1"], ["ego"], SHAPE, "d", 2.0)


def _encoder(seed: int) -> MapEncoder:
    torch.manual_seed(seed)
    return MapEncoder(AEConfig(channels=(2, 4, 4), latent_dim=8, patch=(2, 4, 4)), SHAPE).eval()


@pytest.fixture()
def maps():
    rng = np.random.default_rng(3)
    distinct = (rng.random((7, *SHAPE)) < 0.3).astype(np.float32)
    return distinct[[0, 1, 2, 1, 3, 4, 0, 5, 6, 2]]  # 10 steps, 7 distinct maps


def test_a_second_run_reads_every_latent_back_as_the_first_computed_it(tmp_path, maps):
    enc, mats = _encoder(0), symmetries()
    data = _data(maps)
    first, n1 = encode_cached(enc, data, mats, tmp_path)
    assert n1 == {"steps": 10, "cached": 0, "encoded": 7}  # each distinct map once
    np.testing.assert_allclose(first, encode_all(enc, data, mats), atol=1e-6)
    again, n2 = encode_cached(enc, data, mats, tmp_path)
    assert n2 == {"steps": 10, "cached": 10, "encoded": 0}
    assert np.array_equal(again, first)
    # Another selection and order of the same maps (other filters, other data directories) hits as well.
    sub = _data(maps[[9, 4, 0]])
    part, n3 = encode_cached(enc, sub, mats, tmp_path)
    assert n3["cached"] == 3 and np.array_equal(part, first[:, [9, 4, 0]])


def test_new_maps_add_a_shard_and_another_encoder_gets_its_own_folder(tmp_path, maps):
    enc, mats = _encoder(0), symmetries()
    encode_cached(enc, _data(maps[:4]), mats, tmp_path)  # maps 0, 1, 2
    more, n = encode_cached(enc, _data(maps), mats, tmp_path)
    assert n == {"steps": 10, "cached": 6, "encoded": 4}
    np.testing.assert_allclose(more, encode_all(enc, _data(maps), mats), atol=1e-6)
    other = _encoder(1)
    assert encoder_key(other, mats) != encoder_key(enc, mats)
    assert encoder_key(enc, mats[:1]) != encoder_key(enc, mats)  # the symmetries are part of the key
    lat, n_other = encode_cached(other, _data(maps), mats, tmp_path)
    assert n_other["cached"] == 0 and not np.allclose(lat, more)
    assert len(list(tmp_path.iterdir())) == 2


def test_a_shard_left_half_written_is_not_read(tmp_path, maps):
    enc, mats = _encoder(0), symmetries()[:2]
    cache = LatentCache(tmp_path, encoder_key(enc, mats))
    keys = map_keys(_data(maps).maps_bits)
    cache.dir.mkdir(parents=True)
    np.save(cache.dir / "dead.lat.npy", np.zeros((2, 10, 8), np.float32))  # killed before its keys were written
    (cache.dir / ".x.keys.npy.tmp").write_bytes(b"")
    out = np.empty((2, 10, 8), np.float32)
    assert not cache.lookup(keys, out).any()
    _, n = encode_cached(enc, _data(maps), mats, tmp_path)
    assert n["encoded"] == 7
