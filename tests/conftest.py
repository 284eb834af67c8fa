"""Shared fixtures: the tiny learned-planner run of the learning tests (collect 4 trajectories, train a few steps,
export), and a full disk for the flight recorder's tests."""

import pytest

from flightstack.cli import main

TINY_TRAIN = """
seed: 0
n_step: 2
val_fraction: 0.3
checkpoint_every: 10
ae: {channels: [4, 8, 8], latent_dim: 16}
ae_train: {steps: 12, batch: 8, val_every: 6}
dt: {embed_dim: 32, n_layer: 1, n_head: 2, context_len: 4}
dt_train: {steps: 16, batch: 8, warmup_steps: 4, val_every: 8}
"""
TINY_COLLECT = """
per_world: 2
experts: [ego, medial]
"""


@pytest.fixture(scope="session")
def model(tmp_path_factory):
    root = tmp_path_factory.mktemp("learn")
    (root / "train.yaml").write_text(TINY_TRAIN)
    (root / "collect.yaml").write_text(TINY_COLLECT)
    data = root / "data"
    assert main(["collect", "--suite", "grid,random", "--trajectories", "4", "--out", str(data), "--workers", "2",
                 "--sensing", "oracle", "--config", str(root / "collect.yaml"), "--no-progress"]) == 0
    out = root / "model"
    assert main(["train", "--data", str(data), "--out", str(out), "--config", str(root / "train.yaml"),
                 "--no-progress"]) == 0
    return root, data, out


class FullDisk:
    """A file that takes ``room`` bytes, then fails like a full disk."""

    def __init__(self, f, room: int) -> None:
        self.f, self.room = f, room

    def write(self, data: bytes) -> int:
        if len(data) > self.room:
            raise OSError(28, "No space left on device")
        self.room -= len(data)
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)


@pytest.fixture
def full_disk(monkeypatch):
    """``full_disk(room)``: from then on every file the recorder opens takes ``room`` bytes, then fails."""
    import recorder.writer as writer_module

    real_open = open

    def fill(room: int) -> None:
        monkeypatch.setattr(writer_module, "open", lambda p, mode: FullDisk(real_open(p, mode), room), raising=False)

    return fill


# Property tests (Hypothesis) draw the same examples on every run, so that a CI run cannot fail on a case no earlier
# run drew; to search afresh, change this profile's derandomize for a run.
from hypothesis import settings as _hypothesis_settings  # noqa: E402

_hypothesis_settings.register_profile("ci", derandomize=True, database=None)
_hypothesis_settings.load_profile("ci")
