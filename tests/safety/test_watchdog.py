"""The watchdog's core (freshness, actions, hysteresis, counts), its config, and the loop guard thread; the loop
guard against the simulated PX4 with a hung event loop is in test_watchdog_flight below (rig: conftest.py)."""

from __future__ import annotations

import asyncio
import math
import threading
import time

import pytest

from core.config import ConfigError, from_dict
from flightstack.app import Mode
from safety.watchdog import InputLimit, LoopGuard, Watchdog, WatchdogConfig, worst


def test_a_fresh_input_is_not_stale_and_an_old_one_is_with_its_action():
    wd = Watchdog(WatchdogConfig())
    wd.watch(["depth", "telemetry", "setpoint"], 0.0)
    wd.beat("depth", 0.9)
    wd.beat("telemetry", 0.9)
    wd.beat("setpoint", 0.99)
    assert wd.check(1.0) == []
    v = wd.check(1.5)  # depth 0.6 s (limit 0.5), telemetry 0.6 s (0.25), setpoint 0.51 s (0.1)
    assert [x.name for x in v] == ["setpoint", "depth", "telemetry"]  # failsafe first, then the holds
    assert [x.action for x in v] == ["failsafe", "hold", "hold"]
    assert all(x.new for x in v)
    assert math.isclose(v[1].age_s, 0.6) and v[1].max_age_s == 0.5
    assert "watchdog: depth 0.60 s old (limit 0.5 s)" == v[1].cause
    assert worst(v).name == "setpoint"
    assert worst([]) is None


def test_the_next_check_is_due_when_the_soonest_fresh_input_turns_stale():
    wd = Watchdog(WatchdogConfig())
    assert wd.next_stale_s() == math.inf  # nothing watched
    wd.watch(["depth", "telemetry"], 0.0)
    wd.beat("depth", 1.0)
    wd.beat("telemetry", 1.1)
    assert math.isclose(wd.next_stale_s(), 1.35)  # telemetry: 1.1 + 0.25 comes before depth's 1.0 + 0.5
    assert wd.check(1.35) == [] and [v.name for v in wd.check(1.351)] == ["telemetry"]  # stale just after
    assert math.isclose(wd.next_stale_s(), 1.5)  # a stale input is not due again: depth is next


def test_a_stale_input_is_counted_once_and_recovers_only_after_recover_s():
    wd = Watchdog(WatchdogConfig(plan=InputLimit(1.0, "land"), recover_s=0.5))
    wd.watch(["plan"], 0.0)
    assert wd.check(0.9) == []
    assert wd.fresh(0.9) and not wd.fresh(1.1)
    first = wd.check(1.1)
    assert [(x.name, x.action, x.new) for x in first] == [("plan", "land", True)]
    assert not wd.check(1.2)[0].new  # still stale, no second intervention
    wd.beat("plan", 1.3)
    assert wd.fresh(1.35)  # within its limit again...
    assert wd.check(1.35) and wd.check(1.7)  # ...but fresh for 0.4 s < recover_s: still counts as stale
    wd.beat("plan", 1.8)
    assert wd.check(1.86) == []  # fresh since 1.35: 0.51 s
    assert wd.interventions == {"plan": 1}
    assert wd.check(2.9)[0].new  # stale again: a second intervention
    assert wd.interventions == {"plan": 2}


def test_going_stale_during_recovery_restarts_the_recovery():
    wd = Watchdog(WatchdogConfig(telemetry=InputLimit(0.3, "hold"), recover_s=1.0))
    wd.watch(["telemetry"], 0.0)
    assert wd.check(0.5)  # stale
    for t in (0.6, 0.8, 1.0, 1.2):
        wd.beat("telemetry", t)
        assert wd.check(t + 0.01)
    assert wd.check(1.6)  # 0.4 s without data: stale again (not new: it never recovered)
    for t in (1.7, 1.9, 2.1, 2.3, 2.5, 2.7):
        wd.beat("telemetry", t)
        wd.check(t + 0.01)
    assert wd.check(2.72) == []  # 1.0 s fresh since 1.71
    assert wd.interventions == {"telemetry": 1}


