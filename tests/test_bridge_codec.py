"""Sans-I/O tests of the bridge codec, the tlog framing and the PX4 / ArduPilot flavour strategies."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mavformation.bridge.ardupilot import ArduPilotFlavour
from mavformation.bridge.codec import Codec, command_name, decode_frames, result_name
from mavformation.bridge.flavour import TakeoffPlan, setpoint_type_mask
from mavformation.bridge.flavour_registry import select_flavour
from mavformation.bridge.px4 import PX4Flavour, bytewise_decode, bytewise_encode, custom_mode_of
from mavformation.state import FlightMode


def _vehicle() -> Codec:
    return Codec(src_system=1, src_component=1)


def _heartbeat(codec: Codec, custom_mode: int = 0x03040000, autopilot: int = 12) -> bytes:
    return codec.encode(codec.mav.heartbeat_encode(2, autopilot, 1, custom_mode, 3))


def test_encode_is_mavlink2_and_bumps_seq_after_each_pack() -> None:
    codec = Codec()
    first, second = codec.heartbeat_gcs(), codec.heartbeat_gcs()
    assert first[0] == 0xFD and second[0] == 0xFD
    assert (first[4], second[4]) == (0, 1)  # seq byte of the v2 header
    assert (first[5], first[6]) == (245, 190)
    for _ in range(300):
        codec.heartbeat_gcs()
    assert codec.mav.seq == (2 + 300) % 256


def test_parse_counts_bad_crc_and_garbage_and_keeps_good_frames() -> None:
    vehicle, gcs = _vehicle(), Codec()
    good = _heartbeat(vehicle)
    bad = bytearray(_heartbeat(vehicle))
    bad[-1] ^= 0xFF
    messages = gcs.parse(b"\x00\x11\x22" + bytes(bad) + good)
    assert [m.get_type() for m in messages] == ["HEARTBEAT"]
    assert gcs.stats.bad_crc == 1
    assert gcs.stats.garbage_bytes == 3
    assert gcs.stats.frames_in == 1


def test_stream_parse_reassembles_frames_split_across_chunks() -> None:
    vehicle, gcs = _vehicle(), Codec()
    data = b"".join(_heartbeat(vehicle) for _ in range(3))
    got = [m for i in range(0, len(data), 7) for m in gcs.parse(data[i : i + 7])]
    assert len(got) == 3 and gcs.stats.bad_crc == 0


def test_truncated_datagram_does_not_poison_the_next_one() -> None:
    vehicle, gcs = _vehicle(), Codec()
    frame = _heartbeat(vehicle)
    assert gcs.parse_datagram(frame[:9]) == []
    assert [m.get_type() for m in gcs.parse_datagram(frame)] == ["HEARTBEAT"]
    assert gcs.stats.truncated == 1


def test_command_long_round_trip_keeps_nan_and_targets() -> None:
    gcs = Codec()
    (msg,) = decode_frames(gcs.command_long(3, 22, [math.nan] * 7, confirmation=2))
    assert msg.get_type() == "COMMAND_LONG"
    assert (msg.target_system, msg.target_component, msg.command, msg.confirmation) == (3, 1, 22, 2)
    assert all(math.isnan(getattr(msg, f"param{k}")) for k in range(1, 8))
    with pytest.raises(ValueError, match="expected 7"):
        gcs.command_long(3, 22, [0.0] * 6)


def test_set_position_target_fields() -> None:
    gcs = Codec()
    frame = gcs.set_position_target_local_ned(
        2, time_boot_ms=1234, type_mask=0x0C00, position_ned_m=(1.0, 2.0, -3.0),
        velocity_ned_m_s=(0.5, 0, 0), acceleration_ned_m_s2=(0, 0, 0.1),
    )
    assert frame[0] == 0xFD
    (msg,) = decode_frames(frame)
    assert (msg.target_system, msg.target_component, msg.coordinate_frame) == (2, 1, 1)
    assert msg.type_mask == 0x0C00
    assert (msg.x, msg.y, msg.z, msg.vx, msg.afz) == pytest.approx((1, 2, -3, 0.5, 0.1))
    assert msg.time_boot_ms == 1234


def test_names_for_errors() -> None:
    assert command_name(176) == "MAV_CMD_DO_SET_MODE"
    assert command_name(65000) == "MAV_CMD_65000"
    assert result_name(1) == "TEMPORARILY_REJECTED"
    assert result_name(3) == "UNSUPPORTED"


# ------------------------------------------------------------------ flavours


def test_type_masks_match_the_spec_table() -> None:
    assert setpoint_type_mask(True, True, True, False) == 0x0C00
    assert setpoint_type_mask(True, True, True, True) == 0x0800  # MAVSDK's pos+vel+acc+yaw
    assert setpoint_type_mask(True, False, False, False) == 0x0DF8
    assert setpoint_type_mask(True, False, False, True) == 0x09F8
    assert setpoint_type_mask(False, True, False, False) == 0x0DC7
    assert setpoint_type_mask(True, True, False, False) == 0x0DC0
    assert setpoint_type_mask(False, False, True, False) == 0x0C3F
    with pytest.raises(ValueError, match="at least one"):
        setpoint_type_mask(False, False, False, True)


@pytest.mark.parametrize(
    ("mode", "custom_mode", "params"),
    [
        (FlightMode.HOLD, 0x03040000, (4.0, 3.0)),
        (FlightMode.OFFBOARD, 0x00060000, (6.0, 0.0)),
        (FlightMode.LAND, 0x06040000, (4.0, 6.0)),
        (FlightMode.TAKEOFF, 0x02040000, (4.0, 2.0)),
        (FlightMode.MISSION, 0x04040000, (4.0, 4.0)),
        (FlightMode.RTL, 0x05040000, (4.0, 5.0)),
        (FlightMode.POSITION, 0x00030000, (3.0, 0.0)),
    ],
)
def test_px4_modes_pack_and_request_main_sub_separately(
    mode: FlightMode, custom_mode: int, params: tuple[float, float]
) -> None:
    px4 = PX4Flavour()
    assert custom_mode_of(mode) == custom_mode
    assert px4.decode_mode(1, custom_mode) is mode
    assert px4.set_mode_params(mode, armed=True) == (129.0, *params)
    assert px4.set_mode_params(mode, armed=False)[0] == 1.0


def test_px4_decode_edge_cases() -> None:
    px4 = PX4Flavour()
    assert px4.decode_mode(0, 0x00060000) is FlightMode.UNKNOWN  # CUSTOM_MODE_ENABLED missing
    assert px4.decode_mode(1, 0x00040000) is FlightMode.MISSION  # AUTO sub 0
    assert px4.decode_mode(1, 0x00020000) is FlightMode.OTHER  # ALTCTL
    with pytest.raises(ValueError, match="PX4 has no mode"):
        px4.set_mode_params(FlightMode.OTHER, armed=False)


def test_ardupilot_modes_are_plain_numbers_and_guided_is_offboard() -> None:
    ap = ArduPilotFlavour()
    assert ap.set_mode_params(FlightMode.OFFBOARD, armed=False) == (1.0, 4.0, 0.0)
    assert ap.set_mode_params(FlightMode.LAND, armed=True) == (129.0, 9.0, 0.0)
    assert ap.decode_mode(1, 4) is FlightMode.OFFBOARD
    assert ap.decode_mode(1, 5) is FlightMode.HOLD
    assert ap.decode_mode(1, 9) is FlightMode.LAND
    assert ap.decode_mode(1, 13) is FlightMode.OTHER
    with pytest.raises(ValueError, match="ArduPilot has no mode"):
        ap.set_mode_params(FlightMode.TAKEOFF, armed=False)


def test_takeoff_semantics_differ_per_flavour() -> None:
    px4_plan: TakeoffPlan = PX4Flavour().takeoff_plan(7.5)
    assert [(p.name, p.value, p.param_type) for p in px4_plan.params] == [("MIS_TAKEOFF_ALT", 7.5, 9)]
    assert all(math.isnan(v) for v in px4_plan.command_params)  # finite p7 would be AMSL on PX4
    assert px4_plan.mode_before_arm is None and px4_plan.mode_after is FlightMode.HOLD
    ap_plan = ArduPilotFlavour().takeoff_plan(7.5)
    assert ap_plan.params == () and ap_plan.command_params[6] == 7.5  # relative metres
    assert ap_plan.mode_before_arm is FlightMode.OFFBOARD
    with pytest.raises(ValueError, match="> 0 m"):
        PX4Flavour().takeoff_plan(-1.0)


@given(st.integers(min_value=-(2**31), max_value=2**31 - 1))
def test_px4_int32_params_round_trip_bytewise(value: int) -> None:
    try:
        wire = bytewise_encode(value, 6)
    except ValueError as exc:  # only the signalling-NaN bit patterns are refused
        assert "NaN bit pattern" in str(exc)
        assert math.isnan(struct.unpack("<f", struct.pack("<i", value))[0])
        return
    assert struct.pack("<f", wire) == struct.pack("<i", value)
    assert bytewise_decode(wire, 6) == value


def test_param_encodings_differ_between_flavours() -> None:
    assert PX4Flavour().encode_param(1, 6) == struct.unpack("<f", struct.pack("<i", 1))[0]
    assert ArduPilotFlavour().encode_param(1, 6) == 1.0
    assert ArduPilotFlavour().decode_param(3.0000002, 2) == 3.0
    assert PX4Flavour().encode_param(2.5, 9) == 2.5
    with pytest.raises(ValueError, match="whole value"):
        PX4Flavour().encode_param(1.5, 6)
    with pytest.raises(ValueError, match="not a valid"):
        ArduPilotFlavour().encode_param(300, 2)


def test_flavour_selection() -> None:
    assert select_flavour("auto", 12).name == "px4"
    assert select_flavour("auto", 3).name == "ardupilot"
    assert select_flavour("auto", 0).name == "px4"  # GENERIC emulators use PX4 encoding
    assert select_flavour("ArduPilot", 12).name == "ardupilot"  # the override wins
    with pytest.raises(ValueError, match="expected 'auto'"):
        select_flavour("inav", 12)


# ------------------------------------------------------------------ fast path

_f32 = st.floats(width=32, allow_nan=False)
_i32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
_u32 = st.integers(min_value=0, max_value=2**32 - 1)


@given(
    boot=_u32,
    lpn=st.tuples(_f32, _f32, _f32, _f32, _f32, _f32),
    gpi=st.tuples(_i32, _i32, _i32, _i32, st.integers(-(2**15) + 1, 2**15 - 1), st.integers(0, 65535)),
    att=st.tuples(_f32, _f32, _f32, _f32, _f32, _f32),
)
def test_fast_path_decodes_exactly_like_pymavlink(
    boot: int, lpn: tuple[float, ...], gpi: tuple[int, ...], att: tuple[float, ...]
) -> None:
    vehicle = _vehicle()
    frames = [
        vehicle.encode(vehicle.mav.local_position_ned_encode(boot, *lpn)),
        vehicle.encode(vehicle.mav.global_position_int_encode(boot, *gpi[:4], gpi[4], 0, -gpi[4], gpi[5])),
        vehicle.encode(vehicle.mav.attitude_encode(boot, *att)),
        _heartbeat(vehicle),  # not a fast-path message
    ]
    for frame in frames:
        (fast,) = Codec().parse_datagram(frame)
        (slow,) = Codec().parse(frame)
        assert fast.get_type() == slow.get_type()
        assert fast.to_dict() == slow.to_dict()
        assert (fast.get_srcSystem(), fast.get_srcComponent(), fast.get_seq()) == (1, 1, slow.get_seq())
        assert bytes(fast.get_msgbuf()) == frame


def test_fast_path_counts_bad_crc_and_keeps_order_in_mixed_datagrams() -> None:
    vehicle, gcs = _vehicle(), Codec()
    lpn = vehicle.encode(vehicle.mav.local_position_ned_encode(10, 0, 0, 0, 0, 0, 0))  # all-zero payload
    bad = bytearray(vehicle.encode(vehicle.mav.local_position_ned_encode(11, 1, 2, 3, 4, 5, 6)))
    bad[12] ^= 0x01
    v1 = vehicle.mav.local_position_ned_encode(12, 1, 2, 3, 4, 5, 6).pack(vehicle.mav, force_mavlink1=True)
    assert v1[0] == 0xFE  # MAVLink 1 takes the pymavlink path
    datagram = _heartbeat(vehicle) + lpn + bytes(bad) + b"\x00\x01" + v1
    got = gcs.parse_datagram(datagram)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "LOCAL_POSITION_NED", "LOCAL_POSITION_NED"]
    assert [m.time_boot_ms for m in got[1:]] == [10, 12]
    assert got[1].x == 0.0 and gcs.stats.bad_crc == 1 and gcs.stats.garbage_bytes == 2
    assert gcs.stats.frames_in == 3


@given(
    boot=_u32,
    values=st.lists(_f32, min_size=11, max_size=11),
    mask=st.integers(0, 0xFFFF),
    target=st.integers(0, 255),
    seq=st.integers(0, 255),
)
def test_fast_setpoint_pack_is_byte_identical_to_pymavlink(
    boot: int, values: list[float], mask: int, target: int, seq: int
) -> None:
    ours, reference = Codec(), Codec()
    ours.mav.seq = reference.mav.seq = seq
    frame = ours.set_position_target_local_ned(
        target, time_boot_ms=boot, type_mask=mask, position_ned_m=values[0:3],
        velocity_ned_m_s=values[3:6], acceleration_ned_m_s2=values[6:9], yaw_rad=values[9],
    )
    expected = reference.encode(reference.mav.set_position_target_local_ned_encode(
        boot, target, 1, 1, mask, *values[0:10], 0.0))
    assert frame == expected
    assert ours.mav.seq == (seq + 1) % 256
