"""Benchmark of the simulator: real-time factor, CPU use and telemetry jitter versus fleet size.

``python -m mavformation_sim.bench --vehicles 1,10,50,100`` starts the sim as a subprocess per case
(offboard link per vehicle + the shared GCS link, default PX4 stream rates: 50 Hz LOCAL_POSITION_NED and
GLOBAL_POSITION_INT on both links), consumes every datagram of every stream with plain sockets and a
minimal MAVLink 2 frame splitter, and prints one table row per case:

- rtf: sim seconds per wall second from LOCAL_POSITION_NED.time_boot_ms versus arrival time;
- cpu: CPU time of the sim process per wall second (from /proc/PID/stat; 1.0 = one full core);
- msg/s: frames received per wall second (all links);
- period / jitter: LOCAL_POSITION_NED inter-arrival on the offboard links (kernel receive timestamps,
  SO_TIMESTAMPNS), mean and standard deviation, and the 99th percentile of |period − mean| (wall ms; at
  speed-up 1 the nominal period is 20 ms);
- lost: fraction of LOCAL_POSITION_NED frames missing (from gaps in time_boot_ms).
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .ports import MAX_VEHICLES, free_udp_base, loopback_argv

LPN_ID = 32
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True, slots=True)
class Row:
    """One benchmark case's results."""

    vehicles: int
    speedup: float
    rtf: float
    cpu_cores: float
    msgs_per_s: float
    period_ms: float
    jitter_std_ms: float
    jitter_p99_ms: float
    lost: float


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def _kernel_time(ancillary: list[tuple[int, int, bytes]]) -> float:
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = struct.unpack("qq", payload[:16])
            return float(sec + nsec * 1e-9)
    return time.time()


def _frames(data: bytes) -> list[tuple[int, int, bytes]]:
    """(msgid, sysid, payload) of every MAVLink 2 frame in a datagram (v1 frames are skipped)."""
    out: list[tuple[int, int, bytes]] = []
    k, n = 0, len(data)
    while k + 12 <= n:
        if data[k] != 0xFD:
            k += 1
            continue
        length = data[k + 1]
        signed = 13 if data[k + 2] & 1 else 0
        end = k + 12 + length + signed
        if end > n:
            break
        msgid = data[k + 7] | (data[k + 8] << 8) | (data[k + 9] << 16)
        out.append((msgid, data[k + 5], data[k + 10 : k + 10 + length]))
        k = end
    return out


