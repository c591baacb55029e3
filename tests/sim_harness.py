"""The one way the tests start the simulator: `python -m mavformation_sim` as a real subprocess on
free loopback ports, its ready line read with a timeout, stopped with a signal (SIGTERM unless told),
its stats line and stderr kept. ``conftest.py`` wraps it in fixtures (one per test or one per module)."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from mavformation_sim.ports import loopback_argv

from tests.support import LineReader, free_udp_block

__all__ = ["SimProcess", "StartSim", "loopback_sim", "running_sim"]


@dataclass
class SimProcess:
    """A running sim: its ready line (endpoints), readers of its stdout and stderr, and after exit its
    stats line, whole stderr and exit code."""

    proc: subprocess.Popen[str]
    ready: dict[str, Any]
    output: LineReader
    log: LineReader  # stderr: warnings such as "CPU cannot keep up" arrive here while it runs
    stats: dict[str, Any] = field(default_factory=dict)
    stderr: str = ""
    returncode: int | None = None
    base: int = 0  # vehicle i's offboard link sends to base + i (loopback_sim)
    gcs_port: int = 0


@contextlib.contextmanager
def running_sim(
    *args: str, startup_timeout_s: float = 60.0, stop_signal: int = signal.SIGTERM
) -> Iterator[SimProcess]:
    """Start `python -m mavformation_sim ARGS`, wait for its ready line, stop it with ``stop_signal``.

    The startup timeout only catches a sim that never starts (a loaded box takes seconds to import)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "mavformation_sim", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    output, log = LineReader(proc.stdout), LineReader(proc.stderr)
    sim: SimProcess | None = None
    try:
        try:
            line = output.line(startup_timeout_s)
        except (EOFError, TimeoutError) as problem:
            proc.kill()
            proc.wait(10)
            detail = f"{problem}, exit {proc.returncode}"
            raise RuntimeError(f"simulator did not start ({detail}): {log.rest(10)}") from problem
        ready = json.loads(line)
        assert ready["event"] == "ready", ready
        sim = SimProcess(proc, ready, output, log)
        yield sim
    finally:
        if proc.poll() is None:
            proc.send_signal(stop_signal)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if sim is not None:
            sim.returncode = proc.returncode
            log.rest(10)
            sim.stderr = "".join(log.seen)
            lines = [json.loads(x) for x in output.rest(10).splitlines() if x.startswith("{")]
            sim.stats = next((x for x in lines if x.get("event") == "stats"), {})


@contextlib.contextmanager
def loopback_sim(count: int, *args: str, gcs: bool = False, **options: Any) -> Iterator[SimProcess]:
    """``count`` vehicles whose offboard links send to a free block base..base+count-1 (``sim.base``);
    with ``gcs`` their shared GCS link sends to ``sim.gcs_port`` = base + count, else it is off.
    ``options`` go to ``running_sim``."""
    base = free_udp_block(count + 1 if gcs else count)
    gcs_port = base + count if gcs else 0
    with running_sim(*loopback_argv(count, base, gcs_port=gcs_port), *args, **options) as sim:
        sim.base, sim.gcs_port = base, gcs_port
        yield sim


StartSim = Callable[..., SimProcess]
"""The ``sim`` / ``module_sim`` fixtures: ``start(count, *args, gcs=False, **running_sim_options)``."""
