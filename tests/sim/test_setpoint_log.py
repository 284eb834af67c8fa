"""The simulated PX4's record of setpoint arrivals: rates and intervals over a window, between two stamps."""

import pytest

from sim.vehicle_link import SetpointLog


def _log(stamps):
    log = SetpointLog()
    for t in stamps:
        log.add(t)
    return log


def test_between_keeps_only_the_arrivals_inside_its_stamps():
    fast = [10.0 + 0.02 * i for i in range(51)]  # 50 Hz for 1 s
    slow = [11.0 + 0.05 * i for i in range(1, 41)]  # then 20 Hz for 2 s (MAVSDK's re-sending)
    log = _log(fast + slow)
    inside = log.stats(between=(10.0, 11.0), now_s=20.0)
    assert inside["count"] == 51 and inside["rate_hz"] == pytest.approx(50.0)
    assert inside["interval_max_s"] == pytest.approx(0.02)
    whole = log.stats(now_s=20.0)
    assert whole["count"] == 91 and whole["rate_hz"] < 35.0 and whole["interval_max_s"] == pytest.approx(0.05)
    assert log.stats(between=(12.0, 12.04), now_s=20.0)["count"] == 1
    empty = log.stats(between=(20.0, 21.0), now_s=22.0)
    assert empty["count"] == 0 and empty["rate_hz"] is None


def test_a_window_and_between_combine():
    log = _log([0.1 * i for i in range(100)])  # 0 .. 9.9 s at 10 Hz
    st = log.stats(window_s=2.0, now_s=10.0, between=(0.0, 8.5))  # arrivals from 8.0 to 8.5
    assert st["count"] == 6 and st["last_age_s"] == pytest.approx(1.5)
