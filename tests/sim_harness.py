"""Sim test harness: free UDP port ranges and the simulator as a real subprocess."""

from __future__ import annotations

import contextlib
import json
import random
import select
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any


def free_udp_base(count: int) -> int:
    """A base port P with P..P+count-1 free for UDP on loopback (random, so parallel tests do not collide)."""
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 60000 - count)
        socks: list[socket.socket] = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return base
    raise RuntimeError("no free UDP port range found")


@dataclass
class SimProcess:
    """A running sim: its ready line (endpoints) and, after exit, its stats line."""

    proc: subprocess.Popen[str]
    ready: dict[str, Any]
    stats: dict[str, Any] = field(default_factory=dict)
    stderr: str = ""


def _readline(proc: subprocess.Popen[str], timeout_s: float) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        raise TimeoutError("the simulator printed nothing")
    return proc.stdout.readline()


@contextlib.contextmanager
def running_sim(*args: str, startup_timeout_s: float = 20.0) -> Iterator[SimProcess]:
    """Start `python -m mavformation_sim ARGS`, wait for its ready line, stop it with SIGTERM afterwards."""
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "mavformation_sim", *args], stdout=subprocess.PIPE, stderr=err, text=True
        )
        sim: SimProcess | None = None
        try:
            line = _readline(proc, startup_timeout_s)
            if not line:
                proc.wait(5)
                err.seek(0)
                raise RuntimeError(f"simulator exited with {proc.returncode}: {err.read()}")
            sim = SimProcess(proc, json.loads(line))
            yield sim
        finally:
            proc.terminate()
            try:
                out, _ = proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
            err.seek(0)
            if sim is not None:
                sim.stderr = err.read()
                lines = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
                sim.stats = next((x for x in lines if x.get("event") == "stats"), {})
