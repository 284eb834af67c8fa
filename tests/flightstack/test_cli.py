"""The command line: bad input is one line naming the problem (exit code 2, nothing written), the RTG flags
parsed alike by sim, eval and results, argparse choices, help, where results and sim write and sim's summary.json."""

from pathlib import Path

import pytest

from flightstack.cli import main
from learning.planners import DEFAULT_MODEL
from planner.dt.card import load_card


def _run(argv, capsys):
    """Exit code and stderr lines, the same whether the command returned or argparse exited."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


@pytest.mark.parametrize("extra, needle", [
    (["--planners", "medial,teleport"], "unknown planner 'teleport'"),
    (["--suite", "forest"], "unknown suite 'forest'"),
    (["--suite", "grid,forest"], "unknown suite 'forest'"),
    (["--suite", "grid,grid"], "a suite is named twice"),
    (["--episodes", "0"], "--episodes: must be at least 1"),
    (["--workers", "0"], "--workers: must be at least 1"),
    (["--sensing", "sonar"], "argument --sensing: invalid choice: 'sonar'"),
    (["--planners", ""], "at least one planner"),
])
def test_bad_eval_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, extra, needle):
    out = tmp_path / "out"
    code, err = _run(["eval", "--out", str(out), *extra], capsys)
    assert code == 2
    assert len(err) == 1 and needle in err[0]
    assert not out.exists()


def test_unwritable_out_is_named_and_nothing_is_left(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = blocker / "deeper" / "out"
    code, err = _run(["eval", "--out", str(out), "--episodes", "1"], capsys)
    assert code == 2
    assert len(err) == 1 and "--out" in err[0] and "not writable" in err[0]
    assert blocker.read_text() == "x"


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "results"
    f.write_text("keep me")
    code, err = _run(["eval", "--out", str(f)], capsys)
    assert code == 2 and "not a directory" in err[0]
    assert f.read_text() == "keep me"


def test_argparse_errors_are_one_line_too(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--episodes", "many", "--out", "x"])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_bad_config_file_is_one_line_naming_the_key(tmp_path, capsys):
    cfg = tmp_path / "sim.yaml"
    cfg.write_text("episode:\n  goal_tolerance: 1.0\n")
    out = tmp_path / "out"
    code, err = _run(["eval", "--out", str(out), "--sim-config", str(cfg)], capsys)
    assert code == 2 and "episode.goal_tolerance: unknown key" in err[0]
    assert not out.exists()


def test_suite_takes_the_collect_spelling_too():
    import argparse

    from flightstack.eval_cmds import _validate_eval

    ns = argparse.Namespace(planners="medial", suite="grid,random", episodes=1, workers=1, sensing="oracle")
    assert _validate_eval(ns)[1] == ["grid", "random"]
    ns.suite = "both"
    assert _validate_eval(ns)[1] == ["grid", "random"]
    ns.suite = "random"
    assert _validate_eval(ns)[1] == ["random"]


def test_results_flies_the_planners_config_it_is_given_and_hands_its_path_to_the_report(tmp_path, capsys, monkeypatch):
    import learning.results as results

    cfg = tmp_path / "planners.yaml"
    cfg.write_text("dt:\n  guide_clearance_m: 0.2\n  symmetric_retries: false\n")
    seen = {}

    def fake_report(model, rtgs, episodes, workers, runs, out, sim, pcfg, switch, planners_config=None, readme=None,
                    dynamics=None, resume=False):
        seen.update(pcfg=pcfg, named=planners_config, rtgs=rtgs, switch=switch, sim=sim, dynamics=dynamics,
                    resume=resume)
        return {"claims": {}, "wall_s": 0.0, "display": []}

    monkeypatch.setattr(results, "build_report", fake_report)
    out = tmp_path / "docs" / "results.md"
    assert main(["results", "--planners-config", str(cfg), "--out", str(out), "--runs", str(tmp_path / "r")]) == 0
    assert seen["pcfg"].dt.guide_clearance_m == 0.2 and not seen["pcfg"].dt.symmetric_retries and seen["named"] == cfg
    assert main(["results", "--out", str(out), "--runs", str(tmp_path / "r")]) == 0
    assert seen["pcfg"].dt.guide_clearance_m == 0.35 and seen["named"] is None  # the shipped runtime, named as such
    assert seen["resume"] is False
    knob = load_card(DEFAULT_MODEL, check_graphs=False).rtg_knob  # the default rows span the card's knob
    assert seen["rtgs"][0] == knob.safe and seen["rtgs"][-1] == knob.efficient and len(seen["rtgs"]) == 6
    assert seen["switch"] == (15.0, knob.safe, knob.efficient)
    assert seen["dynamics"] is None and seen["sim"].dynamics.delay_s > 0.0  # the sim YAML's vehicle (px4_sih)
    assert main(["results", "--dynamics", "ideal", "--out", str(out), "--runs", str(tmp_path / "r")]) == 0
    assert seen["dynamics"] == "ideal" and seen["sim"].dynamics.delay_s == 0.0
    assert seen["sim"].episode.setpoints.drag_ff_per_s == 0.0  # the preset's feed-forward comes with it
    code, err = _run(["results", "--dynamics", "ideal", "--readme", "README.md", "--out", str(out)], capsys)
    assert code == 2 and "--readme" in err[0]
    cfg.write_text("dt:\n  stall: 0.2\n")
    code, err = _run(["results", "--planners-config", str(cfg), "--out", str(out)], capsys)
    assert code == 2 and "dt.stall: unknown key" in err[0]


RTG_FORM = "expected RTG values A,B,..."
SWITCH_FORM = "expected T:R0:R1, fly RTG R0 until T s after the start, then R1"


@pytest.mark.parametrize("cmd", ["eval", "sim", "results"])
@pytest.mark.parametrize("rtg, problem", [
    ("9.5,fast", "--rtg: 'fast' is not a number (got '9.5,fast'; "),
    ("9.5,,12", "--rtg: an empty value between commas (got '9.5,,12'; "),
    ("9.5,nan", "--rtg: 'nan' is not a finite number"),
    ("12,12", "--rtg: 12 is given twice"),
    ("", "--rtg: no value given (got ''; "),
])
def test_bad_rtg_list_is_named_the_same_way_by_every_command(tmp_path, capsys, cmd, rtg, problem):
    out = tmp_path / ("report.md" if cmd == "results" else "out")
    extra = ["--planners", "dt"] if cmd == "eval" else []
    code, err = _run([cmd, "--out", str(out), *extra, "--rtg", rtg], capsys)
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"flightstack {cmd}: error: {problem}")
    assert "expected" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("cmd", ["eval", "sim", "results"])
@pytest.mark.parametrize("switch, problem", [
    ("15:9.5", "--rtg-switch: needs three numbers T:R0:R1, not 2 (got '15:9.5'; "),
    ("15:9.5:16.5:1", "--rtg-switch: needs three numbers T:R0:R1, not 4"),
    ("x:9.5:16.5", "--rtg-switch: 'x' is not a number (got 'x:9.5:16.5'; "),
    ("0:9.5:16.5", "--rtg-switch: the switch time T must be > 0 s, not 0"),
    ("15:9.5:inf", "--rtg-switch: 'inf' is not a finite number"),
    ("15:9.5:9.5", "--rtg-switch: R0 and R1 are the same RTG"),
])
def test_bad_rtg_switch_is_named_the_same_way_by_every_command(tmp_path, capsys, cmd, switch, problem):
    out = tmp_path / ("report.md" if cmd == "results" else "out")
    extra = ["--planners", "dt"] if cmd == "eval" else []
    code, err = _run([cmd, "--out", str(out), *extra, "--rtg-switch", switch], capsys)
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"flightstack {cmd}: error: {problem}")
    assert SWITCH_FORM in err[0]
    assert not out.exists()


@pytest.mark.parametrize("argv, problem", [
    (["sim", "--rtg", "9.5,16.5"], "--rtg: takes one value here (got '9.5,16.5'; expected one RTG value"),
    (["results", "--rtg", "9.5"], f"--rtg: needs at least 2 values (got '9.5'; {RTG_FORM}"),
    (["eval", "--planners", "dt", "--rtg", "9.5", "--rtg-switch", "15:9.5:16.5"],
     "--rtg-switch: T:R0:R1 sets the starting RTG (R0) itself; leave out --rtg"),
    (["eval", "--planners", "medial", "--rtg", "9.5"], "--rtg: only applies to the dt planner (add dt to --planners)"),
    (["sim", "--planner", "medial", "--rtg-switch", "15:9.5:16.5"],
     "--rtg-switch: only applies to the dt planner (--planner dt)"),
])
def test_rtg_count_and_planner_rules(tmp_path, capsys, argv, problem):
    out = tmp_path / ("report.md" if argv[0] == "results" else "out")
    code, err = _run([*argv, "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and problem in err[0]
    assert not out.exists()


def test_rtg_parsers_return_the_values_in_order():
    from flightstack.usage import parse_rtg_switch, parse_rtgs

    assert parse_rtgs(" 16.5, 9.5 ") == (16.5, 9.5)
    assert parse_rtgs("10.6", max_count=1) == (10.6,)
    assert parse_rtg_switch("15:9.5:16.5") == (15.0, 9.5, 16.5)


@pytest.mark.parametrize("argv, needle", [
    (["sim", "--suite", "forest"], "argument --suite: invalid choice: 'forest' (choose from "),
    (["sim", "--planner", "teleport"], "argument --planner: invalid choice: 'teleport'"),
    (["sim", "--sensing", "sonar"], "argument --sensing: invalid choice: 'sonar'"),
])
def test_single_valued_choices_are_checked_by_argparse(tmp_path, capsys, argv, needle):
    code, err = _run([*argv, "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and len(err) == 1 and needle in err[0]
    if "--suite" in argv:
        assert "grid" in err[0] and "random" in err[0]


def _help(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_help_lists_the_choices_and_every_flag_has_help_text(capsys):
    import argparse

    from flightstack.cli import build_parser
    from learning.planners import PLANNER_NAMES

    assert ", ".join(PLANNER_NAMES) in " ".join(_help(["eval"], capsys).split())
    sim_help = _help(["sim"], capsys)
    assert "{" + ",".join(PLANNER_NAMES) + "}" in sim_help and "{grid,random}" in sim_help
    assert "(default: runs/results/report.md)" in " ".join(_help(["results"], capsys).split())
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for cmd in ("eval", "sim", "results"):
        for action in sub.choices[cmd]._actions:
            assert action.help, f"{cmd} {action.option_strings} has no help text"


def _fake_report(seen):
    def fake(model, rtgs, episodes, workers, runs, out, sim, pcfg, switch, planners_config=None, readme=None,
             dynamics=None, resume=False):
        seen.update(rtgs=rtgs, runs=runs, out=out, switch=switch, resume=resume)
        return {"claims": {}, "wall_s": 0.0, "display": []}
    return fake


def test_results_writes_under_runs_by_default_and_out_can_name_docs(tmp_path, capsys, monkeypatch):
    import learning.results as results

    seen = {}
    monkeypatch.setattr(results, "build_report", _fake_report(seen))
    monkeypatch.chdir(tmp_path)
    assert main(["results"]) == 0
    assert str(seen["out"]) == "runs/results/report.md"
    assert str(seen["runs"]) == "runs/results"
    assert seen["rtgs"] == (9.5, 10.9, 12.3, 13.7, 15.1, 16.5) and seen["switch"] == (15.0, 9.5, 16.5)
    printed = capsys.readouterr().out.splitlines()
    assert "report: runs/results/report.md" in printed and "runs: runs/results" in printed
    assert main(["results", "--out", "docs/results.md", "--rtg", "16.5,9.5", "--rtg-switch", "10:16.5:9.5"]) == 0
    assert str(seen["out"]) == "docs/results.md" and seen["rtgs"] == (9.5, 16.5)
    assert seen["switch"] == (10.0, 16.5, 9.5) and seen["resume"] is False
    assert main(["results", "--resume"]) == 0 and seen["resume"] is True
    code, err = _run(["results", "--out", "docs/results"], capsys)
    assert code == 2 and "ending in .md" in err[0]


@pytest.fixture(scope="module")
def short_sim_config(tmp_path_factory):
    cfg = tmp_path_factory.mktemp("sim-config") / "sim.yaml"
    cfg.write_text("episode:\n  time_limit_s: 2.0\n")  # a 2 s flight: enough to write every artefact
    return cfg


def test_sim_writes_summary_json_and_prints_where_everything_went(tmp_path, capsys, short_sim_config):
    import json

    out = tmp_path / "sim"
    argv = ["sim", "--fast", "--suite", "random", "--seed", "1001", "--rtg-switch", "1:9.5:16.5",
            "--sim-config", str(short_sim_config), "--out", str(out)]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "timeout" and summary["goal_reached"] is False and summary["collisions"] == 0
    assert summary["flight_time_s"] == pytest.approx(2.0, abs=0.05)
    assert summary["path_length_m"] > 0 and summary["min_clearance_m"] > 0
    assert summary["rtg"] == 9.5 and summary["rtg_switch"] == {"at_s": 1.0, "from": 9.5, "to": 16.5}
    assert summary["model"] == "models/dt-default"
    assert summary["command"] == "flightstack " + " ".join(argv)
    files = summary["files"]
    assert files["summary"] == str(out / "summary.json") and files["results"] == str(out / "results.json")
    assert files["plots"] == [str(out / "plots" / "random-1001.png"), str(out / "plots" / "rtg-switch-random-1001.png")]
    assert files["reference_episodes"] == []  # random worlds fly no DTW reference
    written = [files["summary"], files["results"], files["table"], files["episode"], *files["plots"]]
    assert all(Path(p).is_file() for p in written)
    results = json.loads((out / "results.json").read_text())
    assert results["episodes"][0]["flight_dist_m"] == summary["path_length_m"]
    printed = capsys.readouterr().out.splitlines()
    for path in written:
        assert sum(line.endswith(f": {path}") for line in printed) == 1  # one line per artefact


def test_sim_of_an_expert_names_no_rtg_or_model_and_tells_its_episode_from_the_reference(tmp_path,
                                                                                          short_sim_config):
    import json

    out = tmp_path / "sim"
    assert main(["sim", "--fast", "--planner", "ego", "--sim-config", str(short_sim_config), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["planner"] == "ego" and summary["rtg"] is None and summary["model"] is None
    assert summary["rtg_switch"] is None and summary["files"]["plots"] == [str(out / "plots" / "grid-1000.png")]
    assert summary["files"]["episode"] == str(out / "episodes" / "grid-1000-ego.json")
    assert summary["files"]["reference_episodes"] == [str(out / "episodes" / "grid-1000-medial.json")]


def test_sim_flies_the_vehicle_preset_it_is_given_and_names_it(tmp_path, capsys, short_sim_config):
    import json

    paths = {}
    for preset in ("ideal", "px4_sih"):
        out = tmp_path / preset
        assert main(["sim", "--fast", "--planner", "straight", "--dynamics", preset, "--sim-config",
                     str(short_sim_config), "--out", str(out)]) == 0
        assert json.loads((out / "summary.json").read_text())["dynamics"] == preset
        episode = json.loads((out / "summary.json").read_text())["files"]["episode"]
        paths[preset] = json.loads(Path(episode).read_text())["pos"]
    assert paths["ideal"] != paths["px4_sih"]  # another vehicle flew the same plans differently
    code, err = _run(["sim", "--fast", "--dynamics", "nope", "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and "no such preset" in err[0] and "px4_sih" in err[0]


def test_the_command_lines_names_are_the_simulators():
    """The command line names suites and map sources without importing the simulator (flightstack run)."""
    from flightstack.usage import SENSING_NAMES, SUITES
    from learning.planners import SENSING_NAMES as OFFLINE_SENSING
    from sim.worlds import SUITES as WORLD_SUITES

    assert SUITES == WORLD_SUITES and SENSING_NAMES == OFFLINE_SENSING
