"""Server benchmark: gizmo-to-readout latency with N browser tabs dragging at once.

Starts ``python -m playground.cli serve`` as a subprocess on a free loopback port (so its
memory can be read from ``/proc/<pid>/status``), then, for each N in ``--clients``, connects N
fake browsers (``tests/app/wsclient.py``, all on one asyncio loop) and has each drag its gizmo
at ``--rate`` Hz for ``--duration`` seconds. Every gizmo update goes to a distinct target
(a boustrophedon raster, 1 mm apart in x, 0.1 mm apart between rows), so a readout can be
matched to the update it answers by its ``ro-target`` text (printed to 0.1 mm).

Figures, per N:

* latency: time from sending a gizmo update to receiving the readout of that very target
  (p50/p95/p99/max over every matched readout after a warm-up); the worker solves only the
  newest request of each tab, so updates superseded before the worker got to them never get
  a readout — ``answered`` is the fraction that did;
* backlog: p50 of the first third of the run vs the last third (a growing queue anywhere
  shows up as ``last/first`` well above 1);
* send lag: how late the client sent its updates against the 20 Hz schedule (p99) — if this is
  large, the client machine, not the server, was the bottleneck;
* the server's CPU (utime + stime from ``/proc/<pid>/stat``) and the fake tabs' CPU (this
  process), each as a share of one core over the whole drive; on a 2-core machine the two
  compete, so ``tabs CPU`` near 100 % means the load generator itself was saturated;
* the server's RSS (VmRSS) after the run, and its peak (VmHWM) at the end.

With ``--mode track`` every tab first switches to control mode (a 100 Hz loop per tab, one
differential-IK step per tick, drawn at ~30 Hz): the latency is then from the drag to the first
frame that shows that target, and ``ticks/s`` is each tab's controller rate as its frames
report it (the tick counter in the tracking readout), its p5 over tabs.

Usage::

    python benchmarks/bench_server.py                 # N = 1, 10, 30; 20 s each
    python benchmarks/bench_server.py --long          # 60 s each
    python benchmarks/bench_server.py --clients 1,5 --duration 5
    python benchmarks/bench_server.py --mode track --clients 1,10
    python benchmarks/bench_server.py --clients 30 --repeat 5   # the classroom target, 5 runs

Every row carries the machine's 1-minute load average when its run started (``load``): on a
shared machine compare only rows from the same minute, and take final figures on a quiet one.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.app.procfs import children, tabs_held  # noqa: E402
from tests.app.wsclient import AsyncViserClient, Logged  # noqa: E402

TARGET_RE = re.compile(r'id="ro-target"[^>]*>\(([^)]*)\)')
TICK_RE = re.compile(r'id="trk-t"[^>]*>(\d+)')
TRACK = "track (one step per tick)"
READY_RE = re.compile(r"open http://[^:]+:(\d+)/")
CLK_TCK = os.sysconf("SC_CLK_TCK")


# --- the server process ------------------------------------------------------------------------

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def proc_status_kb(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK   # utime + stime


def family(pid: int) -> list[int]:
    """``pid`` and its child processes (``serve --processes N``'s helpers)."""
    return [pid] + children(pid)


class ServerProcess:
    def __init__(self, arm: str, port: int, processes: int = 1):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "playground.cli", "serve", "--host", "127.0.0.1",
             "--port", str(port), "--arm", arm, "--processes", str(processes)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        deadline = time.monotonic() + 30
        self.port = None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            m = READY_RE.search(line)
            if m:
                self.port = int(m.group(1))     # viser moves on to port+1 if it was taken
                break
        if self.port is None:
            self.stop()
            raise RuntimeError("the server did not print its address within 30 s")
        # Keep draining stdout so the server never blocks on a full pipe.
        self._drain = threading.Thread(target=self.proc.stdout.read, daemon=True)
        self._drain.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def cpu_s(self) -> float:
        """CPU time of the server's processes (all of them with ``--processes``)."""
        return sum(proc_cpu_s(p) for p in family(self.pid))

    def rss_mb(self) -> float:
        return sum(proc_status_kb(p, "VmRSS") for p in family(self.pid)) / 1024

    def peak_mb(self) -> float:
        return sum(proc_status_kb(p, "VmHWM") for p in family(self.pid)) / 1024

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()          # SIGTERM to the one process we started
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


# --- one run -----------------------------------------------------------------------------------

def target_of(k: int) -> tuple[float, float]:
    """The k-th target of a tab's drag: a raster 1 mm apart in x, rows 0.1 mm apart in y,
    inside planar2's reach. The 0.02 mm offset keeps 4-decimal rounding unambiguous."""
    row, col = divmod(k, 100)
    col = col if row % 2 == 0 else 99 - col
    return 0.15002 + 0.001 * col, 0.10002 + 0.0001 * row


def key_of(x: float, y: float) -> tuple[int, int]:
    return round(x * 1e4), round(y * 1e4)


@dataclass
class Sample:
    t_send: float
    latency_s: float


@dataclass
class RunResult:
    n: int
    duration_s: float
    sent: int
    readouts: int
    samples: list[Sample]       # exact: a readout of the very target sent
    fresh: list[Sample]         # every send: until a readout of it or of a newer one arrived
    send_lag_s: list[float]     # lateness of each measured send against the schedule
    cpu_s: float                # the server's CPU time over the whole drive (warm-up included)
    client_cpu_s: float         # this process's (the N fake tabs') CPU time over the same
    wall_s: float               # the wall time those two were measured over
    rss_before_mb: float
    rss_after_mb: float
    tick_rates: list[float]     # track mode: each tab's ticks per second (from its frames)
    split: list[int]            # tabs held by each server process (--processes)


class Tab:
    def __init__(self, port: int):
        self.k_of: dict[tuple[int, int], int] = {}      # target key → index of its send
        self.t_send: list[float] = []
        self.answers: list[tuple[int, float]] = []      # (index answered, arrival time)
        self._answered: set[int] = set()
        self.readouts = 0
        self.ticks: list[tuple[float, int]] = []         # (arrival, tick counter) of frames
        self.first = asyncio.Event()
        self.client = AsyncViserClient(port, on_message=self._on_message, keep_log=False)

    def _on_message(self, client: AsyncViserClient, e: Logged) -> None:
        m = e.msg
        if m.get("type") != "GuiUpdateMessage":
            return
        content = m.get("updates", {}).get("content")
        if not content:
            return
        tick = TICK_RE.search(content)
        if tick is not None:
            self.ticks.append((e.t, int(tick.group(1))))
            return
        match = TARGET_RE.search(content)
        if match is None:
            return
        self.readouts += 1
        self.first.set()
        x, y = (float(v) for v in match.group(1).split(","))
        k = self.k_of.get(key_of(x, y))
        if k is not None and k not in self._answered:   # the first readout of it counts:
            self._answered.add(k)                       # control mode redraws it every frame
            self.answers.append((k, e.t))

    def tick_rate(self, t_from: float) -> float:
        """Ticks per second between the first and last frame after ``t_from``."""
        seen = [(t, k) for t, k in self.ticks if t >= t_from]
        if len(seen) < 2 or seen[-1][0] <= seen[0][0]:
            return float("nan")
        return (seen[-1][1] - seen[0][1]) / (seen[-1][0] - seen[0][0])

    def samples(self, t_from: float) -> tuple[list[Sample], list[Sample]]:
        exact = [Sample(self.t_send[k], t - self.t_send[k]) for k, t in self.answers
                 if self.t_send[k] >= t_from]
        fresh, j = [], 0
        answers = sorted(self.answers, key=lambda a: a[1])      # arrival order
        newest = []                                              # running max of k answered
        for k, _ in answers:
            newest.append(max(k, newest[-1]) if newest else k)
        for k, t in enumerate(self.t_send):
            while j < len(answers) and newest[j] < k:
                j += 1
            if j == len(answers):
                break                                            # never answered (run end)
            if t >= t_from:
                fresh.append(Sample(t, answers[j][1] - t))
        return exact, fresh


async def drive(tab: Tab, start: float, duration: float, rate: float,
                lags: list[tuple[float, float]]) -> int:
    """Drag at ``rate`` Hz on an absolute schedule from ``start``, recording (due, lateness)
    of every send in ``lags``; returns the number of messages sent."""
    n = int(duration * rate)
    for i in range(n):
        due = start + i / rate
        delay = due - time.perf_counter()
        if delay > 0:
            await asyncio.sleep(delay)
        x, y = target_of(i)
        tab.k_of[key_of(x, y)] = i
        tab.t_send.append(time.perf_counter())
        t = await tab.client.drag((x, y, 0.0))
        tab.t_send[i] = t
        lags.append((due, max(0.0, t - due)))
    return n


async def run_n(server: ServerProcess, n: int, duration: float, rate: float,
                warmup: float, mode: str = "solve") -> RunResult:
    tabs = [Tab(server.port) for _ in range(n)]
    for tab in tabs:                     # one by one, like tabs being opened
        await tab.client.connect()
        await asyncio.wait_for(tab.first.wait(), 15)
        if mode == "track":
            await tab.client.set_value("control", TRACK)
    await asyncio.sleep(0.5)
    split = tabs_held(family(server.pid), server.port)
    rss_before = server.rss_mb()
    cpu0, client0, wall0 = server.cpu_s(), time.process_time(), time.perf_counter()
    lags: list[tuple[float, float]] = []
    t0 = time.perf_counter() + 0.2
    # Stagger the tabs across one period, as independent users would be.
    starts = [t0 + (i / max(n, 1)) / rate for i in range(n)]
    total = warmup + duration
    await asyncio.gather(*(drive(tab, s, total, rate, lags) for tab, s in zip(tabs, starts)))
    await asyncio.sleep(1.0)             # let the last answers arrive
    cpu = server.cpu_s() - cpu0
    client_cpu, wall = time.process_time() - client0, time.perf_counter() - wall0
    t_measure = t0 + warmup
    exact, fresh = [], []
    for tab in tabs:
        e, f = tab.samples(t_measure)
        exact += e
        fresh += f
    measured = [lag for due, lag in lags if due >= t_measure]
    readouts = sum(tab.readouts for tab in tabs)
    tick_rates = [tab.tick_rate(t_measure) for tab in tabs] if mode == "track" else []
    for tab in tabs:
        await tab.client.close()
    await asyncio.sleep(0.5)
    return RunResult(n, duration, len(measured), readouts, exact, fresh, measured, cpu,
                     client_cpu, wall, rss_before, server.rss_mb(), tick_rates, split)


# --- report ------------------------------------------------------------------------------------

def pct(values, q) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def row(r: RunResult) -> dict:
    lat = np.array([s.latency_s for s in r.samples]) * 1000
    order = np.argsort([s.t_send for s in r.samples])
    lat_t = lat[order]
    third = len(lat_t) // 3
    first = pct(lat_t[:third], 50) if third else float("nan")
    last = pct(lat_t[-third:], 50) if third else float("nan")
    fresh = np.array([s.latency_s for s in r.fresh]) * 1000
    return {
        "N": r.n, "s": r.duration_s, "sent": r.sent, "answered": len(r.samples) / max(r.sent, 1),
        "rps": r.readouts / max(r.n, 1) / r.wall_s,   # per tab, over the whole drive
        "p50": pct(lat, 50), "p95": pct(lat, 95), "p99": pct(lat, 99),
        "max": float(lat.max()) if len(lat) else float("nan"),
        "fresh50": pct(fresh, 50), "fresh99": pct(fresh, 99),
        "first": first, "last": last, "growth": last / first if first else float("nan"),
        "lag99": pct(np.array(r.send_lag_s) * 1000, 99),
        "cpu": r.cpu_s / r.wall_s * 100, "client": r.client_cpu_s / r.wall_s * 100,
        "rss0": r.rss_before_mb, "rss1": r.rss_after_mb, "split": "/".join(map(str, r.split)),
        "ticks": pct(r.tick_rates, 50) if r.tick_rates else float("nan"),
        "ticks5": pct(r.tick_rates, 5) if r.tick_rates else float("nan"),
    }


COLUMNS = (  # header, width, format, key
    ("N", 3, "{:>3}", "N"), ("dur", 4, "{:>3.0f}s", "s"), ("sent", 6, "{:>6}", "sent"),
    ("answered", 8, "{:>8.1%}", "answered"), ("readouts/s", 10, "{:>10.1f}", "rps"),
    ("p50", 6, "{:>6.1f}", "p50"),
    ("p95", 6, "{:>6.1f}", "p95"), ("p99", 6, "{:>6.1f}", "p99"), ("max", 6, "{:>6.1f}", "max"),
    ("fresh p50", 9, "{:>9.1f}", "fresh50"), ("fresh p99", 9, "{:>9.1f}", "fresh99"),
    ("p50 1st⅓", 8, "{:>8.1f}", "first"), ("p50 last⅓", 9, "{:>9.1f}", "last"),
    ("last/1st", 8, "{:>8.2f}", "growth"), ("send lag p99", 12, "{:>12.1f}", "lag99"),
    ("srv CPU", 7, "{:>6.0f}%", "cpu"), ("tabs CPU", 8, "{:>7.0f}%", "client"),
    ("RSS MB", 11, "{:>11}", "rss"), ("tabs/process", 12, "{:>12}", "split"),
    ("load", 5, "{:>5.1f}", "load"),
)
TRACK_COLUMNS = (("ticks/s p50", 11, "{:>11.1f}", "ticks"), ("ticks/s p5", 10, "{:>10.1f}",
                                                              "ticks5"))


def print_table(rows: list[dict], server: ServerProcess, rss_start: float, rate: float,
                mode: str = "solve") -> None:
    columns = COLUMNS + (TRACK_COLUMNS if mode == "track" else ())
    print()
    print(f"gizmo update → readout of that target, {rate:g} Hz per tab, {mode} mode; latencies "
          f"in ms; server pid {server.pid}, RSS at start {rss_start:.1f} MB")
    head = " ".join(f"{h:>{w}}" for h, w, _, _ in columns)
    print(head)
    print("-" * len(head))
    for d in rows:
        d = dict(d, rss=f"{d['rss0']:.1f}→{d['rss1']:.1f}")
        print(" ".join(fmt.format(d[key]) for _, _, fmt, key in columns))
    print(f"server peak RSS (VmHWM) {server.peak_mb():.1f} MB.\n"
          "answered: updates that got a readout of their own target (the rest were superseded "
          "before the worker took them: it solves only each tab's newest); fresh: from each "
          "update until a readout of it or of a newer one; RSS MB: with the N tabs connected → "
          "after they left.")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clients", default="1,10,30", help="comma-separated tab counts (1,10,30)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds measured per N (20)")
    p.add_argument("--long", action="store_true", help="60 s per N")
    p.add_argument("--rate", type=float, default=20.0, help="gizmo updates per second per tab")
    p.add_argument("--warmup", type=float, default=1.0, help="seconds not measured, per N")
    p.add_argument("--arm", default="planar2", help="planar2 only: the raster fits its reach")
    p.add_argument("--mode", choices=("solve", "track"), default="solve",
                   help="solve (default), or track: every tab in control mode at 100 Hz")
    p.add_argument("--repeat", type=int, default=1,
                   help="runs of each N, one after another (the target: 5 in a row)")
    p.add_argument("--processes", type=int, default=1,
                   help="serve --processes N: the server's processes (CPU and RSS are "
                        "their sums)")
    args = p.parse_args(argv)
    duration = 60.0 if args.long else args.duration
    counts = [int(v) for v in args.clients.split(",") if v.strip()]
    if args.arm != "planar2":
        p.error("the target raster is laid out for planar2's reach")
    if duration * args.rate > 10_000:
        p.error("at most 10 000 updates per tab (the raster's unique targets)")

    server = ServerProcess(args.arm, free_port(), args.processes)
    try:
        rss_start = server.rss_mb()
        print(f"server: pid {server.pid} on 127.0.0.1:{server.port}, {args.processes} "
              f"process(es), RSS {rss_start:.1f} MB",
              flush=True)
        rows = []
        for n in counts:
            for _ in range(max(1, args.repeat)):
                print(f"N = {n}: {duration:g} s at {args.rate:g} Hz …", flush=True)
                load = os.getloadavg()[0]
                r = asyncio.run(run_n(server, n, duration, args.rate, args.warmup, args.mode))
                rows.append(dict(row(r), load=load))
        print_table(rows, server, rss_start, args.rate, args.mode)
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
