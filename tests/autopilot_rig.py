"""An in-process rig for the simulator's autopilots: real ``Autopilot`` objects over a point-mass fleet on
a manual sim clock, fed messages packed by a GCS-side pymavlink codec and decoded again, so the state
machine sees exactly what it would see from the wire. No sockets, no processes."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest
from mavformation_sim.autopilot import Autopilot
from mavformation_sim.dynamics import PointMassFleet
from mavformation_sim.flavour import Dynamics, flavour_named
from mavformation_sim.geo import GeoOrigin
from mavformation_sim.params import FLOAT_TYPE
from mavformation_sim.telemetry import Telemetry
from mavformation_sim.wire import mavlink, new_codec

M = mavlink
NAN = float("nan")
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
DT = 0.02


class Rig:
    """N autopilots on a manual clock; ``send`` returns what the vehicle answered."""

    def __init__(self, flavour: str = "px4", count: int = 1, dynamics: Dynamics = "ideal") -> None:
        spawn = np.stack([np.zeros(count), np.arange(count) * 3.0, np.zeros(count)], axis=1)
        self.fleet = PointMassFleet(spawn, np.zeros(count))
        self.tel = Telemetry(self.fleet, ORIGIN, 0.0)
        fl = flavour_named(flavour)
        self.aps = [Autopilot(i, fl, self.fleet, ORIGIN, telemetry=self.tel, dynamics=dynamics)
                    for i in range(count)]
        self.tel.autopilots = self.aps
        for ap in self.aps:
            self.tel.add_link(ap.index, ap.sysid, 0.0)
        self.gcs = M.MAVLink(None, 245, 190)
        self.parser = new_codec(1, 1)
        self.t = 0.0
        self.seen: list[Any] = []

    def texts(self) -> list[str]:
        return [m.text for m in self.seen if m.get_type() == "STATUSTEXT"]

    def send(self, msg: Any, i: int = 0) -> list[Any]:
        decoded = self.parser.parse_buffer(msg.pack(self.gcs))
        assert decoded is not None
        self.aps[i].handle(decoded[0], i, self.t)
        return self.drain(i)

    def drain(self, i: int = 0) -> list[Any]:
        out = [m for m, _ in self.aps[i].outbox]
        self.aps[i].outbox.clear()
        self.seen += out
        return out

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            self.fleet.step(DT)
            self.t += DT
            for ap in self.aps:
                ap.step(self.t)

    def command(self, cmd: int, *params: float, i: int = 0) -> int:
        p = [*params, *([NAN] * (7 - len(params)))]
        acks = [
            m
            for m in self.send(M.MAVLink_command_long_message(1 + i, 1, cmd, 0, *p), i)
            if m.get_type() == "COMMAND_ACK"
        ]
        assert len(acks) == 1 and acks[0].command == cmd
        assert (acks[0].target_system, acks[0].target_component) == (245, 190)
        return int(acks[0].result)

    def setpoint(
        self,
        mask: int,
        *,
        frame: int = 1,
        pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
        vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
        acc: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
        i: int = 0,
    ) -> None:
        self.send(
            M.MAVLink_set_position_target_local_ned_message(
                int(self.t * 1000), 1 + i, 1, frame, mask, *pos, *vel, *acc, yaw, 0.0
            ),
            i,
        )

    def airborne(self, alt_m: float = 5.0) -> None:
        self.send(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", alt_m, FLOAT_TYPE))
        assert self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert self.command(M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
        self.run(alt_m / 1.5 + 3.0)
        assert self.fleet.position_ned_m[0, 2] == pytest.approx(-alt_m, abs=0.35)


ACCEPTED, REJECTED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED
POS, VEL, POSVEL, ALL, ACC, BODY_VEL = 0x09F8, 0x09C7, 0x09C0, 0x0800, 0x0C3F, 0x05C7


def upload(rig: Rig, items: list[tuple[int, int, float, float, float]], mission_type: int = 0) -> list[Any]:
    out = rig.send(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
    for seq, (frame, cmd, lat, lon, alt) in enumerate(items):
        assert out[-1].get_type() == "MISSION_REQUEST_INT" and out[-1].seq == seq
        out = rig.send(
            M.MAVLink_mission_item_int_message(
                1,
                1,
                seq,
                frame,
                cmd,
                0,
                1,
                0,
                1.0,
                0,
                NAN,
                round(lat * 1e7),
                round(lon * 1e7),
                alt,
                mission_type,
            )
        )
    return out


def int_wire(value: int) -> float:
    """An INT32 parameter value as PX4 carries it in PARAM_SET's float (bytewise)."""
    wire: float = struct.unpack("<f", struct.pack("<i", value))[0]
    return wire


def drain_battery(rig: Rig, i: int = 0) -> None:
    """Leave vehicle ``i``'s pack below the critical charge, as the sim's battery model does once flown
    down to a floor (SIM_BAT_MIN_PCT) of 3 %: 5 % left."""
    ap = rig.aps[i]
    name = b"SIM_BAT_MIN_PCT" if ap.flavour.name == "px4" else b"SIM_BATT_MIN_PCT"
    rig.send(M.MAVLink_param_set_message(1 + i, 1, name, 3.0, FLOAT_TYPE), i)
    rig.fleet.min_fraction[i] = ap.tuning.battery_min_fraction  # the floor the model drains down to
    rig.fleet.battery_fraction[i] = 0.05