def test_unwatched_inputs_are_never_stale_and_old_or_nan_beats_are_ignored():
    wd = Watchdog()
    wd.beat("depth", 5.0)  # not watched: ignored
    assert wd.check(100.0) == [] and wd.watched == ()
    wd.watch(["telemetry"], 10.0)
    wd.beat("telemetry", math.nan)
    wd.beat("telemetry", 9.0)  # older than the grace stamp
    assert wd.age_s("telemetry", 10.2) == pytest.approx(0.2)
    assert wd.age_s("depth", 10.2) == math.inf
    wd.unwatch(["telemetry"])
    assert wd.check(1000.0) == []
    with pytest.raises(KeyError, match="unknown input 'camera'"):
        wd.watch(["camera"], 0.0)


def test_config_is_strict_and_refuses_a_hold_for_the_setpoint_stream():
    cfg = from_dict(WatchdogConfig, {"depth": {"max_age_s": 0.8}, "recover_s": 2.0})
    assert cfg.depth == InputLimit(0.8, "hold") and cfg.telemetry.max_age_s == 0.25 and cfg.recover_s == 2.0
    with pytest.raises(ConfigError, match=r"plan\.action: must be one of"):
        from_dict(WatchdogConfig, {"plan": {"action": "panic"}})
    with pytest.raises(ConfigError, match="rate_hz: must be >= 20"):
        from_dict(WatchdogConfig, {"rate_hz": 10})
    with pytest.raises(ValueError, match=r"setpoint\.action: hold needs the stream"):
        from_dict(WatchdogConfig, {"setpoint": {"action": "hold"}})


def test_the_loop_guard_trips_once_when_beats_stop_and_only_while_armed():
    calls: list[tuple[float, str]] = []
    guard = LoopGuard(0.2, lambda cause: calls.append((time.monotonic(), cause)), poll_s=0.01).start()
    try:
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:  # disarmed: silence does nothing
            time.sleep(0.05)
        assert calls == []
        guard.arm()
        for _ in range(10):  # beaten: nothing
            guard.beat()
            time.sleep(0.05)
        assert calls == []
        last = time.monotonic()
        guard.beat()
        deadline = time.monotonic() + 2.0
        while not calls and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(calls) == 1, calls
        lag = calls[0][0] - last
        assert 0.2 <= lag < 0.35, lag
        assert "event loop silent" in calls[0][1]
        time.sleep(0.3)
        assert len(calls) == 1 and not guard.armed  # one trip, then disarmed
        assert len(guard.trips) == 1
    finally:
        guard.close()
    assert not any(t.name == "loop-guard" for t in threading.enumerate())


def test_a_failing_make_safe_is_recorded_and_the_guard_thread_survives():
    def boom(cause: str) -> None:
        raise RuntimeError("no vehicle")

    guard = LoopGuard(0.05, boom, poll_s=0.01).start()
    try:
        guard.arm()
        deadline = time.monotonic() + 2.0
        while guard.error is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert isinstance(guard.error, RuntimeError)
        assert guard._thread is not None and guard._thread.is_alive()
    finally:
        guard.close()


# ---- in flight, against the simulated PX4 (rig: conftest.py) ---------------------------------------------------

def _offboard_exit(px4, after_s: float):
    """The vehicle's first transition out of OFFBOARD after ``after_s`` (time.monotonic()), or None."""
    return next((t for t in px4.transitions() if t.old == "OFFBOARD" and t.stamp_s >= after_s), None)


