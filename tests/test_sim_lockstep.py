"""`mavformation-sim --lockstep`: sim time runs exactly to each grant read from stdin and no further,
each stop is reported on stdout, and no telemetry is ever stamped later than the latest grant."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from mavformation_sim.ports import loopback_argv

from mavformation.bridge.codec import Codec
from tests.support import LineReader, free_udp_block

pytestmark = pytest.mark.integration
LINE_TIMEOUT_S = 20.0  # only catches a hung simulator


@contextmanager
def _lockstep_sim(count: int, base: int) -> Iterator[tuple[subprocess.Popen[str], LineReader]]:
    proc = subprocess.Popen([sys.executable, "-m", "mavformation_sim", *loopback_argv(count, base),
                             "--speedup", "20", "--lockstep"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    try:
        yield proc, LineReader(proc.stdout)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        proc.wait(20)


def _event(lines: LineReader) -> dict[str, object]:
    return dict(json.loads(lines.line(LINE_TIMEOUT_S)))


def _grant(proc: subprocess.Popen[str], t: float) -> None:
    assert proc.stdin is not None
    proc.stdin.write(f"{t!r}\n")
    proc.stdin.flush()


def test_sim_time_stops_exactly_at_each_grant_and_telemetry_never_passes_it() -> None:
    base = free_udp_block(2)
    listeners = []
    for i in range(2):  # where the vehicles' offboard links send (the ground's udpin ports)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base + i))
        s.settimeout(0.05)
        listeners.append(s)
    try:
        with _lockstep_sim(2, base) as (proc, lines):
            assert _event(lines)["event"] == "ready"
            assert _event(lines) == {"event": "at", "sim_time_s": 0.0}
            # grants off the 20 ms physics lattice: the last step is shortened to land on each one
            grants = [0.05, 0.1, 0.37, 0.5, 1.0, 1.03]
            for t in grants:
                _grant(proc, t)
                assert _event(lines) == {"event": "at", "sim_time_s": t}
            _grant(proc, 0.7)  # a grant behind the clock changes nothing
            with pytest.raises(TimeoutError):  # and without a new grant the sim waits
                lines.line(0.5)
            stamps: list[int] = []
            codec = Codec(255, 190)
            for s in listeners:
                while True:
                    try:
                        data = s.recv(65535)
                    except TimeoutError:
                        break
                    stamps += [m.time_boot_ms for m in codec.parse_datagram(data)
                               if m.get_type() == "LOCAL_POSITION_NED"]
            assert stamps and max(stamps) <= 1030 and max(stamps) >= 990
            proc.send_signal(signal.SIGTERM)
            stats = _event(lines)
            assert stats["event"] == "stats" and stats["sim_time_s"] == 1.03
            # every grant counted (the stale one too); one stop per grant that moved the clock, plus t = 0
            assert stats["lockstep"]["grants"] == len(grants) + 1
            assert stats["lockstep"]["waits"] == len(grants) + 1
            assert stats["counters"].get("bad_grant", 0) == 0
    finally:
        for s in listeners:
            s.close()
