"""The RC RTG knob end to end: RC_CHANNELS_OVERRIDE from the ground station is the simulated PX4's RC, which
streams RC_CHANNELS to the companion; with FS_RTG_SRC = 1 the application turns the knob's channel into the
planner's RTG each plan step (control.rc_knob: end deadbands, low-pass, safe end when RC is lost).
Rig: tests/flightstack/conftest.py."""

from __future__ import annotations

import threading
import time

import numpy as np

from control.rc_knob import KnobStatus
from flightstack.app import Mode

SWEEP = ((1000, 1.0), (1030, 0.7), (1250, 1.5), (1500, 1.5), (1980, 1.5), (2000, 0.7))
"""(pulse µs on the knob's channel, seconds held): the safe end, inside its deadband, up the travel, inside the
efficient end's deadband, the efficient end."""
OVERRIDE_HZ = 25.0


class _Overrides:
    """RC_CHANNELS_OVERRIDE to the vehicle at OVERRIDE_HZ from a thread: channels 1..8 centred, the knob's at
    ``pulse``; ``stop()`` ends them (RC loss at the vehicle after COM_RC_LOSS_T)."""

    def __init__(self, rig, channel: int) -> None:
        self.rig, self.channel, self.pulse = rig, channel, 1000
        self._quit = threading.Event()
        self._thread = threading.Thread(target=self._send, name="test-rc", daemon=True)

    def __enter__(self) -> _Overrides:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self._quit.set()
        if self._thread.is_alive():
            self._thread.join(2.0)

    def _send(self) -> None:
        while not self._quit.wait(1.0 / OVERRIDE_HZ):
            chans = [1500] * 8
            chans[self.channel - 1] = self.pulse
            self.rig.gcs.mav.rc_channels_override_send(1, 1, *chans)


def test_rc_knob_sweeps_the_rtg_and_falls_back_to_safe_on_rc_loss(app_rig):
    rig = app_rig(mission={"autostart": True}, planner={"rtg_source": "rc", "rate_hz": 10.0})
    app, knob, calls = rig.app, rig.planner.knob, rig.planner.rtg_calls
    rig.wait_mode(Mode.PLANNING, 20.0)
    rig.wait(lambda: app.report.rtg, 2.0, "the first RTG applied")
    assert app.params["FS_RTG_SRC"] == 1
    assert app.report.rtg[0][1:] == (knob.safe, "rc never")  # no RC_CHANNELS yet
    tau_s = rig.cfg.rc.tau_s

    starts = []
    with _Overrides(rig, rig.cfg.rc.channel) as rc:
        for pulse, hold_s in SWEEP:
            rc.pulse = pulse
            starts.append(time.monotonic())
            time.sleep(hold_s)
            if pulse in (1000, 1030):  # the safe end exactly, at the end stop and inside its deadband
                r = app.knob.read(app.clock())
                assert r.status is KnobStatus.OK and r.pulse_us == pulse and r.position == 0.0, r
        stopped = time.monotonic()
    sweep = [(t, v) for t, v in calls if t >= starts[0]]

    def last_before(t_s):  # the RTG the planner held at t_s (set_rtg is called only when it changes)
        return [v for t, v in calls if t < t_s][-1]

    # the safe end up to the 1250 µs step (a plan step and an RC_CHANNELS of latency allowed)
    assert all(v == knob.safe for t, v in sweep if t < starts[2] + 0.05)
    assert last_before(starts[2]) == knob.safe
    # then a monotone rise, through the low-pass: values between the steps, settling on each within 5 tau
    values = [v for t, v in sweep if t < stopped]
    assert np.all(np.diff(values) >= -1e-9), values
    rising = [v for t, v in sweep if starts[3] <= t < starts[3] + tau_s]
    assert rising and any(3.45 < v < 4.9 for v in rising), rising  # not a jump to 5.0
    # 1250 µs: (0.25 - 0.05) / 0.9 of the travel, the deadband stretched out of the middle (no-deadband: 3.5)
    assert abs(last_before(starts[3]) - (knob.safe + 0.2 / 0.9 * (knob.efficient - knob.safe))) < 0.05
    assert abs(last_before(starts[4]) - 0.5 * (knob.safe + knob.efficient)) < 0.05  # 1500 µs: the middle
    assert knob.efficient - 0.07 < last_before(starts[5]) <= knob.efficient  # 1980 µs: the efficient end
    assert knob.efficient - 0.03 < last_before(stopped) <= knob.efficient

    # RC loss (no overrides for COM_RC_LOSS_T, no RC_CHANNELS for the knob's timeout): the safe end at once
    budget_s = rig.px4.param("COM_RC_LOSS_T") + rig.cfg.rc.timeout_s + 1.0 / rig.cfg.planner.rate_hz + 1.0
    rig.wait(lambda: calls[-1][1] == knob.safe, budget_s, "the RTG back at the safe end")
    assert app.report.rtg[-1][1] == knob.safe and app.report.rtg[-1][2].startswith("rc "), app.report.rtg[-1]
    back = next(t for t, v in calls if t > stopped and v == knob.safe)
    assert all(v >= knob.efficient - 0.03 for t, v in calls if stopped <= t < back)  # no ramp down
    assert app.mode is Mode.PLANNING and rig.px4.flight_mode == "OFFBOARD"  # RC loss alone ends no flight
