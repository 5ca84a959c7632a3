"""The Mirror against the project's real firmware (static/firmware), running on a simulated
ATmega328P (simavr) behind a pty: the whole host stack — safety filter, protocol, transport,
ack accounting, e-stop — talking to the code that will run on the Uno."""

from __future__ import annotations

import shutil
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from playground.hardware.mirror import Mirror
from playground.kinematics.arm import get_arm

FIRMWARE = Path(__file__).resolve().parents[2] / "static" / "firmware"
TOOLS = ("make", "gcc", "avr-gcc", "avr-g++", "avr-objcopy")


@pytest.fixture(scope="module")
def firmware_sim(tmp_path_factory):
    """(ikfw_sim, ik_servo.elf) built for 2 channels into a private directory."""
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing or not Path("/usr/include/simavr/sim_avr.h").exists():
        pytest.skip(f"needs {', '.join(missing) or 'libsimavr-dev'} (Debian: gcc-avr avr-libc "
                    f"libsimavr-dev libelf-dev pkg-config)")
    out = tmp_path_factory.mktemp("fw2")
    proc = subprocess.run(["make", "--no-print-directory", "-C", str(FIRMWARE), "firmware",
                           "sim", f"BUILD={out}", "FW_DEFS=-DIKFW_CHANNELS=2"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out / "ikfw_sim", out / "ik_servo.elf"


def test_mirror_streams_to_the_real_firmware(firmware_sim):
    sim_bin, elf = firmware_sim
    # --wait: the CPU starts only when told, after the port is open (a Uno resets on open),
    # so the boot $READY reaches the mirror
    sim = subprocess.Popen([str(sim_bin), "--quiet", "--wait", str(elf)], stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    try:
        pty = None
        for line in sim.stdout:
            if line.startswith("PTY "):
                pty = line.split()[1]
                break
        assert pty, "the simulator printed no PTY line"
        threading.Thread(target=lambda: sim.stdout.read(), daemon=True).start()  # drain
        arm = get_arm("planar2")
        with Mirror(arm, pty, rate_hz=50.0, ramp_s=0.3) as m:
            assert m.wait_until(lambda s: s.connected, 3.0), m.state.last_error
            sim.stdin.write("\n")
            sim.stdin.flush()                                  # power on
            assert m.wait_until(lambda s: s.streaming, 5.0), m.state.last_error
            target = np.radians([-40.0, 70.0])
            m.submit(target)
            assert m.wait_until(lambda s: s.arrived, 10.0), m.state.events
            m.submit([np.nan, 0.0])                            # rejected on the host
            assert m.wait_until(lambda s: s.rejected_poses == 1, 1.0)
            assert m.estop() is True
            st = m.state
        assert st.firmware.startswith("ikfw") and st.device_channels == 2
        assert st.nacks == 0 and st.bad_frames == 0 and st.missing_acks == 0
        assert st.acks >= st.poses_sent - 2 and st.poses_sent > 10 and st.rejected_poses == 1
        np.testing.assert_allclose(st.q_sent_rad, target)
    finally:
        sim.terminate()
        sim.wait(timeout=5)
