"""The report's claims read the figures they name (the clearance trend is judged per metre of path), and the
README's shipped-model figures are the ones the report measured."""

import json
import shutil
from pathlib import Path

from learning.results import README_BEGIN, README_END, _clearance_md, check_claims, readme_block, write_readme_block


def _summary(per_metre, per_second):
    rows = {}
    for i, (pm, ps) in enumerate(zip(per_metre, per_second)):
        v = {"dtw_error_m": 0.5, "obs_count": 4.0, "flight_time_s": 50.0 - i, "mean_clearance_m": pm,
             "mean_clearance_time_m": ps, "episodes": 10, "successes": 10, "collisions": 0, "own_frac_all": 0.95}
        rows[f"dt@{10 + i}"] = {"grid": dict(v), "random": dict(v)}
    ego = {"dtw_error_m": 0.2, "obs_count": 3.0, "flight_time_s": 45.0, "mean_clearance_m": 1.0,
           "mean_clearance_time_m": 1.0, "episodes": 10, "successes": 10, "collisions": 0}
    return {"summary": {**rows, "ego": {"grid": dict(ego), "random": dict(ego)}}}


def _trend(claims, suite):
    return next(c for c in claims if c["claim"].startswith(f"{suite}: over"))


def test_the_clearance_trend_is_judged_per_metre_and_shows_the_per_second_figure():
    falling, rising = [1.5, 1.4, 1.3, 1.2, 1.1], [1.1, 1.2, 1.3, 1.4, 1.5]
    claims = check_claims(_summary(falling, rising))
    trend = _trend(claims, "grid")
    assert trend["holds"] is True
    assert "mean clearance) = -1.0" in trend["measured"] and "per second of flight: 1.0" in trend["measured"]
    assert _trend(check_claims(_summary(rising, falling)), "random")["holds"] is False


def _claim(claims, start):
    return next(c for c in claims if c["claim"].startswith(start))


def test_the_rtg_trend_must_be_strong_not_only_negative():
    s = _summary([1.5, 1.4, 1.3, 1.2, 1.1], [1.0] * 5)
    s["summary"]["dt@11"]["grid"]["flight_time_s"] = 45.0  # times 50, 45, 48, 47, 46: Spearman -0.4
    assert "flight time) = -0.4" in _trend(check_claims(s), "grid")["measured"]
    assert _trend(check_claims(s), "grid")["holds"] is False
    assert _trend(check_claims(s), "random")["holds"] is True


def test_every_rtg_must_reach_its_goals_without_collision_flying_its_own_plans():
    s = _summary([1.5, 1.4, 1.3, 1.2, 1.1], [1.0] * 5)
    claims = check_claims(s)
    assert _claim(claims, "at every RTG ≥ 95 % goals")["holds"] is True
    assert _claim(claims, "at every RTG the model's own plan")["holds"] is True
    s["summary"]["dt@12"]["random"].update(successes=9)  # 19/20 over both suites: still 95 %
    s["summary"]["dt@13"]["grid"].update(own_frac_all=0.89)
    claims = check_claims(s)
    assert _claim(claims, "at every RTG ≥ 95 % goals")["holds"] is True
    own = _claim(claims, "at every RTG the model's own plan")
    assert own["holds"] is False and "RTG 13: 89 %" in own["measured"]
    s["summary"]["dt@14"]["grid"].update(collisions=1)
    assert _claim(check_claims(s), "at every RTG ≥ 95 % goals")["holds"] is False


def test_the_clearance_table_has_both_means_per_row():
    lines = _clearance_md(_summary([1.5, 1.4, 1.3, 1.2, 1.1], [1.1, 1.2, 1.3, 1.4, 1.5]), ["dt@10", "ego", "vigo"])
    assert lines[2].endswith("| 1.500 | 1.100 | 1.500 | 1.100 |")
    assert "| 1.000 | 1.000 | 1.000 | 1.000 |" in lines[3]
    assert lines[4].endswith("| — | — | — | — |")  # a row that was not flown


def _evaluation():
    s = _summary([1.5, 1.4, 1.3, 1.2, 1.1], [1.1, 1.2, 1.3, 1.4, 1.5])["summary"]
    for i, per in enumerate(s.values()):
        for v in per.values():
            v.update(successes=10 - i % 2, own_frac_all=0.5 + 0.1 * i)
    s["straight@0.8"] = {"grid": {**s["ego"]["grid"], "own_frac_all": 1.0}}  # the configured speed
    s["straight@1.2"] = {"grid": {**s["ego"]["grid"], "own_frac_all": 1.0}}
    return {"seeds": [900000, 900009], "summary": {"camera": s}}


