"""Free loopback UDP port blocks for whoever starts the sim on non-default ports (the bench, the tests).

The sim's links bind OS-chosen (ephemeral) ports when their base is 0, so a block handed to a client
must lie below the kernel's ephemeral range, or a sim started a moment later could take one of the
client's ports. Candidates are random so that callers running in parallel spread out.
"""

from __future__ import annotations

import random
import socket

HOST = "127.0.0.1"
# below Linux's default ephemeral range (32768-60999) and above the PX4/ArduPilot defaults (<= 18570+N)
PORT_RANGE = (20000, 32700)


# MAVLink system ids are one byte, 0 = broadcast and 255 = the GCS convention: 1..254 per network.
MAX_VEHICLES = 254

def free_udp_base(count: int, *, rng: random.Random | None = None, tries: int = 200) -> int:
    """A base port P such that P..P+count-1 are all free for UDP on loopback right now."""
    if not 0 < count < PORT_RANGE[1] - PORT_RANGE[0]:
        raise ValueError(f"port block size must be in 1..{PORT_RANGE[1] - PORT_RANGE[0] - 1}, got {count}")
    pick = rng or random.Random()
    for _ in range(tries):
        base = pick.randrange(PORT_RANGE[0], PORT_RANGE[1] - count)
        if _block_free(base, count):
            return base
    raise RuntimeError(f"no block of {count} free UDP ports on {HOST} in {PORT_RANGE}")


def _block_free(base: int, count: int) -> bool:
    socks: list[socket.socket] = []
    try:
        for k in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((HOST, base + k))
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()
    return True


def loopback_argv(count: int, base: int, *, gcs_port: int = 0) -> list[str]:
    """`mavformation-sim` arguments for ``count`` vehicles whose offboard links send to base+i.

    The vehicles' own ports are OS-chosen (clients find them by reply-to-sender or the ready line);
    ``gcs_port`` 0 disables the GCS link, so only the offboard links carry traffic.
    """
    return [
        "--count",
        str(count),
        "--base-port",
        str(base),
        "--bind-port",
        "0",
        "--gcs-port",
        str(gcs_port),
        "--gcs-bind-port",
        "0",
    ]
