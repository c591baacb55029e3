"""`.tlog` writing and reading: our files read back by pymavlink's own log reader, pymavlink-style
files (and damaged ones) read by ours."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from mavformation.telemetry.tlog import TlogWriter, frame_length, iter_frames, read_tlog

T0_US = 1_765_000_000_000_000  # December 2025, in µs


def _frames(n: int, sysid: int = 1) -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    out = []
    for k in range(n):
        msg = mav.local_position_ned_encode(50 * k, 0.5 * k, -0.25 * k, -10.0, 1.0, 0.0, 0.0)
        out.append(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_pymavlink_reads_our_tlog_with_our_timestamps(tmp_path: Path) -> None:
    path = tmp_path / "ours.tlog"
    frames = _frames(30)
    with TlogWriter(path) as writer:
        for k, frame in enumerate(frames):
            if k % 2:
                writer.write(frame, timestamp_us=T0_US + 50_000 * k)
            else:
                writer.tap(T0_US + 50_000 * k, "in", frame)  # the bridge's frame-tap signature
    log = mavutil.mavlink_connection(str(path), dialect="common")
    got = []
    while (msg := log.recv_match()) is not None:
        got.append(msg)
    assert len(got) == len(frames)
    for k, msg in enumerate(got):
        assert msg.get_type() == "LOCAL_POSITION_NED"
        assert msg.time_boot_ms == 50 * k and msg.x == pytest.approx(0.5 * k)
        assert round(msg._timestamp * 1e6) == T0_US + 50_000 * k
    assert [f for _, f in iter_frames(path)] == frames


def test_writer_rejects_partial_frames_and_flushes_on_its_interval(tmp_path: Path) -> None:
    path = tmp_path / "w.tlog"
    now = [0.0]
    writer = TlogWriter(path, flush_interval_s=1.0, monotonic=lambda: now[0])
    frame = _frames(1)[0]
    with pytest.raises(ValueError, match="not one complete MAVLink frame"):
        writer.write(frame[:-1], timestamp_us=T0_US)
    writer.write(frame, timestamp_us=T0_US)
    assert path.stat().st_size == 0  # buffered
    now[0] = 1.5
    writer.write(frame, timestamp_us=T0_US + 1)
    assert path.stat().st_size == 2 * (8 + len(frame))
    writer.close()
    stamps = [t for t, _ in iter_frames(path)]
    assert stamps == [T0_US, T0_US]  # the two low bits carry the link number (MAVProxy), 0 here


def test_reader_skips_garbage_and_a_truncated_tail(tmp_path: Path) -> None:
    path = tmp_path / "damaged.tlog"
    frames = _frames(6, sysid=3)
    with TlogWriter(path) as writer:
        for k, frame in enumerate(frames):
            writer.write(frame, timestamp_us=T0_US + 1000 * k)
    data = bytearray(path.read_bytes())
    record = 8 + len(frames[0])
    data[2 * record:2 * record] = b"\x00\x13garbage"  # junk between records 2 and 3
    data += data[:record][:-4]  # a record cut off while being written
    path.write_bytes(bytes(data))
    messages = list(read_tlog(path))
    assert len(messages) == len(frames)
    assert [m.time_boot_ms for _, m in messages] == [50 * k for k in range(6)]
    assert {m.get_srcSystem() for _, m in messages} == {3}


def test_frame_length_of_signed_v2_and_v1_headers() -> None:
    assert frame_length(bytes([0xFD, 20, 0x01])) == 20 + 12 + 13
    assert frame_length(bytes([0xFD, 20, 0x00])) == 32
    assert frame_length(bytes([0xFE, 28])) == 36
    assert frame_length(bytes([0x55, 1, 2])) is None


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 254), st.integers(0, 2**32 - 1),
                          st.text(st.characters(min_codepoint=33, max_codepoint=126), max_size=50)),
                min_size=1, max_size=20))
def test_statustext_round_trip(tmp_path_factory: pytest.TempPathFactory,
                               records: list[tuple[int, int, str]]) -> None:
    path = tmp_path_factory.mktemp("rt") / "rt.tlog"
    with TlogWriter(path) as writer:
        for k, (sysid, boot_ms, text) in enumerate(records):
            mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
            payload = text.encode("ascii")
            frames = [mav.statustext_encode(6, payload).pack(mav),
                      mav.system_time_encode(0, boot_ms).pack(mav)]
            for frame in frames:
                writer.write(bytes(frame), timestamp_us=T0_US + 4 * k)
    got = list(read_tlog(path))
    assert len(got) == 2 * len(records)
    for k, (sysid, boot_ms, text) in enumerate(records):
        (t1, status), (t2, clock) = got[2 * k], got[2 * k + 1]
        assert t1 == t2 == T0_US + 4 * k
        assert status.get_srcSystem() == clock.get_srcSystem() == sysid
        assert clock.time_boot_ms == boot_ms
        assert status.text == text


@pytest.mark.integration
def test_mavlogdump_reads_our_tlog(tmp_path: Path) -> None:
    import shutil
    import subprocess
    import sys

    path = tmp_path / "dump.tlog"
    with TlogWriter(path) as writer:
        for k, frame in enumerate(_frames(12, sysid=5)):
            writer.write(frame, timestamp_us=T0_US + 100_000 * k)
    tool = shutil.which("mavlogdump.py")
    assert tool is not None, "pymavlink's mavlogdump.py is not on PATH"
    out = subprocess.run([sys.executable, tool, "--types", "LOCAL_POSITION_NED", str(path)],
                         capture_output=True, text=True, timeout=60, check=True,
                         env={**os.environ, "MAVLINK20": "1"}).stdout
    lines = [line for line in out.splitlines() if "LOCAL_POSITION_NED" in line]
    assert len(lines) == 12
    assert "time_boot_ms : 550" in lines[-1]


def test_link_loss_meter_counts_gaps_per_vehicle_over_its_window() -> None:
    from pymavlink.dialects.v10 import common as mavlink1

    from mavformation.telemetry.linkloss import LinkLossMeter

    meter = LinkLossMeter(window_s=1.0)
    v2 = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    v1 = mavlink1.MAVLink(None, srcSystem=7, srcComponent=1)
    assert meter.signals() == {}
    for k in range(40):  # 10 frames/s; vehicle 2 drops every 4th frame during the first 2 s
        stamp = T0_US + 100_000 * k
        frame = bytes(v2.local_position_ned_encode(100 * k, 0, 0, 0, 0, 0, 0).pack(v2))
        v2.seq = (v2.seq + 1) % 256
        if k < 20 and k % 4 == 3:
            continue
        meter.tap(stamp, "in", frame)
        meter.tap(stamp, "out", bytes(v1.heartbeat_encode(6, 8, 0, 0, 4).pack(v1)))  # ours: ignored
        if k == 16:  # the 1 s window holds k = 6..16: 7 frames received after k = 6, 3 gaps (7, 11, 15)
            assert meter.loss(2) == pytest.approx(3 / 10)
        meter.tap(stamp, "in", bytes(v1.heartbeat_encode(2, 12, 0, 0, 4).pack(v1)))  # MAVLink 1
        v1.seq = (v1.seq + 1) % 256
    assert meter.signals() == {"link_loss/2": 0.0, "link_loss/7": 0.0}  # the window forgot the gaps
    meter.tap(T0_US + 4_000_000, "in", b"\x00garbage")  # not a frame: ignored
    with pytest.raises(ValueError, match="window_s"):
        LinkLossMeter(window_s=0.0)


def test_a_late_frame_gives_back_the_loss_its_gap_counted() -> None:
    """PX4 sends request answers from another thread than its streams: frames 28..31 can arrive after 32."""
    from mavformation.telemetry.linkloss import REORDER_WINDOW, SequenceGaps

    gaps = SequenceGaps()
    got = [gaps.gap(3, 1, seq) for seq in (27, 32, 28, 29, 30, 31, 33, 33)]
    assert got == [None, 4, -1, -1, -1, -1, 0, 0]  # 4 counted lost, 4 given back; a repeat loses nothing
    assert [gaps.gap(3, 1, seq) for seq in (255, 0)] == [221, 0]  # forward across the wrap
    # farther behind than the reorder window: the sender restarted its count, and counting goes on from it
    restart = 256 - REORDER_WINDOW - 1
    assert [gaps.gap(3, 1, seq) for seq in (restart, restart + 1)] == [restart - 1, 0]
    assert gaps.gap(3, 2, 9) is None  # per (sysid, compid)


def test_preflight_loss_of_a_reordered_stream_is_zero() -> None:
    from mavformation.preflight.probe import LossCounter

    v = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    frames = []
    for _ in range(200):
        frames.append(bytes(v.heartbeat_encode(2, 12, 0, 0, 4).pack(v)))
        v.seq = (v.seq + 1) % 256
    frames[28:33] = [frames[32], *frames[28:32]]  # one answer overtaken by four stream frames
    counter = LossCounter()
    for frame in frames:
        counter.tap(T0_US, "in", frame)
    assert counter.fraction(3) == (0.0, 200)
    counter.tap(T0_US, "in", frames[-1])  # a repeat of the newest
    assert counter.fraction(3) == (0.0, 201)
