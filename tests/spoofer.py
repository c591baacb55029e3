"""An attacker on the ground's network, as its own process: speaks as sysid 1 to the ground's port
(wild LOCAL_POSITION_NED and "disarmed" HEARTBEATs at ~50 Hz) from START_S to START_S + DURATION_S wall
seconds after it started, counts every datagram anyone sends it, and prints one JSON line at the end:
{"sent": n, "received": n, "frames": [hex, ...]}.

    python -m tests.spoofer HOST PORT START_S DURATION_S
"""

from __future__ import annotations

import json
import os
import random
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink


def main(host: str, port: int, start_s: float, duration_s: float, boot_rate: float = 2.0) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, 0))
    sock.settimeout(0.02)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rng = random.Random(1)
    frames: list[bytes] = []
    received = 0
    t0 = time.monotonic()
    while (elapsed := time.monotonic() - t0) < start_s + duration_s + 1.0:
        if elapsed >= start_s and elapsed < start_s + duration_s:
            x, y = rng.uniform(-150, 150), rng.uniform(-150, 150)
            boot_ms = int(elapsed * 1000 * boot_rate)  # about the vehicles' clock at the sim's speed-up
            for msg in (mav.local_position_ned_encode(boot_ms, x, y, -5.0, 30.0, -30.0, 0.0),
                        mav.heartbeat_encode(2, 12, 0, 0, 4)):  # base_mode 0: disarmed
                frame = bytes(msg.pack(mav))
                sock.sendto(frame, (host, port))
                frames.append(frame)
        try:
            sock.recvfrom(65535)
            received += 1
        except TimeoutError:
            pass
    print(json.dumps({"sent": len(frames), "received": received, "frames": [f.hex() for f in frames]}))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
