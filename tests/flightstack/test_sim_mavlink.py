"""`flightstack sim`: the onboard application, unchanged, flying a short world through the simulated PX4 over
MAVLink on loopback (in a process of its own, or started as `flightstack vehicle` and reached with --vehicle)."""

import json
import os
import signal
import subprocess
import sys

import pytest
import yaml

from core.config import CONFIG_DIR
from flightstack.cli import main
from flightstack.sim_flight import free_udp_port

FLOW = ["BOOT", "CONNECTED", "READY", "ARMING", "TAKEOFF", "PLANNING", "HOLD", "LANDING", "DONE"]


@pytest.fixture(scope="module")
def short_world(tmp_path_factory):
    """config/sim.yaml with the worlds cut to 16 m (a 6 m flight through the first pillars): ~25 s real time."""
    data = yaml.safe_load((CONFIG_DIR / "sim.yaml").read_text())
    data["worlds"]["layout"].update(length_m=16.0, lateral_spread_m=1.0)
    data["worlds"]["grid"]["field_start_m"] = 7.0
    path = tmp_path_factory.mktemp("short") / "sim.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _check_flight(out):
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is True and summary["collided"] is False, summary
    assert [t["to"] for t in summary["mode_transitions"]] == FLOW[1:]
    assert all(t["cause"] for t in summary["mode_transitions"])
    assert summary["min_clearance_m"] > 0.25 and summary["flight_dist_m"] > 5.0
    assert 45.0 < summary["setpoint_rate_hz"] < 55.0 and summary["n_plans"] >= 5
    assert all(os.path.isfile(p) for p in summary["files"].values())
    return summary


@pytest.mark.parametrize("planner", ["ego", "dt"])
def test_sim_flies_the_onboard_stack_through_offboard_to_the_goal(planner, short_world, tmp_path):
    out = tmp_path / planner
    flags = ["--record", str(tmp_path / "f.mcap")] if planner == "dt" else []
    assert main(["sim", "--planner", planner, *flags, "--sim-config", str(short_world), "--out", str(out),
                 "--quiet"]) == 0
    summary = _check_flight(out)
    assert summary["setpoints_measured_at"] == "the simulated PX4, on arrival"
    modes = [t["new"] for t in summary["vehicle_transitions"]]
    assert "OFFBOARD" in modes and modes[-1] in ("LAND", "HOLD")  # PX4 itself went through offboard
    if planner == "dt":
        assert summary["rtg"] is not None and summary["model"] == "models/dt-default"
        _check_replay(tmp_path / "f.mcap", tmp_path, summary)


def _check_replay(recording, tmp_path, summary):
    """The recording replays to the same plans (exit 0); a lower speed limit is a per-step diff (exit 1)."""
    (rec,) = summary["recordings"]
    assert rec["dropped"] == 0 and rec["error"] is None and rec["path"] == str(recording)
    n_plans = summary["n_plans"]
    assert main(["replay", str(recording), "--out", str(tmp_path / "same")]) == 0
    same = json.loads((tmp_path / "same" / "replay.json").read_text())["summary"]
    assert same["steps"] == n_plans and same["identical_steps"] == n_plans and same["frames_fused"] > 20
    other = tmp_path / "gate.yaml"
    other.write_text("planner:\n  speed_max_m_s: 0.4\n")  # the gate then refuses what flew
    assert main(["replay", str(recording), "--onboard-config", str(other), "--out", str(tmp_path / "other")]) == 1
    diff = json.loads((tmp_path / "other" / "replay.json").read_text())
    assert diff["summary"]["differing_steps"] > 0 and diff["diffs"][0]["what"]
    assert "## Steps that differ" in (tmp_path / "other" / "replay.md").read_text()


def test_sim_flies_an_external_vehicle_process(short_world, tmp_path):
    api, gcs = free_udp_port(), free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "flightstack.cli", "vehicle", "--api-port", str(api),
                             "--gcs-port", str(gcs)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()  # one line when ready
        assert "simulated PX4 ready" in line, line
        out = tmp_path / "external"
        assert main(["sim", "--planner", "ego", "--vehicle", f"udpin://127.0.0.1:{api}", "--sim-config",
                     str(short_world), "--out", str(out), "--quiet", "--record", str(tmp_path / "x.mcap")]) == 0
        summary = _check_flight(out)
        assert summary["setpoints_measured_at"] == "the companion, on sending"
        assert summary["vehicle"] == f"udpin://127.0.0.1:{api}"
        assert main(["replay", str(tmp_path / "x.mcap"), "--out", str(tmp_path / "replay")]) == 0
        replayed = json.loads((tmp_path / "replay" / "replay.json").read_text())["summary"]
        assert replayed["identical_steps"] == summary["n_plans"] == replayed["steps"]
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0


@pytest.mark.parametrize("argv, message", [
    (["sim", "--sensing", "oracle"], "--sensing oracle: the onboard stack sees through its camera"),
    (["sim", "--fast", "--vehicle", "udpin://0.0.0.0:14540"], "--vehicle: the in-process loop (--fast)"),
    (["sim", "--rtg-switch", "15:9.5:16.5", "--vehicle", "udpin://0.0.0.0:14540"], "--rtg-switch: with --vehicle"),
    (["sim", "--fast", "--record", "f.mcap"], "--record/--rerun: the flight recorder records the onboard application"),
])
def test_sim_refuses_what_the_mavlink_flight_cannot_do(argv, message, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    assert message in capsys.readouterr().err
