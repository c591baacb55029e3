"""Stateful property tests (Hypothesis ``RuleBasedStateMachine``) of the simulator's protocol state
machines: the autopilot's modes and arming, the mission protocol and the parameter protocol.

Each machine drives the real objects in-process (``tests.autopilot_rig``: messages packed and decoded by
pymavlink, a manual sim clock; ``MissionServer`` directly) through random sequences of what a ground
station, a failsafe or the clock can do, and checks every answer against a small model of what the
MAVLink contract and the flavour's rules (docs/mavlink.md) say it must be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule
from mavformation_sim.commands import FORCE_MAGIC
from mavformation_sim.flavour import Behaviour, ModeDef, flavour_named
from mavformation_sim.mission import ALL_TYPES, FENCE, MISSION, RALLY, MissionServer
from mavformation_sim.params import FLOAT_TYPE, INT_TYPES, decode, encode
from mavformation_sim.wire import mavlink

from tests.autopilot_rig import ACCEPTED, ORIGIN, POS, Rig, drain_battery, upload

M = mavlink
MACHINE_SETTINGS = settings(max_examples=40, stateful_step_count=25, deadline=None,
                            suppress_health_check=[HealthCheck.too_slow])
# fewer runs of the autopilot machines: their clock rule steps the dynamics (most of their time)
FLYING_SETTINGS = settings(MACHINE_SETTINGS, max_examples=20, stateful_step_count=20)


# -- modes and arming ----------------------------------------------------------------------------------
class AutopilotModes(RuleBasedStateMachine):
    """Arming, disarming, take-off and mode requests, an offboard stream switched on and off, a mission
    uploaded and cleared, a drained battery, and the clock — on one PX4 (or ArduPilot) vehicle."""

    flavour = "px4"

    def __init__(self) -> None:
        super().__init__()
        self.rig = Rig(self.flavour)
        self.ap = self.rig.aps[0]
        self.refused = int(self.ap.flavour.refused)
        self.streaming = False
        self.has_mission = False
        self.battery_low = False

    # the model of the pre-arm checks and the mode entry rules (docs/mavlink.md), from the rig's facts
    def _offboard_ok(self) -> bool:
        return not self.ap.flavour.entry_needs_setpoints or self.ap.offboard_alive(self.rig.t)

    def _arm_refused(self) -> bool:
        behaviour = self.ap.behaviour
        return (behaviour in (Behaviour.RTL, Behaviour.LAND)
                or (behaviour is Behaviour.MISSION and not self.has_mission)
                or (behaviour is Behaviour.EXTERNAL and not self._offboard_ok())
                or self.battery_low)

    def _entry_refused(self, mode: ModeDef) -> bool:
        if mode == self.ap.mode:
            return False
        return ((mode.behaviour is Behaviour.EXTERNAL and not self._offboard_ok())
                or (mode.behaviour is Behaviour.MISSION and not self.has_mission))

    @rule(force=st.booleans())
    def arm(self, force: bool) -> None:
        was_armed, refused = self.ap.armed, self._arm_refused()
        result = self.rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_MAGIC if force else 0)
        if was_armed or force or not refused:
            assert result == ACCEPTED and self.ap.armed
        else:
            assert result == self.refused and not self.ap.armed
            assert self.rig.texts()[-1].startswith("Arming denied")

    @rule(force=st.booleans())
    def disarm(self, force: bool) -> None:
        was_armed, flying = self.ap.armed, self.ap.in_air()
        result = self.rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_MAGIC if force else 0)
        if was_armed and flying and not force:
            assert result == self.refused and self.ap.armed
            assert self.rig.texts()[-1] == "Disarming denied: not landed"
        else:
            assert result == ACCEPTED and not self.ap.armed

    @rule()
    def takeoff(self) -> None:
        was_armed = self.ap.armed
        result = self.rig.command(M.MAV_CMD_NAV_TAKEOFF)
        if not was_armed:
            assert result == self.refused and self.rig.texts()[-1] == "Takeoff denied: disarmed"
        if result == ACCEPTED:
            assert self.ap.armed

    @rule(data=st.data())
    def set_mode(self, data: st.DataObject) -> None:
        flavour = self.ap.flavour
        mode = data.draw(st.sampled_from(flavour.modes), label="mode")
        before, refused = self.ap.mode, self._entry_refused(mode)
        refusals = self.ap.counters["refused_mode"]
        if flavour.name == "px4":
            main, sub = (mode.custom_mode >> 16) & 0xFF, (mode.custom_mode >> 24) & 0xFF
        else:
            main, sub = mode.custom_mode, 0
        result = self.rig.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub)
        if refused:
            assert result == self.refused and self.ap.mode == before
            assert self.ap.counters["refused_mode"] == refusals + 1
            return
        assert result == ACCEPTED
        took_off = mode.behaviour is Behaviour.TAKEOFF and self.ap.armed and self.ap.in_air()
        # PX4's take-off mode in the air has nothing to do and goes on to its after-take-off mode
        expected = flavour.role("after_takeoff") if took_off else mode
        assert self.ap.mode == expected

    @rule(on=st.booleans())
    def stream(self, on: bool) -> None:
        self.streaming = on
        if on:
            self.rig.setpoint(POS, pos=(0.0, 0.0, -5.0))

    @rule()
    def upload_mission(self) -> None:
        lat, lon = ORIGIN.lat_deg + 1e-4, ORIGIN.lon_deg
        items = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, lat, lon, 5.0)] * 3
        out = upload(self.rig, items)
        assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == M.MAV_MISSION_ACCEPTED
        self.has_mission = True  # ArduPilot's item 0 is home: two items remain to fly

    @rule()
    def clear_mission(self) -> None:
        out = self.rig.send(M.MAVLink_mission_clear_all_message(1, 1, MISSION))
        assert [m.type for m in out if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_ACCEPTED]
        self.has_mission = False

    @precondition(lambda self: not self.battery_low)
    @rule()
    def drain_battery(self) -> None:
        drain_battery(self.rig)
        self.battery_low = True

    @rule(seconds=st.floats(0.1, 4.0))
    def run(self, seconds: float) -> None:
        for _ in range(max(1, round(seconds / 0.1))):
            if self.streaming:
                self.rig.setpoint(POS, pos=(0.0, 0.0, -5.0))
            self.rig.run(0.1)
            self.rig.drain()

    @invariant()
    def armed_is_one_fact(self) -> None:
        assert bool(self.rig.fleet.armed[0]) == self.ap.armed

    @invariant()
    def disarmed_means_idle(self) -> None:
        if not self.ap.armed:
            assert self.ap.guidance.activity == "idle"

    @invariant()
    def offboard_only_with_a_live_stream(self) -> None:
        # PX4's OFFBOARD without setpoints is left by the failsafe on the step it is noticed
        if self.ap.armed and self.ap.behaviour is Behaviour.EXTERNAL:
            assert self._offboard_ok()

    @invariant()
    def mode_is_in_the_table(self) -> None:
        assert self.ap.mode in self.ap.flavour.modes


class ArduPilotModes(AutopilotModes):
    flavour = "ardupilot"


TestPx4ModesAndArming = AutopilotModes.TestCase
TestPx4ModesAndArming.settings = FLYING_SETTINGS
TestArduPilotModesAndArming = ArduPilotModes.TestCase
TestArduPilotModesAndArming.settings = FLYING_SETTINGS


# -- the mission protocol --------------------------------------------------------------------------------
PEER = (245, 190)
ITEM_FIELDS = ("seq", "frame", "command", "x", "y", "z")


@dataclass(slots=True)
class _Transfer:
    mission_type: int
    count: int
    rows: list[tuple[float, ...]] = field(default_factory=list)  # the items accepted so far


class MissionProtocol(RuleBasedStateMachine):
    """Uploads (with repeated, skipped and unsupported items and restarts), downloads, clears and
    out-of-range requests against one ``MissionServer``; the model is the plan per mission type."""

    def __init__(self) -> None:
        super().__init__()
        self.server = MissionServer(1)
        self.plans: dict[int, list[tuple[float, ...]]] = {MISSION: [], FENCE: [], RALLY: []}
        self.transfer: _Transfer | None = None
        self.last_done: tuple[int, int] | None = None  # (type, count) of the last completed upload
        self.version = 0

    def _one(self, msg: Any) -> Any:
        out = self.server.handle(msg, PEER, 0, None)
        assert len(out) == 1 and out[0][1] == 0
        return out[0][0]

    @staticmethod
    def _row(seq: int, frame: int) -> tuple[float, ...]:
        return (seq, frame, M.MAV_CMD_NAV_WAYPOINT, 473977420 + seq, 85455940, 5.0 + seq)

    @rule(mission_type=st.sampled_from([MISSION, FENCE, RALLY]), count=st.integers(0, 4))
    def start_upload(self, mission_type: int, count: int) -> None:
        reply = self._one(M.MAVLink_mission_count_message(1, 1, count, mission_type))
        if count == 0:
            assert reply.get_type() == "MISSION_ACK" and reply.type == M.MAV_MISSION_ACCEPTED
            self._commit(mission_type, [])
            self.transfer = None
        else:
            assert reply.get_type() == "MISSION_REQUEST_INT"
            assert (reply.seq, reply.mission_type) == (0, mission_type)
            self.transfer = _Transfer(mission_type, count)

    @rule(shift=st.sampled_from([0, 0, 0, -1, 1]), bad_frame=st.booleans(),
          mission_type=st.sampled_from([MISSION, FENCE, RALLY]))
    def send_item(self, shift: int, bad_frame: bool, mission_type: int) -> None:
        t = self.transfer
        kind = t.mission_type if t is not None else mission_type
        seq = max(0, (len(t.rows) if t is not None else 0) + shift)
        frame = M.MAV_FRAME_LOCAL_NED if bad_frame else M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        row = self._row(seq, frame)
        reply = self._one(M.MAVLink_mission_item_int_message(
            1, 1, seq, frame, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, math.nan,
            int(row[3]), int(row[4]), float(row[5]), kind))
        if t is None:  # no transfer: the repeated last item of a finished one is ACKed again
            again = self.last_done == (kind, seq + 1)
            expect = M.MAV_MISSION_ACCEPTED if again else M.MAV_MISSION_OPERATION_CANCELLED
            assert reply.get_type() == "MISSION_ACK" and reply.type == expect
        elif seq != len(t.rows):  # repeated or skipped: the one needed is requested again
            assert reply.get_type() == "MISSION_REQUEST_INT" and reply.seq == len(t.rows)
        elif bad_frame and kind == MISSION:
            assert reply.get_type() == "MISSION_ACK" and reply.type == M.MAV_MISSION_UNSUPPORTED_FRAME
            self.transfer = None
        else:
            t.rows.append(row)
            if len(t.rows) < t.count:
                assert reply.get_type() == "MISSION_REQUEST_INT" and reply.seq == len(t.rows)
            else:
                assert reply.get_type() == "MISSION_ACK" and reply.type == M.MAV_MISSION_ACCEPTED
                self._commit(kind, t.rows)
                self.last_done = (kind, t.count)
                self.transfer = None

    def _commit(self, mission_type: int, rows: list[tuple[float, ...]]) -> None:
        self.plans[mission_type] = list(rows)
        if mission_type == MISSION:
            self.version += 1

    @rule(mission_type=st.sampled_from([MISSION, FENCE, RALLY]))
    def download(self, mission_type: int) -> None:
        count = self._one(M.MAVLink_mission_request_list_message(1, 1, mission_type))
        assert count.get_type() == "MISSION_COUNT" and count.count == len(self.plans[mission_type])
        for seq, row in enumerate(self.plans[mission_type]):
            item = self._one(M.MAVLink_mission_request_int_message(1, 1, seq, mission_type))
            assert tuple(getattr(item, f) for f in ITEM_FIELDS) == row
        past = self._one(M.MAVLink_mission_request_int_message(1, 1, count.count, mission_type))
        assert past.get_type() == "MISSION_ACK" and past.type == M.MAV_MISSION_INVALID_SEQUENCE

    @rule(mission_type=st.sampled_from([MISSION, FENCE, RALLY, ALL_TYPES]))
    def clear(self, mission_type: int) -> None:
        reply = self._one(M.MAVLink_mission_clear_all_message(1, 1, mission_type))
        assert reply.get_type() == "MISSION_ACK" and reply.type == M.MAV_MISSION_ACCEPTED
        for t in (list(self.plans) if mission_type == ALL_TYPES else [mission_type]):
            self._commit(t, [])

    @invariant()
    def plans_match_the_model(self) -> None:
        for t, rows in self.plans.items():
            assert [tuple(getattr(item, f) for f in ITEM_FIELDS) for item in self.server.plans[t]] == rows
        assert self.server.version == self.version


TestMissionProtocol = MissionProtocol.TestCase
TestMissionProtocol.settings = MACHINE_SETTINGS


# -- the parameter protocol --------------------------------------------------------------------------------
class ParamProtocol(RuleBasedStateMachine):
    """PARAM_SET / PARAM_REQUEST_READ (by name and index) / PARAM_REQUEST_LIST, known and unknown names,
    over the wire to one autopilot; the model is the value of every parameter."""

    flavour = "px4"

    def __init__(self) -> None:
        super().__init__()
        self.rig = Rig(self.flavour)
        self.store = self.rig.aps[0].params
        self.names = [self.store.spec(k).name for k in range(len(self.store))]
        self.values = {name: self.store[name] for name in self.names}
        self.encoding = flavour_named(self.flavour).encoding

    def _decoded(self, msg: Any) -> float:
        return decode(msg.param_value, msg.param_type, self.encoding)

    def _check_value(self, msg: Any) -> None:
        assert msg.get_type() == "PARAM_VALUE"
        assert msg.param_id == self.names[msg.param_index] and msg.param_count == len(self.names)
        assert self._decoded(msg) == self.values[msg.param_id]

    @rule(data=st.data())
    def set_known(self, data: st.DataObject) -> None:
        name = data.draw(st.sampled_from(self.names), label="name")
        spec = self.store.spec(self.store.index_of(name))
        if spec.param_type in INT_TYPES:
            value = float(data.draw(st.integers(-1000, 100_000), label="int value"))
        else:
            value = data.draw(st.floats(-1e6, 1e6, width=32), label="float value")
        out = self.rig.send(M.MAVLink_param_set_message(1, 1, name.encode(), encode(value, spec.param_type,
                                                                                   self.encoding),
                                                        spec.param_type))
        if spec.minimum <= value <= spec.maximum:
            self.values[name] = value  # outside its range the set is refused: the echo is the value kept
        assert len(out) == 1  # one echo (PX4 sends it on every link; the rig has one)
        self._check_value(out[0])

    @rule(name=st.sampled_from(["NO_SUCH_PARAM", "MPC_XY_CRUIS", "X"]), by_set=st.booleans())
    def unknown(self, name: str, by_set: bool) -> None:
        before = self.rig.aps[0].counters["unknown_param"]
        if by_set:
            out = self.rig.send(M.MAVLink_param_set_message(1, 1, name.encode(), 1.0, FLOAT_TYPE))
            assert [m.text for m in out] == [f"unknown parameter {name}"]
        else:
            assert self.rig.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1)) == []
        assert self.rig.aps[0].counters["unknown_param"] == before + 1

    @rule(data=st.data(), by_index=st.booleans())
    def read(self, data: st.DataObject, by_index: bool) -> None:
        index = data.draw(st.integers(0, len(self.names) - 1), label="index")
        name = b"" if by_index else self.names[index].encode()
        out = self.rig.send(M.MAVLink_param_request_read_message(1, 1, name, index if by_index else -1))
        assert len(out) == 1 and out[0].param_index == index
        self._check_value(out[0])

    @rule()
    def read_all(self) -> None:
        out = self.rig.send(M.MAVLink_param_request_list_message(1, 1))
        assert [m.param_index for m in out] == list(range(len(self.names)))
        for msg in out:
            self._check_value(msg)


class ArduPilotParamProtocol(ParamProtocol):
    flavour = "ardupilot"


TestPx4ParamProtocol = ParamProtocol.TestCase
TestPx4ParamProtocol.settings = MACHINE_SETTINGS
TestArduPilotParamProtocol = ArduPilotParamProtocol.TestCase
TestArduPilotParamProtocol.settings = MACHINE_SETTINGS
