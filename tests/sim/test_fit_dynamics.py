"""`flightstack fit-dynamics` (sim/fit.py, sim/logs.py): the fit recovers the sim's own thrust lag, delay and drag
from a log the sim wrote, as a flightstack .npz and as a PX4 ULog, and writes a preset that loads."""

import argparse
import dataclasses
import json
import struct
import sys

import numpy as np
import pytest

from flightstack import sim_cmds
from flightstack.usage import UsageError
from sim import references
from sim.dynamics import Multicopter
from sim.fit import fit_dynamics, fly_batch
from sim.logs import FlightLog, LogError, read_log, read_ulog, save_npz
from sim.presets import load_dynamics_preset

TRUE = {"tau_s": 0.2, "delay_s": 0.1, "drag_per_s": 0.9}
"""The vehicle the logs are flown with: px4_sih with these three replaced."""


@pytest.fixture(scope="module")
def base():
    """px4_sih without its estimator wander: the fit models none (with it, one 22 s slalom lands 20-50 % off,
    docs/decisions.md D59)."""
    return dataclasses.replace(load_dynamics_preset("px4_sih"), est_pos_std_m=0.0, est_vel_std_m_s=0.0)


@pytest.fixture(scope="module")
def flown(base):
    """A 22 s slalom at 1.2 m/s flown by the TRUE vehicle, every 100 Hz step recorded."""
    return references.flight_log(references.slalom(1.2), dataclasses.replace(base, **TRUE))


def _ulog_msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


SETPOINT_FORMAT = ("trajectory_setpoint:uint64_t timestamp;float[3] position;float[3] velocity;"
                   "float[3] acceleration;float[3] jerk;float yaw;float yawspeed;")
STATE_FORMAT = ("vehicle_local_position:uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;"
                "float ax;float ay;float az;")


def write_ulog(path, log: FlightLog, start_us: int = 1_000_000) -> None:
    """Write ``log`` as a minimal valid PX4 ULog (version 1), the way PX4's logger lays one out: the 16-byte header
    (magic ``ULog\\x01\\x12\\x35``, version, start time in µs), the 'B' flag-bits message (no flags), an 'F' format
    message per topic (the fields PX4's ``trajectory_setpoint`` and a subset of ``vehicle_local_position``), an 'A'
    add-logged-message per topic, then 'D' data messages in time order: a ``vehicle_local_position`` per sample
    and a ``trajectory_setpoint`` each time the setpoint changes (every other 100 Hz step for the 50 Hz stream),
    all fields float32, timestamps ``start_us`` + t in µs, yaw and jerk NaN (unused)."""
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", start_us))
    out += _ulog_msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    out += _ulog_msg("F", SETPOINT_FORMAT.encode())
    out += _ulog_msg("F", STATE_FORMAT.encode())
    out += _ulog_msg("A", struct.pack("<BH", 0, 0) + b"trajectory_setpoint")
    out += _ulog_msg("A", struct.pack("<BH", 0, 1) + b"vehicle_local_position")
    acc = np.gradient(log.vel, log.t_s, axis=0)
    nan3 = [float("nan")] * 3
    for i, t in enumerate(log.t_s):
        ts = start_us + round(t * 1e6)
        if i == 0 or not (np.array_equal(log.pos_sp[i], log.pos_sp[i - 1])
                          and np.array_equal(log.vel_sp[i], log.vel_sp[i - 1])):
            vals = [*log.pos_sp[i], *log.vel_sp[i], *log.acc_sp[i], *nan3, float("nan"), float("nan")]
            out += _ulog_msg("D", struct.pack("<HQ14f", 0, ts, *vals))
        out += _ulog_msg("D", struct.pack("<HQ9f", 1, ts, *log.pos[i], *log.vel[i], *acc[i]))
    path.write_bytes(bytes(out))


def _within_10_percent(fitted: dict) -> None:
    for name, true in TRUE.items():
        assert abs(fitted[name] / true - 1.0) <= 0.10, (name, fitted[name], true)


def test_batch_flight_is_the_sims_own_flight(base):
    """fly_batch flies several vehicles at once exactly as Multicopter flies each (ideal's jerk and acceleration
    limits and px4_sih's tilt limit both on the way)."""
    ref = references.stop_and_go(1.0, legs=1, stop_s=3.0)
    for vehicle in (base, load_dynamics_preset("ideal")):
        cands = [(0.2, 10, 0.9), (0.05, 0, 0.0), (0.35, 17, 2.0)]
        logs = [references.flight_log(ref, dataclasses.replace(vehicle, tau_s=t, delay_s=d / 100, drag_per_s=g))
                for t, d, g in cands]
        cost, out = fly_batch(vehicle, logs[0], *(np.array(c) for c in zip(*cands)), keep=True)
        assert cost[0] < 1e-20 < cost[1] and cost[2] > 1e-6
        for j, log in enumerate(logs):
            np.testing.assert_allclose(out[0, j], log.pos, atol=1e-9)
            np.testing.assert_allclose(out[1, j], log.vel, atol=1e-9)


