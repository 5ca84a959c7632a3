"""Opt-in tests against a real board: ``pytest tests/hardware --hw-port /dev/ttyUSB0``
(``--hw-device maestro`` for a Pololu Maestro, ``--hw-arm`` for the preset wired to it).

They hold the arm at its calibrated home pose (default calibration) and check the link; the
servos will move to home, slowly (the ramp). Skipped, saying so, without ``--hw-port``.
"""

from __future__ import annotations

import time

from playground.hardware import maestro
from playground.hardware.mirror import Mirror
from playground.hardware.protocol import (
    Ack,
    FrameParser,
    Ready,
    encode_heartbeat,
    parse_device_message,
)
from playground.hardware.transport import open_port
from playground.kinematics.arm import get_arm


def test_board_answers(hw):
    port_url, device, _, baud = hw
    port = open_port(port_url, baudrate=baud)
    try:
        deadline = time.monotonic() + 4.0              # an Arduino resets when opened
        if device == "maestro":
            port.write(maestro.get_errors())
            got = b""
            while len(got) < 2 and time.monotonic() < deadline:
                got += port.read(2 - len(got))
            assert len(got) == 2, "the Maestro did not answer Get Errors"
            return
        parser, seen = FrameParser(), []
        seq = 0
        while time.monotonic() < deadline and not any(isinstance(m, Ack) for m in seen):
            port.write(encode_heartbeat(seq))
            seq += 1
            time.sleep(0.1)
            seen += [parse_device_message(f) for f in parser.feed(port.read(4096))
                     if not isinstance(f, Exception)]
        assert any(isinstance(m, Ack) for m in seen), f"no ack; heard {seen}"
        ready = [m for m in seen if isinstance(m, Ready)]
        if ready:
            print(f"firmware {ready[-1].firmware}, {ready[-1].channels} channels")
    finally:
        port.close()


def test_mirror_holds_home_cleanly(hw):
    port_url, device, arm_name, baud = hw
    arm = get_arm(arm_name)
    with Mirror(arm, port_url, device=device, baudrate=baud, rate_hz=50.0, ramp_s=2.0) as m:
        assert m.wait_until(lambda s: s.streaming, 6.0), m.state.last_error
        m.submit(m.calibration.home_rad)
        assert m.wait_until(lambda s: s.arrived, 10.0), m.state.last_error
        time.sleep(1.0)
        st = m.state
    assert st.nacks == 0, st.nack_reasons
    assert st.bad_frames == 0 and st.watchdog_trips == 0 and st.disconnects == 0
    assert st.missing_acks <= max(1, st.poses_sent // 100), st.events
