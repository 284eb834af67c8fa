import asyncio
import math

import numpy as np
import pytest

from control.streamer import SetpointSource, SetpointStreamer, StreamerConfig
from planner.trajectory import Trajectory


def _line(stamp_s: float, start, vel, duration_s: float = 4.0) -> Trajectory:
    """A constant-velocity quintic from ``start``."""
    c = np.zeros((3, 6))
    c[:, 0], c[:, 1] = start, vel
    return Trajectory.single(stamp_s, c, duration_s, "line")


def test_setpoints_follow_the_plan_and_the_yaw_turns_at_the_rate_limit():
    cfg = StreamerConfig(rate_hz=50.0, yaw_rate_max_deg_s=90.0)
    src = SetpointSource(_line(0.0, [0, 0, -2], [0.0, 1.0, 0.0]), cfg, yaw_rad=0.0)
    yaws = []
    for k in range(100):
        sp = src.tick(k * 0.02)
        yaws.append(sp.yaw_rad)
    np.testing.assert_allclose(sp.pos_ned_m, [0, 99 * 0.02, -2], atol=1e-9)
    np.testing.assert_allclose(sp.vel_ned_m_s, [0, 1, 0], atol=1e-9)
    steps = np.diff(yaws)
    assert np.all(steps <= math.radians(90) * 0.02 + 1e-12)  # never faster than the limit
    assert yaws[-1] == pytest.approx(math.pi / 2)  # facing east (the direction of travel) once turned
    assert sp.planner == "line"


def test_yaw_wraps_the_short_way_and_holds_when_at_rest():
    cfg = StreamerConfig(yaw_rate_max_deg_s=1000.0)
    src = SetpointSource(_line(0.0, [0, 0, 0], [-1.0, -0.01, 0.0]), cfg, yaw_rad=math.radians(170))
    sp = src.tick(0.0)  # toward -179.4°: 10.6° the short way (through ±180°), within one tick's 20° of turn
    assert abs(sp.yaw_rad) == pytest.approx(math.radians(179.43), abs=0.01)
    src.set_plan(Trajectory.hold(1.0, np.zeros(3)))
    assert src.tick(1.0).yaw_rad == sp.yaw_rad  # at rest: heading() says hold


def test_a_new_plan_started_from_the_reference_has_no_jump():
    cfg = StreamerConfig()
    src = SetpointSource(_line(0.0, [0, 0, -2], [1.0, 0.0, 0.0]), cfg)
    src.tick(0.98)
    pos, vel, acc = src.reference(1.0)
    coeffs = np.zeros((3, 6))
    coeffs[:, 0], coeffs[:, 1], coeffs[:, 2] = pos, vel, acc / 2
    coeffs[:, 3] = [0.0, 0.3, 0.0]  # the new plan bends east
    new = Trajectory.single(1.0, coeffs, 2.0, "new")
    src.set_plan(new)
    assert src.reference(1.0)[0] is not None and src.plan is new  # pending plan is the reference already
    sp = src.tick(1.0)
    np.testing.assert_allclose(sp.pos_ned_m, pos)
    np.testing.assert_allclose(sp.vel_ned_m_s, vel)
    assert sp.planner == "new"


def test_a_non_finite_plan_is_refused():
    src = SetpointSource(Trajectory.hold(0.0, np.zeros(3)), StreamerConfig())
    bad = Trajectory.hold(0.0, np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="non-finite"):
        src.set_plan(bad)


@pytest.mark.parametrize("key,value", [("rate_hz", 0.0), ("yaw_rate_max_deg_s", -1.0), ("stats_window", 1)])
def test_bad_config_names_the_key(key, value):
    with pytest.raises(ValueError, match=key):
        StreamerConfig(**{key: value})


def test_a_short_real_run_streams_at_about_the_rate_and_replaces_plans():
    sent = []

    async def send(pos, vel, acc, yaw_deg):
        sent.append((pos.copy(), vel.copy(), acc.copy(), yaw_deg))

    async def main():
        s = SetpointStreamer(send, Trajectory.hold(0.0, np.array([0.0, 0.0, -2.0])), StreamerConfig(rate_hz=50.0),
                             clock=asyncio.get_running_loop().time)
        s.start()
        s.start()  # idempotent
        await s.wait_sends(5, timeout_s=5.0)
        s.set_plan(Trajectory.hold(0.0, np.array([1.0, 0.0, -2.0]), planner="moved"))
        await asyncio.sleep(0.5)
        stats = s.stats()
        await s.close()
        await s.close()  # idempotent
        n = len(sent)
        await asyncio.sleep(0.1)
        assert len(sent) == n, "no sends after close"
        return s, stats

    s, stats = asyncio.run(main())
    assert 15 <= stats.sends <= 40  # ~30 in 0.6 s; wide bounds for a loaded CI machine
    assert 20.0 < stats.rate_hz < 80.0
    assert 0.0 < stats.interval_p50_ms <= stats.interval_p99_ms <= stats.interval_max_ms
    assert stats.send_errors == 0 and s.last.planner == "moved"
    np.testing.assert_allclose(sent[-1][0], [1.0, 0.0, -2.0])
    assert all(p[0].shape == (3,) and isinstance(p[3], float) for p in sent)


def test_send_errors_are_counted_and_the_stream_goes_on():
    calls = []

    async def send(pos, vel, acc, yaw_deg):
        calls.append(1)
        if len(calls) % 2:
            raise RuntimeError("link busy")

    async def main():
        s = SetpointStreamer(send, Trajectory.hold(0.0, np.zeros(3)), StreamerConfig(rate_hz=100.0))
        s.start()
        await s.wait_sends(4, timeout_s=5.0)
        await s.close()
        return s

    s = asyncio.run(main())
    assert s.stats().send_errors >= 4 and isinstance(s.last_error, RuntimeError)


def test_hold_at_reference_stops_where_the_plan_commands():
    async def send(*_):
        pass

    s = SetpointStreamer(send, _line(0.0, [0, 0, -2], [1.0, 0, 0]), clock=lambda: 2.0)
    hold = s.hold_at_reference()
    np.testing.assert_allclose(hold.sample(10.0)[0], [2.0, 0, -2])
    assert s.source.plan is hold