def test_nan_position_setpoints_fly_velocity_control(base):
    """A velocity-only stream (position NaN, as PX4 offboard velocity control logs it): no position term."""
    cfg = dataclasses.replace(base, **TRUE)
    dyn = Multicopter(cfg, np.array([0.0, 0.0, -1.5]))
    n = 600
    t = np.arange(n) / cfg.rate_hz
    vel_sp = np.column_stack([np.sin(t), np.where(t > 2.0, 0.5, 0.0), np.zeros(n)])
    pos, vel = np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        pos[k], vel[k] = dyn.pos, dyn.vel
        dyn.step(dyn.pos.copy(), vel_sp[k], np.zeros(3))  # a position setpoint at the vehicle adds nothing
    log = FlightLog(t, np.full((n, 3), np.nan), vel_sp, np.full((n, 3), np.nan), pos, vel)
    cost, out = fly_batch(cfg, log, np.array([0.2]), np.array([10]), np.array([0.9]), keep=True)
    assert cost[0] < 1e-20
    np.testing.assert_allclose(out[0, 0], pos, atol=1e-9)


def test_fit_recovers_the_sims_parameters_from_its_own_log(base, flown, tmp_path):
    path = references.write_log(references.slalom(1.2), dataclasses.replace(base, **TRUE), tmp_path / "flight")
    assert path.name == "flight.npz"
    log = read_log(path)
    np.testing.assert_array_equal(log.pos, flown.pos)
    fit = fit_dynamics(log, base)
    _within_10_percent(fit.report["fitted"])
    assert fit.at_bound == ()
    assert fit.report["fit_vs_log"]["pos_rms_cm"] < 1.0
    # The fitted sim tracks the setpoints as the logged vehicle did (PX4-like: ~30 cm RMS, ~0.2 s lag).
    assert abs(fit.report["fit_vs_setpoints"]["rms_cm"] - fit.report["log_vs_setpoints"]["rms_cm"]) < 1.0
    assert 0.1 < fit.report["log_vs_setpoints"]["lag_s"] < 0.4
    other = fit_dynamics(log, base)
    assert other.report["fitted"] == fit.report["fitted"]  # deterministic


def test_reads_a_px4_ulog(flown, tmp_path):
    path = tmp_path / "flight.ulg"
    write_ulog(path, flown)
    log = read_ulog(path)
    np.testing.assert_allclose(log.t_s, flown.t_s + 1.0, atol=1e-6)
    for name in ("pos_sp", "vel_sp", "acc_sp", "pos", "vel"):
        np.testing.assert_allclose(getattr(log, name), getattr(flown, name), atol=1e-5, rtol=1e-6)


def _cli(argv):
    parser = argparse.ArgumentParser()
    sim_cmds.add_parsers(parser.add_subparsers(dest="cmd"))
    return sim_cmds.cmd_fit_dynamics(parser.parse_args(["fit-dynamics", *argv]))


def test_cli_fits_a_ulog_and_writes_a_preset_it_will_not_overwrite(flown, tmp_path, capsys):
    ulg, out = tmp_path / "flight.ulg", tmp_path / "dyn" / "mine.yaml"
    write_ulog(ulg, flown)
    assert _cli([str(ulg), "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    _within_10_percent(report["fitted"])
    assert report["samples"] == len(flown.t_s) and report["base"] == "px4_sih"
    assert report["log_vs_setpoints"]["rms_cm"] > 20.0 and report["fit_s"] < 20.0
    fitted = load_dynamics_preset(out)
    assert {k: getattr(fitted, k) for k in TRUE} == report["fitted"]
    assert dataclasses.replace(fitted, **TRUE) == dataclasses.replace(load_dynamics_preset("px4_sih"), **TRUE)
    assert out.read_text().startswith("# Fitted by `flightstack fit-dynamics")
    before = out.read_text()
    with pytest.raises(UsageError, match="--force"):
        _cli([str(ulg), "--out", str(out)])
    assert out.read_text() == before


def test_cli_refuses_bad_input(flown, tmp_path, monkeypatch):
    with pytest.raises(UsageError, match="no such file"):
        _cli([str(tmp_path / "missing.ulg")])
    (tmp_path / "flight.csv").write_text("t,x\n")
    with pytest.raises(UsageError, match="unknown log format"):
        _cli([str(tmp_path / "flight.csv")])
    (tmp_path / "junk.ulg").write_bytes(b"not a ulog at all")
    with pytest.raises(UsageError, match="not a readable ULog"):
        _cli([str(tmp_path / "junk.ulg")])
    short = FlightLog(*(a[:300] for a in (flown.t_s, flown.pos_sp, flown.vel_sp, flown.acc_sp, flown.pos,
                                          flown.vel)))
    with pytest.raises(UsageError, match="too short"):
        _cli([str(save_npz(short, tmp_path / "short.npz"))])
    n = 1000
    still = np.tile([0.0, 0.0, -1.5], (n, 1))
    hover = FlightLog(np.arange(n) / 100, still, np.zeros((n, 3)), np.zeros((n, 3)), still, np.zeros((n, 3)))
    with pytest.raises(UsageError, match="no motion"):
        _cli([str(save_npz(hover, tmp_path / "hover.npz"))])
    with pytest.raises(UsageError, match="--base"):
        _cli([str(tmp_path / "hover.npz"), "--base", "no_such_vehicle"])
    monkeypatch.setitem(sys.modules, "pyulog", None)  # as if the 'train' extra were not installed
    with pytest.raises(UsageError, match="needs pyulog"):
        _cli([str(tmp_path / "junk.ulg")])
    with pytest.raises(LogError, match="flightlog"):
        np.savez(tmp_path / "other.npz", t_s=np.arange(3.0))
        read_log(tmp_path / "other.npz")
