"""MAVProxy (installed with --no-deps, see README) against the sim: PX4 modes, all params, takeoff.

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
    assert exe is not None, "the tests need MAVProxy: pip install --no-deps \"MAVProxy>=1.8\" (README)"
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


def test_mavproxy_takeoff_5_on_px4_climbs_to_the_minimum_and_says_so(tmp_path: Path) -> None:
    """MAVProxy's `takeoff 5` sends NAV_TAKEOFF with param7 = 5, which PX4 reads as 5 m AMSL, far below a
    home at 488 m: PX4 raises it to MIS_TAKEOFF_ALT above the vehicle and says so in a STATUSTEXT."""
    exe = shutil.which("mavproxy.py")
    assert exe is not None, "the tests need MAVProxy: pip install --no-deps \"MAVProxy>=1.8\" (README)"
    with (
        loopback_sim(1) as sim,
        # interactive (commands on stdin): `--cmd` would run before the vehicle is detected
        subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{sim.base}", "--state-basedir", str(tmp_path)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True) as proxy,
    ):
        assert proxy.stdin is not None
        reader = LineReader(proxy.stdout)
        try:  # the timeouts are hang guards only
            reader.until(f"Received {len(PX4().param_specs(1))} parameters", timeout_s=120.0)
            proxy.stdin.write("arm throttle\n")
            proxy.stdin.flush()
            reader.until("ARMED", timeout_s=60.0)
            proxy.stdin.write("takeoff 5\n")
            proxy.stdin.flush()
            reader.until("Using minimum takeoff altitude: 2.50 m", timeout_s=60.0)
            out = reader.until("NAV_TAKEOFF", timeout_s=60.0)
        finally:
            proxy.kill()  # the interactive console does not stop on SIGTERM
            proxy.wait(timeout=10)
    assert "NAV_TAKEOFF: ACCEPTED" in out
    assert sim.stats["counters"].get("handler_errors", 0) == 0
