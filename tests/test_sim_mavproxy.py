"""MAVProxy (the pip `MAVProxy` in our test extra) connects to the sim, sees PX4 mode names and all params."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from mavformation_sim.flavour import PX4

from tests.sim_harness import free_udp_base, running_sim

pytestmark = pytest.mark.integration


def test_mavproxy_connects_and_reads_px4_modes_and_params(tmp_path: Path) -> None:
    exe = shutil.which("mavproxy.py")
    assert exe is not None, "MAVProxy is part of the test extra (pip install -e .[test])"
    base = free_udp_base(1)
    with (
        running_sim("--count", "1", "--base-port", str(base), "--bind-port", "0", "--gcs-port", "0"),
        subprocess.Popen(
            [
                exe,
                f"--master=udpin:127.0.0.1:{base}",
                "--non-interactive",
                "--daemon",
                "--state-basedir",
                "/tmp",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        ) as proxy,
    ):
        try:
            out, _ = proxy.communicate(timeout=14)  # MAVProxy tries FTP first, then the param list
        except subprocess.TimeoutExpired:
            proxy.terminate()
            out, _ = proxy.communicate(timeout=10)
    assert "Detected vehicle 1:1" in out
    assert "Mode LOITER" in out  # PX4 AUTO_LOITER decoded from the packed custom_mode
    assert f"Received {len(PX4().param_specs(1))} parameters" in out
    assert "fence breach" not in out
