"""VehicleLink flying the simulated PX4 (sim.vehicle.SimPX4) over loopback UDP: telemetry, a refused arm with PX4's
reason, arm, takeoff, offboard with the streamer, hold. Bounded by timeouts; the vehicle stops in the fixture."""

import asyncio
import socket

import numpy as np
import pytest

from control.link import CommandRefused, FixType, VehicleLink
from control.streamer import SetpointStreamer, StreamerConfig
from planner.trajectory import Trajectory

vehicle = pytest.importorskip("sim.vehicle")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def px4():
    sim = vehicle.SimPX4(api_port=_free_udp_port(), gcs_port=_free_udp_port()).start()
    try:
        yield sim
    finally:
        sim.stop()


def _line(stamp_s, pos, vel, acc, duration_s=3.0, east_m_s=0.5):
    """From the reference state (pos, vel, acc) toward east at ``east_m_s``, a quintic with continuous state."""
    c = np.zeros((3, 6))
    c[:, 0], c[:, 1], c[:, 2] = pos, vel, acc / 2
    c[1, 1] = east_m_s
    return Trajectory.single(stamp_s, c, duration_s, "line")


def test_connect_arm_takeoff_offboard_and_hold(px4):
    async def main():
        link = VehicleLink()
        streamer = None
        try:
            await link.connect(f"udpin://127.0.0.1:{px4.cfg.api_port}", timeout_s=10.0)
            # every group has arrived (each is its own MAVSDK subscription: attitude can come after position)
            s = await link.wait_for(lambda s: s.age_s("pos_stamp_s") < 1.0 and s.age_s("att_stamp_s") < 1.0
                                    and s.home is not None and s.fix is not FixType.NONE
                                    and s.landed_state == "ON_GROUND", 10.0, "telemetry")
            assert not s.armed

            px4.refuse_arming("test refusal")
            with pytest.raises(CommandRefused) as refused:
                await link.arm()
            assert "test refusal" in (refused.value.reason or ""), refused.value
            px4.refuse_arming(None)

            await link.arm()
            await link.takeoff(2.0)
            s = await link.wait_for(lambda s: s.pos_ned_m[2] < -1.7 and s.landed_state == "IN_AIR", 20.0,
                                    "climb to 2 m")

            clock = asyncio.get_running_loop().time
            now = clock()
            streamer = SetpointStreamer(link.send_setpoint, Trajectory.hold(now, s.pos_ned_m),
                                        StreamerConfig(rate_hz=50.0), clock=clock, yaw_rad=s.yaw_rad)
            await link.start_offboard(streamer, warmup_s=1.0, timeout_s=5.0)
            assert link.snapshot().flight_mode == "OFFBOARD"

            t = clock() + 0.1
            streamer.set_plan(_line(t, *streamer.reference(t)))
            s = await link.wait_for(lambda s: s.vel_ned_m_s[1] > 0.2, 10.0, "fly east")
            stats = streamer.stats()
            await link.stop_offboard()
            await link.wait_for(lambda s: s.flight_mode == "HOLD", 5.0, "hold after offboard")
            return stats, px4.setpoint_stats()
        finally:
            if streamer is not None:
                await streamer.close()
            await link.close()

    stats, arrived = asyncio.run(main())
    assert stats.sends >= 50 and stats.send_errors == 0 and 25.0 < stats.rate_hz < 75.0
    assert arrived["count"] >= 50
