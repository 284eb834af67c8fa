"""The RC knob's edges (control/rc_knob.py): the config's accepted ranges and its messages, pulses at the ends of the
deadband, the last channel and the fewest channels still counted, timeouts met exactly, a channel change keeping
every other setting, and RC_CHANNELS with fields left out."""

from __future__ import annotations

import asyncio
import json

import pytest

from control.rc_knob import RSSI_UNKNOWN, KnobStatus, RCKnob, RCKnobConfig, follow_rc_channels, parse_rc_channels, shape

NO_FILTER = RCKnobConfig(tau_s=0.0)


def channels(pulse: int, channel: int = 6, n: int = 18) -> list[int]:
    out = [1500] * n
    out[channel - 1] = pulse
    return out


def test_the_config_accepts_channels_1_to_18_and_a_zero_deadband_and_says_what_is_wrong():
    assert RCKnobConfig(channel=1).channel == 1 and RCKnobConfig(channel=18).channel == 18
    assert RCKnobConfig(end_deadband=0.0).end_deadband == 0.0
    with pytest.raises(ValueError, match=r"^rc_knob.channel: RC channels are 1..18, got 19$"):
        RCKnobConfig(channel=19)
    with pytest.raises(ValueError) as exc:
        RCKnobConfig(pulse_min_us=1500.0, pulse_max_us=1500.0)
    assert str(exc.value) == "rc_knob.pulse_min_us and pulse_max_us: must differ"


def test_a_pulse_exactly_at_the_deadband_reads_as_the_end():
    cfg = RCKnobConfig(end_deadband=0.25)
    assert shape(1250.0, cfg) == 0.0 and shape(1750.0, cfg) == 1.0
    assert 0.0 < shape(1260.0, cfg) < shape(1740.0, cfg) < 1.0


def test_the_last_channel_and_the_fewest_channels_still_count():
    last = RCKnob(RCKnobConfig(channel=8, tau_s=0.0, min_chancount=8))
    assert last.update(0.0, channels(2000, 8, 8), chancount=8).status is KnobStatus.OK  # channel 8 of 8
    assert last.update(0.1, channels(2000, 8, 8), chancount=7).status is KnobStatus.LOST  # under min_chancount
    beyond = RCKnob(RCKnobConfig(channel=8, tau_s=0.0, min_chancount=4))
    assert beyond.update(0.0, channels(2000, 8, 18), chancount=7).status is KnobStatus.UNUSED  # past chancount
    short = RCKnob(RCKnobConfig(channel=8, tau_s=0.0, min_chancount=4))
    assert short.update(0.0, [1500] * 7).status is KnobStatus.UNUSED  # the message has no 8th channel


def test_timeouts_met_exactly_still_count_as_fresh():
    knob = RCKnob(RCKnobConfig(tau_s=1.0, timeout_s=0.5))
    knob.update(0.0, channels(2000))
    first = knob.update(0.25, channels(2000)).position
    assert knob.read(0.75).status is KnobStatus.OK  # exactly timeout_s after the last: still fresh
    assert knob.read(0.76).status is KnobStatus.STALE
    after = knob.update(0.75, channels(2000))  # exactly timeout_s after the last OK sample: the filter goes on
    assert after.position > first
    assert after.stamp_s == 0.75


def test_before_any_message_and_after_a_channel_change_the_knob_starts_from_the_safe_end():
    knob = RCKnob(RCKnobConfig(channel=6, tau_s=0.3, pulse_min_us=1100.0, pulse_max_us=1900.0, end_deadband=0.1,
                               timeout_s=0.7, min_chancount=5))
    assert knob.read(0.0).position == 0.0 and knob.read(0.0).status is KnobStatus.NEVER
    r = knob.update(0.0, channels(1500))
    assert r.position == pytest.approx(0.0)  # the first OK sample starts the filter at the safe end
    knob.update(0.2, channels(1900))
    knob.set_channel(7)
    cfg = knob.config
    assert (cfg.channel, cfg.pulse_min_us, cfg.pulse_max_us, cfg.end_deadband, cfg.tau_s, cfg.timeout_s,
            cfg.min_chancount) == (7, 1100.0, 1900.0, 0.1, 0.3, 0.7, 5)
    assert knob.update(0.3, channels(1900, 7)).position == pytest.approx(0.0)  # restarted from the safe end


def test_a_loss_drops_to_the_safe_end_and_the_return_rises_from_it():
    knob = RCKnob(NO_FILTER)
    assert knob.update(0.0, channels(2000)).position == 1.0
    assert knob.update(0.1, channels(2000), rssi=0).position == 0.0
    slow = RCKnob(RCKnobConfig(tau_s=1.0))
    slow.update(0.0, channels(2000))
    slow.update(0.1, channels(2000), rssi=0)
    assert slow.update(0.2, channels(2000)).position == pytest.approx(0.0)  # from the safe end again


def test_rc_channels_with_fields_left_out_read_as_unused_channels_no_count_and_unknown_rssi():
    chans, count, rssi = parse_rc_channels(json.dumps({"chan1_raw": 1200}))
    assert chans == [1200] + [65535] * 17 and count == 0 and rssi == RSSI_UNKNOWN and len(chans) == 18
    assert parse_rc_channels(json.dumps({"chancount": 9, "rssi": 0, "chan18_raw": 1000}))[1:] == (9, 0)


def test_follow_rc_channels_feeds_the_count_and_rssi_through():
    class Msg:
        def __init__(self, fields: dict) -> None:
            self.fields_json = json.dumps(fields)

    class Direct:
        async def subscribe_message(self, name: str):
            assert name == "RC_CHANNELS"
            yield Msg({"chan6_raw": 2000, "chancount": 8, "rssi": 200})
            yield Msg({"chan6_raw": 2000, "chancount": 8, "rssi": 0})
            yield Msg({"chan6_raw": 2000, "chancount": 3, "rssi": 200})

    got = []
    asyncio.run(follow_rc_channels(Direct(), RCKnob(NO_FILTER), lambda: 1.0, got.append))
    assert [r.status for r in got] == [KnobStatus.OK, KnobStatus.LOST, KnobStatus.LOST]
