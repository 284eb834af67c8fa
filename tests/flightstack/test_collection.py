"""Collection settings: what decides whether a directory may be resumed."""

import dataclasses

import pytest

from flightstack.collection import CollectError, _settings, prepare
from flightstack.planners import PlannersConfig
from flightstack.settings import SimConfig
from planner.collect import CollectConfig


def _of(pcfg: PlannersConfig) -> dict:
    return _settings(["grid"], 0, "oracle", CollectConfig(), SimConfig(), pcfg)


def test_dt_runtime_settings_do_not_block_a_resume(tmp_path):
    base = PlannersConfig()
    prepare(tmp_path, _of(base))
    retuned_dt = dataclasses.replace(base, dt=dataclasses.replace(base.dt, check_s=base.dt.check_s + 0.5))
    prepare(tmp_path, _of(retuned_dt))  # the experts fly the same: resumes


def test_expert_settings_block_a_resume(tmp_path):
    base = PlannersConfig()
    prepare(tmp_path, _of(base))
    retuned_ego = dataclasses.replace(base, ego=dataclasses.replace(base.ego, speed_m_s=base.ego.speed_m_s + 0.1))
    with pytest.raises(CollectError, match="planners differ"):
        prepare(tmp_path, _of(retuned_ego))
