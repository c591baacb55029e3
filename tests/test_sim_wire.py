"""The sim's own MAVLink 2 framing (``wire.frame_message``, ``wire.BatchPacker``) gives pymavlink's bytes."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mavformation_sim.wire import BatchPacker, frame_message, mavlink

M = mavlink
MESSAGES = [
    M.MAVLink_heartbeat_message(2, 12, 157, 0x03040000, 4, 3),
    M.MAVLink_battery_status_message(
        0, 0, 1, 32767, [3900] * 4 + [65535] * 6, 1000, -1, -1, 87, 0, 1, [0] * 4, 0, 0
    ),
    M.MAVLink_home_position_message(473977420, 85455940, 488000, 1.0, -2.0, 0.0, [1.0, 0, 0, 0], 0, 0, 0, 7),
    M.MAVLink_attitude_quaternion_message(10, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, [0.0] * 4),
    M.MAVLink_statustext_message(2, b"Failsafe activated", 0, 0),
    M.MAVLink_autopilot_version_message(
        0xE4EF, 0x010F00FF, 0x010F00FF, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0x26AC, 0x11, 7, b"\1" * 18
    ),
    M.MAVLink_file_transfer_protocol_message(0, 245, 190, list(range(251))),
    M.MAVLink_param_value_message(b"MIS_TAKEOFF_ALT", 2.5, 9, 46, 14),
    M.MAVLink_mission_item_int_message(245, 190, 2, 6, 16, 1, 1, 0, 1, 0, float("nan"), 473, 85, 7.0, 0),
]


def _pymavlink_frame(msg: Any, seq: int, sysid: int) -> bytes:
    codec = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    codec.seq = seq
    packed: bytes = msg.pack(codec)
    return packed


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.get_type())
def test_frame_message_is_pymavlink_pack(msg: Any) -> None:
    assert frame_message(msg, 17, 3) == _pymavlink_frame(msg, 17, 3)


position = st.floats(-1e4, 1e4, allow_nan=False, width=32)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(position, position, position), min_size=1, max_size=5), st.integers(0, 255))
def test_batch_packer_is_pymavlink_pack(points: list[tuple[float, float, float]], seq0: int) -> None:
    k = len(points)
    xyz = np.array(points)
    seqs, sysids = (np.arange(k) + seq0) % 256, np.arange(k) + 1
    columns = {"time_boot_ms": 1234, "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "vx": 0.0}
    columns |= {"vy": xyz[:, 0] / 10, "vz": 0.0}
    frames = BatchPacker(M.MAVLink_local_position_ned_message).frames(seqs, sysids, columns)
    for j, got in enumerate(frames):
        msg = M.MAVLink_local_position_ned_message(1234, *xyz[j], 0.0, xyz[j, 0] / 10, 0.0)
        assert got == _pymavlink_frame(msg, int(seqs[j]), int(sysids[j]))