def run_case(vehicles: int, speedup: float, duration_s: float, warmup_s: float) -> Row:
    base = free_udp_base(vehicles + 1)
    gcs_port = base + vehicles
    socks = []
    for i in range(vehicles + 1):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        # kernel receive timestamps: the arrival times do not depend on how fast this client reads
        s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        s.bind(("127.0.0.1", base + i))
        s.setblocking(False)
        socks.append(s)
    cmd = [
        sys.executable,
        "-m",
        "mavformation_sim",
        *loopback_argv(vehicles, base, gcs_port=gcs_port),
        "--speedup",
        str(speedup),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    selector = selectors.DefaultSelector()
    for s in socks:
        selector.register(s, selectors.EVENT_READ)
    try:
        assert proc.stdout is not None
        json.loads(proc.stdout.readline())
        arrivals: list[list[float]] = [[] for _ in range(vehicles)]
        boots: list[list[int]] = [[] for _ in range(vehicles)]
        frames = 0
        start = time.monotonic()
        measuring = False
        cpu0 = 0.0
        t_measure = start + warmup_s
        end = t_measure + duration_s
        while True:
            now = time.monotonic()
            if now >= end:
                break
            if not measuring and now >= t_measure:
                measuring, cpu0, frames = True, _cpu_s(proc.pid), 0
            for key, _ in selector.select(0.05):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                is_offboard = sock is not socks[-1]
                while True:
                    try:
                        data, ancillary, _, _ = sock.recvmsg(65536, 64)
                    except BlockingIOError:
                        break
                    arrival = _kernel_time(ancillary)
                    for msgid, sysid, payload in _frames(data):
                        frames += 1
                        if measuring and is_offboard and msgid == LPN_ID:
                            boot = struct.unpack_from("<I", payload.ljust(4, b"\0"))[0]
                            arrivals[sysid - 1].append(arrival)
                            boots[sysid - 1].append(boot)
        wall = time.monotonic() - t_measure
        cpu = (_cpu_s(proc.pid) - cpu0) / wall
    finally:
        proc.terminate()
        proc.wait(10)
        selector.close()
        for s in socks:
            s.close()
    return _summarise(vehicles, speedup, arrivals=arrivals, boots=boots, msgs_per_s=frames / wall, cpu=cpu)


def _summarise(
    vehicles: int,
    speedup: float,
    *,
    arrivals: list[list[float]],
    boots: list[list[int]],
    msgs_per_s: float,
    cpu: float,
) -> Row:
    periods, rtfs, expected, got = [], [], 0, 0
    for arr, boot in zip(arrivals, boots, strict=True):
        if len(arr) < 3:
            continue
        a = np.array(arr)
        b = np.array(boot, dtype=np.float64) / 1000.0
        periods.append(np.diff(a) * 1000.0)
        rtfs.append((b[-1] - b[0]) / (a[-1] - a[0]))
        step = np.median(np.diff(b))
        expected += round((b[-1] - b[0]) / step) + 1 if step > 0 else len(b)
        got += len(b)
    if not periods:
        return Row(vehicles, speedup, float("nan"), cpu, msgs_per_s, *(float("nan"),) * 4)
    p = np.concatenate(periods)
    dev = np.abs(p - p.mean())
    return Row(
        vehicles,
        speedup,
        float(np.median(rtfs)),
        cpu,
        msgs_per_s,
        float(p.mean()),
        float(p.std()),
        float(np.percentile(dev, 99)),
        max(0.0, 1.0 - got / max(expected, 1)),
    )


def _cases(text: str, speedup: float, extra: str) -> list[tuple[int, float]]:
    cases = [(int(v), speedup) for v in text.split(",") if v.strip()]
    for item in (x for x in extra.split(",") if x.strip()):
        n, _, k = item.partition("@")
        cases.append((int(n), float(k)))
    too_many = [n for n, _ in cases if n > MAX_VEHICLES]
    if too_many:
        raise SystemExit(f"--vehicles {too_many[0]}: one simulator is one MAVLink network, whose system ids "
                         f"are 1..{MAX_VEHICLES}; benchmark at most {MAX_VEHICLES} vehicles per simulator")
    return cases


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mavformation_sim.bench", description=__doc__.splitlines()[0])
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicles", default="1,10,50,100,200", help="comma-separated fleet sizes")
    p.add_argument("--speedup", type=float, default=1.0, help="speed-up for the --vehicles cases")
    p.add_argument(
        "--extra", default="7@20", help="extra cases N@K (N vehicles at speed-up K), comma-separated"
    )
    p.add_argument("--duration", type=float, default=8.0, help="measured wall seconds per case")
    p.add_argument("--warmup", type=float, default=2.0, help="wall seconds before measuring")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    header = (
        f"{'vehicles':>8} {'speedup':>7} {'rtf':>7} {'cpu':>6} {'msg/s':>8} {'period_ms':>9} "
        f"{'jit_std':>7} {'jit_p99':>7} {'lost':>6} {'sim_s/cpu_s':>11}"
    )
    print(header)
    print("-" * len(header))
    for vehicles, speedup in _cases(args.vehicles, args.speedup, args.extra):
        r = run_case(vehicles, speedup, args.duration, args.warmup)
        print(
            f"{r.vehicles:>8} {r.speedup:>7.1f} {r.rtf:>7.3f} {r.cpu_cores:>6.2f} {r.msgs_per_s:>8.0f} "
            f"{r.period_ms:>9.2f} {r.jitter_std_ms:>7.2f} {r.jitter_p99_ms:>7.2f} {r.lost:>6.3f} "
            f"{r.rtf / max(r.cpu_cores, 1e-9):>11.1f}",
            flush=True,
        )
    print(
        "rtf = sim s per wall s (achieved; requested = speedup); cpu = sim process cores; jitter = "
        "LOCAL_POSITION_NED inter-arrival std / p99 |dev| (wall ms); lost = missing LOCAL_POSITION_NED; "
        "sim_s/cpu_s = speed-up one free core sustains"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