def test_the_readme_block_gives_the_knob_ends_every_flown_expert_and_the_baseline(tmp_path):
    block = readme_block(_evaluation(), "flightstack results --out r.md")
    assert block[0] == README_BEGIN and block[-1] == README_END
    rows = [ln for ln in block if ln.startswith("| ") and not ln.startswith("| Method")]
    assert [r.split(" | ")[0] for r in rows] == ["| DT (RTG = 10)", "| DT (RTG = 14)", "| EGO-style",
                                                 "| Straight (0.8 m/s)"]
    assert rows[0].endswith("| 50 % |") and rows[-1].endswith("| — | — | — | 100 % |")  # no random row flown
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{README_BEGIN}\nstale\n{README_END}\n\nafter\n")
    write_readme_block(readme, block)
    text = readme.read_text()
    assert "stale" not in text and text.startswith("# x\n\n") and text.endswith("\n\nafter\n")
    assert text.count(README_BEGIN) == 1 and "| DT (RTG = 14) |" in text


def test_the_readme_is_a_short_users_guide_whose_figures_come_from_the_shipped_models_evaluation():
    root = Path(__file__).resolve().parents[2]
    text = (root / "README.md").read_text()
    assert len(text.splitlines()) <= 150 and "make sim" in text and "make test" in text
    evaluation = json.loads((root / "models" / "dt-default" / "evaluation.json").read_text())
    block = "\n".join(readme_block(evaluation, evaluation["command"]))
    assert block in text, "README's shipped-model figures are stale: run `flightstack results --readme README.md`"


def test_the_report_draws_the_frontier_and_names_the_runtime_it_flew(tmp_path, monkeypatch):
    import learning.bench
    from learning import results
    from learning.planners import load_planners_config
    from learning.settings import load_sim_config

    flown = []

    def fake_eval(planners, suites, episodes, seed, out, workers, sensing, sim, pcfg, command="", dt=None,
                  straight_speeds=(), resume=False):
        flown.append((sensing, straight_speeds))
        s = _summary([1.5, 1.4, 1.3, 1.2, 1.1], [1.0] * 5)["summary"]
        for v in straight_speeds:
            s[f"straight@{v:g}"] = {suite: {**s["ego"][suite], "flight_time_s": 60.0 / v} for suite in suites}
        keys = ("flight_dist_m", "avg_vel_m_s", "min_clearance_m_worst", "track_p99_m_mean", "plan_ms_mean",
                "realtime_factor", "progress_mean", "flight_dist_all_m", "near_time_frac_all",
                *(f"{k}_frac_all" for k, _ in results.PROVENANCE))
        for per in s.values():
            for v in per.values():
                v.update({k: v.get(k, 0.5) for k in keys})
        return {"summary": s, "command": command, "episodes": []}

    monkeypatch.setattr(results, "run_eval", fake_eval)
    monkeypatch.setattr(learning.bench, "bench_dt", lambda model, steps: {"dt_step_ms": 1.0, "plan_step_ms": 2.0})
    model = tmp_path / "model"  # the report writes the model's evaluation.json: a copy of the shipped card
    model.mkdir()
    shutil.copy(Path(__file__).resolve().parents[2] / "models" / "dt-default" / "card.json", model)
    out = tmp_path / "report.md"
    pcfg = load_planners_config()
    report = results.build_report(model, (10, 11, 12, 13, 14), 1, 1, tmp_path / "runs", out, load_sim_config(), pcfg,
                                  (15.0, 10.0, 14.0))
    assert json.loads((model / "evaluation.json").read_text())["claims"] == report["claims"]
    assert flown[0] == ("camera", results.STRAIGHT_SPEEDS) and flown[1] == ("oracle", ())
    text = out.read_text()
    for suite in ("grid", "random"):
        assert (tmp_path / "report" / f"frontier-{suite}.png").stat().st_size > 10_000
        assert f"![frontier-{suite}.png](report/frontier-{suite}.png)" in text
    frontier = [c for c in report["claims"]["camera"] if "for every straight speed" in c["claim"]]
    assert len(frontier) == 2 and not any("straight speed" in c["claim"] for c in report["claims"]["oracle"])
    assert f'"guide_clearance_m": {pcfg.dt.guide_clearance_m}' in text and '"gate"' in text  # the runtime flown, named
    assert "| Straight (0.6 m/s) |" in text and "--straight-speeds 0.6,0.8,1,1.2" in text
