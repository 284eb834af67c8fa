"""Collection settings: what decides whether a directory may be resumed."""

import dataclasses

import pytest

from learning.collect import CollectConfig
from learning.collection import SETTINGS_FILE, CollectError, _experts_view, _settings, prepare
from learning.planners import PlannersConfig
from learning.settings import SimConfig


def _of(pcfg: PlannersConfig | None = None, sim: SimConfig | None = None) -> dict:
    return _settings(["grid"], 0, "oracle", CollectConfig(), sim or SimConfig(), pcfg or PlannersConfig())


def test_dt_runtime_settings_do_not_block_a_resume(tmp_path):
    base = PlannersConfig()
    prepare(tmp_path, _of(base))
    retuned_dt = dataclasses.replace(base, dt=dataclasses.replace(base.dt, threads=base.dt.threads + 1))
    assert _of(retuned_dt) == _of(base)  # only the DT reads it: the settings that decide a resume are the same
    before = (tmp_path / SETTINGS_FILE).read_bytes()
    prepare(tmp_path, _of(retuned_dt))  # the experts fly the same: resumes, the settings left as they were
    assert (tmp_path / SETTINGS_FILE).read_bytes() == before


def test_expert_settings_block_a_resume(tmp_path):
    base = PlannersConfig()
    prepare(tmp_path, _of(base))
    retuned_ego = dataclasses.replace(base, ego=dataclasses.replace(base.ego, speed_m_s=base.ego.speed_m_s + 0.1))
    with pytest.raises(CollectError, match="planners differ"):
        prepare(tmp_path, _of(retuned_ego))


def test_episode_settings_block_a_resume(tmp_path):
    base = SimConfig()
    prepare(tmp_path, _of(sim=base))
    prepare(tmp_path, _of(sim=base))
    longer = dataclasses.replace(base, episode=dataclasses.replace(
        base.episode, time_limit_s=base.episode.time_limit_s + 1))
    with pytest.raises(CollectError, match="sim differ"):
        prepare(tmp_path, _of(sim=longer))


@dataclasses.dataclass(frozen=True)
class _Section:
    shared: float = 1.0
    dt_only: float = dataclasses.field(default=2.0, metadata={"dt_only": True})
    later: float = dataclasses.field(default=0.0, metadata={"off": 0.0})


def test_the_experts_view_leaves_out_dt_only_settings_and_later_ones_while_off():
    assert _experts_view(_Section()) == {"shared": 1.0}
    assert _experts_view(_Section(dt_only=5.0)) == {"shared": 1.0}  # only the DT reads it: never recorded
    assert _experts_view(_Section(later=0.1)) == {"shared": 1.0, "later": 0.1}  # on: it changes the flights


def test_a_style_can_tie_the_experts_speed_to_their_margin():
    from learning.collect import TrajectoryJob, draw_style, styled
    from learning.planners import make_planner

    jobs = [TrajectoryJob(i, "grid", 7 + i // 10, expert, "oracle") for i in range(40)
            for expert in ("medial", "ego", "vigo")]
    tied = CollectConfig()  # wide margins fly 0.6 m/s, close ones 1.1 m/s
    plain = dataclasses.replace(tied, style_speed_m_s=(0.8, 0.8))
    assert all("speed_m_s" not in draw_style(j, plain) for j in jobs)  # equal speeds: the margin alone
    base = PlannersConfig()
    for job in jobs:
        style = draw_style(job, tied)
        assert style["style"] == draw_style(job, plain)["style"]  # the same draw, only a speed added
        assert style["speed_m_s"] == pytest.approx(1.1 - 0.5 * style["style"], abs=1e-4)  # close margin: fast
        cfg = make_planner(job.expert, styled(base, job.expert, style)).cfg
        assert cfg.speed_m_s == style["speed_m_s"]
        margin = next(k for k in style if k not in ("style", "speed_m_s"))
        assert getattr(cfg, margin) == style[margin]
    styles = [draw_style(j, tied) for j in jobs]
    assert min(s["speed_m_s"] for s in styles) < 0.7 and max(s["speed_m_s"] for s in styles) > 1.0


def test_collect_flies_the_planners_config_it_is_given(tmp_path, monkeypatch, capsys):
    import learning.collection as collection
    from flightstack.cli import main

    seen = {}

    def fake_collect(n, suites, out, seed, sensing, workers, cfg, sim, pcfg, **kw):
        seen["pcfg"] = pcfg
        return {"trajectories": n, "steps": 0, "bytes_per_step": 0.0, "digest": "d", "per_expert": {}}

    monkeypatch.setattr(collection, "collect", fake_collect)
    p = tmp_path / "planners.yaml"
    p.write_text("dt:\n  threads: 2\nego:\n  speed_m_s: 0.7\n")
    args = ["collect", "--trajectories", "1", "--out", str(tmp_path / "d"), "--no-progress"]
    assert main([*args, "--planners-config", str(p)]) == 0
    assert seen["pcfg"].dt.threads == 2 and seen["pcfg"].ego.speed_m_s == 0.7
    assert main(args) == 0 and seen["pcfg"] == PlannersConfig()  # without it: config/planners.yaml
    p.write_text("ego:\n  speed: 0.7\n")
    capsys.readouterr()
    assert main([*args, "--planners-config", str(p)]) == 2
    assert "ego.speed: unknown key" in capsys.readouterr().err
