"""The watchdog's edges (safety/watchdog.py): what its config errors tell the operator, limits and recovery met
exactly, forgetting inputs, each verdict's fields, and the loop guard's thread, record and log."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from safety.watchdog import InputLimit, LoopGuard, Watchdog, WatchdogConfig


def test_config_errors_name_the_key_and_what_to_do():
    with pytest.raises(ValueError) as exc:
        WatchdogConfig(setpoint=InputLimit(0.1, "hold"))
    assert str(exc.value) == ("watchdog.setpoint.action: hold needs the stream that is stale; use failsafe "
                              "(PX4 Hold) or land")
    with pytest.raises(ValueError) as exc:
        WatchdogConfig(rate_hz=20.0, loop_timeout_s=0.05)  # exactly one beat: too short
    assert str(exc.value) == "watchdog.loop_timeout_s: must be longer than one beat (1 / rate_hz = 0.050 s), got 0.05"
    assert WatchdogConfig(rate_hz=20.0, loop_timeout_s=0.08).loop_timeout_s == 0.08  # more than one beat: fine
    with pytest.raises(KeyError) as exc:
        WatchdogConfig().limit("camera")
    assert "unknown input 'camera' (known: depth, telemetry, plan, setpoint)" in str(exc.value)


def test_an_input_exactly_at_its_limit_is_fresh_and_recovery_exactly_at_recover_s_counts():
    wd = Watchdog(WatchdogConfig(depth=InputLimit(0.5, "hold"), recover_s=1.0))
    wd.watch(["depth"], 0.0)
    wd.beat("depth", 1.0)
    assert wd.fresh(1.5) and wd.check(1.5) == []  # 0.5 s old: at the limit, not over it
    (v,) = wd.check(2.0)
    assert (v.stamp_s, v.name, v.age_s, v.max_age_s, v.action, v.new) == (2.0, "depth", 1.0, 0.5, "hold", True)
    (v,) = wd.check(2.5)
    assert v.new is False and v.stamp_s == 2.5
    wd.beat("depth", 3.0)
    assert [x.name for x in wd.check(3.0)] == ["depth"]  # fresh again: recovering from 3.0
    wd.beat("depth", 3.5)
    assert [x.name for x in wd.check(3.5)] == ["depth"]
    wd.beat("depth", 4.0)
    assert wd.check(4.0) == []  # exactly recover_s after it came back


def test_going_stale_while_recovering_restarts_the_recovery_from_the_next_fresh_check():
    wd = Watchdog(WatchdogConfig(depth=InputLimit(0.5, "hold"), recover_s=1.0))
    wd.watch(["depth"], 0.0)
    wd.check(1.0)  # stale (never came)
    wd.beat("depth", 1.0)
    wd.check(1.0)  # recovering from 1.0
    wd.check(1.75)  # stale again (0.75 s old): the recovery is off
    wd.beat("depth", 1.75)
    assert wd.check(1.75) and wd.check(2.0)  # recovering from 1.75, not from 1.0
    wd.beat("depth", 2.5)
    assert wd.check(2.5)  # 1.75 + 1.0 not reached (a recovery kept from 1.0 would have ended at 2.0)
    wd.beat("depth", 2.75)
    assert wd.check(2.75) == []


def test_unwatch_forgets_what_it_names_and_without_names_everything():
    wd = Watchdog(WatchdogConfig())
    wd.watch(["depth", "telemetry", "plan"], 0.0)
    assert {v.name for v in wd.check(5.0)} == {"depth", "telemetry", "plan"}
    wd.unwatch(["depth"])
    assert wd.watched == ("telemetry", "plan") and {v.name for v in wd.check(5.1)} == {"telemetry", "plan"}
    wd.watch(["depth"], 5.1)  # watched again: a fresh grace, not the old stale state
    wd.beat("depth", 5.1)
    assert "depth" not in {v.name for v in wd.check(5.2)}
    wd.unwatch(["setpoint", "plan"])  # a name never watched is nothing to forget (the app unwatches twice)
    assert wd.watched == ("telemetry", "depth")
    wd.unwatch()
    assert wd.watched == () and wd.check(100.0) == [] and wd.fresh(100.0)
    wd.watch(["plan"], 100.0)
    assert wd.check(100.1) == []  # no stale state survived the unwatch
    assert wd.interventions == {"depth": 1, "telemetry": 1, "plan": 1}  # the counts are kept


def test_the_loop_guard_thread_is_a_named_daemon_and_closes_twice():
    guard = LoopGuard(0.5, lambda cause: None)
    assert guard.armed is False
    guard.start()
    try:
        assert guard._thread.name == "loop-guard" and guard._thread.daemon  # never holds the process open
    finally:
        guard.close()
    guard.close()
    assert guard._thread is None


def test_a_trip_is_recorded_logged_and_disarms(caplog):
    def boom(cause: str) -> None:
        raise RuntimeError("no vehicle")

    guard = LoopGuard(0.05, boom).start()  # the default poll: it trips within a few polls of its limit
    try:
        with caplog.at_level(logging.CRITICAL, logger="safety.watchdog"):
            guard.arm()
            t_armed = time.monotonic()
            deadline = t_armed + 2.0
            while guard.error is None and time.monotonic() < deadline:
                time.sleep(0.005)
            t_tripped = time.monotonic()
        assert guard.error is not None and t_tripped - t_armed < 0.5
        ((when, silent),) = guard.trips
        assert silent > 0.05 and abs(when - t_tripped) < 0.5
        assert guard.armed is False
        texts = [r.getMessage() for r in caplog.records]
        assert any(t.startswith("loop guard: event loop silent ") and
                   t.endswith(" s (limit 0.05 s); making the vehicle safe from its own thread") for t in texts)
        assert "loop guard: making safe failed: RuntimeError('no vehicle')" in texts
    finally:
        guard.close()


def test_close_does_not_wait_forever_for_a_make_safe_that_hangs():
    release = threading.Event()
    guard = LoopGuard(0.02, lambda cause: release.wait(8.0), poll_s=0.01).start()
    guard.arm()
    time.sleep(0.2)  # tripped: make_safe is hanging
    t0 = time.monotonic()
    guard.close()
    took = time.monotonic() - t0
    release.set()
    assert took < 5.0
