import pytest

from core.config import ConfigError, from_dict, load
from learning.settings import SimConfig, load_sim_config


def test_shipped_sim_config_loads_and_overrides_defaults():
    cfg = load_sim_config()
    assert cfg.observation.shape == (100, 100, 10)
    assert cfg.episode.plan_rate_hz == 2.0


def test_unknown_key_is_named_with_its_path():
    with pytest.raises(ConfigError, match=r"episode\.goal_tolerence_m: unknown key"):
        from_dict(SimConfig, {"episode": {"goal_tolerence_m": 1.0}})


def test_out_of_range_and_wrong_type_are_named():
    with pytest.raises(ConfigError, match=r"episode\.vehicle_radius_m: must be >= 0.05"):
        from_dict(SimConfig, {"episode": {"vehicle_radius_m": 0.0}})
    with pytest.raises(ConfigError, match=r"dynamics\.rate_hz: expected a number"):
        from_dict(SimConfig, {"dynamics": {"rate_hz": "fast"}})
    with pytest.raises(ConfigError, match=r"observation\.shape: expected 3 values"):
        from_dict(SimConfig, {"observation": {"shape": [100, 100]}})


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "sim.yaml"
    bad.write_text("episode: {time_limit_s: -1}\n")
    with pytest.raises(ConfigError, match=r"sim\.yaml:1: episode\.time_limit_s"):
        load(SimConfig, bad)
    bad.write_text("episode: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load(SimConfig, bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load(SimConfig, tmp_path / "missing.yaml")
