"""MAVProxy (the pip `MAVProxy` in our test extra) connects to the sim, sees PX4 mode names and all params.

MAVProxy asks for the parameters over MAVLink FTP first; the sim refuses at once (it has no files), so
the plain PARAM_REQUEST_LIST download follows without MAVProxy's ~12 s FTP timeout.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from mavformation_sim.flavour import PX4

from tests.sim_harness import loopback_sim
from tests.support import LineReader

pytestmark = pytest.mark.integration


def test_mavproxy_connects_and_reads_px4_modes_and_params(tmp_path: Path) -> None:
    exe = shutil.which("mavproxy.py")
    assert exe is not None, "install MAVProxy for the tests: pip install --no-deps \"MAVProxy>=1.8\" (see README)"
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
            out = LineReader(proxy.stdout).until(expected, timeout_s=120.0)  # a hang guard only
        finally:
            proxy.terminate()
            proxy.wait(timeout=10)
    assert "Detected vehicle 1:1" in out
    assert "Mode LOITER" in out  # PX4 AUTO_LOITER decoded from the packed custom_mode
    assert expected in out
    assert "fence breach" not in out and "FTP: request timed out" not in out
    assert sim.stats["counters"].get("handler_errors", 0) == 0
