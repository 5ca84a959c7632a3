"""The mirror: every solved pose to real servos, at a fixed rate, on its own thread.

``submit(q_rad)`` only stores the newest pose (never a queue). Every period ``T = 1/rate`` the
mirror thread runs the newest pose through the :class:`~playground.hardware.safety.SafetyFilter`,
writes one frame, then reads what the device said. Faults never raise out
of the thread: a missing, busy or forbidden port, an unplug mid-run (pyserial raises
SerialException/OSError), bad or missing acks and a device reset all end up in
:attr:`Mirror.state` (and ``on_event``), and the mirror keeps trying — reconnecting with
backoff and ramping in from the last pose after every (re)connect.

>>> from playground.kinematics.arm import get_arm
>>> with Mirror(get_arm("planar2"), "emulator", ramp_s=0.1) as m:           # doctest: +SKIP
...     m.wait_until(lambda s: s.streaming, 2.0)
...     m.submit([0.5, 0.5])
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..kinematics.arm import Arm
from ..kinematics.errors import InvalidInput
from . import maestro
from .calibration import Calibration, default_calibration
from .errors import CalibrationError, PortError
from .links import FirmwareLink, LinkEvent, MaestroLink
from .safety import (
    DEFAULT_ACCEL_DEG_S2,
    DEFAULT_RAMP_S,
    DEFAULT_SPEED_DEG_S,
    SafetyConfig,
    SafetyFilter,
)
from .transport import DEFAULT_BAUD, open_port

DEVICES = ("firmware", "maestro")
MAX_RATE_HZ = 100.0
EMULATOR_URL = "emulator"
REALTIME_PRIORITY = 10
SILENCE_S = 0.5          # no answer at all for this long: the device is lost (its own watchdog)
DRAIN_POLL_S = 0.002     # after the closing stop: how often to read the answers still owed


@dataclass(frozen=True)
class FrameRecord:
    """One frame written (for benchmarks, logs and tests). Times are ``time.perf_counter()``.

    kind: ``pose``, ``heartbeat`` or ``stop``; t_due: when the schedule wanted it;
    t_write / t_written: just before ``write`` and when it returned; submit_id / t_submit:
    the submitted pose it was computed from (0 / nan before any submit).
    """

    kind: str
    seq: int
    data: bytes
    t_due: float
    t_write: float
    t_written: float
    submit_id: int = 0
    t_submit: float = math.nan
    pulse_us: tuple[int, ...] = ()
    q_rad: tuple[float, ...] = ()


# Device events that only bump a MirrorState counter: event kind -> counter name.
_EVENT_COUNTERS = {"missing_ack": "missing_acks", "late_ack": "late_acks",
                   "unanswered": "unanswered", "bad_frame": "bad_frames", "echo": "echoes",
                   "unexpected": "unexpected", "device_error": "device_errors",
                   "watchdog": "watchdog_trips"}
_NOT_ANSWERS = ("missing_ack", "unanswered", "echo")   # events that are no sign of the device


@dataclass(frozen=True)
class MirrorState:
    """A snapshot for a UI or the CLI. Counters are since the mirror started.

    With the firmware, every frame sent ends in exactly one of acks, nacks, missing_acks and
    unanswered, so once the mirror is closed they add up to frames_sent. With a Maestro,
    only the Get Errors queries among the frames are answered (acks, device_errors, or a
    bad reply), or counted missing or unanswered.
    """

    port: str
    device: str
    rate_hz: float
    running: bool = False
    connected: bool = False
    streaming: bool = False          # connected, device confirmed, poses going out
    estopped: bool = False
    firmware: str | None = None
    device_channels: int | None = None
    frames_sent: int = 0
    poses_sent: int = 0
    acks: int = 0
    nacks: int = 0
    nack_reasons: tuple[tuple[str, int], ...] = ()
    missing_acks: int = 0            # no answer within the ack timeout
    late_acks: int = 0               # answers that came after being counted missing
    unanswered: int = 0              # still awaiting an answer when the port closed, or a
                                     # probe sent while waiting for the device to answer
    bad_frames: int = 0              # replies that failed checksum / format
    unexpected: int = 0
    echoes: int = 0
    device_errors: int = 0
    watchdog_trips: int = 0
    device_resets: int = 0
    connects: int = 0
    disconnects: int = 0
    rejected_poses: int = 0
    clamped_poses: int = 0
    limited_frames: int = 0
    ramping: bool = False
    settled: bool = False
    arrived: bool = False            # settled, and the device acknowledged that pose
    range_hold: bool = False         # held short of the target: the board refused a pose as
                                     # out of its pulse range (cleared by the next target)
    limited_joints: tuple[str, ...] = ()    # limited in the last frame
    limited_by_joint: tuple[tuple[str, int], ...] = ()   # frames each joint was limited in
    clamped_joints: tuple[str, ...] = ()
    q_sent_rad: tuple[float, ...] | None = None
    pulse_us: tuple[int, ...] | None = None
    target_rad: tuple[float, ...] | None = None
    last_seq: int | None = None
    last_acked_seq: int | None = None
    submit_id: int = 0               # latest submit
    submit_id_sent: int = 0          # the submit the last pose frame was computed from
    last_error: str | None = None
    events: tuple[str, ...] = ()


class Mirror:
    """Streams poses to a servo controller; see the module docstring.

    Args:
        arm: the arm whose joint angles are submitted.
        port: a device path, a pyserial URL, or ``"emulator"`` (an in-process pty emulator).
        device: ``"firmware"`` (the project protocol) or ``"maestro"`` (Pololu compact).
        calibration: joint → pulse mapping (default: :func:`default_calibration`).
        rate_hz: frames per second, 1…100.
        speed_deg_s, accel_deg_s2, ramp_s: the safety filter's limits (accel 0/None: none).
        ack_timeout_s: an ack not seen within this counts as missing [s].
        handshake_timeout_s: after connecting, wait this long for ``$READY``/an ack before
            saying the device does not answer (poses wait for the device either way) [s].
        require_handshake: False streams poses without waiting for the device (loop://).
        on_event: called with a one-line message for each notable event (mirror thread).
        on_frame: called with a :class:`FrameRecord` after each write (mirror thread).
        switch_interval_s: while running, lower the interpreter's thread switch interval to
            this (CPython's default is 5 ms: a busy solver or UI thread could otherwise hold
            the GIL for 5 ms and delay a frame by that much); restored by close(). None
            leaves it alone.
        realtime: run the mirror thread under SCHED_FIFO (Linux; needs root, CAP_SYS_NICE
            or an rtprio limit) so other busy processes cannot delay a frame; if refused,
            say so and run at normal priority.
    """

    def __init__(self, arm: Arm, port: str, *, device: str = "firmware",
                 calibration: Calibration | None = None, rate_hz: float = 50.0,
                 speed_deg_s: float = DEFAULT_SPEED_DEG_S,
                 accel_deg_s2: float | None = DEFAULT_ACCEL_DEG_S2,
                 ramp_s: float = DEFAULT_RAMP_S, baudrate: int = DEFAULT_BAUD,
                 ack_timeout_s: float = 0.25, handshake_timeout_s: float = 3.0,
                 require_handshake: bool = True, backoff_s: tuple[float, float] = (0.1, 2.0),
                 on_event: Callable[[str], None] | None = None,
                 on_frame: Callable[[FrameRecord], None] | None = None,
                 emulator_config=None, switch_interval_s: float | None = 0.001,
                 realtime: bool = False):
        if device not in DEVICES:
            raise InvalidInput(f"unknown device {device!r}; expected one of {', '.join(DEVICES)}")
        if port == EMULATOR_URL and device != "firmware":
            raise InvalidInput("the built-in emulator speaks the firmware protocol; use "
                               "--device firmware with --port emulator")
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or \
                not math.isfinite(rate_hz) or not 1.0 <= rate_hz <= MAX_RATE_HZ:
            raise InvalidInput(f"rate must be 1…{MAX_RATE_HZ:g} Hz, got {rate_hz!r}")
        self.arm = arm
        self.port_url = port
        self.device = device
        self.calibration = calibration or default_calibration(arm)
        if self.calibration.arm_name != arm.name:
            raise CalibrationError(f"calibration is for {self.calibration.arm_name!r}, "
                                   f"not {arm.name!r}")
        if device == "firmware" and not self.calibration.contiguous_channels():
            raise CalibrationError(f"the firmware protocol sends channels 0…{arm.dof - 1} in one "
                                   f"$P frame; the calibration uses channels "
                                   f"{list(self.calibration.channels)}")
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.safety = SafetyConfig(period_s=self.period_s, speed_deg_s=speed_deg_s,
                                   accel_deg_s2=accel_deg_s2 or None, ramp_s=ramp_s)
        self.filter = SafetyFilter(self.calibration, self.safety)
        self.baudrate = baudrate
        self.handshake_timeout_s = handshake_timeout_s
        self.require_handshake = require_handshake
        self.backoff_s = backoff_s
        self.on_event = on_event
        self.on_frame = on_frame
        self.emulator_config = emulator_config
        self.emulator = None
        self.switch_interval_s = switch_interval_s
        self._saved_switch: float | None = None
        self.realtime = realtime
        if device == "firmware":
            self.link = FirmwareLink(arm.dof, ack_timeout_s)
        else:
            k = self.calibration.us_per_rad
            speed = [maestro.speed_units(math.radians(speed_deg_s) * ki) for ki in k]
            accel = None if not accel_deg_s2 else \
                [maestro.accel_units(math.radians(accel_deg_s2) * ki) for ki in k]
            self.link = MaestroLink(self.calibration.channels, speed, accel,
                                    ack_timeout_s=ack_timeout_s)

        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port = None
        # newest submitted pose
        self._target: np.ndarray | None = None
        self._submit_id = 0
        self._t_submit = math.nan
        self._consumed_id = 0
        # connection
        self._retry_at = 0.0
        self._backoff = backoff_s[0]
        self._connected_at = 0.0
        self._handshake_reported = False
        self._needs_ramp = True
        self._start_q: np.ndarray | None = None     # where the servos are believed to be
        # pose frames awaiting an answer (seq → pose sent), the last pose the device acked,
        # and whether a pose refused as out of range has us holding (see _send_frame)
        self._unanswered: dict[int, tuple[float, ...]] = {}
        self._acked_q: tuple[float, ...] | None = None
        self._nack_hold = False
        self._ramp_from = self.calibration.home_rad   # the start of the last ramp
        self._last_answer = 0.0                      # when the device last said anything
        # silence longer than this means the device is lost (a few answers' worth at slow rates)
        self.silence_s = max(SILENCE_S, 3.0 * self.period_s * getattr(self.link, "query_every", 1))
        self._maestro_ready = False                  # Maestro: limits set, positions read
        self._streaming = False
        self._mismatch: str | None = None
        self._estop = False
        self._estop_sent = False
        self._final_stop_seq: int | None = None     # the stop written by close()
        self._seen_echo = False
        self._last_report: dict[str, tuple[float, int]] = {}
        self._events: deque[str] = deque(maxlen=50)
        self._c = dict(frames_sent=0, poses_sent=0, acks=0, nacks=0, missing_acks=0, late_acks=0,
                       unanswered=0, bad_frames=0, unexpected=0, echoes=0, device_errors=0,
                       watchdog_trips=0, device_resets=0, connects=0, disconnects=0,
                       rejected_poses=0, clamped_poses=0, limited_frames=0)
        self._nack_reasons: dict[str, int] = {}
        self._limited_counts: dict[str, int] = {}
        self._s = dict(connected=False, streaming=False, firmware=None, device_channels=None,
                       ramping=False, settled=False, arrived=False, range_hold=False,
                       limited_joints=(),
                       clamped_joints=(), q_sent_rad=None, pulse_us=None, target_rad=None,
                       last_seq=None, last_acked_seq=None, submit_id_sent=0, last_error=None)

    # public API -------------------------------------------------------------------------------

    def start(self) -> Mirror:
        """Start the mirror thread (it connects, and keeps reconnecting). Never raises for a
        port problem: read :attr:`state` (``last_error``) or wait with :meth:`wait_until`."""
        if self._thread is not None:
            return self
        self._stop.clear()
        self._final_stop_seq = None
        if self.port_url == EMULATOR_URL and self.emulator is None:
            from .emulator import EmulatorConfig, PtyEmulator

            cfg = self.emulator_config or EmulatorConfig(channels=self.arm.dof)
            self.emulator = PtyEmulator(cfg).start()
            self._event(f"emulator started on {self.emulator.pts} ({self.emulator.path})")
        if self.switch_interval_s and sys.getswitchinterval() > self.switch_interval_s:
            self._saved_switch = sys.getswitchinterval()
            sys.setswitchinterval(self.switch_interval_s)
        self._thread = threading.Thread(target=self._run, name="mirror", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout_s: float = 1.0) -> int | None:
        """Send a stop (the device holds, or releases per its setting), read the answers still
        owed for up to one ack timeout, end the thread, close the port (and the emulator, if
        ours).

        Returns the seq of that stop once it was written, or None if it could not be (the
        port was down, or the thread did not finish within ``timeout_s``); closing again
        returns the same.
        """
        if self._thread is not None:
            self._stop.set()
            self._wake.set()
            self._thread.join(timeout=timeout_s)
            self._thread = None
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator = None
        if self._saved_switch is not None:
            if sys.getswitchinterval() == self.switch_interval_s:
                sys.setswitchinterval(self._saved_switch)
            self._saved_switch = None
        return self._final_stop_seq

    def __enter__(self) -> Mirror:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def submit(self, q_rad) -> int:
        """Store ``q_rad`` as the newest pose (replacing any not yet sent); returns its id.

        A non-finite pose is accepted here and rejected whole by the safety filter (reported
        in ``state.rejected_poses`` and ``on_event``; the last good pose is held). A pose of
        the wrong length raises InvalidInput: that is a bug in the caller.
        """
        q = np.array(q_rad, dtype=float).reshape(-1)
        if q.shape != (self.arm.dof,):
            raise InvalidInput(f"{self.arm.name} has {self.arm.dof} joints "
                               f"({', '.join(self.arm.joint_names)}); got {q.size} angle(s)")
        with self._lock:
            self._submit_id += 1
            self._target = q
            self._t_submit = time.perf_counter()
            return self._submit_id

    def estop(self, wait_s: float = 0.5) -> bool:
        """Stop now: send ``$S`` (Maestro: re-assert the last targets), then send no pose until
        :meth:`resume`. Returns True once the stop was written (False if the port is down —
        the mirror stays stopped and sends the stop when it reconnects)."""
        with self._lock:
            self._estop = True
            self._estop_sent = False
        self._wake.set()
        return self.wait_until(lambda s: self._estop_sent, wait_s) if wait_s else False

    def resume(self) -> None:
        """Leave the e-stop: ramp from the held pose to the newest target. Without an e-stop
        this does nothing (restarting the ramp mid-motion would stop the joints in one frame)."""
        with self._lock:
            if not self._estop:
                return
            self._estop = False
            self._needs_ramp = True
            self._start_q = None
        self._event("resumed: ramping from the held pose")

    def wait_until(self, predicate: Callable[[MirrorState], bool], timeout_s: float) -> bool:
        """Block until ``predicate(state)`` holds (checked after every tick); False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                if predicate(self._snapshot()):
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))

    @property
    def state(self) -> MirrorState:
        with self._lock:
            return self._snapshot()

    # internals --------------------------------------------------------------------------------

    def _snapshot(self) -> MirrorState:
        return MirrorState(port=self.port_url, device=self.device, rate_hz=self.rate_hz,
                           running=self._thread is not None and self._thread.is_alive(),
                           estopped=self._estop, submit_id=self._submit_id,
                           nack_reasons=tuple(sorted(self._nack_reasons.items())),
                           limited_by_joint=tuple(self._limited_counts.items()),
                           events=tuple(self._events), **self._c, **self._s)

    def _event(self, message: str) -> None:
        with self._lock:
            self._events.append(message)
        if self.on_event is not None:
            try:
                self.on_event(message)
            except Exception:  # a broken callback must not stop the mirror
                self.on_event = None

    def _error(self, message: str) -> None:
        with self._lock:
            self._s["last_error"] = message
        self._event(message)

    def _report(self, key: str, message: str, now: float, error: bool = True) -> None:
        """Report at most once a second per kind; say how many were folded in."""
        last, folded = self._last_report.get(key, (-math.inf, 0))
        if now - last < 1.0:
            self._last_report[key] = (last, folded + 1)
            return
        if folded:
            message += f" (+{folded} more in the last second)"
        self._last_report[key] = (now, 0)
        (self._error if error else self._event)(message)

    def _go_realtime(self) -> None:
        """SCHED_FIFO for this thread (``sched_setscheduler(0, …)`` applies to the caller)."""
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
            self._event(f"mirror thread runs under SCHED_FIFO priority {REALTIME_PRIORITY}")
        except (AttributeError, OSError) as exc:
            self._event(f"realtime scheduling refused ({exc}); running at normal priority "
                        f"(grant CAP_SYS_NICE or an rtprio limit in "
                        f"/etc/security/limits.conf)")

    def _run(self) -> None:
        if self.realtime:
            self._go_realtime()
        next_t = time.perf_counter()
        try:
            while not self._stop.is_set():
                if self._port is None:
                    if time.monotonic() >= self._retry_at:
                        self._connect()
                    if self._port is None:
                        self._wake.wait(max(0.0, min(0.05, self._retry_at - time.monotonic())))
                        self._wake.clear()
                        continue
                    next_t = time.perf_counter()
                now = time.perf_counter()
                if self._estop and not self._estop_sent:
                    self._guarded(self._send_stop_now)
                    continue
                if now < next_t:
                    self._wake.wait(next_t - now)
                    self._wake.clear()
                    continue
                self._guarded(self._tick, next_t)
                next_t += self.period_s
                if time.perf_counter() >= next_t + self.period_s:
                    next_t = time.perf_counter()      # fell behind: skip, never burst
                with self._cond:
                    self._cond.notify_all()
            self._guarded(self._send_stop_now, True, final=True)
        except BaseException as exc:  # the thread must never die silently
            self._error(f"mirror thread stopped: {type(exc).__name__}: {exc}")
        finally:
            self._close_port()
            self._abandon_pending()
            with self._cond:
                self._s["connected"] = self._s["streaming"] = False
                self._cond.notify_all()

    def _guarded(self, fn, *args, final: bool = False) -> None:
        """Run ``fn(*args)``; a port failure → disconnected (retry with backoff), any other
        error → reported, the connection reset. Nothing escapes."""
        import serial

        if self._port is None:
            return
        try:
            fn(*args)
        except (serial.SerialException, OSError) as exc:
            self._disconnect(f"lost {self.port_url}: {exc}" if not final else None)
        except Exception as exc:
            self._disconnect(f"internal error ({type(exc).__name__}: {exc}); reconnecting")

    def _target_url(self) -> str:
        return self.emulator.path if self.emulator is not None else self.port_url

    def _connect(self) -> None:
        url = self._target_url()
        try:
            port = open_port(url, baudrate=self.baudrate)
        except PortError as exc:
            self._retry_at = time.monotonic() + self._backoff
            self._report("connect", f"{exc} (retrying in {self._backoff:.1f} s)",
                         time.monotonic())
            self._backoff = min(self.backoff_s[1], 2 * self._backoff)
            return
        self._port = port
        self.link.reset()
        self._connected_at = time.monotonic()
        self._handshake_reported = False
        self._streaming = False
        self._needs_ramp = True
        self._estop_sent = False
        self._mismatch = None
        self._unanswered.clear()
        self._acked_q = None
        self._nack_hold = False
        self._last_answer = self._connected_at
        self._maestro_ready = False
        with self._lock:
            self._c["connects"] += 1
            self._s.update(connected=True, streaming=False, range_hold=False, last_error=None)
        self._event(f"connected to {self.port_url}" + (
            f" ({url})" if url != self.port_url else ""))
        if isinstance(self.link, MaestroLink):
            self._guarded(self._maestro_handshake)

    def _maestro_handshake(self) -> None:
        status, positions, bits = self.link.handshake(self._port)
        self._maestro_ready = status == "ok"
        if status != "ok":
            self.link.confirmed = False     # a later Get Errors answer must not skip the setup
            why = {"silent": "did not answer Get Errors",
                   "echo": "echoes our own bytes back (loop:// or TX wired to RX?)",
                   "garbage": "answered with bytes that are not a Maestro reply"}[status]
            self._error(f"the Maestro on {self.port_url} {why}; is this its command port, "
                        f"in USB Dual Port mode? (sending only Get Errors until it answers)")
            return
        if bits:
            self._event(f"Maestro errors at connect (now cleared): "
                        f"{', '.join(maestro.error_names(bits))}")
        if positions is not None:
            q = self.calibration.q_of_pulses(positions)
            self._start_q = np.clip(q, self.filter.lower_rad, self.filter.upper_rad)
            self._event("Maestro reports its servo positions; ramping from there")

    def _disconnect(self, reason: str | None) -> None:
        self._close_port()
        self._abandon_pending()
        with self._lock:
            self._c["disconnects"] += 1
            self._s.update(connected=False, streaming=False)
        self._streaming = False
        self._retry_at = time.monotonic() + self._backoff
        if reason:
            self._error(reason + f"; retrying in {self._backoff:.1f} s")
        self._backoff = min(self.backoff_s[1], 2 * self._backoff)   # reset once stable

    def _abandon_pending(self) -> None:
        """The port is gone: the frames still awaiting an answer will never get one here."""
        now = time.monotonic()
        for ev in self.link.abandon():
            self._handle(ev, now)

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:
                pass

    def _write(self, kind: str, data: bytes, seq: int, due: float, **extra) -> None:
        t0 = time.perf_counter()
        try:
            self._port.write(data)
        except Exception:
            self.link.forget(seq)        # not sent, so not counted: await no answer for it
            raise
        t1 = time.perf_counter()
        with self._lock:
            self._c["frames_sent"] += 1
            self._s["last_seq"] = seq
        if self.on_frame is not None:
            try:
                self.on_frame(FrameRecord(kind, seq, data, due, t0, t1, **extra))
            except Exception:
                self.on_frame = None

    def _send_stop_now(self, final: bool = False) -> None:
        now = time.perf_counter()
        self._read_and_handle(time.monotonic())
        data, seq = self.link.stop(time.monotonic())
        self._write("stop", data, seq, now)
        if final:
            self._port.flush()           # let the stop leave before the port closes
            self._final_stop_seq = seq
            self._event(f"closing: stop sent (seq {seq})")
            self._drain()
        elif self._estop:
            with self._lock:
                self._estop_sent = True
            self._event(f"e-stop: stop sent (seq {seq}); holding, no poses until resume")
        with self._cond:
            self._cond.notify_all()

    def _drain(self) -> None:
        """After the closing stop: read the answers still owed (the stop's own, at least)
        until none is, for at most one ack timeout, by when any still owed is missing."""
        deadline = time.monotonic() + self.link.ack_timeout_s + 2 * DRAIN_POLL_S
        while self.link.awaiting() and time.monotonic() < deadline:
            time.sleep(DRAIN_POLL_S)
            self._read_and_handle(time.monotonic())

    def _read_and_handle(self, now: float) -> None:
        data = self._port.read(4096)
        events = (self.link.feed(data, now) if data else []) + self.link.expire(now)
        for ev in events:
            self._handle(ev, now)

    def _handle(self, ev: LinkEvent, now: float) -> None:
        c, s = self._c, self._s
        if ev.kind not in _NOT_ANSWERS:
            self._last_answer = now
        with self._lock:
            if ev.kind == "ack":
                c["acks"] += 1
                s["last_acked_seq"] = ev.seq
                if ev.settled and s["settled"]:
                    s["arrived"] = True
                q = self._unanswered.pop(ev.seq, None)
                if q is not None:
                    self._acked_q = q
            elif ev.kind == "nack":
                c["nacks"] += 1
                self._nack_reasons[ev.detail] = self._nack_reasons.get(ev.detail, 0) + 1
                refused_pose = self._unanswered.pop(ev.seq, None) is not None
                # Out of range keeps happening for as long as the target stays there; a
                # checksum or format nack is one bad frame, which the next pose supersedes.
                if refused_pose and ev.detail == "range":
                    self._nack_hold = True
                    s["range_hold"] = True
            elif ev.kind in _EVENT_COUNTERS:
                c[_EVENT_COUNTERS[ev.kind]] += 1
                if ev.kind == "missing_ack":
                    self._unanswered.pop(ev.seq, None)
            elif ev.kind == "ready":
                s["firmware"], s["device_channels"] = ev.detail, ev.channels
        if ev.kind == "nack":
            self._report("nack", f"device rejected seq {ev.seq}: {ev.detail}"
                         + ("; the pose is outside the board's pulse range, so the mirror "
                            "holds at the last pose the board accepted until the target "
                            "moves (keep the calibration inside the sketch's MIN_US/MAX_US)"
                            if self._nack_hold else ""), now)
        elif ev.kind == "missing_ack":
            self._report("missing", f"no ack for seq {ev.seq} within "
                         f"{1e3 * self.link.ack_timeout_s:.0f} ms", now)
        elif ev.kind == "bad_frame":
            self._report("bad", f"corrupt reply from the device ({ev.detail})", now)
        elif ev.kind == "echo" and not self._seen_echo:
            self._seen_echo = True
            self._error(f"{self.port_url} echoes our own frames back (loop:// or TX wired to "
                        f"RX?); no device is answering")
        elif ev.kind == "unexpected":
            self._report("unexpected", ev.detail, now)
        elif ev.kind == "device_error":
            self._report("device_error", f"Maestro reports: {ev.detail}", now)
        elif ev.kind == "watchdog":
            self._error(f"device watchdog tripped ({ev.detail}): it went 500 ms without a "
                        f"valid frame")
        elif ev.kind == "ready":
            if self._streaming:
                with self._lock:
                    c["device_resets"] += 1
                self._needs_ramp = True
                self._streaming = False
                self._error(f"device reset ($READY {ev.detail}); ramping in again")
            else:
                self._event(f"device ready: {ev.detail}, {ev.channels} channels")
            need = self.arm.dof
            if ev.channels != need:
                self._mismatch = (f"device {ev.detail!r} has {ev.channels} channels, "
                                  f"{self.arm.name} needs {need}; sending no poses")
                self._error(self._mismatch)
            else:
                self._mismatch = None

    def _tick(self, due: float) -> None:
        """One period: write this period's frame first (the time-critical part), then read
        and handle what the device said since the last tick."""
        now = time.monotonic()
        if self._backoff != self.backoff_s[0] and now - self._connected_at > 2.0:
            self._backoff = self.backoff_s[0]       # connected for 2 s: no longer flapping
        self._send_frame(now, due)
        self._read_and_handle(time.monotonic())
        self._check_silence(time.monotonic())

    def _check_silence(self, now: float) -> None:
        """Frames go out but nothing comes back: stop sending poses (heartbeats only, which
        the device holds on) until it answers, then ramp in again. Checked after reading, so
        a tick that came late (a stalled host) reads the replies waiting for it first."""
        if not (self.require_handshake and self.link.confirmed and
                now - self._last_answer > self.silence_s):
            return
        self.link.confirmed = False
        self._maestro_ready = False
        self._needs_ramp = True
        self._streaming = False
        self._connected_at = now
        self._handshake_reported = False
        with self._lock:
            self._s["streaming"] = False
        self._error(f"{self.port_url} stopped answering ({1e3 * self.silence_s:.0f} ms "
                    f"without a reply); sending no poses until it answers, then ramping "
                    f"in again")

    def _heartbeat(self, now: float, due: float) -> None:
        data, seq = self.link.heartbeat(now)
        self._write("heartbeat", data, seq, due)

    def _send_frame(self, now: float, due: float) -> None:
        if isinstance(self.link, MaestroLink) and self.link.confirmed and \
                not self._maestro_ready:
            # It answered a Get Errors, but the limits and positions were never set up.
            if not self.link.queries:       # wait for the replies in flight first
                self._maestro_handshake()
                if self._maestro_ready:
                    self._needs_ramp = True
                    self._event(f"the Maestro on {self.port_url} answers now; limits set")
            return
        confirmed = self.link.confirmed or not self.require_handshake
        if not confirmed:
            if not self._handshake_reported and now - self._connected_at > \
                    self.handshake_timeout_s:
                self._handshake_reported = True
                self._error(f"no $READY or ack from {self.port_url} after "
                            f"{self.handshake_timeout_s:g} s: is the playground firmware "
                            f"running, at {self.baudrate} baud? (still waiting)")
            data, seq = self.link.heartbeat(now, count_missing=False)
            self._write("heartbeat", data, seq, due)
            return
        if self._nack_hold and self._unanswered:
            # The board refused a pose as out of its range and stopped at the one before;
            # poses sent after it may still be in flight. Send none until all are answered,
            # then hold at the last pose it accepted (at rest: it is holding it) until a
            # new target comes: heading for the same one would only be refused again.
            self._heartbeat(now, due)
            return
        if self._nack_hold:
            self._nack_hold = False
            if self._acked_q is not None:
                self.filter.reset(self._acked_q, ramp_s=0.0)
            else:                      # none accepted since connecting: where the ramp began
                self.filter.reset(self._ramp_from, ramp_s=0.0)
            with self._lock:
                self._consumed_id = self._submit_id
        if self._mismatch or self._estop:
            self._heartbeat(now, due)
            return
        force = False
        if self._needs_ramp:
            force = True       # feed the newest target again: the reset forgot it
            start = self._start_q if self._start_q is not None else (
                np.array(self._s["q_sent_rad"]) if self._s["q_sent_rad"] is not None
                else self.calibration.home_rad)
            self.filter.reset(start)
            self._ramp_from = start
            self._start_q = None
            self._needs_ramp = False
            self._event("ramping in from " + ", ".join(
                f"{n} {math.degrees(v):.1f}°" for n, v in zip(self.filter.names, start))
                + f" over {self.safety.ramp_s:g} s")
        with self._lock:
            new = force or self._submit_id != self._consumed_id
            target, sid, t_sub = self._target, self._submit_id, self._t_submit
            self._consumed_id = sid
            if new:                  # heading for a target again: no longer held short
                self._s["range_hold"] = False
        out = self.filter.step(target if new else None)
        pulses = list(out.pulse_us)
        if isinstance(self.link, FirmwareLink):
            pulses = self.calibration.by_channel(pulses)
        data, seq = self.link.pose(pulses, now, out.settled)
        self._unanswered[seq] = out.q_rad
        if len(self._unanswered) > 256:      # answers never came (counted as missing)
            del self._unanswered[next(iter(self._unanswered))]
        self._write("pose", data, seq, due, submit_id=sid, t_submit=t_sub,
                    pulse_us=out.pulse_us, q_rad=out.q_rad)
        self._streaming = True
        with self._lock:
            c, s = self._c, self._s
            c["poses_sent"] += 1
            c["rejected_poses"] += out.rejected
            c["clamped_poses"] += bool(out.clamped)
            c["limited_frames"] += bool(out.limited)
            for name in out.limited:
                self._limited_counts[name] = self._limited_counts.get(name, 0) + 1
            if not out.settled:
                s["arrived"] = False
            s.update(streaming=True, ramping=out.ramping, settled=out.settled,
                     limited_joints=out.limited, q_sent_rad=out.q_rad, pulse_us=out.pulse_us,
                     target_rad=out.target_rad, submit_id_sent=sid)
            if new:
                s["clamped_joints"] = out.clamped
        if out.message and new:
            (self._error if out.rejected else self._event)(out.message)
