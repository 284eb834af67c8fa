"""The deployment files: the systemd unit keeps what the vehicle relies on (notify + watchdog, restart, hardening,
no telemetry), systemd itself accepts it, mavlink-router's example feeds the port the application listens on, and
the Jetson's requirement list is the base install with its markers evaluated for aarch64."""

from __future__ import annotations

import configparser
import importlib.util
import json
import shutil
import subprocess
from pathlib import Path
from urllib.parse import urlparse

import pytest

ROOT = Path(__file__).resolve().parent.parent
UNIT = ROOT / "systemd" / "flightstack.service"
ROUTER = ROOT / "systemd" / "mavlink-router.conf"
SYSTEM_UNIT_DIRS = (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system"))


def unit_entries(text: str) -> dict[str, dict[str, list[str]]]:
    """A unit file as {section: {key: [values in order]}} (systemd keys may repeat: Environment=, After=)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = out.setdefault(line[1:-1], {})
            continue
        assert section is not None, f"{line!r} before any [section]"
        key, _, value = line.partition("=")
        section.setdefault(key.strip(), []).append(value.strip())
    return out


def seconds(text: str) -> float:
    """A systemd time span with one unit or none (seconds): ``2``, ``2s``, ``500ms``, ``1min``."""
    for suffix, scale in (("ms", 1e-3), ("min", 60.0), ("s", 1.0)):
        if text.endswith(suffix):
            return float(text[: -len(suffix)]) * scale
    return float(text)


@pytest.fixture(scope="module")
def unit() -> dict[str, dict[str, list[str]]]:
    return unit_entries(UNIT.read_text())


def test_the_unit_is_a_notify_service_that_systemd_kills_when_it_hangs(unit):
    svc = unit["Service"]
    assert svc["Type"] == ["notify"]
    assert svc["NotifyAccess"] == ["main"], "only the application's own process may send READY/WATCHDOG"
    assert 0 < seconds(svc["WatchdogSec"][-1]) <= 2.0, "a hung application must die within 2 s (MAVSDK re-sends)"
    assert svc["Restart"] == ["on-failure"]


def test_the_unit_starts_after_mavlink_router_as_the_flightstack_user(unit):
    u, svc = unit["Unit"], unit["Service"]
    assert "mavlink-router.service" in " ".join(u.get("After", [])).split()
    assert "mavlink-router.service" in " ".join(u.get("Wants", [])).split()
    assert svc["User"] == ["flightstack"]
    assert {"dialout", "video", "plugdev"} <= set(" ".join(svc["SupplementaryGroups"]).split())
    exec_start = svc["ExecStart"][-1].split()
    assert exec_start[0].endswith("/bin/flightstack") and exec_start[1] == "run" and "--config" in exec_start


def test_the_unit_is_hardened_and_sends_no_telemetry(unit):
    svc = unit["Service"]
    assert svc["NoNewPrivileges"] == ["yes"]
    assert svc["ProtectSystem"] == ["strict"]
    assert svc["PrivateTmp"] == ["yes"]
    assert svc.get("ProtectHome", ["no"])[-1] in ("yes", "read-only", "tmpfs")
    writable = " ".join(svc.get("ReadWritePaths", [])).split()
    assert writable, "ProtectSystem=strict: the logs and recordings need ReadWritePaths="
    env = {kv.split("=", 1)[0]: kv.split("=", 1)[1] for e in svc["Environment"] for kv in e.split()}
    assert env.get("ORT_DISABLE_TELEMETRY") == "1"


def _system_unit_dir() -> Path | None:
    return next((d for d in SYSTEM_UNIT_DIRS if (d / "sysinit.target").exists()), None)


def _verify(root: Path, name: str, text: str) -> subprocess.CompletedProcess:
    """``systemd-analyze verify`` of a unit with ``text`` inside ``root``, a copy of this machine's system units and
    a stand-in for the unit's ExecStart= program (verify checks that it exists and is executable)."""
    (root / "etc/systemd/system").mkdir(parents=True, exist_ok=True)
    (root / "etc/systemd/system" / name).write_text(text)
    exe = root / unit_entries(text)["Service"]["ExecStart"][-1].split()[0].lstrip("-@:+!").lstrip("/")
    exe.parent.mkdir(parents=True, exist_ok=True)
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    return subprocess.run(["systemd-analyze", "verify", f"--root={root}", name], capture_output=True, text=True,
                          timeout=60, check=False)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed here")
def test_systemd_analyze_verify_accepts_the_unit(tmp_path):
    units = _system_unit_dir()
    if units is None:
        pytest.skip("no system unit directory with sysinit.target to verify against")
    shutil.copytree(units, tmp_path / "usr/lib/systemd/system", symlinks=True)
    done = _verify(tmp_path, "flightstack.service", UNIT.read_text())
    # verify exits 0 on an unknown key or a value it cannot parse, and only says so: any word from it is a failure
    assert done.returncode == 0 and not (done.stdout + done.stderr).strip(), done.stdout + done.stderr
    planted = UNIT.read_text().replace("WatchdogSec=2", "WatchdogSec=two\nWatchdogSeconds=2")
    bad = _verify(tmp_path, "planted.service", planted)
    assert "WatchdogSeconds" in bad.stderr and "two" in bad.stderr, bad.stderr


def test_mavlink_router_feeds_the_port_the_application_listens_on():
    import yaml

    conf = configparser.ConfigParser(interpolation=None)
    conf.read_string(ROUTER.read_text())
    sections = {name.split()[0]: [] for name in conf.sections()}
    for name in conf.sections():
        sections[name.split()[0]].append(conf[name])
    (uart,) = sections["UartEndpoint"]
    assert uart["Device"] == "/dev/ttyTHS1" and uart["Baud"] == "921600"
    udp = {(e["Mode"].lower(), e["Address"], int(e["Port"])) for e in sections["UdpEndpoint"]}
    link = urlparse(yaml.safe_load((ROOT / "config" / "onboard.yaml").read_text())["link"]["url"])
    assert link.scheme == "udpin", "the application listens; mavlink-router sends to it (Mode = Normal)"
    assert ("normal", "127.0.0.1", link.port) in udp, f"config/onboard.yaml listens on {link.port}; router: {udp}"
    assert ("server", "0.0.0.0", 14550) in udp, "QGroundControl's endpoint"


def _requirements_script():
    spec = importlib.util.spec_from_file_location("onboard_requirements", ROOT / "scripts" / "onboard_requirements.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_jetson_list_evaluates_markers_for_aarch64_and_every_line_is_pinned():
    script = _requirements_script()
    pyproject = ROOT / "pyproject.toml"
    jetson = script.requirements(pyproject, ["realsense"], script.target_environment("aarch64", "3.10.12"))
    names = [line.split(">")[0].split("=")[0].split("<")[0] for line in jetson]
    assert "open3d" in names and "open3d-cpu" not in names, jetson
    assert "pyrealsense2" in names
    pc = script.requirements(pyproject, [], script.target_environment("x86_64", "3.11.7"))
    assert any(r.startswith("open3d-cpu") for r in pc) and not any(r.startswith("open3d>") for r in pc), pc
    pins = {line.split("==")[0].lower() for line in (ROOT / "constraints-onboard.txt").read_text().splitlines()
            if "==" in line and not line.startswith("#")}
    assert {n.lower() for n in names} <= pins, f"constraints-onboard.txt lacks {set(names) - pins}"


def test_the_pin_check_names_what_constraints_onboard_does_not_pin(tmp_path):
    script = _requirements_script()
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"install": [{"metadata": {"name": "NumPy", "version": "2.2.6"}},
                                              {"metadata": {"name": "scipy", "version": "9.9"}},
                                              {"metadata": {"name": "left_out", "version": "1"}}]}))
    assert script.unpinned(report, ROOT / "constraints-onboard.txt") == ["scipy==9.9", "left_out==1"]
