"""Shared plumbing of the test suite: the missions folder, free loopback ports, the TCP listener check
and a bounded reader for a child process's pipe. Fixtures built on these live in ``conftest.py``."""

from __future__ import annotations

import queue
import socket
import threading
import time
from pathlib import Path
from typing import IO

from mavformation_sim.ports import PORT_RANGE, free_udp_base

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
HOST = "127.0.0.1"

# Ports handed out in this process: a later block never overlaps an earlier one even before the
# earlier one's user has bound it (two probes in a row would otherwise see the same free ports).
_handed_out: set[int] = set()
_lock = threading.Lock()


def free_udp_block(count: int = 1) -> int:
    """A base port P with P..P+count-1 free for UDP on loopback and not handed out before in this run.

    Candidates are random below the ephemeral range (``mavformation_sim.ports``), so parallel runs
    spread out and OS-chosen ports of the processes under test cannot take them."""
    with _lock:
        for _ in range(200):
            base = free_udp_base(count)
            block = set(range(base, base + count))
            if not block & _handed_out:
                _handed_out.update(block)
                return base
    raise RuntimeError(f"no fresh block of {count} UDP ports in {PORT_RANGE}")


def free_tcp_port() -> int:
    """A TCP port on loopback that was free a moment ago (OS-chosen, so parallel runs do not collide)."""
    with _lock:
        while True:
            with socket.socket() as s:
                s.bind((HOST, 0))
                port = int(s.getsockname()[1])
            if port not in _handed_out:
                _handed_out.add(port)
                return port


def tcp_listeners(port: int) -> set[str]:
    """The local addresses listening on TCP ``port``, from /proc/net/tcp ("127.0.0.1", "0.0.0.0")."""
    found: set[str] = set()
    for row in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = row.split()
        address, hex_port = fields[1].split(":")
        if fields[3] == "0A" and int(hex_port, 16) == port:  # state LISTEN
            found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


class LineReader:
    """The lines of a child's text pipe through a reader thread, each wait bounded by a timeout.

    A thread rather than select(): readline() buffers several lines at once, which select() cannot see."""

    def __init__(self, pipe: IO[str] | None) -> None:
        assert pipe is not None, "start the process with this stream = subprocess.PIPE"
        self._lines: queue.Queue[str | None] = queue.Queue()
        self.seen: list[str] = []
        self._thread = threading.Thread(target=self._pump, args=(pipe,), daemon=True)
        self._thread.start()

    def _pump(self, pipe: IO[str]) -> None:
        for line in pipe:
            self._lines.put(line)
        self._lines.put(None)  # end of stream

    def line(self, timeout_s: float) -> str:
        """The next line; TimeoutError if none within ``timeout_s``, EOFError at the end of the stream."""
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty:
            raise TimeoutError(f"no line within {timeout_s:g} s; so far: {self.seen[-5:]}") from None
        if line is None:
            self._lines.put(None)
            raise EOFError(f"stream ended; last lines: {self.seen[-5:]}")
        self.seen.append(line)
        return line

    def until(self, marker: str, timeout_s: float) -> str:
        """Lines up to and including the first containing ``marker``; TimeoutError/EOFError otherwise."""
        deadline = time.monotonic() + timeout_s
        start = len(self.seen)
        while marker not in self.line(max(deadline - time.monotonic(), 0.0)):
            pass
        return "".join(self.seen[start:])

    def rest(self, timeout_s: float) -> str:
        """Everything until the end of the stream (the process has exited or is exiting)."""
        self._thread.join(timeout_s)
        lines: list[str] = []
        while True:
            try:
                line = self._lines.get_nowait()
            except queue.Empty:
                break
            if line is None:
                self._lines.put(None)
                break
            lines.append(line)
        self.seen += lines
        return "".join(lines)
