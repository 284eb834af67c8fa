import json

import numpy as np
import pytest

from control.rc_knob import (
    KnobStatus,
    RCKnob,
    RCKnobConfig,
    follow_rc_channels,
    knob_to_rtg,
    parse_rc_channels,
    shape,
)
from planner.dt.card import RTGKnob


def _channels(pulse: int, channel: int = 6, n: int = 18) -> list[int]:
    ch = [1500] * 8 + [65535] * 10
    ch[channel - 1] = pulse
    return ch[:n]


def test_sweep_is_monotonic_with_end_deadbands_and_no_centre_deadband():
    cfg = RCKnobConfig(end_deadband=0.05)
    pulses = np.arange(1000, 2001, 5)
    pos = np.array([shape(p, cfg) for p in pulses])
    assert np.all(np.diff(pos) >= 0)
    assert np.all(pos[pulses <= 1050] == 0.0) and np.all(pos[pulses >= 1950] == 1.0)
    assert shape(1055, cfg) > 0.0 and shape(1945, cfg) < 1.0
    assert shape(1500, cfg) == pytest.approx(0.5)
    # no centre deadband: the position moves right through the centre
    assert shape(1490, cfg) < shape(1500, cfg) < shape(1510, cfg)
    assert shape(900, cfg) == 0.0 and shape(2100, cfg) == 1.0


def test_a_reversed_knob():
    cfg = RCKnobConfig(pulse_min_us=2000, pulse_max_us=1000)
    assert shape(2000, cfg) == 0.0 and shape(1000, cfg) == 1.0


def test_low_pass_settles_with_its_time_constant():
    knob = RCKnob(RCKnobConfig(tau_s=0.3, timeout_s=1.0))
    knob.update(0.0, _channels(1000))
    r = None
    for k in range(1, 31):  # 0.3 s of 100 Hz samples at the efficient end
        r = knob.update(k * 0.01, _channels(2000))
    assert r.status is KnobStatus.OK
    assert r.position == pytest.approx(1 - np.exp(-1), abs=0.02)  # one time constant: 63 %
    for k in range(31, 200):
        r = knob.update(k * 0.01, _channels(2000))
    assert r.position == pytest.approx(1.0, abs=3e-3)  # 6.6 time constants


@pytest.mark.parametrize("pulse", [65535, 0])
def test_unused_channel_reads_safe(pulse):
    knob = RCKnob(RCKnobConfig(tau_s=0.0))
    assert knob.update(0.0, _channels(2000)).position == 1.0
    r = knob.update(0.02, _channels(pulse))
    assert (r.position, r.status) == (0.0, KnobStatus.UNUSED)


def test_a_channel_beyond_chancount_reads_unused():
    knob = RCKnob(RCKnobConfig(channel=9, tau_s=0.0))
    ch = _channels(2000, channel=9)
    assert knob.update(0.0, ch, chancount=8).status is KnobStatus.UNUSED
    assert knob.update(0.1, ch, chancount=12).position == 1.0


def test_rc_lost_and_stale_read_safe_and_recovery_restarts_from_safe():
    knob = RCKnob(RCKnobConfig(tau_s=0.2, timeout_s=0.5))
    for k in range(100):
        knob.update(k * 0.02, _channels(2000))
    assert knob.read(1.99).position > 0.99
    r = knob.update(2.0, _channels(2000), rssi=0)
    assert (r.position, r.status) == (0.0, KnobStatus.LOST)
    assert knob.update(2.02, _channels(2000), chancount=0).status is KnobStatus.LOST
    r = knob.update(2.04, _channels(2000), rssi=200)
    assert r.status is KnobStatus.OK and r.position == 0.0  # back: from the safe end
    assert knob.update(2.14, _channels(2000)).position > 0.0
    r = knob.read(2.7)  # nothing for 0.56 s
    assert (r.position, r.status) == (0.0, KnobStatus.STALE) and r.age_s == pytest.approx(0.56)
    assert knob.update(3.0, _channels(2000)).position == 0.0  # after a gap, again from the safe end


def test_before_any_message_the_knob_is_safe():
    r = RCKnob().read(10.0)
    assert (r.position, r.status, r.pulse_us) == (0.0, KnobStatus.NEVER, None) and r.age_s == float("inf")


def test_set_channel_reads_the_new_channel():
    knob = RCKnob(RCKnobConfig(channel=6, tau_s=0.0))
    ch = _channels(2000)
    ch[7] = 1000
    assert knob.update(0.0, ch).position == 1.0
    knob.set_channel(8)
    assert knob.channel == 8 and knob.update(0.02, ch).position == 0.0
    with pytest.raises(ValueError, match=r"1\.\.18"):
        knob.set_channel(19)


def test_knob_position_maps_through_the_cards_rtg_knob():
    k = RTGKnob(safe=2.0, efficient=10.0, default=6.0)
    assert knob_to_rtg(k, 0.0) == 2.0 and knob_to_rtg(k, 1.0) == 10.0
    for p in np.linspace(0, 1, 11):
        assert k.share_safe(knob_to_rtg(k, p)) == pytest.approx(1 - p)
    assert knob_to_rtg(k, 1.5) == 10.0


@pytest.mark.parametrize("key,value", [("channel", 0), ("end_deadband", 0.5), ("tau_s", -1.0)])
def test_bad_config_names_the_key(key, value):
    with pytest.raises(ValueError, match=key):
        RCKnobConfig(**{key: value})


class _FakeDirect:
    """MavlinkDirect's subscribe_message, replaying recorded RC_CHANNELS."""

    def __init__(self, messages):
        self.messages = messages

    async def subscribe_message(self, name):
        assert name == "RC_CHANNELS"
        for m in self.messages:
            yield m


class _Msg:
    def __init__(self, fields):
        self.fields_json = json.dumps(fields)


def test_the_mavlink_direct_adapter_feeds_the_knob():
    import asyncio

    fields = {f"chan{i}_raw": 65535 for i in range(1, 19)} | {"chan6_raw": 2000, "chancount": 8, "rssi": 254}
    assert parse_rc_channels(json.dumps(fields))[1:] == (8, 254)
    seen = []
    times = iter([0.0, 0.1, 0.2])
    knob = RCKnob(RCKnobConfig(tau_s=0.0))
    asyncio.run(follow_rc_channels(_FakeDirect([_Msg(fields)] * 3), knob, clock=lambda: next(times),
                                   on_reading=seen.append))
    assert [r.position for r in seen] == [1.0, 1.0, 1.0] and seen[-1].pulse_us == 2000
