"""core.config: every problem of a file in one pass, each on its key path and line; the dataclasses' own
``__post_init__`` checks reported the same way, under the key the file knows the section by."""

import pickle
import textwrap
from dataclasses import dataclass, field

import pytest

from control.streamer import StreamerConfig
from core.config import ConfigError, Problem, from_dict, load, load_yaml, read
from flightstack.onboard_config import OnboardConfig
from learning.settings import SimConfig

BAD_SIM = textwrap.dedent("""\
    episode:
      goal_tolerence_m: 1.0
      vehicle_radius_m: 0.0
    dynamics:
      rate_hz: fast
    observation:
      shape: [100, 100]
    """)


def _problems(cls, text, tmp_path, name="cfg.yaml"):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load(cls, path)
    return exc.value


def test_every_problem_is_collected_with_its_key_and_line(tmp_path):
    exc = _problems(SimConfig, BAD_SIM, tmp_path, "sim.yaml")
    assert [(p.line, p.key) for p in exc.problems] == [
        (2, "episode.goal_tolerence_m"), (3, "episode.vehicle_radius_m"), (5, "dynamics.rate_hz"),
        (7, "observation.shape")]
    lines = str(exc).splitlines()
    assert lines[0].startswith("sim.yaml:2: episode.goal_tolerence_m: unknown key (known: ")
    assert lines[1] == "sim.yaml:3: episode.vehicle_radius_m: must be >= 0.05, got 0.0"
    assert lines[2] == "sim.yaml:5: dynamics.rate_hz: expected a number, got 'fast'"
    assert lines[3] == "sim.yaml:7: observation.shape: expected 3 values, got 2"


def test_from_dict_collects_too_and_keeps_its_line_free_format():
    with pytest.raises(ConfigError) as exc:
        from_dict(SimConfig, {"episode": {"vehicle_radius_m": 0.0, "time_limit_s": "long"}, "nope": 1})
    assert str(exc.value).splitlines() == [  # unknown keys first, then the fields in their declared order
        "nope: unknown key (known: dynamics, episode, observation, worlds)",
        "episode.time_limit_s: expected a number, got 'long'",
        "episode.vehicle_radius_m: must be >= 0.05, got 0.0"]


def test_list_items_and_missing_keys_are_placed_on_the_nearest_line(tmp_path):
    exc = _problems(SimConfig, "observation:\n  shape:\n    - 100\n    - x\n    - 10\n", tmp_path)
    assert exc.problems == (Problem("observation.shape[1]", "expected an integer, got 'x'", "cfg.yaml", 4),)
    assert str(exc) == "cfg.yaml:4: observation.shape[1]: expected an integer, got 'x'"


def test_post_init_errors_name_the_section_key_and_line(tmp_path):
    text = "streamer:\n  rate_hz: 0\nrc:\n  pulse_min_us: 1500\n  pulse_max_us: 1500\nplanner:\n  planner: teleport\n"
    exc = _problems(OnboardConfig, text, tmp_path, "onboard.yaml")
    got = str(exc).splitlines()
    assert got[0] == "onboard.yaml:2: streamer.rate_hz: must be > 0, got 0.0"
    assert got[1] == "onboard.yaml:4: rc: pulse_min_us and pulse_max_us: must differ"  # its own "rc_knob." prefix gone
    assert got[2].startswith("onboard.yaml:7: planner.planner: 'teleport' is none of ")
    exc = _problems(OnboardConfig, "mission: {}\nrc:\n  channel: 20\n", tmp_path, "onboard.yaml")
    assert str(exc) == "onboard.yaml:3: rc.channel: RC channels are 1..18, got 20"
    with pytest.raises(ConfigError, match=r"^streamer\.stats_window: must be >= 2, got 1$"):
        from_dict(StreamerConfig, {"stats_window": 1}, "streamer")


@dataclass(frozen=True)
class _Inner:
    x_m: float = 1.0


@dataclass(frozen=True)
class _Outer:
    inner: _Inner = field(default_factory=_Inner)
    limit_m: float = 2.0

    def __post_init__(self) -> None:
        if self.inner.x_m > self.limit_m:
            raise ValueError(f"inner.x_m: {self.inner.x_m} is beyond limit_m ({self.limit_m})")


def test_a_cross_section_check_is_placed_on_the_key_it_names(tmp_path):
    exc = _problems(_Outer, "limit_m: 1.0\ninner:\n  x_m: 3.0\n", tmp_path)
    assert str(exc) == "cfg.yaml:3: inner.x_m: 3.0 is beyond limit_m (1.0)"
    exc = _problems(_Outer, "limit_m: 0.5\n", tmp_path)  # the key it names is not in the file: no line
    assert str(exc) == "cfg.yaml: inner.x_m: 1.0 is beyond limit_m (0.5)"


def test_a_key_given_twice_is_an_error(tmp_path):
    exc = _problems(SimConfig, "episode:\n  time_limit_s: 10\n  time_limit_s: 20\n", tmp_path)
    assert str(exc) == "cfg.yaml:3: episode.time_limit_s: given twice (first on line 2)"
    with pytest.raises(ConfigError, match="given twice"):
        load_yaml(tmp_path / "cfg.yaml")


def test_syntax_errors_are_one_line_with_their_line(tmp_path):
    bad = tmp_path / "sim.yaml"
    bad.write_text("episode:\n  time_limit_s: 1\n bad: [1\n")
    with pytest.raises(ConfigError) as exc:
        read(bad)
    assert "not valid YAML" in str(exc.value) and len(str(exc.value).splitlines()) == 1
    assert str(exc.value).startswith(f"{bad}:3: ")
    js = tmp_path / "x.json"
    js.write_text('{"a": 1,\n}\n')
    with pytest.raises(ConfigError, match=r"x\.json:2: not valid JSON"):
        read(js)


def test_json_keeps_lines(tmp_path):
    path = tmp_path / "actions.json"
    path.write_text('{\n  "actions": [\n    {"label": "a"}\n  ]\n}\n')
    assert read(path).lines == {"actions": 2, "actions[0]": 3, "actions[0].label": 3}


def test_the_error_survives_a_process_boundary():
    with pytest.raises(ConfigError) as exc:
        from_dict(SimConfig, {"episode": {"vehicle_radius_m": 0.0}})
    again = pickle.loads(pickle.dumps(exc.value))
    assert str(again) == str(exc.value)
