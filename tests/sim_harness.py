"""Sim test harness: the simulator as a real subprocess on free loopback ports, stopped with SIGTERM."""

from __future__ import annotations

import contextlib
import json
import select
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from mavformation_sim.ports import free_udp_base, loopback_argv

__all__ = ["SimProcess", "free_udp_base", "loopback_sim", "running_sim"]


@dataclass
class SimProcess:
    """A running sim: its ready line (endpoints) and, after exit, its stats line."""

    proc: subprocess.Popen[str]
    ready: dict[str, Any]
    stats: dict[str, Any] = field(default_factory=dict)
    stderr: str = ""
    returncode: int | None = None
    base: int = 0  # vehicle i's offboard link sends to base + i (loopback_sim)
    gcs_port: int = 0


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
                sim.returncode = proc.returncode
                sim.stderr = err.read()
                lines = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
                sim.stats = next((x for x in lines if x.get("event") == "stats"), {})


@contextlib.contextmanager
def loopback_sim(count: int, *args: str, gcs: bool = False) -> Iterator[SimProcess]:
    """``count`` vehicles whose offboard links send to a free block base..base+count-1 (``sim.base``);
    with ``gcs`` their shared GCS link sends to ``sim.gcs_port`` = base + count, else it is off."""
    base = free_udp_base(count + 1 if gcs else count)
    gcs_port = base + count if gcs else 0
    with running_sim(*loopback_argv(count, base, gcs_port=gcs_port), *args) as sim:
        sim.base, sim.gcs_port = base, gcs_port
        yield sim