def test_a_hung_event_loop_is_taken_out_of_offboard_by_the_loop_guard(flight_rig):
    rig = flight_rig()
    rig.wait_mode(Mode.PLANNING, 20.0)
    time.sleep(0.5)  # flying on the planner's plans
    assert rig.px4.flight_mode == "OFFBOARD"
    t_hang = rig.hang_loop(2.0)
    rig.wait(lambda: rig.px4.flight_mode != "OFFBOARD", 1.9, "PX4 out of offboard during the hang", poll_s=0.005)
    exit_tr = _offboard_exit(rig.px4, t_hang)
    took = exit_tr.stamp_s - t_hang
    print(f"hang -> PX4 {exit_tr.new}: {took:.3f} s ({exit_tr.cause})")
    assert took < 1.5, took
    assert (exit_tr.new, exit_tr.cause) == ("HOLD", "MAV_CMD_DO_SET_MODE")  # the guard's stop, not a PX4 failsafe
    time.sleep(0.3)
    assert time.monotonic() < t_hang + 2.0  # still inside the hang: the loop did not help
    assert rig.px4.setpoint_stats(window_s=0.25)["count"] == 0  # MAVSDK's re-sending of the last setpoint ended
    report = rig.join(15.0)  # the loop wakes, finds PX4 out of offboard and ends the flight in FAILSAFE
    assert report.loop_guard_trips == 1 and report.outcome == "failsafe"
    # what the woken loop sees first ends it: PX4 out of offboard, or its own stale stream and telemetry
    fs = rig.causes("FAILSAFE")
    assert len(fs) == 1, fs
    assert "PX4 left offboard: HOLD" in fs[0] or fs[0].startswith(("watchdog: ", "position telemetry")), fs
    assert rig.px4.flight_mode == "HOLD"
    assert not any(t.new == "OFFBOARD" for t in rig.px4.transitions() if t.stamp_s > t_hang)  # never back
    assert not rig.app.guard.armed


def test_without_the_guard_a_hung_loop_leaves_the_vehicle_in_offboard(flight_rig):
    """The hazard the guard exists for, shown on the same rig: MAVSDK keeps PX4 in offboard on a stale setpoint."""
    rig = flight_rig()
    rig.app.guard.make_safe = lambda cause: None
    rig.wait_mode(Mode.PLANNING, 20.0)
    time.sleep(0.5)
    t_hang = rig.hang_loop(2.0)
    time.sleep(1.8)
    assert rig.px4.flight_mode == "OFFBOARD" and _offboard_exit(rig.px4, t_hang) is None
    assert rig.px4.setpoint_stats(window_s=0.5)["rate_hz"] > 10  # MAVSDK's re-sent stale setpoint
    assert rig.app.guard.trips  # it did trip; its action did nothing


def test_a_hung_planner_holds_until_it_plans_again_and_a_stalled_stream_fails_safe(flight_rig):
    rig = flight_rig(watchdog={"recover_s": 0.5})
    app = rig.app
    rig.wait_mode(Mode.PLANNING, 20.0)
    time.sleep(0.5)
    rig.planner.stall = True  # the planner hangs: the last plan flies on, then the watchdog holds
    rig.wait_mode(Mode.HOLD, 4.0)
    assert rig.causes("HOLD")[-1].startswith("watchdog: plan ") and "(limit 1.5 s)" in rig.causes("HOLD")[-1]
    assert app.report.watchdog == {"plan": 1}
    assert rig.px4.flight_mode == "OFFBOARD"  # held in offboard at the commanded position
    held = app.streamer.source.plan
    assert held.planner == "hold"
    time.sleep(0.5)
    assert app.streamer.source.plan is held  # the hung step's plan, when it comes, does not fly
    rig.planner.stall = False
    rig.wait_mode(Mode.PLANNING, 3.0)
    assert rig.causes("PLANNING")[-1] == "watchdog: plan fresh again"
    rig.wait(lambda: app.streamer.source.plan.planner == rig.planner.name, 2.0, "plans flown again")

    async def stalled(*args):  # the stream's sender stops answering (a hung MAVSDK call)
        await asyncio.sleep(10.0)

    rig.in_loop(lambda: setattr(app.streamer, "_send", stalled))
    report = rig.join(15.0)
    fs = rig.causes("FAILSAFE")
    assert fs and fs[0].startswith("watchdog: setpoint ") and fs[0].endswith("; PX4 holds"), fs
    assert report.watchdog == {"plan": 1, "setpoint": 1} and report.outcome == "failsafe"
    assert rig.px4.flight_mode == "HOLD"
