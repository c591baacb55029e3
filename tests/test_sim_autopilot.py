"""The sim's autopilot state machine and dynamics, driven directly (no sockets, manual sim clock).

Messages are packed by a GCS-side pymavlink codec and decoded again before they reach the autopilot, so
the state machine sees exactly what it would see from the wire.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from mavformation_sim.flavour import ArduPilot, Behaviour
from mavformation_sim.params import FLOAT_TYPE, ParamEncoding, decode, encode
from mavformation_sim.wire import mavlink

from tests.autopilot_rig import (
    ACC,
    ACCEPTED,
    ALL,
    BODY_VEL,
    NAN,
    ORIGIN,
    POS,
    POSVEL,
    REJECTED,
    VEL,
    Rig,
    drain_battery,
    upload,
)

M = mavlink


def test_every_px4_mode_in_the_table_can_be_set_when_flying() -> None:
    rig = Rig()
    rig.airborne()
    flavour = rig.aps[0].flavour
    for mode in flavour.modes:
        if mode.behaviour is Behaviour.EXTERNAL:
            rig.setpoint(POS, pos=(0.0, 0.0, -5.0))
        if mode.behaviour is Behaviour.MISSION:
            continue  # needs a mission: covered below
        main, sub = (mode.custom_mode >> 16) & 0xFF, (mode.custom_mode >> 24) & 0xFF
        assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, main, sub) == ACCEPTED, mode.name
        # in the air a takeoff has nothing to do: PX4 goes on to Hold
        expected = "AUTO_LOITER" if mode.behaviour is Behaviour.TAKEOFF else mode.name
        assert rig.aps[0].mode.name == expected
        if mode.behaviour in (Behaviour.LAND, Behaviour.RTL, Behaviour.TAKEOFF):
            rig.command(M.MAV_CMD_DO_SET_MODE, 129, 4, 3)  # back to Hold before it lands or climbs away
        rig.run(0.1)


def test_mode_refusals_and_the_packed_word_quirk() -> None:
    rig = Rig()
    hold = rig.aps[0].mode
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == REJECTED  # offboard without setpoints
    assert "Switching to Offboard is currently not possible" in rig.texts()
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == REJECTED  # mission without a mission
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 0x04040000, 0) == ACCEPTED  # PX4: truncates to 0, no-op
    assert rig.aps[0].mode == hold
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 99, 0) == REJECTED
    assert rig.command(4242) == M.MAV_RESULT_UNSUPPORTED


def test_commands_are_idempotent_under_retries() -> None:
    rig = Rig()
    results = [rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) for _ in range(4)]
    assert results == [ACCEPTED] * 4 and rig.aps[0].armed
    takeoffs = [rig.command(M.MAV_CMD_NAV_TAKEOFF) for _ in range(4)]
    assert takeoffs == [ACCEPTED] * 4
    rig.run(1.0)
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF) == ACCEPTED  # a late retry does not restart the climb
    rig.run(4.0)
    assert rig.aps[0].mode.name == "AUTO_LOITER"
    assert rig.fleet.position_ned_m[0, 2] == pytest.approx(-2.5, abs=0.3)


def test_arming_rules_and_disarm_in_air_refused() -> None:
    rig = Rig()
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF) == REJECTED
    assert rig.texts() == ["Takeoff denied: disarmed"]
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    rig.airborne()
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == REJECTED
    assert rig.aps[0].armed
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ACCEPTED  # kill: falls
    rig.run(2.0)
    assert rig.fleet.on_ground[0] and not rig.aps[0].armed
    assert "Disarming denied: not landed" in rig.texts()


def test_preflight_auto_disarm() -> None:
    rig = Rig()
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    rig.run(9.5)
    assert rig.aps[0].armed
    rig.run(1.0)
    assert not rig.aps[0].armed  # COM_DISARM_PRFLT = 10 s


@pytest.mark.parametrize("mask", [POS, POSVEL, ALL])
def test_offboard_position_masks_reach_the_target(mask: int) -> None:
    rig = Rig()
    rig.airborne()
    target = (8.0, -3.0, -6.0)
    rig.setpoint(mask, pos=target)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == ACCEPTED
    for _ in range(150):  # stream at 10 Hz for 15 s
        rig.setpoint(mask, pos=target)
        rig.run(0.1)
    assert np.linalg.norm(rig.fleet.position_ned_m[0] - target) < 0.1


@pytest.mark.parametrize(
    ("mask", "frame", "expect"),
    [
        (VEL, 1, (1.0, 2.0, -0.5)),
        (BODY_VEL, 8, (0.0, 1.0, 0.0)),  # yaw is 90 deg: body forward = east
    ],
)
def test_offboard_velocity_in_local_and_body_frames(mask: int, frame: int, expect: tuple[float, ...]) -> None:
    rig = Rig()
    rig.airborne()
    rig.setpoint(POS, pos=(0.0, 0.0, -5.0), yaw=math.pi / 2)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == ACCEPTED
    for _ in range(30):
        rig.setpoint(POS, pos=(0.0, 0.0, -5.0), yaw=math.pi / 2)
        rig.run(0.1)
    vel = (1.0, 2.0, -0.5) if frame == 1 else (1.0, 0.0, 0.0)
    for _ in range(30):
        rig.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, 0, 0, 0, *vel, 0, 0, 0, math.pi / 2, 0.0
            )
        )
        rig.run(0.1)
    assert rig.fleet.velocity_ned_m_s[0] == pytest.approx(expect, abs=0.05)


def test_acceleration_setpoints_and_rejections_are_counted() -> None:
    rig = Rig()
    rig.airborne()
    ap = rig.aps[0]
    rig.setpoint(ACC | (1 << 9), acc=(1.0, 0.0, 0.0))  # force flag with accelerations
    rig.setpoint(0x0FFF)  # ignores everything
    rig.setpoint(POS, frame=7, pos=(1.0, 0.0, 0.0))  # LOCAL_OFFSET_NED: PX4 rejects
    rig.setpoint(POS, frame=9, pos=(1.0, 0.0, 0.0))  # BODY_OFFSET_NED: PX4 rejects
    rig.setpoint(POS, pos=(NAN, 0.0, -5.0))  # NaN in a used field
    rig.send(
        M.MAVLink_set_position_target_local_ned_message(0, 7, 1, 1, POS, 1, 1, -5, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    assert ap.counters["invalid_setpoint"] == 2
    assert ap.counters["unsupported_frame"] == 2
    assert ap.counters["nan_setpoint"] == 1
    assert ap.counters["wrong_target"] == 1
    assert not ap.offboard_alive(rig.t)  # none of them is proof of life
    rig.setpoint(ACC, acc=(1.0, 0.0, 0.0))
    assert ap.offboard_alive(rig.t)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == ACCEPTED
    for _ in range(10):
        rig.setpoint(ACC, acc=(1.0, 0.0, 0.0))
        rig.run(0.1)
    assert rig.fleet.velocity_ned_m_s[0, 0] == pytest.approx(1.0, abs=0.1)


def test_calibrated_acceleration_setpoints_build_up_through_the_attitude_lag_against_drag() -> None:
    rig = Rig(dynamics="calibrated")
    ap = rig.aps[0]
    rig.airborne()
    rig.setpoint(ACC, acc=(1.0, 0.0, 0.0))
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == ACCEPTED
    for _ in range(10):
        rig.setpoint(ACC, acc=(1.0, 0.0, 0.0))
        rig.run(0.1)
    # v' = a (1 - e^(-t/τ)) - c v: the attitude lag τ (1/MC_ROLL_P) and SIH's drag c (SIH_KDV / SIH_MASS)
    tau, c, t = ap.tuning.lag_xy_s, ap.tuning.drag_1_s, 1.0
    assert tau > 0.0 and c > 0.0
    k = tau / (1.0 - c * tau)
    expected = 1.0 / c + k * math.exp(-t / tau) - (1.0 / c + k) * math.exp(-c * t)
    assert rig.fleet.velocity_ned_m_s[0, 0] == pytest.approx(expected, abs=0.05)


@pytest.mark.parametrize(
    ("action", "mode"), [(0, "POSCTL"), (3, "AUTO_RTL"), (4, "AUTO_LAND"), (5, "AUTO_LOITER")]
)
def test_offboard_loss_failsafe(action: int, mode: str) -> None:
    rig = Rig()
    rig.airborne()
    ap = rig.aps[0]
    value = struct.unpack("<f", struct.pack("<i", action))[0]
    rig.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", value, M.MAV_PARAM_TYPE_INT32))
    rig.setpoint(POS, pos=(0.0, 0.0, -5.0))
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == ACCEPTED
    rig.run(0.9)
    assert ap.mode.name == "OFFBOARD"
    rig.run(0.3)  # > COM_OF_LOSS_T = 1 s since the last setpoint
    assert ap.mode.name == mode
    assert ap.counters["offboard_loss_failsafe"] == 1
    rig.setpoint(POS, pos=(0.0, 0.0, -5.0))
    rig.run(0.5)
    assert ap.mode.name == mode  # the stream resuming does not bring OFFBOARD back


def test_land_then_auto_disarm_after_com_disarm_land() -> None:
    rig = Rig()
    rig.airborne(3.0)
    assert rig.command(M.MAV_CMD_NAV_LAND) == ACCEPTED
    assert rig.aps[0].landed_state() == M.MAV_LANDED_STATE_LANDING
    rig.run(3.0 / 0.7 + 1.0)
    assert rig.aps[0].landed_state() == M.MAV_LANDED_STATE_ON_GROUND
    assert rig.aps[0].armed
    rig.run(2.5)
    assert not rig.aps[0].armed


def test_rtl_returns_home_and_lands() -> None:
    rig = Rig()
    rig.send(M.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 8.0, FLOAT_TYPE))
    rig.airborne()
    rig.setpoint(POS, pos=(15.0, 10.0, -5.0))
    rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0)
    for _ in range(80):
        rig.setpoint(POS, pos=(15.0, 10.0, -5.0))
        rig.run(0.1)
    assert rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACCEPTED
    peak = 0.0
    for _ in range(60):
        rig.run(0.5)
        peak = min(peak, float(rig.fleet.position_ned_m[0, 2]))
    assert peak == pytest.approx(-8.0, abs=0.5)
    assert np.linalg.norm(rig.fleet.position_ned_m[0, :2]) < 0.5
    assert rig.fleet.on_ground[0] and not rig.aps[0].armed


def test_reposition_command_int_holds_at_the_target() -> None:
    rig = Rig()
    rig.airborne()
    lat, lon = ORIGIN.to_global(np.array(20.0), np.array(-10.0))
    rig.send(
        M.MAVLink_command_int_message(
            1,
            1,
            M.MAV_FRAME_GLOBAL_INT,
            M.MAV_CMD_DO_REPOSITION,
            0,
            0,
            -1,
            1,
            0,
            NAN,
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            495.0,
        )
    )
    rig.run(12.0)
    assert rig.aps[0].mode.name == "AUTO_LOITER"
    assert rig.fleet.position_ned_m[0] == pytest.approx((20.0, -10.0, -7.0), abs=0.2)


def test_mission_upload_retries_download_and_flight() -> None:
    rig = Rig()
    lat0, lon0 = ORIGIN.lat_deg, ORIGIN.lon_deg
    dlat = 1 / 111_195.0
    items = [
        (3, 16, lat0 + 10 * dlat, lon0, 6.0),
        (2, 178, 0.0, 0.0, 0.0),
        (6, 16, lat0 + 20 * dlat, lon0, 7.0),
    ]
    out = rig.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    out = rig.send(
        M.MAVLink_mission_item_int_message(1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, 0, 0, 5, 0)
    )  # out of order
    assert out[-1].get_type() == "MISSION_REQUEST_INT" and out[-1].seq == 0
    out = upload(rig, items)
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == M.MAV_MISSION_ACCEPTED
    out = rig.send(
        M.MAVLink_mission_item_int_message(1, 1, 2, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 7, 0)
    )  # lost ACK
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == M.MAV_MISSION_ACCEPTED
    count = rig.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert count[-1].count == 3
    item = rig.send(M.MAVLink_mission_request_int_message(1, 1, 2, 0))[-1]
    assert (item.get_type(), item.seq, item.frame, item.z) == ("MISSION_ITEM_INT", 2, 6, 7.0)
    legacy = rig.send(M.MAVLink_mission_request_message(1, 1, 0, 0))[-1]
    assert legacy.get_type() == "MISSION_ITEM" and legacy.x == pytest.approx(lat0 + 10 * dlat)
    for mission_type in (1, 2):  # fence and rally plans are accepted
        assert upload(rig, [(0, 5001, lat0, lon0, 0.0)], mission_type)[-1].type == M.MAV_MISSION_ACCEPTED
    current = rig.send(M.MAVLink_mission_set_current_message(1, 1, 1))
    assert current[-1].get_type() == "MISSION_CURRENT" and current[-1].seq == 1
    rig.send(M.MAVLink_mission_set_current_message(1, 1, 0))
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 4, 4) == ACCEPTED
    seen: list[Any] = []
    for _ in range(40):
        rig.run(1.0)
        seen += rig.drain()
    reached = [m.seq for m in seen if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2]
    final = [m for m in seen if m.get_type() == "MISSION_CURRENT"][-1]
    assert final.mission_state == M.MISSION_STATE_COMPLETE and final.total == 3
    assert rig.aps[0].mode.name == "AUTO_LOITER"
    assert rig.fleet.position_ned_m[0] == pytest.approx((20.0, 0.0, -7.0), abs=0.5)
    assert rig.send(M.MAVLink_mission_clear_all_message(1, 1, 0))[-1].type == M.MAV_MISSION_ACCEPTED
    assert rig.aps[0].mission_state == M.MISSION_STATE_NO_MISSION


def test_ardupilot_guided_takeoff_item0_and_velocity_timeout() -> None:
    rig = Rig("ardupilot")
    ap = rig.aps[0]
    assert ap.mode.name == "STABILIZE"
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0) == M.MAV_RESULT_FAILED  # disarmed
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == ACCEPTED
    assert ap.mode.custom_mode == 4
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0) == ACCEPTED  # relative metres
    rig.run(6.0)
    assert rig.fleet.position_ned_m[0, 2] == pytest.approx(-4.0, abs=0.3)
    assert ap.mode.name == "GUIDED"
    mask = 0x0DC7  # ArduPilot velocity mask (all three axes)
    rig.send(
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, mask, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)
    )
    rig.run(2.5)
    assert rig.fleet.velocity_ned_m_s[0, 0] == pytest.approx(1.0, abs=0.05)
    rig.run(2.0)  # > GUID_TIMEOUT = 3 s without a new velocity command: it stops
    assert abs(rig.fleet.velocity_ned_m_s[0, 0]) < 0.3
    rig.run(2.0)
    assert abs(rig.fleet.velocity_ned_m_s[0, 0]) < 0.05
    rig.send(
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x09F8, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    assert ap.counters["invalid_setpoint"] == 0
    rig.send(
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0DFB, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    assert ap.counters["invalid_setpoint"] == 1  # ArduPilot wants all three axes
    home = rig.send(M.MAVLink_mission_request_int_message(1, 1, 0, 0))[-1]
    assert home.get_type() == "MISSION_ITEM_INT" and home.x == round(ap.home_lat_deg * 1e7)


@pytest.mark.parametrize("name", ["px4", "ardupilot"])
def test_param_protocol_encoding(name: str) -> None:
    rig = Rig(name)
    ap = rig.aps[0]
    listed = rig.send(M.MAVLink_param_request_list_message(1, 1))
    assert len(listed) == len(ap.params) and all(v.param_count == len(ap.params) for v in listed)
    assert [v.param_index for v in listed] == list(range(len(ap.params)))
    sysid_name = "MAV_SYS_ID" if name == "px4" else "SYSID_THISMAV"
    value = next(v for v in listed if v.param_id == sysid_name)
    if name == "px4":
        assert value.param_type == M.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 1  # bytewise
    else:
        assert value.param_value == 1.0  # C-cast
    by_index = rig.send(M.MAVLink_param_request_read_message(1, 1, b"", value.param_index))
    assert by_index[0].param_id == sysid_name
    assert rig.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)) == []
    assert ap.counters["unknown_param"] == 1


@settings(max_examples=60, deadline=None)
@given(st.integers(-(2**31), 2**31 - 1), st.sampled_from(list(ParamEncoding)))
def test_int_param_encodings_round_trip(value: int, encoding: ParamEncoding) -> None:
    # bit patterns of signalling NaNs do not survive Python's float32 -> float64 -> float32 (known limit)
    assume(not ((value >> 23) & 0xFF == 0xFF and value & 0x7FFFFF and not value & 0x400000))
    wire = encode(value, M.MAV_PARAM_TYPE_INT32, encoding)
    back = decode(struct.unpack("<f", struct.pack("<f", wire))[0], M.MAV_PARAM_TYPE_INT32, encoding)
    if encoding is ParamEncoding.BYTEWISE:
        assert back == value
    else:
        assert back == pytest.approx(value, rel=1e-7)


@settings(max_examples=60, deadline=None)
@given(st.floats(-2000, 2000), st.floats(-2000, 2000))
def test_geo_projection_round_trip(north: float, east: float) -> None:
    lat, lon = ORIGIN.to_global(np.array(north), np.array(east))
    n2, e2 = ORIGIN.to_local(lat, lon)
    assert float(n2) == pytest.approx(north, abs=1e-4)
    assert float(e2) == pytest.approx(east, abs=1e-4)


def test_ardupilot_modes_are_plain_numbers() -> None:
    fl = ArduPilot()
    assert {m.name: m.custom_mode for m in fl.modes}["GUIDED"] == 4
    assert fl.from_set_mode(6, 0) is not None and fl.from_set_mode(6, 0).name == "RTL"  # type: ignore[union-attr]


def test_mission_with_takeoff_land_and_return_items() -> None:
    rig = Rig()
    lat0, lon0 = ORIGIN.lat_deg, ORIGIN.lon_deg
    dlat = 1 / 111_195.0
    items = [(6, 22, 0.0, 0.0, 4.0), (6, 16, lat0 + 12 * dlat, lon0, 4.0), (6, 20, 0.0, 0.0, 0.0)]
    rig.send(M.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 6.0, FLOAT_TYPE))
    assert upload(rig, items)[-1].type == M.MAV_MISSION_ACCEPTED
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert rig.command(M.MAV_CMD_MISSION_START, 0) == ACCEPTED
    assert rig.aps[0].mode.name == "AUTO_MISSION"
    seen: list[Any] = []
    peak = 0.0
    for _ in range(100):
        rig.run(0.5)
        peak = min(peak, float(rig.fleet.position_ned_m[0, 2]))
        seen += rig.drain()
    assert [m.seq for m in seen if m.get_type() == "MISSION_ITEM_REACHED"] == [0, 1, 2]
    assert peak == pytest.approx(-6.0, abs=0.3)  # RTL climbed to RTL_RETURN_ALT before returning
    assert np.linalg.norm(rig.fleet.position_ned_m[0, :2]) < 0.5 and rig.fleet.on_ground[0]
    assert not rig.aps[0].armed and rig.aps[0].mission_state == M.MISSION_STATE_COMPLETE


def test_set_mode_message_for_both_flavours() -> None:
    px4 = Rig()
    px4.send(M.MAVLink_set_mode_message(1, 1, (6 << 16)))  # OFFBOARD without setpoints: refused
    assert px4.aps[0].counters["refused_mode"] == 1
    px4.send(M.MAVLink_set_mode_message(1, 1, (3 << 16)))
    assert px4.aps[0].mode.name == "POSCTL"
    ardu = Rig("ardupilot")
    ardu.send(M.MAVLink_set_mode_message(1, 1, 5))
    assert ardu.aps[0].mode.name == "LOITER"


def test_gcs_link_loss_failsafe_when_enabled() -> None:
    rig = Rig()
    rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
    rig.airborne()
    rig.run(15.0)
    assert rig.aps[0].mode.name == "AUTO_LOITER"  # NAV_DLL_ACT = 0: disabled by default, as on PX4
    on = struct.unpack("<f", struct.pack("<i", 2))[0]
    rig.send(M.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", on, M.MAV_PARAM_TYPE_INT32))
    rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
    rig.run(9.0)
    assert rig.aps[0].mode.name == "AUTO_LOITER"
    rig.run(1.5)  # > COM_DL_LOSS_T = 10 s without a GCS heartbeat
    assert rig.aps[0].mode.name == "AUTO_RTL"
    assert rig.aps[0].counters["gcs_loss_failsafe"] == 1


def test_ftp_requests_are_refused_at_once() -> None:
    rig = Rig()
    open_ro = struct.pack("<HBBBBBBI", 41, 0, 4, 0, 0, 0, 0, 0) + b"@PARAM/param.pck"
    reply = rig.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(open_ro.ljust(251, b"\0"))))
    assert [m.get_type() for m in reply] == ["FILE_TRANSFER_PROTOCOL"]
    assert (reply[0].target_system, reply[0].target_component) == (245, 190)
    seq, _, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply[0].payload))
    assert (seq, opcode, size, req_opcode, reply[0].payload[12]) == (42, 129, 1, 4, 10)  # NAK FileNotFound
    reset = struct.pack("<HBBBBBBI", 7, 0, 2, 0, 0, 0, 0, 0)
    ack = rig.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(reset.ljust(251, b"\0"))))
    assert struct.unpack_from("<HBB", bytes(ack[0].payload)) == (8, 0, 128)


@pytest.mark.parametrize(("param7", "climb_m", "severity"), [
    (NAN, 2.5, M.MAV_SEVERITY_INFO),  # no altitude: MIS_TAKEOFF_ALT above the vehicle, said as info
    (5.0, 2.5, M.MAV_SEVERITY_CRITICAL),  # 5 m AMSL, far below home: raised to the minimum, said loudly
    (ORIGIN.alt_m + 8.0, 8.0, None),  # a usable AMSL altitude is flown as given
])
def test_px4_takeoff_altitude_is_amsl_and_never_below_mis_takeoff_alt(param7: float, climb_m: float,
                                                                       severity: int | None) -> None:
    rig = Rig()
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, param7) == ACCEPTED
    notes = [m for m in rig.seen if m.get_type() == "STATUSTEXT" and "takeoff altitude" in m.text]
    if severity is None:
        assert not notes
    else:
        assert [(m.severity, m.text) for m in notes] == [(severity, "Using minimum takeoff altitude: 2.50 m")]
    rig.run(climb_m / 1.5 + 4.0)
    assert rig.aps[0].mode.name == "AUTO_LOITER"
    assert -rig.fleet.position_ned_m[0, 2] == pytest.approx(climb_m, abs=0.3)


def test_ardupilot_refuses_a_takeoff_that_is_not_above_the_vehicle() -> None:
    rig = Rig("ardupilot")
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == ACCEPTED  # GUIDED
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    for below in (0.0, -2.0):  # param7 is relative to home: 0 m is where it stands
        assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, below) == M.MAV_RESULT_FAILED
    assert any("not above the vehicle" in t for t in rig.texts())
    rig.run(2.0)
    assert rig.fleet.position_ned_m[0, 2] == pytest.approx(0.0, abs=0.05)  # still on the ground
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == ACCEPTED
    rig.run(6.0)
    assert rig.fleet.position_ned_m[0, 2] == pytest.approx(-5.0, abs=0.3)


def _set_int(rig: Rig, name: str, value: int) -> None:
    wire = struct.unpack("<f", struct.pack("<i", value))[0] if rig.aps[0].flavour.name == "px4" else value
    rig.send(M.MAVLink_param_set_message(1, 1, name.encode(), wire, M.MAV_PARAM_TYPE_INT32))


@pytest.mark.parametrize("action", [6, 7])
def test_offboard_loss_actions_6_and_7_disarm_in_the_air(action: int) -> None:
    rig = Rig()
    rig.airborne()
    ap = rig.aps[0]
    _set_int(rig, "COM_OBL_RC_ACT", action)
    rig.setpoint(POS, pos=(0.0, 0.0, -5.0))
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == ACCEPTED
    rig.run(1.2)  # > COM_OF_LOSS_T = 1 s since the last setpoint
    assert (ap.armed, bool(rig.fleet.armed[0]), ap.mode.name) == (False, False, "OFFBOARD")
    assert ap.counters["offboard_loss_failsafe"] == 1
    rig.drain()
    assert "Failsafe activated: offboard signal lost" in rig.texts()


@pytest.mark.parametrize(("action", "mode", "armed"), [
    (1, "AUTO_LOITER", True), (2, "AUTO_RTL", True), (3, "AUTO_LAND", True), (4, "OFFBOARD", False),
])
def test_px4_gcs_loss_holds_returns_lands_or_terminates(action: int, mode: str, armed: bool) -> None:
    rig = Rig()
    rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
    rig.airborne()
    ap = rig.aps[0]
    _set_int(rig, "NAV_DLL_ACT", action)
    rig.setpoint(POS, pos=(0.0, 0.0, -5.0))
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == ACCEPTED
    rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
    for _ in range(105):  # 10.5 s: setpoints keep coming, GCS heartbeats do not (COM_DL_LOSS_T = 10 s)
        rig.setpoint(POS, pos=(0.0, 0.0, -5.0))
        rig.run(0.1)
    assert (ap.mode.name, ap.armed) == (mode, armed)
    assert ap.counters["gcs_loss_failsafe"] == 1
    assert ap.counters["offboard_loss_failsafe"] == 0


def test_ardupilot_fs_gcs_enable_returns_after_fs_gcs_timeout_and_not_when_off() -> None:
    def flown(enable: int) -> Any:
        rig = Rig("ardupilot")
        rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
        rig.send(M.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", float(enable), M.MAV_PARAM_TYPE_INT8))
        assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == ACCEPTED
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0) == ACCEPTED
        rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
        rig.run(4.9)
        assert rig.aps[0].mode.name == "GUIDED"  # FS_GCS_TIMEOUT = 5 s not yet over
        rig.run(0.3)
        return rig.aps[0]

    on, off = flown(1), flown(0)
    assert (on.mode.name, on.counters["gcs_loss_failsafe"]) == ("RTL", 1)
    assert (off.mode.name, off.counters["gcs_loss_failsafe"]) == ("GUIDED", 0)


def test_arming_is_refused_on_a_critically_low_battery_unless_forced() -> None:
    rig = Rig()
    ap = rig.aps[0]
    drain_battery(rig)  # 5 % left, below BAT_CRIT_THR = 7 %
    rig.run(1.0)
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == REJECTED
    assert not ap.armed and rig.texts()[-1] == "Arming denied: battery critically low"
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == ACCEPTED and ap.armed


@pytest.mark.parametrize("name", ["px4", "ardupilot"])
def test_a_paused_mission_brakes_ahead_holds_and_continues_at_its_leg_speed(name: str) -> None:
    """ArduCopter pauses and continues a mission in AUTO with DO_PAUSE_CONTINUE; PX4 refuses it
    (UNSUPPORTED, as it does not implement it) and pauses in HOLD, continuing in MISSION. Either way the
    vehicle brakes to a stop ahead (never flying back), and flies on at the leg's DO_CHANGE_SPEED
    (1 m/s here), not at the cruise speed."""
    rig = Rig(name)
    ap = rig.aps[0]
    lat0, lon0 = ORIGIN.lat_deg, ORIGIN.lon_deg
    dlat = 1 / 111_195.0
    home = [(0, 16, lat0, lon0, 0.0)] if name == "ardupilot" else []
    far = (3, 16, lat0 + 60 * dlat, lon0, 5.0)
    upload(rig, [*home, (3, 22, lat0, lon0, 5.0), (2, 178, 0.0, 0.0, 0.0), far])
    if name == "ardupilot":
        assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == ACCEPTED  # GUIDED to arm and take off
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    auto = (1, 3) if name == "ardupilot" else (129, 4, 4)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, *auto) == ACCEPTED
    rig.run(12.0)
    assert rig.fleet.velocity_ned_m_s[0, 0] == pytest.approx(1.0, abs=0.02)
    mission_mode = ap.mode.name
    north = rig.fleet.position_ned_m[0, 0]
    result = rig.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 0)
    if name == "ardupilot":
        assert result == ACCEPTED and ap.mission_state == M.MISSION_STATE_PAUSED
    else:
        assert result == M.MAV_RESULT_UNSUPPORTED
        assert rig.command(M.MAV_CMD_DO_SET_MODE, 129, 4, 3) == ACCEPTED  # AUTO_LOITER
    track = []
    for _ in range(250):
        rig.run(0.02)
        track.append(rig.fleet.position_ned_m[0, 0])
    assert abs(rig.fleet.velocity_ned_m_s[0, 0]) < 0.05
    # braked ahead onto its stopping point, v / k_p on (the cascade settles on it with < 10 % overshoot
    # instead of flying back the braking distance)
    assert max(track) - track[-1] < 0.1 and min(track) >= north
    assert track[-1] - north == pytest.approx(1.0 / ap.tuning.kp_xy, abs=0.05)
    if name == "ardupilot":
        assert ap.mode.name == mission_mode
        assert rig.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 1) == ACCEPTED
        assert ap.mission_state == M.MISSION_STATE_ACTIVE
    else:
        assert rig.command(M.MAV_CMD_DO_SET_MODE, *auto) == ACCEPTED
    rig.run(4.0)
    assert ap.mode.name == mission_mode
    assert rig.fleet.velocity_ned_m_s[0, 0] == pytest.approx(1.0, abs=0.02)
