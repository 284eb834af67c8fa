"""systemd's notify protocol against real AF_UNIX datagram sockets: a path and an abstract (@) name."""

from __future__ import annotations

import os
import socket
import uuid

import pytest

from safety.notify import Notifier, notify, notify_address


@pytest.fixture
def listener(tmp_path):
    """(NOTIFY_SOCKET value, receive()) for a datagram socket bound at a path; closed afterwards."""
    path = tmp_path / "notify.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(1.0)
    try:
        yield str(path), lambda: s.recv(4096).decode()
    finally:
        s.close()


def test_notify_sends_one_datagram_to_a_path_socket(listener):
    addr, recv = listener
    assert notify("READY=1\nSTATUS=booting", {"NOTIFY_SOCKET": addr})
    assert recv() == "READY=1\nSTATUS=booting"


def test_notify_reaches_an_abstract_socket():
    name = f"flightstack-test-{uuid.uuid4().hex}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        s.bind("\0" + name)
        s.settimeout(1.0)
        env = {"NOTIFY_SOCKET": "@" + name}
        assert notify_address(env) == "\0" + name
        n = Notifier(env)
        try:
            assert n.status("PLANNING: offboard\n planning")
            assert s.recv(4096) == b"STATUS=PLANNING: offboard planning"  # one line
        finally:
            n.close()


def test_without_notify_socket_everything_is_a_no_op(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert not notify("READY=1")
    n = Notifier()
    assert not n.enabled and not n.ready() and not n.watchdog(0.0) and n.sent == 0
    assert notify_address({"NOTIFY_SOCKET": "vsock:2:1234"}) is None  # not an AF_UNIX address


def test_a_socket_nobody_listens_on_fails_quietly(tmp_path):
    env = {"NOTIFY_SOCKET": str(tmp_path / "nobody.sock")}
    assert not notify("READY=1", env)
    n = Notifier(env)
    assert not n.ready() and n.sent == 0
    n.close()


def test_notifier_ready_status_and_rate_limited_watchdog(listener):
    addr, recv = listener
    n = Notifier({"NOTIFY_SOCKET": addr, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())})
    try:
        assert n.watchdog_interval_s == 1.0  # half of WatchdogSec=2 s
        assert not n.watchdog(0.0)  # not before READY=1
        assert n.ready("CONNECTED: vehicle on udpin://0.0.0.0:14540")
        assert recv() == "READY=1\nSTATUS=CONNECTED: vehicle on udpin://0.0.0.0:14540"
        assert n.watchdog(10.0) and recv() == "WATCHDOG=1"
        assert not n.watchdog(10.5)  # within the interval: nothing sent
        assert n.watchdog(11.0) and recv() == "WATCHDOG=1"
        assert n.sent == 3
    finally:
        n.close()
    other = Notifier({"NOTIFY_SOCKET": addr, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"})
    assert other.watchdog_interval_s == 1.0  # another process's watchdog: the default interval
    other.close()


def test_the_application_reports_ready_status_and_pings_only_while_fresh(flight_rig, monkeypatch, tmp_path):
    """READY=1 at CONNECTED, STATUS= at each transition, WATCHDOG=1 while telemetry is fresh and not while the
    vehicle's link drops, STOPPING=1 at the end (rig: conftest.py)."""
    import threading
    import time

    from flightstack.app import Mode

    path = str(tmp_path / "systemd.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.05)
    got: list[tuple[float, str]] = []
    quit_ = threading.Event()

    def read() -> None:
        while not quit_.is_set():
            try:
                got.append((time.monotonic(), sock.recv(4096).decode()))
            except TimeoutError:
                continue

    reader = threading.Thread(target=read, name="test-systemd", daemon=True)
    reader.start()
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "100000")  # ping every 0.05 s at most
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    try:
        rig = flight_rig(mission={"autostart": False})
        rig.wait_mode(Mode.READY, 15.0)
        time.sleep(0.5)
        t_stall = time.monotonic()
        rig.px4.drop_api_link(1.5)  # no telemetry reaches the application
        time.sleep(2.2)
        rig.close()
        time.sleep(0.2)
    finally:
        quit_.set()
        reader.join(2.0)
        sock.close()
    texts = [m for _, m in got]
    assert texts[0] == f"STATUS=CONNECTED: vehicle on {rig.cfg.link.url}"
    assert texts[1] == f"READY=1\nSTATUS=CONNECTED: vehicle on {rig.cfg.link.url}"
    assert any(m.startswith("STATUS=READY: PX4 healthy") for m in texts)
    assert texts[-1] == "STOPPING=1"
    pings = [t for t, m in got if m == "WATCHDOG=1"]
    before = [t for t in pings if t < t_stall]
    assert len(before) >= 5
    # telemetry 0.25 s old from +0.25 s on, back at +1.5 s (pings follow freshness itself, not the hysteresis)
    silent = [t for t in pings if t_stall + 0.4 < t < t_stall + 1.45]
    assert silent == [], [round(t - t_stall, 2) for t in silent]
    assert any(t_stall + 1.5 < t < t_stall + 2.0 for t in pings)  # fresh again: pings again
