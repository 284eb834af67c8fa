"""`flightstack config check` and `config show`: every shipped file passes, a bad file has each of its problems
named with key and line (exit code 2), and what `show` prints loads back to the same config."""

import dataclasses

import pytest
import yaml

from core.config import CONFIG_DIR, from_dict, load
from flightstack.cli import main
from flightstack.config_cmd import KINDS, kind_of
from flightstack.onboard_config import OnboardConfig, load_onboard_config

SHIPPED = sorted([*CONFIG_DIR.glob("*.yaml"), *CONFIG_DIR.glob("*.json"), *(CONFIG_DIR / "dynamics").glob("*.yaml")])


def _run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out.splitlines(), out.err.splitlines()


def test_every_shipped_file_passes(capsys):
    assert len(SHIPPED) >= 9
    code, out, err = _run(["config", "check", *map(str, SHIPPED)], capsys)
    assert code == 0, err
    assert out == [f"{p}: ok" for p in SHIPPED] and err == []


def test_every_kind_has_its_shipped_file():
    for kind in KINDS.values():
        if kind.shipped is not None:
            assert (CONFIG_DIR / kind.shipped).is_file(), kind.name
            assert kind_of(CONFIG_DIR / kind.shipped) is kind


def test_a_bad_file_has_every_problem_named_with_key_and_line(tmp_path, capsys):
    bad = tmp_path / "sim.yaml"
    bad.write_text("episode:\n  goal_tolerence_m: 1.0\n  plan_rate_hz: often\nworlds:\n  layout:\n"
                   "    clear_radius_m: -1.0\n")
    good = CONFIG_DIR / "planners.yaml"
    code, out, err = _run(["config", "check", str(bad), str(good)], capsys)
    assert code == 2
    assert out == [f"{good}: ok"]
    assert err[0].startswith(f"{bad}:2: episode.goal_tolerence_m: unknown key (known: ")
    assert err[1] == f"{bad}:3: episode.plan_rate_hz: expected a number, got 'often'"
    assert err[2].startswith(f"{bad}:6: worlds.layout.clear_radius_m: must be >= ")
    assert err[3] == "flightstack config: error: 1 of 2 files bad"


def test_kind_comes_from_the_flag_or_the_dynamics_directory(tmp_path, capsys):
    odd = tmp_path / "mine.yaml"
    odd.write_text("dynamics:\n  rate_hz: 0\n")
    code, out, err = _run(["config", "check", str(odd)], capsys)
    assert code == 2 and len(err) == 1 and "--kind" in err[0] and out == []
    code, out, err = _run(["config", "check", "--kind", "dynamics", str(odd)], capsys)
    assert code == 2 and err[0].startswith(f"{odd}:2: dynamics.rate_hz: must be >= ")
    preset = tmp_path / "dynamics" / "mine.yaml"
    preset.parent.mkdir()
    preset.write_text("setpoints:\n  lead_s: 0.2\n")
    assert _run(["config", "check", str(preset)], capsys)[:2] == (0, [f"{preset}: ok"])


def test_qgc_actions_are_checked_as_qgc_reads_them(tmp_path, capsys):
    bad = tmp_path / "actions.json"
    bad.write_text('{"version": 1, "fileType": "MavlinkActions",\n "actions": [{"label": "go", "mavCmd": -1}]}\n')
    code, _, err = _run(["config", "check", str(bad)], capsys)
    assert code == 2 and err[0] == f"{bad}:2: actions[0].mavCmd: must be >= 0, got -1"
    bad.write_text('{"version": 1,\n "actions": [}\n')
    code, _, err = _run(["config", "check", str(bad)], capsys)
    assert code == 2 and err[0].startswith(f"{bad}:2: not valid JSON")


def test_show_onboard_loads_back_to_the_same_config(capsys):
    code, out, _ = _run(["config", "show", "onboard"], capsys)
    assert code == 0 and out[0].startswith("# config/onboard.yaml")
    data = yaml.safe_load("\n".join(out))
    assert from_dict(OnboardConfig, data) == load_onboard_config()
    assert list(data) == [f.name for f in dataclasses.fields(OnboardConfig)]  # every section, defaults included


@pytest.mark.parametrize("target, kind, source", [
    ("config/sim.yaml", "sim", "sim.yaml"), ("planners", "planners", "planners.yaml"),
    ("perception", "perception", "perception.yaml"), ("collect", "collect", "collect.yaml"),
    ("train", "train", "train.yaml"), ("px4_sih", "dynamics", "dynamics/px4_sih.yaml"),
    ("dynamics", "dynamics", None), ("config/qgc_custom_actions.json", "qgc-actions", "qgc_custom_actions.json")])
def test_show_prints_what_loads_back(target, kind, source, capsys, tmp_path):
    if "/" in target:
        target = str(CONFIG_DIR.parent / target)
    code, out, _ = _run(["config", "show", target], capsys)
    assert code == 0
    again = tmp_path / "again.yaml"
    again.write_text("\n".join(out))
    cls = KINDS[kind].cls()
    assert load(cls, again) == (cls() if source is None else load(cls, CONFIG_DIR / source))


def test_show_of_a_bad_target_is_a_usage_error(capsys):
    code, _, err = _run(["config", "show", "teleport"], capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith("flightstack config: error: teleport: no such file")
