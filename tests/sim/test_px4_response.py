"""The px4_sih vehicle tracks the issue-26 reference streams as PX4 SIH does: lag 0.2-0.4 s, RMS within 30 %."""

import dataclasses

import numpy as np
import pytest

from learning.settings import load_sim_config
from sim import references
from sim.dynamics import DynamicsConfig
from sim.presets import load_dynamics_preset

PX4_RMS_CM = {"slalom_0.8": 32.0, "slalom_1.2": 41.0, "stop_and_go_1": 34.0}
"""PX4 SIH's position RMS on each stream (issue 26)."""


SEEDS = (0, 1, 2)
"""PX4's figures are means of 3 runs; so are these (the estimator's wander is seeded)."""


@pytest.fixture(scope="module")
def px4_figures():
    cfg = load_dynamics_preset("px4_sih")
    out = {}
    for ref in references.references():
        runs = [references.track(ref, cfg, seed) for seed in SEEDS]
        out[ref.name] = dataclasses.replace(runs[0], rms_cm=float(np.mean([r.rms_cm for r in runs])),
                                            lag_s=float(np.mean([r.lag_s for r in runs])))
    return out


@pytest.mark.parametrize("name", sorted(PX4_RMS_CM))
def test_px4_sih_lag_is_in_px4s_band(px4_figures, name):
    assert 0.2 <= px4_figures[name].lag_s <= 0.4


@pytest.mark.parametrize("name", sorted(PX4_RMS_CM))
def test_px4_sih_rms_is_within_30_percent_of_px4(px4_figures, name):
    assert abs(px4_figures[name].rms_cm / PX4_RMS_CM[name] - 1.0) <= 0.30


def test_ideal_tracks_several_times_more_tightly_than_px4_sih(px4_figures):
    ideal = DynamicsConfig()
    for ref in references.references():
        fig = references.track(ref, ideal)
        assert fig.rms_cm * 3 < px4_figures[ref.name].rms_cm
        assert fig.lag_s < 0.1


def test_px4_sih_is_the_default_vehicle_and_ideal_the_codes_defaults():
    from sim.presets import load_preset

    assert load_dynamics_preset("ideal") == DynamicsConfig()
    sim, preset = load_sim_config(), load_preset("px4_sih")
    assert sim.dynamics == preset.dynamics
    assert sim.episode.setpoints == preset.setpoints
    assert load_preset("ideal").setpoints.drag_ff_per_s == 0.0  # ideal: the plan as it is


def test_a_preset_loads_by_path_and_only_overrides(tmp_path):
    path = tmp_path / "v.yaml"
    path.write_text("dynamics:\n  tau_s: 0.3\n")
    assert load_dynamics_preset(path) == dataclasses.replace(DynamicsConfig(), tau_s=0.3)
    with pytest.raises(ValueError, match="no such preset"):
        load_dynamics_preset("no_such_vehicle")


def test_the_streams_are_at_flight_altitude_and_end_at_rest():
    for ref in references.references():
        np.testing.assert_allclose(ref.pos[:, 2], -references.ALTITUDE_M, atol=1e-9)
        assert np.linalg.norm(ref.vel[-1]) < 0.01
        np.testing.assert_allclose(ref.pos[-1], ref.stops[-1].point, atol=0.02)
    assert len(references.stop_and_go(1.0).stops) == 3


def test_the_figures_of_a_perfect_and_of_a_late_vehicle():
    ref = references.slalom(0.8)
    perfect = references.figures(ref, ref.pos)
    assert perfect.rms_cm == 0.0 and perfect.lag_s == 0.0
    late = np.concatenate([np.repeat(ref.pos[:1], 15, axis=0), ref.pos[:-15]])  # 0.3 s behind
    assert abs(references.figures(ref, late).lag_s - 0.3) < 0.011


def _step_response(preset: str) -> tuple[float, float]:
    """A 0.5 m position setpoint jump from hover, applied unsmoothed as PX4 offboard does: (time to 90 % in s,
    overshoot in cm)."""
    from sim.dynamics import Multicopter

    # The controller's own response: the estimator's wander (0.1 m) would swamp a 0.5 m step's overshoot.
    cfg = dataclasses.replace(load_dynamics_preset(preset), est_pos_std_m=0.0, est_vel_std_m_s=0.0)
    start = np.array([0.0, 0.0, -1.5])
    vehicle = Multicopter(cfg, start)
    x = []
    for _ in range(int(8.0 * cfg.rate_hz)):
        vehicle.step(start + np.array([0.5, 0.0, 0.0]), np.zeros(3), np.zeros(3))
        x.append(vehicle.pos[0] - start[0])
    x = np.asarray(x)
    return float((np.argmax(x >= 0.45) + 1) / cfg.rate_hz), float((x.max() - 0.5) * 100.0)


def test_a_half_metre_setpoint_jump_reaches_90_percent_in_px4s_time():
    t90, _ = _step_response("px4_sih")
    assert 2.7 - 0.9 <= t90 <= 2.7 + 0.9  # PX4 SIH: 2.7 ± 0.9 s


@pytest.mark.xfail(strict=True, reason="3.4 cm against PX4's 14 ± 8 cm: the calibration went to the tracking "
                   "figures, not the step (D58)")
def test_a_half_metre_setpoint_jump_overshoots_as_px4s():
    _, overshoot = _step_response("px4_sih")
    assert 14.0 - 8.0 <= overshoot <= 14.0 + 8.0


def test_feeding_the_drag_forward_halves_px4_sihs_lag_and_cuts_its_error():
    """px4_sih's own setpoint feed-forward (its ``setpoints:`` section) against the plain stream (D59)."""
    from sim.dynamics import Multicopter
    from sim.presets import load_preset

    preset = load_preset("px4_sih")
    assert preset.setpoints.drag_ff_per_s == preset.dynamics.drag_per_s  # the vehicle's drag, fed forward
    ref = references.slalom(1.2)
    plain = references.figures(ref, references.fly(ref, preset.dynamics))
    # What control.setpoints.sample sends (tested in tests/control), on the stream's own 50 Hz samples.
    dyn = Multicopter(preset.dynamics, ref.pos[0])
    flown = np.empty_like(ref.pos)
    lead_idx = round(preset.setpoints.lead_s * references.SETPOINT_HZ)
    for j in range(len(ref.t_s)):
        flown[j] = dyn.pos
        k = min(j + lead_idx, len(ref.t_s) - 1)
        for _ in range(round(preset.dynamics.rate_hz / references.SETPOINT_HZ)):
            dyn.step(ref.pos[k], ref.vel[k], ref.acc[k] + preset.setpoints.drag_ff_per_s * ref.vel[k])
    fed = references.figures(ref, flown)
    assert fed.lag_s < 0.5 * plain.lag_s
    assert fed.rms_cm < 0.75 * plain.rms_cm
