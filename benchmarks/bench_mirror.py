"""Mirror timing over a real pty to the emulator: the send loop's period jitter, and the time
from a solved pose to its frame leaving.

For each rate (50 and 100 Hz) this runs the emulator in a separate process (as a board would
be), streams planar2 through the Mirror for ``--seconds``, while a solver thread solves a
moving target with ``solve()`` and submits each result at random moments (2–18 ms apart, so
the phase to the mirror's ticks is uniform). It reports

* period error ``e_k = (t_k − t_{k−1}) − T`` of successive pose frames (t_k: when ``write``
  started), p50 / p99 / max of ``|e_k|``;
* lateness ``t_k − due_k`` against the mirror's schedule;
* submit → written: from ``submit()`` to the return of the ``write`` of the first frame
  computed from that pose (poses overtaken by a newer one before any frame are counted, not
  timed — the mirror keeps only the newest). Expected: uniform over one period, plus the write.

Each rate runs with the mirror thread at normal priority and, when permitted, under
SCHED_FIFO (``Mirror(realtime=True)``); the load column is the 1-minute load average, since
other processes on the machine are the main source of jitter at normal priority.

Run: ``.venv/bin/python benchmarks/bench_mirror.py [--seconds 10] [--in-process]``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from playground.hardware.emulator import EmulatorConfig, PtyEmulator
from playground.hardware.mirror import Mirror
from playground.kinematics.arm import get_arm
from playground.kinematics.solve import solve


class Emulator:
    """The emulator in its own process (default) or in this one."""

    def __init__(self, in_process: bool):
        self.in_process = in_process
        self.tmp = tempfile.TemporaryDirectory(prefix="bench-mirror-")
        link = os.path.join(self.tmp.name, "ttyBENCH")
        if in_process:
            self.emu = PtyEmulator(EmulatorConfig(channels=2), link_dir=self.tmp.name,
                                   name="ttyBENCH").start()
            self.path = self.emu.path
        else:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "playground.hardware.emulator", "--channels", "2",
                 "--link", link], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            self.path = self.proc.stdout.readline().strip()

    def close(self) -> None:
        if self.in_process:
            self.emu.stop()
        else:
            self.proc.terminate()
            self.proc.wait(timeout=5)
        self.tmp.cleanup()


def run_rate(path: str, rate_hz: float, seconds: float, seed: int = 1,
             realtime: bool = False) -> dict:
    arm = get_arm("planar2")
    frames = []
    events = []
    mirror = Mirror(arm, path, rate_hz=rate_hz, ramp_s=0.0, on_frame=frames.append,
                    on_event=events.append, realtime=realtime)
    stop = threading.Event()
    submits: dict[int, float] = {}

    def solver():
        rng = random.Random(seed)
        q = arm.home
        t0 = time.perf_counter()
        while not stop.is_set():
            t = time.perf_counter() - t0
            target = (0.25 + 0.03 * math.cos(2 * t), 0.15 + 0.03 * math.sin(2 * t))
            result = solve(arm, target, q0=q)
            if result.converged:
                q = result.q
                sid = mirror.submit(q)
                submits[sid] = time.perf_counter()
            time.sleep(rng.uniform(0.002, 0.018))

    with mirror:
        if not mirror.wait_until(lambda s: s.streaming, 5.0):
            raise SystemExit(f"mirror did not stream: {mirror.state.last_error}")
        worker = threading.Thread(target=solver, daemon=True)
        worker.start()
        time.sleep(0.5)                        # warm-up: first solves, caches
        start = len(frames)
        time.sleep(seconds)
        stop.set()
        worker.join()
        state = mirror.state
    poses = [f for f in frames[start:] if f.kind == "pose"]
    t_write = np.array([f.t_write for f in poses])
    period = 1.0 / rate_hz
    err = np.abs(np.diff(t_write) - period)
    late = np.array([f.t_write - f.t_due for f in poses])
    first_frame: dict[int, float] = {}
    for f in poses:
        if f.submit_id and f.submit_id not in first_frame:
            first_frame[f.submit_id] = f.t_written - f.t_submit
    lat = np.array(list(first_frame.values()))
    write = np.array([f.t_written - f.t_write for f in poses])
    mode = "normal"
    if realtime:
        mode = "FIFO" if any("SCHED_FIFO" in e for e in events) else "refused"
    return dict(rate=rate_hz, mode=mode, load=os.getloadavg()[0], frames=len(poses),
                mean_period_ms=1e3 * np.mean(np.diff(t_write)),
                err_p50_ms=1e3 * np.percentile(err, 50), err_p99_ms=1e3 * np.percentile(err, 99),
                err_max_ms=1e3 * err.max(), late_p99_ms=1e3 * np.percentile(late, 99),
                submits=len(submits), timed=len(lat), lat_p50_ms=1e3 * np.percentile(lat, 50),
                lat_p99_ms=1e3 * np.percentile(lat, 99), lat_max_ms=1e3 * lat.max(),
                write_p99_ms=1e3 * np.percentile(write, 99), acks=state.acks,
                missing=state.missing_acks, nacks=state.nacks)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="per rate (default 10)")
    p.add_argument("--rates", type=float, nargs="+", default=[50.0, 100.0])
    p.add_argument("--in-process", action="store_true",
                   help="run the emulator in this process (shares the GIL with the mirror)")
    p.add_argument("--modes", nargs="+", choices=("normal", "realtime"),
                   default=["normal", "realtime"],
                   help="scheduling of the mirror thread (realtime: SCHED_FIFO, if permitted)")
    args = p.parse_args(argv)
    emu = Emulator(args.in_process)
    try:
        rows = [run_rate(emu.path, r, args.seconds, realtime=(m == "realtime"))
                for m in args.modes for r in args.rates]
    finally:
        emu.close()
    where = "in-process" if args.in_process else "separate process"
    print(f"mirror over a pty to the emulator ({where}), {args.seconds:g} s per rate, "
          f"planar2, solver thread submitting every 2–18 ms")
    print(f"{'sched':>7} {'load':>5} {'rate':>5} {'frames':>6} {'period':>7} | "
          f"{'|period err| ms':^22} | {'late':>6} | {'submit → written ms':^22} | "
          f"{'write':>6} | acks / missing / nacks")
    print(f"{'':>7} {'1 min':>5} {'Hz':>5} {'':>6} {'ms':>7} | {'p50':>6} {'p99':>6} "
          f"{'max':>8} | {'p99':>6} | {'p50':>6} {'p99':>6} {'max':>8} | {'p99':>6} |")
    for r in rows:
        print(f"{r['mode']:>7} {r['load']:>5.2f} {r['rate']:>5.0f} {r['frames']:>6} "
              f"{r['mean_period_ms']:>7.3f} | "
              f"{r['err_p50_ms']:>6.3f} {r['err_p99_ms']:>6.3f} {r['err_max_ms']:>8.3f} | "
              f"{r['late_p99_ms']:>6.3f} | {r['lat_p50_ms']:>6.3f} {r['lat_p99_ms']:>6.3f} "
              f"{r['lat_max_ms']:>8.3f} | {r['write_p99_ms']:>6.3f} | {r['acks']} / "
              f"{r['missing']} / {r['nacks']}")
    for r in rows:
        period_ms = 1e3 / r["rate"]
        print(f"{r['mode']}, {r['rate']:.0f} Hz: jitter p99 {r['err_p99_ms']:.3f} ms (target ≤ 3 ms"
              f"{', met' if r['err_p99_ms'] <= 3 else ', MISSED'}); submit → written p99 "
              f"{r['lat_p99_ms']:.3f} ms vs one period {period_ms:.1f} ms"
              f"{' (met)' if r['lat_p99_ms'] <= period_ms else ' (MISSED)'}; "
              f"{r['timed']} of {r['submits']} submits reached a frame, the rest were "
              f"overtaken by newer poses")
    return 0


if __name__ == "__main__":
    sys.exit(main())
