"""Leaving offboard ends every setpoint the vehicle receives, even when PX4 acknowledges the switch to Hold late:
MAVSDK's offboard plugin starts re-sending (20 Hz, for good) any setpoint it is given after its stop. Rig:
tests/flightstack/conftest.py."""

from __future__ import annotations

import asyncio
import time

from flightstack.app import Mode

START, LAND = 31010, 31012
SLOW_ACK_S = 0.3


def test_no_setpoint_reaches_the_vehicle_after_offboard_ends_even_with_a_slow_hold_ack(app_rig):
    rig = app_rig()
    px4, link = rig.px4, rig.app.link
    real_stop = link.stop_offboard

    async def slow_stop() -> None:  # PX4's ack of the Hold arrives late: the stream would still tick meanwhile
        await real_stop()
        await asyncio.sleep(SLOW_ACK_S)

    link.stop_offboard = slow_stop
    rig.ack(START, rig.command(START))
    rig.wait_mode(Mode.PLANNING, 20.0)
    time.sleep(0.5)
    assert px4.setpoint_stats(window_s=0.4)["rate_hz"] > 40  # the stream is on
    rig.ack(LAND, rig.command(LAND))
    rig.wait_mode(Mode.LANDING, 5.0)
    left = [t.stamp_s for t in px4.transitions() if t.old == "OFFBOARD"]
    assert left, px4.transitions()
    time.sleep(SLOW_ACK_S + 1.0)
    after = px4.setpoint_stats(between=(left[0] + 0.1, time.monotonic()))
    assert after["count"] == 0, after  # none re-sent while PX4 lands
