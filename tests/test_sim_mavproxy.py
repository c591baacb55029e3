"""MAVProxy (the pip `MAVProxy` in our test extra) connects to the sim, sees PX4 mode names and all params.

MAVProxy asks for the parameters over MAVLink FTP first; the sim refuses at once (it has no files), so
the plain PARAM_REQUEST_LIST download follows without MAVProxy's ~12 s FTP timeout.
"""

from __future__ import annotations

import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
from mavformation_sim.flavour import PX4

from tests.sim_harness import loopback_sim

pytestmark = pytest.mark.integration


def _read_until(proc: subprocess.Popen[str], marker: str, timeout_s: float) -> str:
    """MAVProxy's output up to and including the first line containing ``marker`` (or the deadline).

    Lines come through a reader thread: select() on the pipe cannot see lines that readline() has
    already pulled into its buffer, so a marker arriving in the same chunk as earlier lines would be
    missed until the deadline."""
    assert proc.stdout is not None
    stdout = proc.stdout
    queued: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [queued.put(line) for line in stdout], daemon=True).start()
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = queued.get(timeout=left)
        except queue.Empty:
            break
        lines.append(line)
        if marker in line:
            break
    return "".join(lines)


def test_mavproxy_connects_and_reads_px4_modes_and_params(tmp_path: Path) -> None:
    exe = shutil.which("mavproxy.py")
    assert exe is not None, "MAVProxy is part of the test extra (pip install -e .[test])"
    expected = f"Received {len(PX4().param_specs(1))} parameters"
    with (
        loopback_sim(1) as sim,
        subprocess.Popen(
            [
                exe,
                f"--master=udpin:127.0.0.1:{sim.base}",
                "--non-interactive",
                "--daemon",
                "--state-basedir",
                str(tmp_path),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        ) as proxy,
    ):
        try:
            out = _read_until(proxy, expected, timeout_s=30.0)
        finally:
            proxy.terminate()
            proxy.communicate(timeout=10)
    assert "Detected vehicle 1:1" in out
    assert "Mode LOITER" in out  # PX4 AUTO_LOITER decoded from the packed custom_mode
    assert expected in out
    assert "fence breach" not in out and "FTP: request timed out" not in out
    assert sim.stats["counters"].get("handler_errors", 0) == 0
