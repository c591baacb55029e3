"""An attacker on the ground's network, as its own process: on a `go T_MS` line on stdin (sent when the
maneuver starts, T_MS the vehicles' clock then) it speaks as sysid 1 to the ground's port - COUNT wild
LOCAL_POSITION_NED and "disarmed" HEARTBEAT pairs, ~50 a second - and counts every datagram anyone sends
it until stdin closes, then prints one JSON line: {"sent": n, "received": n, "frames": [hex, ...]}.

    python -m tests.spoofer HOST PORT COUNT
"""

from __future__ import annotations

import json
import os
import random
import selectors
import socket
import sys

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink

PERIOD_S = 0.02  # between two frame pairs (a pacing, not a measurement)


def main(host: str, port: int, count: int, boot_rate: float = 2.0) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, 0))
    sock.setblocking(False)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rng = random.Random(1)
    frames: list[bytes] = []
    received = 0
    events = selectors.DefaultSelector()
    events.register(sock, selectors.EVENT_READ)
    events.register(sys.stdin, selectors.EVENT_READ)
    left, boot_ms = 0, 0
    while True:
        for key, _ in events.select(timeout=PERIOD_S if left else None):
            if key.fileobj is sock:
                sock.recvfrom(65535)
                received += 1
                continue
            line = sys.stdin.readline()
            if not line:  # the flight is over
                hexed = [f.hex() for f in frames]
                print(json.dumps({"sent": len(frames), "received": received, "frames": hexed}))
                return
            left, boot_ms = count, int(line.split()[1])
        if left:
            left -= 1
            boot_ms += int(PERIOD_S * 1000 * boot_rate)  # about the vehicles' clock at the sim's speed-up
            x, y = rng.uniform(-150, 150), rng.uniform(-150, 150)
            for msg in (mav.local_position_ned_encode(boot_ms, x, y, -5.0, 30.0, -30.0, 0.0),
                        mav.heartbeat_encode(2, 12, 0, 0, 4)):  # base_mode 0: disarmed
                frame = bytes(msg.pack(mav))
                sock.sendto(frame, (host, port))
                frames.append(frame)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
